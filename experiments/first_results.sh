#!/usr/bin/env bash
# Issue 6 end to end on this box (pfjax installed: the venv active), resumable: rerun it after any interruption and every stage
# continues where it stopped (training resumes from its checkpoints; a finished stage is skipped).
#
#   nohup nice -n -5 bash experiments/first_results.sh > /work/runs/first_results.log 2>&1 &
#   STAGES="eval tables" bash experiments/first_results.sh
#
# Stages: f1 (detector, cpu_default f1) -> f3 (tracker, from f1) -> eval (f1 detection mAP/NDS,
# image dependence, f3 tracking AMOTA... on val_s2) -> tables (the paper-table scripts that need
# only the trained model) -> variants (the trained-variant tables: ~20-40 min of f3 per variant).
# Worlds: pfjax world --out $TRAIN --scenes 40 --val-scenes 4 --seed 1;
#         pfjax world --out $VAL --scenes 2 --val-scenes 10 --seed 2.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-/work/runs}
TRAIN=${TRAIN:-/work/worlds/train_s1}
VAL=${VAL:-/work/worlds/val_s2}
OUT=${OUT:-/work/results}
V=v1.0-trainval
F1_STEPS=${F1_STEPS:-1491}
STAGES=${STAGES:-"f1 f3 eval tables variants"}   # also: session9, session10, session11, session12
mkdir -p "$OUT"
has() { [[ " $STAGES " == *" $1 "* ]]; }
say() { echo "[first_results $(date +%H:%M:%S)] $*"; }

# f1_ps2's model options; f1 legs 6-7 and f3 train them on the released targets (valid_flag=True).
F3="multiview_pe=False,point_sampling=True,point_sampling_layers=True"
if has f1; then
  # The detector as it was trained (BENCHMARKS.md "First results", "Session 6"): five legs, each --init from the last.
  say "f1 leg 1 -> $RUNS/f1_q500 (sessions 2-4 recipe, to step $F1_STEPS of a 4000-step schedule)"
  pfjax train --config "f1:multiview_pe=False,valid_flag=False" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_q500" --steps "$F1_STEPS" --no-progress
  PS="multiview_pe=False,valid_flag=False,point_sampling=True"
  say "f1 leg 2 -> $RUNS/f1_ps (+ point sampling under the reference points; 300 of 1500 steps)"
  pfjax train --config "f1:$PS,total_steps=1500" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_ps" --init "$RUNS/f1_q500" --steps 300 --no-progress
  say "f1 leg 3 -> $RUNS/f1_psl (+ again under every layer's boxes; 400 of 1200 steps)"
  pfjax train --config "f1:$PS,point_sampling_layers=True,total_steps=1200,warmup_steps=50" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_psl" --init "$RUNS/f1_ps/checkpoints/300" --steps 400 --no-progress
  say "f1 leg 4 -> $RUNS/f1_ctl (300 steps; its A/B twin f1_pe added aux_2d_pe=True)"
  pfjax train --config "f1:$PS,point_sampling_layers=True,total_steps=300,warmup_steps=20" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_ctl" --init "$RUNS/f1_psl/checkpoints/400" --no-progress
  say "f1 leg 5 -> $RUNS/f1_ps2 (1000 steps)"
  pfjax train --config "f1:$PS,point_sampling_layers=True,total_steps=1000,warmup_steps=20" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_ps2" --init "$RUNS/f1_ctl/checkpoints/300" --no-progress
  # Leg 6 (sessions 7-8): the released targets (valid_flag=True), 3000 steps (val_s2 mAP 0.054 -> 0.094).
  # Session 8 resumed it at step 731 with matcher='hungarian_host' (now the default; same optimum, faster).
  say "f1 leg 6 -> $RUNS/f1_ps3 (valid_flag=True, 3000 steps)"
  pfjax train --config "f1:$F3,total_steps=3000,warmup_steps=20" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_ps3" --init "$RUNS/f1_ps2/checkpoints/1000" --no-progress
  # Leg 7 (session 8 on, training across sessions): 4000 more steps; f3 moves to it once it beats leg 6.
  say "f1 leg 7 -> $RUNS/f1_ps4 (4000 steps)"
  pfjax train --config "f1:$F3,total_steps=4000,warmup_steps=20" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_ps4" --init "$RUNS/f1_ps3/checkpoints/3000" --no-progress
