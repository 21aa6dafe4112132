"""Length of motion prediction (paper Tab. prediction_length), trained variants.

Three stage-f3 runs from the f1 checkpoint with ``fut_len`` 4 / 6 / 8 (2 / 3 / 4 s at 2 Hz),
each evaluated with and without track extension. ``max_age`` must stay < fut_len (the
extension walks the stored forecast), so each run sets ``max_age = min(7, fut_len - 1)``:
3 / 5 / 7 (pfjax extends at most max_age - 1 frames). fut_len changes no parameter shape
(the motion tokens are zeros, the time embedding is sinusoidal), so f1 initialises all three;
the fut_len=8 run is the full model (run "full", shared with ablation.py and attention.py).

    nice -n 19 python experiments/prediction_length.py --f1 runs/f1_q500 --runs-dir runs/variants --steps 150
    nice -n 19 python experiments/prediction_length.py --eval-only --steps 150
    python experiments/prediction_length.py --base tiny_f3 ...             # smoke test, see ablation.py

(the tiny config has fut_len 4: its smoke test trains fut_len 2 / 3 / 4 instead: ``--tiny``.)

Writes experiments/results/prediction_length.{json,md}. Paper (PF-Track-S) beside each row.
Result, 2026-12-17, 2-vCPU AMD EPYC CPU box, 25 min wall (2 trainings of ~8 min; "full" reused
from ablation.py), every run 100 f3 steps from the f1 detector f1_sh step 1200, tracked with
record_threshold 0.3 (see ablation.py):

    B="f3:multiview_pe=False,point_sampling=True,point_sampling_layers=True,fp_tracks=8"
    python experiments/prediction_length.py --base "$B" --f1 runs/f1_sh/checkpoints/1200 \
        --runs-dir runs/abl100 --steps 100 --eval-overrides record_threshold=0.3

| row | AMOTA | AMOTP | RECALL | MOTA | IDS | boxes | paper AMOTA / AMOTP / IDS |
|---|---|---|---|---|---|---|---|
| 2 s | 0.000 | 1.975 | 0.047 | 0.000 | 277 | 21578 | 0.392 / 1.376 / 604 |
| 2 s + Ext | 0.000 | 1.975 | 0.047 | 0.000 | 271 | 21823 | 0.402 / 1.342 / 217 |
| 3 s | 0.000 | 1.975 | 0.064 | 0.000 | 472 | 23583 | 0.392 / 1.372 / 540 |
| 3 s + Ext | 0.000 | 1.974 | 0.049 | 0.000 | 326 | 22909 | 0.402 / 1.340 / 208 |
| 4 s | 0.000 | 1.973 | 0.067 | 0.000 | 479 | 25532 | 0.391 / 1.387 / 471 |
| 4 s + Ext | 0.000 | 1.971 | 0.069 | 0.000 | 448 | 25629 | 0.408 / 1.343 / 166 |

AMOTA is 0 in every row. As in the paper, 4 s gives the best AMOTP and recall. IDS grow with
the length here (271 -> 448 with extension) where the paper's fall (217 -> 166): the shorter
runs also have a shorter max_age (3 / 5 / 7), so their tracks die sooner and fewer switch ids.

Smoke test, 2026-12-13, 2-vCPU Xeon box (shared): every run of this table trains 2 steps of
``tiny_f3`` + its overrides from a 2-step tiny_f1 run and evaluates end to end on a tiny world
(``pfjax world --out tw --scenes 2 --val-scenes 2 --samples 8 --resolution 200x112 --seed 5``):

    python experiments/prediction_length.py --tiny --base tiny_f3 --f1 tw_runs/f1 \
        --runs-dir tw_runs/v --steps 2 --dataroot tw --eval-dataroot tw --out-dir tw_results

(10 min wall, 2 trainings ("full" reused).)
A 2-step tiny model emits no box above 0.4, so its metrics are all 0; with ``--eval-only
--eval-overrides record_threshold=0.0,output_threshold=0.0`` the same runs emit boxes.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

PAPER = {2.0: ((0.392, 1.376, 604), (0.402, 1.342, 217)), 3.0: ((0.392, 1.372, 540), (0.402, 1.340, 208)),
         4.0: ((0.391, 1.387, 471), (0.408, 1.343, 166))}


def variants(lengths=(4, 6, 8), full=8):
    out, paper = {}, {}
    for f in lengths:
        sec = f * 0.5
        train = {} if f == full else dict(fut_len=f, max_age=min(7, f - 1))
        out["full" if f == full else f"fut{f}"] = (train, {f"{sec:g} s": dict(extension=False),
                                                          f"{sec:g} s + Ext": {}})
        for (a, p, i), lab in zip(PAPER.get(sec, ()), (f"{sec:g} s", f"{sec:g} s + Ext")):
            paper[lab] = dict(amota=a, amotp=p, ids=i)
    return out, paper


if __name__ == "__main__":
    tiny = "--tiny" in sys.argv
    if tiny:
        sys.argv.remove("--tiny")
    v, paper = variants((2, 3, 4), full=4) if tiny else variants()
    sys.exit(common.variant_main("prediction_length", __doc__, v, paper))
