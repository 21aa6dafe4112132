"""Where the decoder's boxes land against the reference points their queries start from.

For fresh queries on single frames (no track queries: a fresh tracker state each frame), the xy distance
from each query's box to the nearest scored GT box (experiments/target_coverage.py), at its input reference
point, after each decoder layer and after refinement. Queries are split into image proposals (the last
``model.num_proposals`` fresh queries, placed by the centre head) and learned queries. Printed: for the
proposal queries that start within 2 m of a GT box, the median gap and the shares within 1 m and 2 m at each
stage (a decoder that localises moves them closer); for the frame's top-40 boxes by score, the share that are
proposals and the share within 2 m of a GT box.

    python experiments/refinement_gap.py --checkpoint experiments/models/centre_f1 --dataroot worlds/easy_4243 \\
        --frames 20

Results: docs/RESEARCH_LOG.md, "Moved from BENCHMARKS.md" (Depth first, "Where the decoder's boxes land").
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np
from common import add_model_frame_args, frame_positions
from target_coverage import scored_mask


def gaps_to_gt(centres, gt_xy):
    """centres [Q, >=2], gt_xy [G, 2] -> [Q] xy distance to the nearest GT centre."""
    return np.linalg.norm(centres[:, None, :2] - gt_xy[None], axis=-1).min(1)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_frame_args(p, frames=20)
    args = p.parse_args(argv)

    import jax

    from pfjax.data import load_scenes, loader_config
    from pfjax.models.heads import CENTRE, denormalize_centre
    from pfjax.models.load import load_model
    from pfjax.models.pftrack import frame_forward
    from pfjax.tracker.state import init_state

    model = load_model(args.checkpoint, args.config)
    cfg, m = model.cfg, model.cfg.model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg, gt_capacity=256), progress=False)
    forward = jax.jit(lambda params, frame: frame_forward(params, cfg, init_state(cfg), frame, train=False)[0])
    q, k = m.num_queries, m.num_proposals
    stages = ["reference"] + [f"layer {i}" for i in range(m.num_decoder_layers)] + ["refined"]
    gaps, proposal, scores = [], [], []
    for sc, t in frame_positions(scenes, args.frames):
        gt = np.nan_to_num(sc.gt_boxes[t][scored_mask(sc)[t]])[:, :2]
        if not len(gt):
            continue
        out = jax.device_get(forward(model.params, {key: v[t] for key, v in sc.frames().items()}))
        centres = [np.asarray(denormalize_centre(out.query_ref[:q], m.pc_range))]
        centres += [np.asarray(out.boxes[i][:q, CENTRE]) for i in range(out.boxes.shape[0])]
        centres += [np.asarray(out.refined_boxes[:q, CENTRE])]
        gaps.append(np.stack([gaps_to_gt(c, gt) for c in centres]))                  # [stages, Q]
        proposal.append(np.arange(q) >= q - k)
        top = np.argsort(-np.asarray(out.refined_logits[:q]).max(-1))[:40]
        scores.append(top)
    g, prop = np.concatenate(gaps, 1), np.concatenate(proposal)
    near = prop & (g[0] < 2.0)
    print(f"{model.source} on {args.dataroot} {args.split}: {len(gaps)} frames, {near.sum()} of {prop.sum()} proposal "
          f"queries start within 2 m of a GT box")
    for i, name in enumerate(stages):
        if not near.any():
            print(f"  {name:10s} no query starts within 2 m of a GT box")
            continue
        print(f"  {name:10s} median gap {np.median(g[i][near]):.2f} m, within 1 m {np.mean(g[i][near] < 1):.3f}, "
              f"within 2 m {np.mean(g[i][near] < 2):.3f}")
    top_prop = np.mean([proposal[j][scores[j]].mean() for j in range(len(scores))])
    top_near = np.mean([(gaps[j][-1][scores[j]] < 2.0).mean() for j in range(len(scores))])
    print(f"  top-40 boxes by score per frame: {top_prop:.2f} proposals, {top_near:.2f} within 2 m of a GT box")


if __name__ == "__main__":
    main()
