"""A speedrun probe: one f1 recipe from nothing for a fixed wall-clock budget, then its detection
metrics on an unseen world (BENCHMARKS.md "Time to track": every change is scored at equal wall
time, not equal steps, so a change that slows the step pays for it).

    python experiments/speedrun.py runs/probe_base --config shipped_f1 --minutes 12 \
        --train worlds/easy_train --val worlds/easy_val

The budget counts from the start of training (worlds are made beforehand, the same for every
probe): ``--calibrate`` steps measure the step time (and compile), the schedule's length
(``total_steps``) is then set so that it ends at the budget, and training resumes to it (a stage
that overruns gets SIGINT and saves). Then ``pfjax track --task detection`` + ``pfjax eval`` on
``--val`` (split val). One JSON line per probe is appended to ``--table`` (default
RUNDIR/../speedrun.jsonl): config, minutes, steps, s/step, mAP, NDS, per-class AP, AP by distance threshold, TP errors.
A finished probe (RUNDIR/probe.json) is not rerun.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_pftrack as tp  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rundir", type=Path)
    p.add_argument("--config", required=True, help="an f1 config with overrides, e.g. 'shipped_f1:lr=2e-4'")
    p.add_argument("--minutes", type=float, default=12.0, help="training wall-clock budget (default 12)")
    p.add_argument("--train", type=Path, required=True, help="training world (split train)")
    p.add_argument("--val", type=Path, required=True, help="unseen evaluation world (split val)")
    p.add_argument("--calibrate", type=int, default=15, help="steps that measure the step time (default 15)")
    p.add_argument("--table", type=Path, default=None, help="JSON-lines table (default RUNDIR/../speedrun.jsonl)")
    args = p.parse_args(argv)
    run = args.rundir
    run.mkdir(parents=True, exist_ok=True)
    if (run / "probe.json").exists():
        print((run / "probe.json").read_text())
        return 0
    log = open(run / "stages.log", "a")
    t0 = time.time()
    info = tp.train_stage("f1", run / "f1", args.config, args.train, deadline=t0 + 60 * args.minutes,
                          calibrate=args.calibrate, min_steps=args.calibrate + 1, max_steps=10 ** 6, log=log)
    val = ["--dataroot", args.val, "--version", tp.V, "--split", "val"]
    out = run / "detection.json"
    code, _ = tp.pfjax("track", "--checkpoint", run / "f1", *val, "--task", "detection", "--out", out,
                       "--no-progress", log=log)
    code, text = tp.pfjax("eval", *val, "--results", out, "--task", "detection", "--json", log=log) if code == 0 else (code, "")
    if code:
        raise SystemExit(f"speedrun: track / eval failed (exit {code}); see {run / 'stages.log'}")
    m = json.loads(text)
    row = dict(config=args.config, minutes=args.minutes, steps=info["steps"], s_per_step=info["s_per_step"],
               first_step_s=info["first_step_s"], train_s=info["seconds"], mAP=round(m["mean_ap"], 4),
               NDS=round(m["nd_score"], 4), class_ap={k: round(v, 3) for k, v in m["mean_dist_aps"].items()},
               ap_by_threshold={th: round(sum(d[th] for d in m["label_aps"].values()) / len(m["label_aps"]), 4)
                                for th in next(iter(m["label_aps"].values()))},
               tp_errors={k: round(float(v), 3) for k, v in m["tp_errors"].items()}, last_loss=info["last_loss"])
    (run / "probe.json").write_text(json.dumps(row, indent=1) + "\n")
    table = args.table or run.parent / "speedrun.jsonl"
    with open(table, "a") as f:
        f.write(json.dumps(dict(run=run.name, **row)) + "\n")
    print(json.dumps(row, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
