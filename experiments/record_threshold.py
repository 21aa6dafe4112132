"""Record (birth / confident-frame) threshold, tuned on a separate split, inference only.

docs/METHOD.md §4.3, §5.1: a fresh query is born as a track when its score is > 0.4 and a live track
is confident (committed, not extended) when its score is >= 0.4; the released code fixes 0.4.
A detector trained on this CPU box for a few thousand steps scores its cars and pedestrians
below 0.4 (experiments/detection_f1.py), so nothing of the seven tracking classes is ever born.
``tracker.record_threshold`` is a config option; this script sweeps it on the tuning split
(default: worlds/train_s1 split val, 4 scenes training never saw), picks the best AMOTA
there (ties: the value closest to the released 0.4), and reports that value and the released
0.4 on the eval split (default: worlds/val_s2 val), the way tbd_baselines.py tunes the
baselines' score thresholds.

    nice -n 19 python experiments/record_threshold.py --checkpoint runs/f3_ps

Writes experiments/results/record_threshold.{json,md}.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

RELEASED = 0.4


def choose(grid, amotas, released=RELEASED):
    """The setting with the best AMOTA; ties: the one closest to the released value."""
    return max(zip(grid, amotas), key=lambda ta: (ta[1], -abs(ta[0] - released)))[0]


def tuned_sweep(args, field: str, grid, released, title: str, out_name: str):
    """Sweep ``field`` over ``grid`` on the tuning split, report the chosen and the released value
    on the eval split; writes results/OUT_NAME.{json,md} (meta: ``chosen``)."""
    args.checkpoint = str(common.resolve_checkpoint(args.checkpoint or common.default_checkpoint()))  # one step
    settings = [(f"{field}={v}", {field: v}) for v in grid]
    tune = common.run_settings(_on(args, args.tune_dataroot, args.tune_split), settings)
    best = choose(grid, [r["amota"] for r in tune], released)
    chosen = [(f"{field}={v}", {field: v}) for v in dict.fromkeys([best, released])]
    rows = [dict(r, split=f"tune ({args.tune_dataroot} {args.tune_split})") for r in tune]
    rows += [dict(r, split=f"eval ({args.dataroot} {args.split})") for r in common.run_settings(args, chosen)]
    cols = [("split", "split"), ("setting", "row"), *common.METRIC_COLUMNS, ("boxes", "num_boxes")]
    md = (common.header(title, args, rows) + common.markdown_table(rows, cols)
          + f"\nTuned on {args.tune_dataroot} {args.tune_split}: {field}={best} (best AMOTA; ties: closest "
          f"to the released {released}).\n")
    common.save_results(args.out_name or out_name, rows, md,
                        meta=dict(vars(args), chosen=best, machine=common.machine()), out_dir=args.out_dir)
    return best


def tuning_parser(doc):
    p = common.inference_parser(doc)
    p.add_argument("--tune-dataroot", default="worlds/train_s1")
    p.add_argument("--tune-split", default="val")
    return p


def main(argv=None):
    p = tuning_parser(__doc__)
    p.add_argument("--thresholds", default="0.2,0.25,0.3,0.35,0.4", help="record_threshold grid")
    args = p.parse_args(argv)
    tuned_sweep(args, "record_threshold", [float(x) for x in args.thresholds.split(",")], RELEASED,
                "Record threshold, tuned on a separate split (inference only)", "record_threshold")
    return 0


def _on(args, dataroot, split):
    import argparse
    return argparse.Namespace(**{**vars(args), "dataroot": dataroot, "split": split})


if __name__ == "__main__":
    sys.exit(main())
