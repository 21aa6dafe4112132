"""Query denoising (pfjax option ``train.dn_queries``; DN-DETR, StreamPETR's ``prepare_for_dn``; not in
PF-Track): every GT box of a frame also enters the decoder as a query whose reference point is the box
centre moved by uniform noise, and is supervised to decode that box: no matching, so the positives
of a step do not flip between queries, and the decoder is trained to re-localise a query from the image
under it (what a track query must do every frame). The matched queries cannot see these queries
(pfjax.models.pftrack); their outputs never reach the tracker.

    ref, valid = denoising_queries(gt_boxes, gt_mask, rng, noise=0.4, noise_m=1.0, pc_range=PC_RANGE)
    loss = denoising_loss(outputs, targets, cfg)            # every decoder layer, focal + L1
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.models.heads import CENTRE, normalize_centre
from pfjax.train import losses


def denoising_queries(gt_boxes, gt_mask, rng, *, noise: float, noise_m: float, pc_range):
    """gt_boxes [G, 10] box code (centre in metres), gt_mask [G] -> (ref [G, 3] normalised to
    ``pc_range`` and clipped to [0, 1], valid [G]). Per box, x and y move by U(-1, 1) *
    (noise * max(w, l) / 2 + noise_m), z by U(-1, 1) * noise * h / 2."""
    box = jnp.nan_to_num(gt_boxes)
    w, l, h = jnp.exp(box[:, 2]), jnp.exp(box[:, 3]), jnp.exp(box[:, 5])
    half_xy = noise * jnp.maximum(w, l) / 2 + noise_m
    half = jnp.stack([half_xy, half_xy, noise * h / 2], -1)                       # [G, 3]
    centre = box[:, CENTRE] + jax.random.uniform(rng, half.shape, minval=-1.0, maxval=1.0) * half
    valid = gt_mask & jnp.isfinite(gt_boxes[:, CENTRE]).all(-1)
    return jnp.clip(normalize_centre(centre, pc_range), 0.0, 1.0), valid


def denoising_loss(outputs, targets, cfg):
    """Focal + L1 of the denoising queries (outputs.dn_logits / dn_boxes [L, G, ...], query g holds GT g),
    summed over the decoder layers, times ``train.dn_weight``."""
    t = cfg.train
    g = targets["gt_boxes"].shape[0]
    valid = targets["gt_mask"]
    gt_index = jnp.where(valid, jnp.arange(g), -1)
    kw = dict(gt_index=gt_index, gt_boxes=targets["gt_boxes"], gt_labels=targets["gt_labels"], query_mask=valid,
              cls_weight=t.cls_weight, l1_weight=t.l1_weight, code_weights=t.code_weights,
              alpha=t.focal_alpha, gamma=t.focal_gamma)
    per_layer = jax.vmap(lambda lg, bx: losses.detection_losses(logits=lg, boxes=bx, **kw))(
        outputs.dn_logits, outputs.dn_boxes)
    return t.dn_weight * (per_layer["cls"].sum() + per_layer["l1"].sum())
