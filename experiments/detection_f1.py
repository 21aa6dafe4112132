"""Detection quality of the stage-f1 detector alone (mAP, NDS, per-class AP, TP errors) and its
score distribution, on a split of a nuScenes-format world.

    python experiments/detection_f1.py --checkpoint /work/runs/f1_q150 --config "f1:aux_2d=False,num_queries=150,multiview_pe=False" --dataroot /work/worlds/val_s2 --split val

Every frame is decoded from an empty tracker state (``pfjax.tracker.detect_sequence``), exported
with ``pfjax.eval.export.detection_submission`` and scored by ``pfjax.eval.detection``.

Result (2026-12-13, 2-vCPU Xeon CPU box, f1 checkpoint step 1389 of 1800, eval world val_s2 val,
10 scenes x 40 keyframes): mAP 0.0047, NDS 0.032 (AP car 0.025, pedestrian 0.022, others 0.000;
mATE 1.07 m, mASE 0.83, mAOE 0.99 rad); max score 0.36, ~85 of 150 queries per frame above 0.3,
none above the 0.4 birth threshold.
"""
from __future__ import annotations

import argparse
import collections
import warnings

import numpy as np


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="f1 training workdir, checkpoint or shipped-model folder")
    p.add_argument("--config", default=None, help="config (default: the one the checkpoint records)")
    p.add_argument("--dataroot", required=True)
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    args = p.parse_args(argv)

    from pfjax import tracker
    from pfjax.classes import DETECTION_CLASSES
    from pfjax.data import load_scenes
    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.export import detection_submission
    from pfjax.tracker.run import load_model, loader_config

    model = load_model(args.checkpoint, args.config)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(model.cfg))
    outputs = [tracker.detect_sequence(model.params, model.cfg, s.frames()) for s in scenes]
    scores = np.concatenate([np.asarray(o["scores"]) for o in outputs])          # [sum T, K_det]
    labels = np.concatenate([np.asarray(o["labels"]) for o in outputs])
    above = collections.Counter(DETECTION_CLASSES[int(k)] for k in labels[scores > 0.4])
    print(f"{model.source}: max score {scores.max():.3f}; per frame: "
          + ", ".join(f">{t}: {(scores > t).sum(1).mean():.1f}" for t in (0.2, 0.3, 0.4))
          + "; boxes above 0.4 by class: " + (", ".join(f"{k} {v}" for k, v in above.most_common()) or "none"))
    r = evaluate_detection(args.dataroot, args.version, args.split, detection_submission(scenes, outputs))
    print(f"mAP {r['mean_ap']:.4f}  NDS {r['nd_score']:.4f}")
    print("AP: " + ", ".join(f"{k} {v:.3f}" for k, v in r["mean_dist_aps"].items()))
    print("TP errors: " + ", ".join(f"{k} {v:.3f}" for k, v in r["tp_errors"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
