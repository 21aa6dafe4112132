"""Which scored objects do the image targets name? Coverage of the centre head's targets
(pfjax.train.centre_targets) per range bin, without training.

A *scored* box is what the devkit evaluates: a GT box of a detection class within its class range
(distance from the LiDAR origin) with at least one LiDAR or radar point. Of those whose projected
centre lies inside some camera's image, the share that own a slot (``centre_owners``) in some
camera, for every (stride, owners) asked, at the config's image size and cameras:

    python experiments/target_coverage.py --dataroot worlds/easy_4243 --split val \\
        --strides 16 8 --owners 0 1 2 3

``--owners 0`` is today's aux 2-D rule (pfjax.train.aux2d, the token centre inside the box's 2-D rectangle,
all 8 corners in front, the front-most box's token) on the same boxes.

Also printed: the share whose centre projects into no camera (not counted above).
Results: BENCHMARKS.md "Depth first" (the coverage table: docs/RESEARCH_LOG.md, "Moved from BENCHMARKS.md").
"""
from __future__ import annotations

import argparse

import numpy as np

BINS = (0, 10, 20, 30, 40, 60)


def scored_mask(sc):
    """[T, G] bool: the boxes of scene ``sc`` the devkit scores (class range, >= 1 point)."""
    from pfjax.classes import CLASS_RANGE, DETECTION_CLASSES

    rng = np.array([CLASS_RANGE[c] for c in DETECTION_CLASSES] + [0.0])
    dist = np.hypot(sc.gt_boxes[..., 0], sc.gt_boxes[..., 1])
    pts = sc.gt_num_lidar_pts + sc.gt_num_radar_pts
    return sc.gt_mask & (sc.gt_labels >= 0) & (pts > 0) & (dist < rng[sc.gt_labels])


def coverage(scenes, *, stride: int, owners: int, image_size):
    """-> (dist [B], in_view [B], owned [B]) over every scored box of every frame; ``owners=0``: the aux 2-D
    head's rule (pfjax.train.aux2d: a token inside the box's 2-D rectangle, the front-most box's)."""
    import jax
    import jax.numpy as jnp

    from pfjax.train.aux2d import aux_2d_targets
    from pfjax.train.centre_targets import centre_owners

    w, h = image_size
    kw = dict(h=h // stride, w=w // stride, stride=stride)

    def fn(boxes, labels, mask, l2i):
        geo = centre_owners(gt_boxes=boxes, gt_mask=mask, lidar2img=l2i, owners=max(owners, 1), **kw)[1]
        if owners == 0:
            tok = aux_2d_targets(gt_boxes=boxes, gt_labels=labels, gt_mask=mask, lidar2img=l2i, owner=True, **kw)[2]
            geo["owned"] = (tok.reshape(tok.shape[0], -1, 1) == jnp.arange(boxes.shape[0])).any(1)
        return geo
    fn = jax.jit(fn)
    dist, seen, owned = [], [], []
    for sc in scenes:
        mask = scored_mask(sc)
        for t in range(sc.num_frames):
            geo = fn(jnp.asarray(np.nan_to_num(sc.gt_boxes[t])), jnp.asarray(sc.gt_labels[t]), jnp.asarray(mask[t]),
                     jnp.asarray(sc.lidar2img[t]))
            m = mask[t]
            dist.append(np.hypot(sc.gt_boxes[t, m, 0], sc.gt_boxes[t, m, 1]))
            seen.append(np.asarray(geo["in_view"]).any(0)[m])
            owned.append(np.asarray(geo["owned"]).any(0)[m])
    return np.concatenate(dist), np.concatenate(seen), np.concatenate(owned)


def table(dist, seen, owned):
    """{bin label: (share owned of those in view, boxes in view)} plus 'all'."""
    rows = {}
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        sel = seen & (dist >= lo) & (dist < hi)
        rows[f"{lo}-{hi} m"] = (float(owned[sel].mean()) if sel.any() else float("nan"), int(sel.sum()))
    rows["all"] = (float(owned[seen].mean()) if seen.any() else float("nan"), int(seen.sum()))
    return rows


def main(argv=None):
    from pfjax.data.splits import add_dataset_arguments

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_dataset_arguments(ap)
    ap.add_argument("--config", default="speedrun_f1", help="config whose cameras and image size are used")
    ap.add_argument("--strides", type=int, nargs="+", default=[16, 8])
    ap.add_argument("--owners", type=int, nargs="+", default=[0, 1, 2, 3],
                    help="slots per location (0: the aux 2-D head's rectangle rule, for comparison)")
    args = ap.parse_args(argv)

    from pfjax.configs import get_config
    from pfjax.data import load_scenes, loader_config

    cfg = get_config(args.config)
    scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg, gt_capacity=256, cache=False))
    header = None
    for stride in args.strides:
        for a in args.owners:
            dist, seen, owned = coverage(scenes, stride=stride, owners=a, image_size=cfg.model.image_size)
            rows = table(dist, seen, owned)
            if header is None:
                header = list(rows)
                print(f"scored boxes: {len(dist)}, centre in no camera: {1 - seen.mean():.3f}")
                print("| stride | owners | " + " | ".join(header) + " |")
                print("|---" * (len(header) + 2) + "|")
            print(f"| {stride} | {a or 'aux 2-D rule'} | " + " | ".join(f"{rows[k][0]:.3f} ({rows[k][1]})" for k in header) + " |")


if __name__ == "__main__":
    main()
