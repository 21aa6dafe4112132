"""Track-extension length sweep (paper Fig. "Track extension assists MOT"), inference only.

One trained model, tracked on the eval split with ``extension=True`` and ``max_age`` 0..7
(must stay < fut_len = 8) and with ``extension=False``; AMOTA, AMOTP, RECALL, MOTA, IDS per row.

pfjax's ``max_age`` counts consecutive low-score frames including the one that kills: a
track is extended for at most ``max_age - 1`` frames (``max_age`` 0 and 1 both mean: a
low-score live track dies at once). ``extension=False`` is not the same as no extension
length: the low-score track then stays live on its own noisy outputs (committed, counted as
misses) until ``max_age`` (7) misses. The paper gives the curve only as a figure (no numbers):
AMOTA rises with the extension length up to ~2 s and then saturates, IDS falls; the paper's
appendix picks 4 frames (2.0 s) for the small-res model, the released code 7 (PFTRACK.md §4).

    nice -n 19 python experiments/extension_sweep.py                       # /work/runs/f3_q500, else f1_q500
    nice -n 19 python experiments/extension_sweep.py --checkpoint /work/runs/f3_q500 --dataroot /work/worlds/val_s2

Writes experiments/results/extension_sweep.{json,md}.

Result, 2026-12-13, 2-vCPU Intel Xeon CPU box (shared with a training run), 37 min wall: the stage-f1
DETECTOR at step 1389 (/work/runs/f1_q150 step 1389, the first recipe: 150 queries, no auxiliary head; f1 never trained tracking, and its
refined scores never reach 0.4 -- max 0.356 -- so with the default record_threshold nothing is born
and every row is empty; this run lowers it):

    nice -n 19 python experiments/extension_sweep.py --checkpoint /work/runs/f1_q150/checkpoints/1389 --config "f1:aux_2d=False,num_queries=150,multiview_pe=False,record_threshold=0.3"

| setting | max extended frames | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes |
|---|---|---|---|---|---|---|---|
| max_age=0 | 0 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 28225 |
| max_age=1 | 0 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 28225 |
| max_age=2 | 1 | 0.000 | 1.995 | 0.036 | 0.000 | 535 | 24578 |
| max_age=3 | 2 | 0.000 | 1.993 | 0.033 | 0.000 | 359 | 21884 |
| max_age=4 | 3 | 0.000 | 1.990 | 0.033 | 0.000 | 255 | 20035 |
| max_age=5 | 4 | 0.000 | 1.990 | 0.031 | 0.000 | 195 | 18941 |
| max_age=6 | 5 | 0.000 | 1.988 | 0.034 | 0.000 | 182 | 18643 |
| max_age=7 | 6 | 0.000 | 1.990 | 0.029 | 0.000 | 139 | 18029 |
| extension=False | 0 | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 27371 |

AMOTA is 0 everywhere (a detector, not a tracker); IDS falls monotonically with the extension
length as in the paper. max_age 0 and 1 are identical, as they must be. Rerun on /work/runs/f3_q500.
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
