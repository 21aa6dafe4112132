"""Where do the camera features say "object here"? A training-free read-out of the auxiliary 2-D
head (model.aux_2d) under each fresh query's reference point vs under its box centre.

For K frames (empty tracker state, stage f1) every fresh query is labelled positive when its box
lies within 2 m (x, y) of a visible GT centre. Each query's point (reference point or box centre)
is projected into the cameras; in the camera where the 2-D head's max class logit at that token is
highest, read that logit and the depth gap |aux log depth - log depth of the point|. Printed: the
ROC AUC, for those positives, of the model's own score and of the read-outs (logit, -gap,
logit - 2 gap). AUC 0.5 = no signal. This is what model.point_sampling (at the reference points) and
point_sampling_layers (also at every layer's boxes) give the classifier to work with. Then the 2-D
head's depth error at the token under each visible GT centre, by true depth (it places image
queries and makes the depth gap).

    python experiments/sampling_signal.py --checkpoint runs/f1_ps/checkpoints/200

Results: docs/RESEARCH_LOG.md "2026-12-13: point sampling" and, before and after stage f0 (the aux 2-D
head's depth and read-out AUC), "2026-12-13 to 12-14: f1 to 2500 steps past f1_q500 ..., stage f0".
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

from common import add_model_frame_args, frame_positions


def tokens_under(lidar2img, points, h: int, w: int, stride: int):
    """lidar2img [N, 4, 4], points [Q, 3] -> (row, col, depth, in view), each [N, Q]."""
    from pfjax.geometry import project_points

    uv, d = project_points(lidar2img, points)                              # [N, Q, 2], [N, Q]
    col, row = np.floor(uv[..., 0] / stride).astype(int), np.floor(uv[..., 1] / stride).astype(int)
    return row, col, d, (d > 0.5) & (col >= 0) & (col < w) & (row >= 0) & (row < h)


def read_out(image_logits, lidar2img, points, stride: int):
    """image_logits [N, h, w, K + 1], lidar2img [N, 4, 4], points [Q, 3] -> (best max-class logit [Q],
    its depth gap [Q]); -10 / 5 where no camera sees the point."""
    n, h, w, _ = image_logits.shape
    row, col, d, seen = tokens_under(lidar2img, points, h, w, stride)
    tok = image_logits[np.arange(n)[:, None], row.clip(0, h - 1), col.clip(0, w - 1)]    # [N, Q, K + 1]
    logit = np.where(seen, tok[..., :-1].max(-1), -10.0)
    gap = np.where(seen, np.abs(tok[..., -1] - np.log(np.maximum(d, 0.5))), 5.0)
    cam = logit.argmax(0)
    q = np.arange(points.shape[0])
    return logit[cam, q], gap[cam, q]


def depth_errors(image_logits, lidar2img, centres, stride: int):
    """-> [G', 2] (true depth, the 2-D head's depth at the token under the centre) for every
    (camera, GT centre) pair in which the centre is in view."""
    _, h, w, _ = image_logits.shape
    row, col, d, seen = tokens_under(lidar2img, centres, h, w, stride)
    cam, g = np.nonzero(seen)
    return np.stack([d[cam, g], np.exp(image_logits[cam, row[cam, g], col[cam, g], -1])], -1)


def auc(score, positive):
    """ROC AUC (Mann-Whitney U with average ranks for ties); nan without both classes."""
    from scipy.stats import rankdata

    r, p = rankdata(score), positive.sum()
    if p == 0 or p == len(positive):
        return float("nan")
    return float((r[positive].sum() - p * (p + 1) / 2) / (p * (len(positive) - p)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_frame_args(p, frames=8)
    args = p.parse_args(argv)

    import jax

    from pfjax.data import load_scenes
    from pfjax.models.heads import CENTRE, denormalize_centre
    from pfjax.models.pftrack import frame_forward
    from pfjax.data import loader_config
    from pfjax.models.load import load_model
    from pfjax.tracker.state import init_state

    model = load_model(args.checkpoint, args.config)
    cfg, M = model.cfg, model.cfg.model.num_queries
    if not cfg.model.aux_2d:
        p.error(f"{model.source}: needs a model with the auxiliary 2-D head (model.aux_2d)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg), progress=False)
    forward = jax.jit(lambda params, frame: frame_forward(params, cfg, init_state(cfg), frame, train=False)[0])
    pos, score, feats, depth = [], [], {"reference point": [], "box centre": []}, []
    for sc, t in frame_positions(scenes, args.frames):
        frame = {k: v[t] for k, v in sc.frames().items()}
        o = forward(model.params, frame)
        gt = sc.gt_boxes[t][sc.gt_mask[t] & (sc.gt_num_lidar_pts[t] > 0)]
        boxes = np.asarray(o.refined_boxes[:M])
        near = np.linalg.norm(boxes[:, None, :2] - gt[None, :, :2], axis=-1).min(1) < 2.0 if len(gt) else np.zeros(M, bool)
        pos.append(near)
        score.append(np.asarray(o.scores[:M]))
        il, l2i = np.asarray(o.image_logits), np.asarray(frame["lidar2img"], np.float64)
        depth.append(depth_errors(il, l2i, gt[:, CENTRE].astype(np.float64), cfg.model.stride))
        points = {"reference point": np.asarray(denormalize_centre(o.query_ref[:M], cfg.model.pc_range)),
                  "box centre": boxes[:, CENTRE]}
        for k, pts in points.items():
            feats[k].append(np.stack(read_out(il, l2i, pts.astype(np.float64), cfg.model.stride), -1))
    pos, score = np.concatenate(pos), np.concatenate(score)
    print(f"{model.source}, {args.frames} frames of {args.dataroot} {args.split}: {pos.sum()} of {len(pos)} "
          f"fresh-query boxes within 2 m of a GT; AUC of the model's score {auc(score, pos):.3f}")
    for k, f in feats.items():
        f = np.concatenate(f)
        print(f"  aux 2-D read-out at the {k}: AUC logit {auc(f[:, 0], pos):.3f}, -depth gap {auc(-f[:, 1], pos):.3f}, "
              f"logit - 2 gap {auc(f[:, 0] - 2 * f[:, 1], pos):.3f}")
    depth = np.concatenate(depth)
    err = np.abs(depth[:, 1] - depth[:, 0])
    print(f"  2-D head depth at {len(depth)} GT centres in view: |error| median {np.median(err):.2f} m, "
          f"relative {np.median(err / depth[:, 0]):.3f}; by true depth:",
          ", ".join(f"{lo}-{hi} m {np.median(err[m]):.2f} m (n={m.sum()})" for lo, hi in ((0, 10), (10, 20), (20, 35), (35, 60))
                    if (m := (depth[:, 0] >= lo) & (depth[:, 0] < hi)).any()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
