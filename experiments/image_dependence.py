"""Does the detector look at the images? Its fresh-query outputs on real vs grey camera images.

A DETR-style detector early in training predicts from its learned reference points alone: the
same scores and boxes whatever the cameras show. This decodes K frames of a split from an empty
tracker state (stage f1), once with the real images and once with every pixel grey (128), and
compares query by query (same query index, not re-sorted):

* max / mean score of the fresh queries, real and grey;
* mean |score(real) - score(grey)| per query;
* mean centre shift |box(real) - box(grey)| (x, y) in metres;
* recall@2m of the top-N real boxes (N = visible GT count) vs of the grey ones;
* with ``model.image_queries``: their mean score vs the learned queries', their share of the
  top-N, and how many GT their lifted reference points reach (within 2 m, real images).

    python experiments/image_dependence.py --checkpoint /work/runs/f1_q150 --config "f1:aux_2d=False,num_queries=150,multiview_pe=False"
    python experiments/image_dependence.py --checkpoint /work/runs/f1_q500

Result (2026-12-13, 2-vCPU Xeon CPU box, host steal ~60%, 3 min wall), the first f1 run (150 queries,
backbone lr x0.1, no auxiliary head; step 1389):

    python experiments/image_dependence.py --checkpoint /work/runs/f1_q150 --config ":aux_2d=False,num_queries=150,multiview_pe=False"

max score real 0.356 / grey 0.356, mean 0.280 / 0.281; per query |score real - grey| 0.0047, centre
shift 0.93 m; recall@2m of the top-N boxes real 0.211, grey 0.171: the classifier ignores the images
and the boxes barely use them. Later runs: BENCHMARKS.md "First results".
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np


def recall_at_2m(boxes, scores, gt):
    """Share of GT centres within 2 m of one of the len(gt) best-scoring boxes."""
    if len(gt) == 0:
        return float("nan")
    top = boxes[np.argsort(-scores)[: len(gt)], :2]
    d = np.linalg.norm(top[:, None] - gt[None, :, :2], axis=-1)
    return float((d.min(0) < 2.0).mean())


def add_model_frame_args(p, *, frames: int):
    """--checkpoint/--config (the model), --dataroot/--version/--split/--frames (the frames)."""
    p.add_argument("--checkpoint", required=True, help="training workdir, checkpoint or shipped-model folder")
    p.add_argument("--config", default=None, help="config (default: the one the checkpoint records)")
    p.add_argument("--dataroot", default="/work/worlds/val_s2")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--frames", type=int, default=frames, help=f"frames used, spread over the split's scenes (default {frames})")


def frame_positions(scenes, n: int):
    """n (scene, keyframe index) pairs spread over the scenes: [(SceneData, t), ...]."""
    return [(scenes[i % len(scenes)], (i // len(scenes) * 7 + 5) % scenes[i % len(scenes)].num_frames) for i in range(n)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_frame_args(p, frames=8)
    args = p.parse_args(argv)

    import jax

    from pfjax.data import load_scenes
    from pfjax.models.heads import denormalize_centre
    from pfjax.models.pftrack import frame_forward
    from pfjax.tracker.run import load_model, loader_config
    from pfjax.tracker.state import init_state

    model = load_model(args.checkpoint, args.config)
    cfg, M, P = model.cfg, model.cfg.model.num_fresh, model.cfg.model.image_queries
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg), progress=False)
    forward = jax.jit(lambda params, frame: frame_forward(params, cfg, init_state(cfg), frame, train=False)[0])
    rows = []
    for sc, t in frame_positions(scenes, args.frames):
        frame = {k: v[t] for k, v in sc.frames().items()}
        gt = sc.gt_boxes[t][sc.gt_mask[t] & (sc.gt_num_lidar_pts[t] > 0)]
        out = {}
        for name, images in (("real", frame["images"]), ("grey", np.full_like(frame["images"], 128))):
            o = forward(model.params, dict(frame, images=images))
            out[name] = (np.asarray(o.scores[:M]), np.asarray(o.refined_boxes[:M]), np.asarray(o.query_ref[:M]))
        (s_r, b_r, ref_r), (s_g, b_g, _) = out["real"], out["grey"]
        rows.append(dict(max_real=s_r.max(), max_grey=s_g.max(), mean_real=s_r.mean(), mean_grey=s_g.mean(),
                         dscore=np.abs(s_r - s_g).mean(), shift=np.linalg.norm(b_r[:, :2] - b_g[:, :2], axis=-1).mean(),
                         recall_real=recall_at_2m(b_r, s_r, gt), recall_grey=recall_at_2m(b_g, s_g, gt)))
        if P:   # image queries: their scores, and how many GT their lifted reference points reach
            xy = np.asarray(denormalize_centre(ref_r[-P:], cfg.model.pc_range))[:, :2]
            near = np.linalg.norm(xy[:, None] - gt[None, :, :2], axis=-1) < 2.0 if len(gt) else np.zeros((P, 0), bool)
            rows[-1].update(img_mean=s_r[-P:].mean(), learned_mean=s_r[:-P].mean(),
                            img_top=float(np.mean(np.argsort(-s_r)[: max(len(gt), 1)] >= M - P)),
                            lift_recall=float(near.any(0).mean()) if len(gt) else float("nan"),
                            lift_precision=float(near.any(1).mean()))
    mean = {k: float(np.nanmean([r[k] for r in rows])) for k in rows[0]}
    print(f"{model.source}, {len(rows)} frames of {args.dataroot} {args.split}:")
    print(f"  max score real {mean['max_real']:.3f} / grey {mean['max_grey']:.3f}; mean score real "
          f"{mean['mean_real']:.3f} / grey {mean['mean_grey']:.3f}")
    print(f"  per query: mean |score real - grey| {mean['dscore']:.4f}, mean centre shift {mean['shift']:.2f} m")
    print(f"  recall@2m of the top-N boxes: real {mean['recall_real']:.3f}, grey {mean['recall_grey']:.3f}")
    if P:
        print(f"  image queries ({P} of {M}): mean score {mean['img_mean']:.3f} (learned {mean['learned_mean']:.3f}); "
              f"share of the top-N that are image queries {mean['img_top']:.2f}; their lifted reference points: "
              f"GT within 2 m of one {mean['lift_recall']:.3f}, share within 2 m of a GT {mean['lift_precision']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
