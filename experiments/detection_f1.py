"""Detection quality of the stage-f1 detector alone (mAP, NDS, per-class AP, TP errors) and its
score distribution, on a split of a nuScenes-format world.

    python experiments/detection_f1.py --checkpoint CKPT [--config C] --dataroot worlds/val_s2 --split val [--candidates-vs-all-gt]

Every frame is decoded from an empty tracker state (``pfjax.tracker.detect_sequence``), exported
with ``pfjax.eval.export.detection_submission`` and scored by ``pfjax.eval.detection``.

Result (2026-12-14, 2-vCPU Xeon CPU box, alone, 1.5 min wall), the f1 detector f1_ps3 step 3000
(docs/RESEARCH_LOG.md):

    python experiments/detection_f1.py --checkpoint runs/f1_ps3/checkpoints/3000 --dataroot worlds/val_s2 --split val

mAP 0.0941, NDS 0.1333 (AP car 0.095, pedestrian 0.102, traffic cone 0.436, barrier 0.281,
construction vehicle 0.028, others 0.000; mATE 1.00 m, mASE 0.62, mAOE 0.77 rad); max score 0.738,
62.0 boxes per frame above 0.3, 10.4 above 0.4 (of those, over 400 frames: 1955 traffic cones,
1098 barriers, 839 pedestrians, 288 cars). Car boxes above 0.3: 34.6 per frame, 15.7% within 2 m
of a car GT, 0.1% duplicates, median 4.8 m from the nearest; pedestrians 14.8, 24.8%, 4.8 m.
(Leg 5, f1_ps2 step 1000: mAP 0.0537, NDS 0.0685, nothing of a tracking class above 0.4.)
"""
from __future__ import annotations

import argparse
import collections
import warnings

import numpy as np


def candidate_precision(pred_xy, pred_score, pred_label, gt_xy, gt_label, label, threshold, radius=2.0):
    """What the boxes of class ``label`` above ``threshold`` hit, in one frame: greedy by score,
    a box is a hit when its nearest unclaimed same-class GT centre is within ``radius`` m, a
    duplicate when only an already claimed one is. -> (boxes, hits, duplicates, [distance of each
    box to its nearest same-class GT centre])."""
    keep = (pred_score > threshold) & (pred_label == label)
    order = np.argsort(-pred_score[keep], kind="stable")
    p, g = pred_xy[keep][order], gt_xy[gt_label == label]
    if len(p) == 0 or len(g) == 0:
        return len(p), 0, 0, np.full(len(p), np.inf)
    d = np.linalg.norm(p[:, None] - g[None], axis=-1)              # [boxes, GT]
    claimed = np.zeros(len(g), bool)
    hits = dups = 0
    for row in d:
        free = np.where(claimed, np.inf, row)
        j = int(np.argmin(free))
        if free[j] < radius:
            claimed[j], hits = True, hits + 1
        elif row.min() < radius:
            dups += 1
    return len(p), hits, dups, d.min(1)


def candidate_report(scenes, outputs, threshold=0.3, classes=("car", "pedestrian"), all_gt=False) -> str:
    """Per class: boxes per frame above ``threshold``, the share within 2 m of a GT of that class
    with >= 1 LiDAR/radar point (the devkit's GT; ``all_gt``: every annotation), duplicates, and
    the median distance to the nearest."""
    from pfjax.classes import DETECTION_CLASSES

    lines = []
    for name in classes:
        k = DETECTION_CLASSES.index(name)
        n = hits = dups = frames = 0
        dist = []
        for sc, o in zip(scenes, outputs):
            for t in range(sc.num_frames):
                gt = sc.gt_mask[t] & ((sc.gt_num_lidar_pts[t] > 0) | all_gt)
                c, h, du, d = candidate_precision(
                    np.asarray(o["boxes"][t, :, :2]), np.where(np.asarray(o["valid"][t]), np.asarray(o["scores"][t]), -1.0),
                    np.asarray(o["labels"][t]), sc.gt_boxes[t][gt][:, :2], sc.gt_labels[t][gt], k, threshold)
                n, hits, dups, frames = n + c, hits + h, dups + du, frames + 1
                dist.append(d)
        dist = np.concatenate(dist) if dist else np.zeros(0)
        med = f"{np.median(dist):.1f} m" if len(dist) and np.isfinite(np.median(dist)) else "-"
        lines.append(f"{name} boxes above {threshold}: {n / max(frames, 1):.1f} per frame, within 2 m of a {name} GT "
                     f"{hits / max(n, 1):.3f}, duplicates {dups / max(n, 1):.3f}, median distance to the nearest {med}")
    return "\n".join(lines)


def precision_report(summary, classes=("car", "pedestrian"), recalls=(0.1, 0.2, 0.3), dist_th=2.0) -> str:
    """Precision at a few recalls on the 2 m detection PR curve. Tracking's MOTAR at recall r is
    1 - (FP + IDS) / TP, positive only where precision beats 1/2: below that AMOTA is 0 whatever the
    tracker does with identities."""
    lines = []
    for c in classes:
        prec = np.asarray(summary["_metric_data"][f"{c}:{dist_th}"]["precision"])     # on recall 0, 0.01, ... 1
        lines.append(f"{c} precision at recall " + ", ".join(f"{r:.1f}: {prec[round(100 * r)]:.3f}" for r in recalls)
                     + f" ({dist_th:g} m; AMOTA needs > 0.5)")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="f1 training workdir, checkpoint or shipped-model folder")
    p.add_argument("--config", default=None, help="config (default: the one the checkpoint records)")
    p.add_argument("--dataroot", required=True)
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--candidate-threshold", type=float, default=0.3,
                   help="score above which car / pedestrian boxes are checked against the GT (default 0.3)")
    p.add_argument("--candidates-vs-all-gt", action="store_true",
                   help="check them against every annotation too, GT without LiDAR/radar points included")
    args = p.parse_args(argv)

    from pfjax import tracker
    from pfjax.classes import DETECTION_CLASSES
    from pfjax.data import load_scenes
    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.export import detection_submission
    from pfjax.data import loader_config
    from pfjax.models.load import load_model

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
    print(candidate_report(scenes, outputs, args.candidate_threshold))
    if args.candidates_vs_all_gt:
        print("against every annotation (GT without points too):")
        print(candidate_report(scenes, outputs, args.candidate_threshold, all_gt=True))
    r = evaluate_detection(args.dataroot, args.version, args.split, detection_submission(scenes, outputs))
    print(f"mAP {r['mean_ap']:.4f}  NDS {r['nd_score']:.4f}")
    print("AP: " + ", ".join(f"{k} {v:.3f}" for k, v in r["mean_dist_aps"].items()))
    print("TP errors: " + ", ".join(f"{k} {v:.3f}" for k, v in r["tp_errors"].items()))
    print(precision_report(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
