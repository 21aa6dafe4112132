#!/usr/bin/env bash
# pfjax eval vs the official nuScenes devkit on the same results files, end to end (process
# start, table load, evaluation), 3 runs each; prints both tools' headline metrics.
# Produced the "Evaluation: pfjax vs the official devkit" table of BENCHMARKS.md:
#   bash experiments/eval_vs_devkit.sh        (2-core CPU box: tracking 3.2 s vs 131 s)
#   TASKS=det bash experiments/eval_vs_devkit.sh    (detection only)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="${WORK:-/tmp/pfjax-evbench}"
W="$work/world"
mkdir -p "$work"
DEVKIT_PY="$(python -m pfjax.eval.devkit)"
[ -d "$W/v1.0-trainval" ] || pfjax world --out "$W" --scenes 2 --val-scenes 6 --quiet
python - "$repo/tests" "$W" "$work" <<'PY'
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from test_eval_helpers import gt_records, tracking_submission, detection_submission  # submission makers of the agreement tests
W, work = sys.argv[2], sys.argv[3]
tb, tokens, recs = gt_records(W, "v1.0-trainval")
sub = tracking_submission(tokens, recs, np.random.default_rng(0), noise=0.5, drop_box=0.1, drop_track=0.05, swap_ids=True,
                          fp=300, fp_score=(0, 1), zero_pts=True, score_noise=0.3)
json.dump(sub, open(f"{work}/bench_track.json", "w"))
json.dump(detection_submission(tokens, recs, tb, np.random.default_rng(1), noise=0.4, fp=300, drop=0.1), open(f"{work}/bench_det.json", "w"))
print("tracking boxes", sum(len(v) for v in sub["results"].values()), "samples", len(tokens), "annotations", len(recs))
PY
tasks="${TASKS:-track det}"
for task in $tasks; do
  for i in 1 2 3; do
    /usr/bin/time -f "pfjax $task %e s (%U s user)" pfjax eval --dataroot "$W" --version v1.0-trainval --split val \
      --results "$work/bench_$task.json" --json > "$work/pf_$task.json"
  done
done
for i in 1 2 3; do
  case " $tasks " in *" track "*)
  /usr/bin/time -f "devkit track %e s (%U s user)" "$DEVKIT_PY" -m nuscenes.eval.tracking.evaluate "$work/bench_track.json" --eval_set val \
    --dataroot "$W" --version v1.0-trainval --output_dir "$work/dk_track" --render_curves 0 --verbose 0 > /dev/null;; esac
  case " $tasks " in *" det "*)
  /usr/bin/time -f "devkit det %e s (%U s user)" "$DEVKIT_PY" -m nuscenes.eval.detection.evaluate "$work/bench_det.json" --eval_set val \
    --dataroot "$W" --version v1.0-trainval --output_dir "$work/dk_det" --render_curves 0 --plot_examples 0 --verbose 0 > /dev/null;; esac
done
python - "$work" $tasks <<'PY'
import json, sys
w = sys.argv[1]
for t, keys in (("track", ["amota", "amotp", "ids", "fp", "fn", "mota"]), ("det", ["mean_ap", "nd_score"])):
    if t not in sys.argv[2:]:
        continue
    a, b = json.load(open(f"{w}/pf_{t}.json")), json.load(open(f"{w}/dk_{t}/metrics_summary.json"))
    print(t, {k: (a[k], b[k]) for k in keys})
PY
