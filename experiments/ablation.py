"""Ablation of PF-Track's modules (paper Tab. ablation, small-res), trained variants.

Each run is a stage-f3 training from the f1 checkpoint with the switches below
(pfjax/configs/base.py), then tracked on the eval split:

=========  =====================================================  ==========================
run        trained with                                          rows (inference setting)
=========  =====================================================  ==========================
baseline   query_refinement, track_refinement, prediction off    baseline (extension off)
qr         track_refinement, prediction off                      +QR (extension off)
qr_tr      prediction off                                        +QR+TR (extension off); +QR+TR+Ext
pred       query_refinement, track_refinement off                +Pred (extension off); +Pred+Ext
full       (the f3 config)                                       all; all without Ext
=========  =====================================================  ==========================

QR = ``query_refinement`` (cross-frame and cross-object attention, both on), TR =
``track_refinement`` (refined cls/reg heads; off: the boxes of the last decoder layer),
Pred = ``prediction`` (motion head; off: queries propagate by the decoded velocity), Ext =
``extension``. Extension is inference-only (training has no extended tracks, docs/METHOD.md §6.2),
so +Pred and +Pred+Ext are one trained model evaluated twice, as are "all" and "all without
Ext" (the paper's 0.391 / 471 row of its other tables). "+QR+TR+Ext" extends along constant-
velocity forecasts; the paper's "Velo Prop" (0.382 / 192) trained the motion head but propagated
by velocity, which pfjax does not model, so it is only comparable in spirit. Each variant starts from
the f1 params its modules share (``pfjax train --init`` reads the common arrays).

    # real runs (the lead; f3 takes ~12 s/step on this CPU -> ~30 min per 150-step variant plus eval):
    nice -n 19 python experiments/ablation.py --f1 runs/f1_q500 --runs-dir runs/variants --steps 150
    nice -n 19 python experiments/ablation.py --eval-only --steps 150          # re-evaluate existing runs
    # a weak model whose scores stay under record_threshold (0.4) emits nothing; for a diagnostic:
    nice -n 19 python experiments/ablation.py --eval-only --steps 150 --eval-overrides record_threshold=0.3

Writes experiments/results/ablation.{json,md}. Paper (nuScenes val, PF-Track-S) beside each row.
Result, 2026-12-17, 2-vCPU AMD EPYC CPU box (beside the test suite), 45 min wall (5 trainings of
7-9 min, 8 evaluations of ~1 min), every variant 100 f3 steps (lr 2e-4, the f3 default) from the
f1 detector f1_sh step 1200 (val mAP 0.10), tracked with record_threshold 0.3 (at the released 0.4
these models start almost no track):

    B="f3:multiview_pe=False,point_sampling=True,point_sampling_layers=True,fp_tracks=8"
    python experiments/ablation.py --base "$B" --f1 runs/f1_sh/checkpoints/1200 \
        --runs-dir runs/abl100 --steps 100 --eval-overrides record_threshold=0.3

| row | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes | paper AMOTA / AMOTP / IDS |
|---|---|---|---|---|---|---|---|
| baseline | 0.000 | 1.989 | 0.052 | 0.000 | 542 | 26904 | 0.368 / 1.421 / 507 |
| +QR | 0.000 | 1.983 | 0.062 | 0.000 | 668 | 29019 | 0.378 / 1.414 / 453 |
| +QR+TR | 0.000 | 1.978 | 0.043 | 0.000 | 239 | 22744 | 0.380 / 1.408 / 400 |
| +QR+TR+Ext | 0.000 | 1.976 | 0.046 | 0.000 | 248 | 22691 | 0.382 / 1.359 / 192 |
| +Pred | 0.000 | 1.989 | 0.057 | 0.000 | 747 | 31468 | 0.374 / 1.402 / 469 |
| +Pred+Ext | 0.000 | 1.983 | 0.063 | 0.000 | 724 | 31597 | 0.391 / 1.360 / 155 |
| all (PF-Track) | 0.000 | 1.971 | 0.069 | 0.000 | 448 | 25629 | 0.408 / 1.343 / 166 |
| all without Ext | 0.000 | 1.973 | 0.067 | 0.000 | 479 | 25532 | 0.391 / 1.387 / 471 |

AMOTA is 0 in every row (the detector's precision is below what MOTAR needs, BENCHMARKS.md "Paper
tables"), so the table cannot rank the modules by AMOTA. Where it agrees with the paper: the full
model has the best AMOTP and recall, and track refinement cuts IDS the most (668 -> 239). Where
it does not: extension changes IDS little (the paper: ~3x fewer), because these tracks do not
follow their objects (experiments/track_drift.py) and an extended box is soon off its object.

Smoke test, 2026-12-13, 2-vCPU Xeon box (shared): every run of this table trains 2 steps of
``tiny_f3`` + its overrides from a 2-step tiny_f1 run and evaluates end to end on a tiny world
(``pfjax world --out tw --scenes 2 --val-scenes 2 --samples 8 --resolution 200x112 --seed 5``):

    python experiments/ablation.py --base tiny_f3 --f1 tw_runs/f1 --runs-dir tw_runs/v \
        --steps 2 --dataroot tw --eval-dataroot tw --out-dir tw_results

(47 min wall, 5 trainings of ~6-10 min each (compiles, on a CPU shared with two other jobs).)
A 2-step tiny model emits no box above 0.4, so its metrics are all 0; with ``--eval-only
--eval-overrides record_threshold=0.0,output_threshold=0.0`` the same runs emit boxes.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

OFF = dict(extension=False)
VARIANTS = {
    "baseline": (dict(query_refinement=False, track_refinement=False, prediction=False), {"baseline": OFF}),
    "qr": (dict(track_refinement=False, prediction=False), {"+QR": OFF}),
    "qr_tr": (dict(prediction=False), {"+QR+TR": OFF, "+QR+TR+Ext": {}}),
    "pred": (dict(query_refinement=False, track_refinement=False), {"+Pred": OFF, "+Pred+Ext": {}}),
    "full": ({}, {"all (PF-Track)": {}, "all without Ext": OFF}),
}
PAPER = {"baseline": (0.368, 1.421, 507), "+QR": (0.378, 1.414, 453), "+QR+TR": (0.380, 1.408, 400),
         "+QR+TR+Ext": (0.382, 1.359, 192), "+Pred": (0.374, 1.402, 469), "+Pred+Ext": (0.391, 1.360, 155),
         "all (PF-Track)": (0.408, 1.343, 166), "all without Ext": (0.391, 1.387, 471)}

if __name__ == "__main__":
    sys.exit(common.variant_main("ablation", __doc__, VARIANTS, {
        k: dict(amota=a, amotp=p, ids=i) for k, (a, p, i) in PAPER.items()}))
