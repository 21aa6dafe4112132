"""Where the centre head places vehicles before the decoder, by range (issue "Vehicles where they stand").

For every scored vehicle box (car, truck, bus, trailer, construction vehicle; experiments/target_coverage.py's
devkit filter) and camera where it owns a slot (pfjax.train.centre_targets.centre_owners: the location under its
projected centre), that slot's
- **centre pixel** error: |(cell + offset) - projected centre|, pixels (2-D);
- **contact pixel** error (``model.ground_depth``): |predicted - true visible ground contact| (where the column of
  the projected centre leaves the projection of the box's bottom face), 2-D and its row alone (the row sets the
  ground depth), after the refinement on the image and (row) before it;
- **depth** error, metres, of the direct, the ground (where the contact's ray meets the ground) and the fused
  depth against the centre's true camera depth;
as medians per ego-distance bin (0-20 / 20-30 / 30-40 / 40-60 m, the box's xy distance from the LiDAR).

    python experiments/ground_contact.py --checkpoint runs/g1/f1 --dataroot worlds/easy_4247_v16 [--json]
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from target_coverage import scored_mask  # noqa: E402

BINS = ((0, 20), (20, 30), (30, 40), (40, 60))
VEHICLES = ("car", "truck", "bus", "trailer", "construction_vehicle")


def slot_errors(slots, owner, geo, gt_boxes, stride: int) -> dict:
    """slots [N, h, w, A, F], owner [N, h, w, A] (GT index or -1), geo of centre_owners -> dict of [P] arrays over the
    owned slots: g (GT index), centre_px, contact_px, contact_row_px, coarse_row_px (NaN without the ground fields or
    a contact), and depth_true, direct / ground / fused depth (metres; ground NaN where its ray misses)."""
    from pfjax.models.centre_head import COARSE, CONTACT, DEPTH, DIRECT, GROUND, NO_GROUND, OFFSET, SLOT_FIELDS

    cam, r, c, a = np.nonzero(owner >= 0)
    g = owner[cam, r, c, a]
    s = slots[cam, r, c, a]                                                      # [P, F]
    cell = (np.stack([c, r], -1) + 0.5) * stride
    uv, contact = geo["uv"][cam, g], geo["contact"][cam, g]                      # contact NaN: none
    out = dict(g=g, dist=np.hypot(gt_boxes[g, 0], gt_boxes[g, 1]), depth_true=geo["depth"][cam, g],
               centre_px=np.linalg.norm(cell + s[:, OFFSET] * stride - uv, axis=-1))
    nan = np.full(len(g), np.nan)
    if s.shape[-1] > SLOT_FIELDS:
        pred = cell + s[:, CONTACT] * stride
        out.update(contact_px=np.linalg.norm(pred - contact, axis=-1), contact_row_px=np.abs(pred[:, 1] - contact[:, 1]),
                   coarse_row_px=np.abs(cell[:, 1] + s[:, COARSE.start + 1] * stride - contact[:, 1]),
                   direct=np.exp(s[:, DIRECT]), ground=np.where(s[:, GROUND] > NO_GROUND, np.exp(s[:, GROUND]), np.nan),
                   fused=np.exp(s[:, DEPTH]))
    else:
        out.update(contact_px=nan, contact_row_px=nan, coarse_row_px=nan, direct=np.exp(s[:, DEPTH]), ground=nan, fused=np.exp(s[:, DEPTH]))
    return out


def report(rows: dict, bins=BINS) -> list:
    """Medians per distance bin of ``slot_errors``' concatenated rows."""
    med = (lambda x: round(float(np.nanmedian(x)), 3) if np.isfinite(x).any() else None)
    out = []
    for lo, hi in bins:
        sel = (rows["dist"] >= lo) & (rows["dist"] < hi)
        true = rows["depth_true"][sel]
        out.append(dict(range=f"{lo}-{hi} m", slots=int(sel.sum()), centre_px=med(rows["centre_px"][sel]),
                        contact_px=med(rows["contact_px"][sel]), contact_row_px=med(rows["contact_row_px"][sel]),
                        coarse_row_px=med(rows["coarse_row_px"][sel]),
                        **{f"{k}_depth_m": med(np.abs(rows[k][sel] - true)) for k in ("direct", "ground", "fused")},
                        ground_hit=round(float(np.isfinite(rows["ground"][sel]).mean()), 3) if sel.any() else None))
    return out


def main(argv=None):
    from common import add_model_frame_args

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_frame_args(p, frames=0)
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = p.parse_args(argv)

    import jax
    import jax.numpy as jnp

    from pfjax.classes import DETECTION_CLASSES
    from pfjax.data import load_scenes, loader_config
    from pfjax.models.centre_head import split_outputs
    from pfjax.models.load import load_model
    from pfjax.models.pftrack import image_branch
    from pfjax.train.centre_targets import centre_owners

    model = load_model(args.checkpoint, args.config)
    cfg, m = model.cfg, model.cfg.model
    if not m.centre_head:
        p.error(f"{model.source}: needs a model with the centre head (model.centre_head)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg, gt_capacity=256), progress=False)
    vehicle = np.isin(np.arange(len(DETECTION_CLASSES)), [DETECTION_CLASSES.index(c) for c in VEHICLES])

    @jax.jit
    def frame_rows(params, frame, boxes, mask):
        slots = split_outputs(image_branch(params, cfg, frame), m.centre_owners)[0]
        h, w = slots.shape[1:3]
        owner, geo = centre_owners(gt_boxes=boxes, gt_mask=mask, lidar2img=frame["lidar2img"], h=h, w=w,
                                   stride=m.centre_stride, owners=m.centre_owners, ground=frame["ground"])
        return slots, owner, geo

    parts = []
    for sc in scenes:
        frames, keep = sc.frames(), scored_mask(sc) & vehicle[np.maximum(sc.gt_labels, 0)]
        for t in range(sc.num_frames if not args.frames else min(args.frames, sc.num_frames)):
            boxes = np.nan_to_num(sc.gt_boxes[t])
            slots, owner, geo = jax.device_get(frame_rows(model.params, {k: v[t] for k, v in frames.items()},
                                                          jnp.asarray(boxes), jnp.asarray(keep[t])))
            parts.append(slot_errors(np.asarray(slots), np.asarray(owner), {k: np.asarray(v) for k, v in geo.items()},
                                     boxes, m.centre_stride))
    rows = report({k: np.concatenate([q[k] for q in parts]) for k in parts[0]})
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{model.source} on {args.dataroot} ({args.split}), vehicles' own slots")
    print("| range | slots | centre px | contact px (row; coarse row) | depth error direct / ground / fused | ground ray hits |")
    print("|---|---|---|---|---|---|")
    fmt = (lambda v, unit="": "-" if v is None else f"{v:.2f}{unit}")
    for r in rows:
        print(f"| {r['range']} | {r['slots']} | {fmt(r['centre_px'])} | {fmt(r['contact_px'])} ({fmt(r['contact_row_px'])}; {fmt(r['coarse_row_px'])}) "
              f"| {fmt(r['direct_depth_m'])} / {fmt(r['ground_depth_m'])} / {fmt(r['fused_depth_m'], ' m')} "
              f"| {fmt(r['ground_hit'])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
