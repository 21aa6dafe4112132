"""Cross-frame / cross-object attention in query refinement (paper appendix Tab.
cross_frame_cross_object), trained variants.

Four stage-f3 runs from the f1 checkpoint, each evaluated with and without track extension:

================  ==========================================  =================================
run               trained with                                attention
================  ==========================================  =================================
full              (the f3 config)                             cross-frame + cross-object
no_cross_object   cross_object=False                          cross-frame only
no_cross_frame    cross_frame=False                           cross-object only
no_qr             query_refinement=False                      none (TR and Pred stay on)
================  ==========================================  =================================

The paper has no "none" row (its ablation's QR-off rows also drop TR). Each variant starts from
the f1 params its modules share. "full" is shared with ablation.py.

    nice -n 19 python experiments/attention.py --f1 runs/f1_q500 --runs-dir runs/variants --steps 150
    nice -n 19 python experiments/attention.py --eval-only --steps 150
    python experiments/attention.py --base tiny_f3 ...                     # smoke test, see ablation.py

Writes experiments/results/attention.{json,md}. Paper (PF-Track-S) beside each row.
Result, 2026-12-17, 2-vCPU AMD EPYC CPU box, 31 min wall (3 trainings of 7-8 min; "full" reused
from ablation.py), every run 100 f3 steps from the f1 detector f1_sh step 1200, tracked with
record_threshold 0.3 (see ablation.py):

    B="f3:multiview_pe=False,point_sampling=True,point_sampling_layers=True,fp_tracks=8"
    python experiments/attention.py --base "$B" --f1 runs/f1_sh/checkpoints/1200 \
        --runs-dir runs/abl100 --steps 100 --eval-overrides record_threshold=0.3

| row | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes | paper AMOTA / AMOTP / IDS |
|---|---|---|---|---|---|---|---|
| both | 0.000 | 1.973 | 0.067 | 0.000 | 479 | 25532 | 0.391 / 1.387 / 471 |
| both + Ext | 0.000 | 1.971 | 0.069 | 0.000 | 448 | 25629 | 0.408 / 1.343 / 166 |
| cross-frame only | 0.000 | 1.982 | 0.057 | 0.000 | 462 | 25521 | 0.383 / 1.390 / 481 |
| cross-frame only + Ext | 0.000 | 1.979 | 0.061 | 0.000 | 511 | 25561 | 0.399 / 1.352 / 155 |
| cross-object only | 0.000 | 1.995 | 0.030 | 0.000 | 425 | 24758 | 0.385 / 1.402 / 410 |
| cross-object only + Ext | 0.000 | 1.995 | 0.029 | 0.000 | 374 | 24680 | 0.395 / 1.373 / 171 |
| none | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 4426 | - |
| none + Ext | 0.000 | 2.000 | 0.000 | 0.000 | 0 | 4711 | - |

AMOTA is 0 in every row. As in the paper, both attentions together give the best AMOTP and
recall, and cross-frame attention matters more than cross-object (without it recall halves). With
neither (track refinement and the motion head still on) the model emits a sixth as many boxes
(fewer refined scores reach 0.3) and recall is 0.

Smoke test, 2026-12-13, 2-vCPU Xeon box (shared): every run of this table trains 2 steps of
``tiny_f3`` + its overrides from a 2-step tiny_f1 run and evaluates end to end on a tiny world
(``pfjax world --out tw --scenes 2 --val-scenes 2 --samples 8 --resolution 200x112 --seed 5``):

    python experiments/attention.py --base tiny_f3 --f1 tw_runs/f1 --runs-dir tw_runs/v \
        --steps 2 --dataroot tw --eval-dataroot tw --out-dir tw_results

(37 min wall, 3 trainings ("full" reused from ablation.py).)
A 2-step tiny model emits no box above 0.4, so its metrics are all 0; with ``--eval-only
--eval-overrides record_threshold=0.0,output_threshold=0.0`` the same runs emit boxes.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

RUNS = {"full": ({}, "both"), "no_cross_object": (dict(cross_object=False), "cross-frame only"),
        "no_cross_frame": (dict(cross_frame=False), "cross-object only"),
        "no_qr": (dict(query_refinement=False), "none")}
VARIANTS = {run: (train, {label: dict(extension=False), f"{label} + Ext": {}}) for run, (train, label) in RUNS.items()}
PAPER = {"both": (0.391, 1.387, 471), "both + Ext": (0.408, 1.343, 166),
         "cross-object only": (0.385, 1.402, 410), "cross-object only + Ext": (0.395, 1.373, 171),
         "cross-frame only": (0.383, 1.390, 481), "cross-frame only + Ext": (0.399, 1.352, 155)}

if __name__ == "__main__":
    sys.exit(common.variant_main("attention", __doc__, VARIANTS, {
        k: dict(amota=a, amotp=p, ids=i) for k, (a, p, i) in PAPER.items()}))
