"""Forecasting (paper Tab. e2e_prediction) and velocity vs learned propagation, inference only.

1. ADE / FDE at 4 s (horizon 8 keyframes) of the tracker's forecasts on true-positive tracks
   (``pfjax.eval.forecasting.forecasting_metrics``: Hungarian match < 2 m per class, GT with
   all 8 future boxes), against the constant-velocity baseline on the same pairs (each box's
   own decoded velocity x the real time offsets). Paper: PF-Track 1.88 / 2.38, constant
   velocity 2.10 / 2.64 (LSTM 2.32 / 2.87, VectorNet 2.01 / 2.48 are trained baselines, not run).
2. Tracking metrics of the same model with ``prediction=False`` at inference ("velocity
   propagation": queries move by the decoded velocity x 0.5 s and the forecast used by track
   extension is constant velocity) vs its learned motion head, each with extension on/off.
   This is an INFERENCE-TIME SWITCH on a model trained with prediction on (its motion head is
   simply not used); the paper's "Velo Prop" rows (0.374 / 478 IDS without extension, 0.382 /
   192 with; PF-Track 0.391 / 471 and 0.408 / 166) are a model trained that way
   (experiments/ablation.py trains pfjax's equivalent).

    nice -n 19 python experiments/forecasting.py                           # runs/f3_q500, else runs/f1_q500
    nice -n 19 python experiments/forecasting.py --checkpoint runs/f3_q500

Writes experiments/results/forecasting.{json,md}.

Result, 2026-12-17, 2-vCPU AMD EPYC CPU box, 9 min wall: the paper tables' full model (100 f3
steps from the f1 detector f1_sh step 1200, experiments/ablation.py), record_threshold 0.3:

    python experiments/forecasting.py --checkpoint runs/abl100/full/checkpoints/100 \
        --config ":record_threshold=0.3" --dataroot worlds/val_s2

| method | ADE | FDE | miss rate (FDE > 2 m) | pairs | paper ADE | paper FDE |
|---|---|---|---|---|---|---|
| PF-Track (learned forecasts) | 2.816 | 4.476 | 0.546 | 1715 | 1.880 | 2.380 |
| constant velocity (same pairs) | 2.823 | 4.455 | 0.526 | 1715 | 2.100 | 2.640 |
| prediction=False at inference (its own pairs) | 2.861 | 4.522 | 0.523 | 1714 | - | - |

| setting | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes | paper AMOTA / IDS |
|---|---|---|---|---|---|---|---|
| learned motion head, extension | 0.000 | 1.971 | 0.069 | 0.000 | 448 | 25629 | 0.408 / 166 |
| learned motion head, no extension | 0.000 | 1.973 | 0.067 | 0.000 | 479 | 25532 | 0.391 / 471 |
| velocity propagation, extension | 0.000 | 1.974 | 0.065 | 0.000 | 407 | 25681 | 0.382 / 192 |
| velocity propagation, no extension | 0.000 | 1.974 | 0.066 | 0.000 | 447 | 25396 | 0.374 / 478 |

The learned forecasts equal constant velocity (ADE 2.816 against 2.823; the paper: 1.88 against
2.10). On f3_sh step 450, the shipped model, experiments/track_drift.py measured why: the tracks'
decoded speed is 0.01 m/s against their pedestrians' 0.98 m/s, and the learned forecasts do no
better than that velocity (BENCHMARKS.md "Do the tracks follow their objects?"). (2026-12-14, the shipped f3_ps3 at record_threshold 0.4: ADE 2.479
against 2.476 on 192 pairs.)
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

PAPER_TRACKING = {"learned motion head, extension": (0.408, 166), "learned motion head, no extension": (0.391, 471),
                  "velocity propagation, extension": (0.382, 192), "velocity propagation, no extension": (0.374, 478)}


def main():
    from pfjax.eval.forecasting import forecasting_metrics

    p = common.inference_parser(__doc__)
    p.add_argument("--horizon", type=int, default=8, help="forecast steps scored (8 = 4 s at 2 Hz)")
    args = p.parse_args()
    settings = [("learned motion head, extension", {}),
                ("learned motion head, no extension", dict(extension=False)),
                ("velocity propagation, extension", dict(prediction=False)),
                ("velocity propagation, no extension", dict(prediction=False, extension=False))]
    rows = common.run_settings(args, settings, keep=lambda s: forecasting_metrics(
        s["_scenes"], s["_outputs"], horizon=args.horizon))
    for r in rows:
        r["paper_amota"], r["paper_ids"] = PAPER_TRACKING[r["row"]]
    learned, velo = rows[0], rows[2]
    fc = [dict(row="PF-Track (learned forecasts)", ade=learned["ade"], fde=learned["fde"],
               miss=learned["miss_rate"], pairs=learned["num_pairs"], paper_ade=1.88, paper_fde=2.38),
          dict(row="constant velocity (same pairs)", ade=learned["cv_ade"], fde=learned["cv_fde"],
               miss=learned["cv_miss_rate"], pairs=learned["num_pairs"], paper_ade=2.10, paper_fde=2.64),
          dict(row="prediction=False at inference (its own pairs)", ade=velo["ade"], fde=velo["fde"],
               miss=velo["miss_rate"], pairs=velo["num_pairs"])]
    fc_cols = [("method", "row"), ("ADE", "ade"), ("FDE", "fde"), ("miss rate (FDE > 2 m)", "miss"),
               ("pairs", "pairs"), ("paper ADE", "paper_ade"), ("paper FDE", "paper_fde")]
    tr_cols = [("setting", "row"), ("inference", "eval"), *common.METRIC_COLUMNS, ("boxes", "num_boxes"),
               ("ADE", "ade"), ("FDE", "fde"), ("paper AMOTA", "paper_amota"), ("paper IDS", "paper_ids")]
    md = common.header("Forecasting and velocity propagation (inference only)", args, rows)
    md += f"## ADE / FDE at {args.horizon * 0.5:g} s on true-positive tracks (extension on)\n\n"
    md += common.markdown_table(fc, fc_cols)
    md += ("\n## Tracking: learned forecasts vs velocity propagation\n\n`prediction=False` is an inference-time "
           "switch here (the model was trained with the motion head); the paper's numbers are of models trained "
           "each way.\n\n") + common.markdown_table(rows, tr_cols)
    common.save_results(args.out_name or "forecasting", rows + fc, md, meta=dict(vars(args), machine=common.machine()),
                        out_dir=args.out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
