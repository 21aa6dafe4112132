"""Track-extension length sweep (paper Fig. "Track extension assists MOT"), inference only.

One trained model, tracked on the eval split with ``extension=True`` and ``max_age`` 0..7
(must stay < fut_len = 8) and with ``extension=False``; AMOTA, AMOTP, RECALL, MOTA, IDS per row.

pfjax's ``max_age`` counts consecutive low-score frames including the one that kills: a
track is extended for at most ``max_age - 1`` frames (``max_age`` 0 and 1 both mean: a
low-score live track dies at once). ``extension=False`` is not the same as no extension
length: the low-score track then stays live on its own noisy outputs (committed, counted as
misses) until ``max_age`` (7) misses. The paper gives the curve only as a figure (no numbers):
AMOTA rises with the extension length up to ~2 s and then saturates, IDS falls; the paper's
appendix picks 4 frames (2.0 s) for the small-res model, the released code 7 (docs/METHOD.md §4.3).

    nice -n 19 python experiments/extension_sweep.py                       # runs/f3_q500, else runs/f1_q500
    nice -n 19 python experiments/extension_sweep.py --checkpoint runs/f3_q500 --dataroot worlds/val_s2

Writes experiments/results/extension_sweep.{json,md}.

Result, 2026-12-17, 2-vCPU AMD EPYC CPU box, 11 min wall: the paper tables' full model (100 f3
steps from the f1 detector f1_sh step 1200, experiments/ablation.py), record_threshold 0.3:

    python experiments/extension_sweep.py --checkpoint runs/abl100/full/checkpoints/100 \
        --config ":record_threshold=0.3" --dataroot worlds/val_s2

| setting | max extended frames | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes |
|---|---|---|---|---|---|---|---|
| max_age=0 | 0 | 0.000 | 1.974 | 0.067 | 0.000 | 476 | 22574 |
| max_age=1 | 0 | 0.000 | 1.974 | 0.067 | 0.000 | 476 | 22574 |
| max_age=2 | 1 | 0.000 | 1.974 | 0.067 | 0.000 | 460 | 24269 |
| max_age=3 | 2 | 0.000 | 1.974 | 0.067 | 0.000 | 463 | 25034 |
| max_age=4 | 3 | 0.000 | 1.974 | 0.068 | 0.000 | 450 | 25380 |
| max_age=5 | 4 | 0.000 | 1.971 | 0.070 | 0.000 | 469 | 25626 |
| max_age=6 | 5 | 0.000 | 1.974 | 0.067 | 0.000 | 447 | 25633 |
| max_age=7 | 6 | 0.000 | 1.971 | 0.069 | 0.000 | 448 | 25629 |
| extension=False | 0 | 0.000 | 1.973 | 0.067 | 0.000 | 479 | 25532 |

AMOTA is 0 in every row. IDS fall with the extension length as in the paper's figure, but by 6%
(476 -> 448) where the paper's fall ~3x: an extended box walks along a forecast no better than a
~0 velocity (experiments/forecasting.py) and is off its object within a few frames, so the object
is re-born under a new id. (2026-12-13, the f1 detector f1_q150 step 1389 tracked at record
threshold 0.3, a model that never trained tracking: IDS 535 -> 139 over max_age 2 -> 7, recall
0.03.)
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def main():
    args = common.inference_parser(__doc__).parse_args()
    settings = [(f"max_age={a}", dict(extension=True, max_age=a)) for a in range(8)]
    settings.append(("extension=False", dict(extension=False)))
    rows = common.run_settings(args, settings)
    for r in rows:
        ov = dict(settings)[r["row"]]
        r["extended_frames"] = max(0, ov["max_age"] - 1) if ov["extension"] else 0
    cols = [("setting", "row"), ("max extended frames", "extended_frames"), *common.METRIC_COLUMNS,
            ("boxes", "num_boxes")]
    md = common.header("Track-extension length sweep (inference only)", args, rows) + common.markdown_table(rows, cols)
    common.save_results(args.out_name or "extension_sweep", rows, md, meta=dict(vars(args), machine=common.machine()),
                        out_dir=args.out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