fi
if has f3; then
  # f3 trains on the released code's targets (valid_flag=True: GT with >= 1 LiDAR/radar point), as the devkit scores.
  say "f3 -> $RUNS/f3_ps3"
  pfjax train --config "f3:$F3" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f3_ps3" --init "$RUNS/f1_ps3/checkpoints/3000" --no-progress
fi
if has session9; then
  # Session 9 (BENCHMARKS.md "Session 9"): f3 from f1_ps4 step 2348, plain and with false-positive track insertion,
  # and where their precision goes (track_precision.py on record_threshold 0.3 tracks). Needs f1_ps4 checkpoint 2348
  # (where session 9 stopped leg 7; from scratch: leg 7 with --steps 2348 first, checkpoints keep only the last few).
  say "session 9 -> $RUNS/f3_ps4, $RUNS/f3_fp, $RUNS/f3_fp2"
  pfjax train --config "f3:$F3" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f3_ps4" --init "$RUNS/f1_ps4/checkpoints/2348" --no-progress
  pfjax train --config "f3:$F3,fp_tracks=8" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f3_fp" --init "$RUNS/f1_ps4/checkpoints/2348" --no-progress
  pfjax train --config "f3:$F3,fp_tracks=8,warmup_steps=20" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f3_fp2" --init "$RUNS/f3_fp" --no-progress
  for r in f3_ps4 f3_fp f3_fp2; do
    pfjax track --checkpoint "$RUNS/$r" --config ":record_threshold=0.3" --dataroot "$VAL" --version $V --split val --out "$OUT/${r}_t03.json"
    python experiments/track_precision.py --results "$OUT/${r}_t03.json" --dataroot "$VAL" | tee "$OUT/${r}_track_precision.txt"
  done
  python experiments/birth_suppression.py --checkpoint "$RUNS/f3_ps4" --config ":record_threshold=0.3" --radii 0,1,2,4
fi
if has session10; then
  # Session 10 (BENCHMARKS.md "Session 10"): the chain restarted from the shipped model (the earlier run
  # directories were gone): f1 1200 steps, then f3 450 steps at lr 5e-5 with false-positive tracks.
  say "session 10 -> $RUNS/f1_sh, $RUNS/f3_sh"
  pfjax train --config "f1:$F3,total_steps=1200,warmup_steps=20" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f1_sh" --init pfjax/assets/model --no-progress
  python experiments/detection_f1.py --checkpoint "$RUNS/f1_sh/checkpoints/1200" --dataroot "$VAL" --split val | tee "$OUT/f1_sh_detection.txt"
  pfjax train --config "f3:$F3,fp_tracks=8,lr=5e-5,total_steps=450,warmup_steps=20,keep_checkpoints=20" --dataroot "$TRAIN" --version $V --workdir "$RUNS/f3_sh" --init "$RUNS/f1_sh" --no-progress
  for step in 150 450; do
    for bs in 0.0 2.0; do
      r="f3_sh${step}_bs$bs"
      pfjax track --checkpoint "$RUNS/f3_sh/checkpoints/$step" --config ":record_threshold=0.3,birth_suppression=$bs" --dataroot "$VAL" --version $V --split val --out "$OUT/$r.json"
      pfjax eval --dataroot "$VAL" --version $V --split val --results "$OUT/$r.json" | tee "$OUT/${r}_eval.txt"
      for score in box mean; do
        python experiments/track_precision.py --results "$OUT/$r.json" --dataroot "$VAL" --score $score | tee "$OUT/${r}_precision_$score.txt"
      done
    done
  done
  python experiments/output_policy.py --checkpoint "$RUNS/f3_sh/checkpoints/450" --config ":record_threshold=0.3" --dataroot "$VAL"
