"""Training curves of several runs side by side, at matched steps (from each WORKDIR/metrics.jsonl).

    python experiments/compare_runs.py runs/f1_q150 runs/f1_aux runs/f1_q500 --every 100

For each run and step range [k*every, (k+1)*every): the mean of each term (default: loss,
refined_cls = refined focal, centre_err = mean centre error of matched queries in metres, aux_2d)
and the median s/step, as a markdown table. Ranges a run has not reached are left empty.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def read(workdir) -> list[dict]:
    path = Path(workdir) / "metrics.jsonl"
    if not path.is_file():
        raise SystemExit(f"compare_runs: no metrics.jsonl in {workdir}")
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="training workdirs")
    p.add_argument("--every", type=int, default=100, help="steps per row")
    p.add_argument("--terms", default="loss,refined_cls,centre_err,aux_2d")
    args = p.parse_args(argv)
    terms = args.terms.split(",")
    rows = {r: read(r) for r in args.runs}
    last = max(max(m["step"] for m in ms) for ms in rows.values())
    head = ["steps"] + [f"{Path(r).name} {t}" for r in args.runs for t in terms + ["s/step"]]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for lo in range(0, last, args.every):
        cells = [f"{lo + 1}-{lo + args.every}"]
        for r in args.runs:
            chunk = [m for m in rows[r] if lo < m["step"] <= lo + args.every]
            for t in terms:
                vals = [m[t] for m in chunk if t in m]
                cells.append(f"{np.mean(vals):.3f}" if vals else "")
            cells.append(f"{np.median([m['s_per_step'] for m in chunk]):.1f}" if chunk else "")
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
