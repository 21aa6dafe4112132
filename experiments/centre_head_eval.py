"""What the centre head (model.centre_head) knows before the decoder, on every keyframe of a split:

1. its **depth at GT centres**: for every scored box (experiments/target_coverage.py) and camera whose
   image holds the box's projected centre, the depth of the best-scoring slot at the location under that
   centre against the true depth; median |error| and median relative error by true depth
   (0-10 / 10-20 / 20-35 / 35-60 m), and its bias: the median of log(head / true depth), > 0 too far;
2. **proposal recall**: the share of scored boxes with one of the frame's top-k lifted proposals (the
   queries' reference points, ``lift_proposals``) within 2 m (boxes at 0-30 m) and 4 m (30-60 m), xy,
   and why the others are missed (``miss_causes``): no camera's image holds their centre, the best slot
   under their centre lifts within the radius but is not among the top k (ranking), or it lifts beyond
   the radius (localisation);
3. **the image head alone as a detector**: the top-k slots decoded as boxes (centre, size, yaw,
   velocity, class, score = max class probability), same-class centres closer than the config's
   ``tracker.nms_radius`` (else ``NMS_RADIUS``) suppressed (CenterPoint's circle NMS, as the decoder's
   output), written as a detection submission and scored by the devkit-equal evaluator (mAP, NDS) beside
   the full detector's numbers when ``--detector`` gives them.

    python experiments/centre_head_eval.py --checkpoint runs/probe/f1 --dataroot worlds/easy_4243 \\
        --split val --out runs/probe/centre_eval

Writes OUT/image_head_detection.json (the submission; not with ``--frames``, which leaves keyframes
unscored) and OUT/centre_head_eval.json (every number).
Results: BENCHMARKS.md "Depth first"; every probe's rows: docs/RESEARCH_LOG.md, "Moved from BENCHMARKS.md".
"""
from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from target_coverage import scored_mask

DEPTH_BINS = ((0, 10), (10, 20), (20, 35), (35, 60))
# circle-NMS radius (m) by detection class when the model's config has no tracker.nms_radius: vehicles 2 m, the rest 0.75 m
NMS_RADIUS = (2.0,) * 5 + (0.75,) * 5


def at_centres(slots, lidar2img, gt_boxes, stride: int):
    """For every (camera, box) pair whose centre is in that camera's image: -> (box index [P], true depth [P],
    the best-scoring slot under the centre [P, 20], that slot lifted to 3-D [P, 3] (LiDAR frame))."""
    from sampling_signal import tokens_under

    from pfjax.models.centre_head import NUM_CLASSES, _decode, grid_centres

    n, h, w = slots.shape[:3]
    row, col, d, seen = tokens_under(lidar2img, gt_boxes[:, [0, 1, 4]].astype(np.float64), h, w, stride)
    cam, g = np.nonzero(seen)
    r, c = row[cam, g], col[cam, g]
    at = slots[cam, r, c]                                                                  # [P, A, 20]
    best = at[np.arange(len(cam)), at[..., :NUM_CLASSES].max(-1).argmax(-1)]                # [P, 20]
    cell = np.asarray(grid_centres(h, w, stride))[r, c]                                    # [P, 2] pixels (u, v)
    lifted = _decode(best, cell, np.linalg.inv(lidar2img)[cam], stride)["centre"]
    return g, d[cam, g], best, np.asarray(lifted, np.float64).reshape(-1, 3)


def miss_causes(gap, slot_gap, radius: float):
    """Scored boxes [G]: gap (xy metres to the nearest proposal), slot_gap (xy metres from the box to the best
    slot under its centre, lifted; inf where no camera's image holds the centre) -> the shares of all G: hit
    (a proposal within ``radius``), unseen (missed, its centre in no image), not_ranked (missed, though its
    centre slot lifts within the radius: the top-k passed it over), misplaced (missed, its centre slot lifts
    beyond the radius)."""
    hit, seen = gap < radius, np.isfinite(slot_gap)
    miss = ~hit
    share = (lambda m: float(m.mean())) if len(hit) else (lambda m: float("nan"))
    return dict(hit=share(hit), unseen=share(miss & ~seen), not_ranked=share(miss & seen & (slot_gap < radius)),
                misplaced=share(miss & seen & (slot_gap >= radius)))


