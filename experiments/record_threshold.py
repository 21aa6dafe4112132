"""Record (birth / confident-frame) threshold, tuned on a separate split, inference only.

PFTRACK.md §4-5: a fresh query is born as a track when its score is > 0.4 and a live track
is confident (committed, not extended) when its score is >= 0.4; the released code fixes 0.4.
A detector trained on this CPU box for a few thousand steps scores its cars and pedestrians
below 0.4 (experiments/detection_f1.py), so nothing of the seven tracking classes is ever born.
``tracker.record_threshold`` is a config option; this script sweeps it on the tuning split
(default: /work/worlds/train_s1 split val, 4 scenes training never saw), picks the best AMOTA
there (ties: the value closest to the released 0.4), and reports that value and the released
0.4 on the eval split (default: /work/worlds/val_s2 val), the way tbd_baselines.py tunes the
baselines' score thresholds.

    nice -n 19 python experiments/record_threshold.py --checkpoint /work/runs/f3_ps

Writes experiments/results/record_threshold.{json,md}.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

RELEASED = 0.4


def choose(grid, amotas):
    """The threshold with the best AMOTA; ties: the one closest to the released 0.4."""
    return max(zip(grid, amotas), key=lambda ta: (ta[1], -abs(ta[0] - RELEASED)))[0]


def main(argv=None):
    p = common.inference_parser(__doc__)
    p.add_argument("--tune-dataroot", default="/work/worlds/train_s1")
    p.add_argument("--tune-split", default="val")
    p.add_argument("--thresholds", default="0.2,0.25,0.3,0.35,0.4", help="record_threshold grid")
    args = p.parse_args(argv)
    args.checkpoint = str(common.resolve_checkpoint(args.checkpoint or common.default_checkpoint()))  # one step
    grid = [float(x) for x in args.thresholds.split(",")]
    settings = [(f"record_threshold={t}", dict(record_threshold=t)) for t in grid]
    tune = common.run_settings(_on(args, args.tune_dataroot, args.tune_split), settings)
    best = choose(grid, [r["amota"] for r in tune])
    chosen = [(f"record_threshold={t}", dict(record_threshold=t)) for t in dict.fromkeys([best, RELEASED])]
    rows = [dict(r, split=f"tune ({args.tune_dataroot} {args.tune_split})") for r in tune]
    rows += [dict(r, split=f"eval ({args.dataroot} {args.split})") for r in common.run_settings(args, chosen)]
    cols = [("split", "split"), ("setting", "row"), *common.METRIC_COLUMNS, ("boxes", "num_boxes")]
    md = (common.header("Record threshold, tuned on a separate split (inference only)", args, rows)
          + common.markdown_table(rows, cols)
          + f"\nTuned on {args.tune_dataroot} {args.tune_split}: record_threshold={best} (best AMOTA; ties: closest "
          f"to the released {RELEASED}).\n")
    common.save_results(args.out_name or "record_threshold", rows, md,
                        meta=dict(vars(args), chosen=best, machine=common.machine()), out_dir=args.out_dir)
    return 0


def _on(args, dataroot, split):
    import argparse
    return argparse.Namespace(**{**vars(args), "dataroot": dataroot, "split": split})


if __name__ == "__main__":
    sys.exit(main())
