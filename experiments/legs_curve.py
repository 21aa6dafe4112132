"""mAP / NDS against cumulative training minutes: a chain of legs beside runs made of speedrun legs.

    python experiments/legs_curve.py --chain experiments/models/centre_f1/legs.jsonl \\
        --speedrun experiments/models/centre_f1/from_nothing.jsonl --out docs/images/depth_first_curve.png

``--chain``: one JSON line per leg of a model trained in legs (``leg``, ``cum_minutes``, ``mAP``, ``NDS``; the
rows of BENCHMARKS.md's legs tables, e.g. ``experiments/models/centre_f1/legs.jsonl``). ``--speedrun``: tables
written by ``experiments/speedrun.py`` (one line per leg of one run, in the order they ran); a table's legs are
drawn at the running sum of their ``minutes`` budgets. Every point should be scored on the same world.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        raise SystemExit(f"legs_curve: no such file: {path}")
    rows = []
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise SystemExit(f"legs_curve: {path} line {i} is not JSON: {e}")
    return rows


def chain_points(rows: list[dict], path: Path) -> list[tuple]:
    """-> [(minutes, mAP, NDS, label)] of a chain of legs."""
    try:
        return [(float(r["cum_minutes"]), float(r["mAP"]), float(r["NDS"]), str(r["leg"])) for r in rows]
    except KeyError as e:
        raise SystemExit(f"legs_curve: {path}: a row has no field {e} (need leg, cum_minutes, mAP, NDS)")


def speedrun_points(rows: list[dict], path: Path) -> list[tuple]:
    """-> [(cumulative minutes, mAP, NDS, run)] of one run's speedrun legs, in table order."""
    pts, total = [], 0.0
    for r in rows:
        if "mAP" not in r:
            raise SystemExit(f"legs_curve: {path}: row {r.get('run')!r} is not a detection probe (no mAP)")
        total += float(r["minutes"])
        pts.append((total, r["mAP"], r["NDS"], r.get("run", "")))
    return pts


def draw(series: dict, out: Path, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, pts in series.items():
        for ax, k, metric in ((axes[0], 1, "mAP"), (axes[1], 2, "NDS")):
            line, = ax.plot([p[0] for p in pts], [p[k] for p in pts], "o-", label=name)
            for p in pts:
                ax.annotate(p[3], (p[0], p[k]), textcoords="offset points", xytext=(3, -10), fontsize=7,
                            color=line.get_color())
            ax.set_ylabel(metric)
    for ax in axes:
        ax.set_xlabel("training minutes (cumulative)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--chain", type=Path, action="append", default=[], help="a chain of legs (JSON lines)")
    p.add_argument("--speedrun", type=Path, action="append", default=[], help="one run's speedrun table")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    p.add_argument("--title", default="detection against training minutes")
    args = p.parse_args(argv)
    if not args.chain and not args.speedrun:
        raise SystemExit("legs_curve: give at least one --chain or --speedrun table")
    series = {f"legs ({c.parent.name})" if c.name == "legs.jsonl" else c.stem: chain_points(read_jsonl(c), c)
              for c in args.chain}
    series.update({s.stem: speedrun_points(read_jsonl(s), s) for s in args.speedrun})
    draw(series, args.out, args.title)
    for name, pts in series.items():
        print(f"{name}: " + ", ".join(f"{m:g} min mAP {a:.3f} NDS {n:.3f}" for m, a, n, _ in pts))
    print(f"legs_curve: wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