def main(argv=None):
    from common import add_model_frame_args

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_frame_args(p, frames=0)
    p.add_argument("--k", type=int, default=0, help="proposals / boxes per frame (default: the model's num_proposals, "
                                                    "else 250)")
    p.add_argument("--out", type=Path, required=True, help="folder for the submission and the numbers")
    p.add_argument("--detector", type=Path, default=None,
                   help="the full detector's metrics_summary.json (or a speedrun.py probe.json), printed beside")
    args = p.parse_args(argv)

    import jax

    from pfjax.data import load_scenes, loader_config
    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.export import detection_submission
    from pfjax.models.centre_head import DEPTH, lift_proposals, split_outputs
    from pfjax.models.load import load_model
    from pfjax.models.pftrack import frame_forward
    from pfjax.tracker.nms import circle_nms
    from pfjax.tracker.state import init_state

    model = load_model(args.checkpoint, args.config)
    cfg = model.cfg
    m = cfg.model
    if not m.centre_head:
        p.error(f"{model.source}: needs a model with the centre head (model.centre_head)")
    k = args.k or m.num_proposals or 250
    radius = cfg.tracker.nms_radius or NMS_RADIUS
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg, gt_capacity=256), progress=False)

    def head(params, frame):
        out = frame_forward(params, cfg, init_state(cfg), frame, train=False)[0].centre_out
        slots, _ = split_outputs(out, m.centre_owners)
        props = lift_proposals(out, frame["lidar2img"], k=k, stride=m.centre_stride, owners=m.centre_owners)
        return slots, props
    head = jax.jit(head)
    depth, near, far, outputs = [], [], [], []
    for sc in scenes:
        mask = scored_mask(sc)
        frames = sc.frames()
        per = {key: [] for key in ("boxes", "scores", "labels", "ids", "valid")}
        for t in range(sc.num_frames) if not args.frames else range(min(args.frames, sc.num_frames)):
            slots, props = jax.device_get(head(model.params, {key: v[t] for key, v in frames.items()}))
            gt = np.nan_to_num(sc.gt_boxes[t][mask[t]])
            g, true_depth, best, lifted = at_centres(slots, sc.lidar2img[t].astype(np.float64), gt, m.centre_stride)
            depth.append(np.stack([true_depth, np.exp(best[:, DEPTH])], -1))
            if len(gt):
                dist = np.hypot(gt[:, 0], gt[:, 1])
                gap = np.linalg.norm(gt[:, None, :2] - props["centre"][None, :, :2], axis=-1).min(1)
                slot_gap = np.full(len(gt), np.inf)
                np.minimum.at(slot_gap, g, np.hypot(*(lifted[:, :2] - gt[g, :2]).T))
                for rows, sel in ((near, dist < 30), (far, (dist >= 30) & (dist < 60))):
                    rows.append(np.stack([gap[sel], slot_gap[sel]], -1))
            score = 1 / (1 + np.exp(-props["logits"].max(-1)))
            labels = props["logits"].argmax(-1)
            order = np.argsort(-score, kind="stable")
            valid = np.zeros(k, bool)
            valid[order] = np.asarray(circle_nms(props["centre"][order, :2], labels[order], np.ones(k, bool), radius))
            per["boxes"].append(props["box"]), per["scores"].append(score), per["labels"].append(labels)
            per["ids"].append(np.full(k, -1)), per["valid"].append(valid)
        outputs.append({key: np.stack(v) for key, v in per.items()})
    depth = np.concatenate(depth)
    err = np.abs(depth[:, 1] - depth[:, 0])
    res = dict(source=str(model.source), dataroot=str(args.dataroot), split=args.split, k=k, depth={})
    for lo, hi in DEPTH_BINS:
        sel = (depth[:, 0] >= lo) & (depth[:, 0] < hi)
        res["depth"][f"{lo}-{hi} m"] = dict(n=int(sel.sum()), median_abs=float(np.median(err[sel])) if sel.any() else None,
                                            median_rel=float(np.median(err[sel] / depth[sel, 0])) if sel.any() else None,
                                            median_log_ratio=float(np.median(np.log(depth[sel, 1] / depth[sel, 0])))
                                            if sel.any() else None)
    near, far = (np.concatenate(v) if v else np.zeros((0, 2)) for v in (near, far))  # [G, 2]: gap, slot gap (m)
    res["proposal_misses"] = {b: miss_causes(v[:, 0], v[:, 1], r) for b, v, r in (("0-30 m", near, 2.0), ("30-60 m", far, 4.0))}
    res["proposal_recall"] = {"0-30 m within 2 m": res["proposal_misses"]["0-30 m"]["hit"],
                              "30-60 m within 4 m": res["proposal_misses"]["30-60 m"]["hit"],
                              "boxes 0-30 m": int(len(near)), "boxes 30-60 m": int(len(far))}
    args.out.mkdir(parents=True, exist_ok=True)
    whole = all(len(o["valid"]) == sc.num_frames for o, sc in zip(outputs, scenes))
    if whole:   # the devkit scores every keyframe of the split: not with --frames cutting scenes short
        sub = detection_submission(scenes, outputs)
        (args.out / "image_head_detection.json").write_text(json.dumps(sub))
        met = evaluate_detection(args.dataroot, args.version, args.split, sub)
        res["image_head"] = {key: met[key] for key in ("mean_ap", "nd_score")}
        res["image_head"]["car_ap_1m"] = met["label_aps"]["car"][1.0]
        res["image_head"]["mean_dist_aps"] = met.get("mean_dist_aps")
    print(f"{model.source} on {args.dataroot} {args.split}, k={k}")
    print("  depth at GT centres: " + ", ".join(f"{b} {v['median_abs']:.2f} m / rel {v['median_rel']:.3f}, bias {v['median_log_ratio']:+.3f} (n={v['n']})"
                                                for b, v in res["depth"].items() if v["n"]))
    recall = res["proposal_recall"]
    print(f"  proposal recall: {recall['0-30 m within 2 m']:.3f} of {len(near)} boxes at 0-30 m within 2 m, "
          f"{recall['30-60 m within 4 m']:.3f} of {len(far)} at 30-60 m within 4 m")
    for b, v in res["proposal_misses"].items():
        print(f"  missed at {b}: centre in no image {v['unseen']:.3f}, centre slot close but not proposed "
              f"{v['not_ranked']:.3f}, centre slot too far {v['misplaced']:.3f}")
    if whole:
        print(f"  image head alone: mAP {met['mean_ap']:.4f}, NDS {met['nd_score']:.4f}, car AP@1m {res['image_head']['car_ap_1m']:.4f}")
    else:
        print(f"  image head alone: not scored (--frames {args.frames} leaves keyframes of the split without boxes)")
    if args.detector and args.detector.is_file():   # a metrics_summary.json or an experiments/speedrun.py probe.json
        d = json.loads(args.detector.read_text())
        res["detector"] = dict(mean_ap=d.get("mean_ap", d.get("mAP")), nd_score=d.get("nd_score", d.get("NDS")))
        print(f"  full detector:    mAP {res['detector']['mean_ap']:.4f}, NDS {res['detector']['nd_score']:.4f}")
    (args.out / "centre_head_eval.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