fi
if has session11; then
  # Session 11 (BENCHMARKS.md "Session 11"): do the tracks follow their objects? Then 100 f3 steps from f3_sh
  # step 450 with and without longer clips / track reference noise, and tracking-by-detection with SimpleTrack.
  say "session 11 -> $RUNS/f3_sh2, $RUNS/f3_c5, $RUNS/f3_rn, $RUNS/tbd_sh"
  python experiments/track_drift.py --results "$OUT/f3_sh450_bs0.0.json" --dataroot "$VAL" | tee "$OUT/f3_sh450_drift.txt"
  for run in "f3_sh2:" "f3_c5:,clip_len=5" "f3_rn:,track_ref_noise=1.0"; do
    name=${run%%:*}; change=${run#*:}
    pfjax train --config "f3:$F3,fp_tracks=8,lr=5e-5$change,total_steps=900,warmup_steps=20,keep_checkpoints=20,checkpoint_every=50" --dataroot "$TRAIN" --version $V --workdir "$RUNS/$name" --init "$RUNS/f3_sh" --steps 100 --no-progress
    pfjax track --checkpoint "$RUNS/$name/checkpoints/100" --config ":record_threshold=0.3" --dataroot "$VAL" --version $V --split val --out "$OUT/${name}_100.json"
    pfjax eval --dataroot "$VAL" --version $V --split val --results "$OUT/${name}_100.json" | tee "$OUT/${name}_100_eval.txt"
    for score in box mean; do
      python experiments/track_precision.py --results "$OUT/${name}_100.json" --dataroot "$VAL" --score $score | tee "$OUT/${name}_100_precision_$score.txt"
    done
    python experiments/track_drift.py --results "$OUT/${name}_100.json" --dataroot "$VAL" | tee "$OUT/${name}_100_drift.txt"
  done
  python experiments/tbd_baselines.py --checkpoint "$RUNS/f1_sh/checkpoints/1200" --config "f1:$F3" --workdir "$RUNS/tbd_sh" --pftrack "$OUT/f3_sh450_bs0.0.json"
fi
if has session12; then
  # Session 12 (BENCHMARKS.md "Paper tables"): the trained-variant tables at 100 f3 steps each from f1_sh step 1200,
  # the inference-only tables on their full model, all tracked with record_threshold 0.3; then f3_sh step 450 shipped.
  say "session 12 -> $RUNS/abl100"
  B="f3:$F3,fp_tracks=8"
  for t in ablation attention prediction_length; do
    python experiments/$t.py --base "$B" --f1 "$RUNS/f1_sh/checkpoints/1200" --runs-dir "$RUNS/abl100" --steps 100 --eval-overrides record_threshold=0.3
  done
  for t in forecasting extension_sweep; do
    python experiments/$t.py --checkpoint "$RUNS/abl100/full/checkpoints/100" --config ":record_threshold=0.3" --dataroot "$VAL"
  done
  python experiments/ship_model.py --checkpoint "$RUNS/f3_sh/checkpoints/450" --config "f3:$F3,fp_tracks=8,lr=5e-5,record_threshold=0.3" --out pfjax/assets/model
fi
# tracker.record_threshold tuned on the training world's 4 val scenes (experiments/record_threshold.py), used by every later row.
tuned() { python -c "import json; print(json.load(open('experiments/results/record_threshold.json'))['meta']['chosen'])"; }
if has eval; then
  say "eval on $VAL val"
  python experiments/detection_f1.py --checkpoint "$RUNS/f1_ps3/checkpoints/3000" --dataroot "$VAL" --split val | tee "$OUT/detection_f1.txt"
  python experiments/image_dependence.py --checkpoint "$RUNS/f1_ps3/checkpoints/3000" --dataroot "$VAL" | tee "$OUT/image_dependence_f1.txt"
  python experiments/record_threshold.py --checkpoint "$RUNS/f3_ps3" --tune-dataroot "$TRAIN" --dataroot "$VAL"
  pfjax track --checkpoint "$RUNS/f3_ps3" --config ":record_threshold=$(tuned)" --dataroot "$VAL" --version $V --split val --out "$OUT/f3_val_s2.json"
  pfjax eval --dataroot "$VAL" --version $V --split val --results "$OUT/f3_val_s2.json" --out "$OUT/f3_val_s2_metrics" | tee "$OUT/f3_val_s2_eval.txt"
fi
if has tables; then
  say "inference-only tables (record_threshold=$(tuned))"
  for t in forecasting extension_sweep output_policy; do
    python experiments/$t.py --checkpoint "$RUNS/f3_ps3" --config ":record_threshold=$(tuned)" --dataroot "$VAL"
  done
  python experiments/tbd_baselines.py --checkpoint "$RUNS/f1_ps3/checkpoints/3000" --pftrack "$OUT/f3_val_s2.json"
fi
if has variants; then
  say "trained-variant tables"
  for t in ablation prediction_length attention; do
    python experiments/$t.py --f1 "$RUNS/f1_ps3/checkpoints/3000" --base "f3:$F3" --runs-dir "$RUNS/variants" --steps 150 --eval-overrides "record_threshold=$(tuned)"
  done
fi
say "done"
