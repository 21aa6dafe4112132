"""Auxiliary 2-D supervision of the camera features (pfjax option ``model.aux_2d``; not in PF-Track).

PETR-family detectors start from pretrained image backbones; none exist here, and a backbone
trained from scratch through the 3-D decoder alone learns slowly (the f1 run without it ended with
a classifier that ignored the images: the same scores on grey frames). Focal-PETR and StreamPETR
add a per-token 2-D objective on the image features; pfjax does the simplest such target:

* every stride-``s`` token of camera n whose centre lies inside the 2-D bounding rectangle of a
  projected GT box (all 8 corners in front of the camera, box seen by some sensor:
  ``num_lidar_pts > 0``) gets the class of the front-most such box, and the log depth of its centre;
* loss = sigmoid focal over the 10 classes (all tokens, background = all zeros) + L1 on log depth
  (foreground tokens), both normalised by the number of foreground tokens.

    labels, depth = aux_2d_targets(gt_boxes=, gt_labels=, gt_mask=, lidar2img=, h=, w=, stride=)
    loss = aux_2d_loss(image_logits, labels, depth)
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.geometry import box_corners, decode_boxes, project_points
from pfjax.train.losses import sigmoid_focal_loss

MIN_DEPTH = 0.5


def aux_2d_targets(*, gt_boxes, gt_labels, gt_mask, lidar2img, h: int, w: int, stride: int, owner: bool = False):
    """gt_boxes [G, 10] box code, gt_labels [G], gt_mask [G] (boxes to draw), lidar2img [N, 4, 4]
    -> (labels [N, h, w] int32, -1 background; depth [N, h, w] metres, 0 background)
    (+ with ``owner``: [N, h, w] int32 the GT index each token names, -1 background)."""
    box = decode_boxes(gt_boxes, xp=jnp)
    corners = box_corners(box["center"], box["size_wlh"], box["yaw"], xp=jnp)        # [G, 8, 3]
    uv, dep = project_points(lidar2img[:, None], corners[None], xp=jnp)               # [N, G, 8, 2], [N, G, 8]
    centre_depth = dep.mean(-1)                                                        # [N, G] (depth is affine)
    ok = gt_mask[None] & (gt_labels[None] >= 0) & (dep.min(-1) > MIN_DEPTH)            # [N, G]
    lo, hi = uv.min(-2), uv.max(-2)                                                    # [N, G, 2]
    u = (jnp.arange(w, dtype=jnp.float32) + 0.5) * stride                              # [w]
    v = (jnp.arange(h, dtype=jnp.float32) + 0.5) * stride                              # [h]
    inside = (ok[:, None, None, :]
              & (u[None, None, :, None] >= lo[:, None, None, :, 0]) & (u[None, None, :, None] <= hi[:, None, None, :, 0])
              & (v[None, :, None, None] >= lo[:, None, None, :, 1]) & (v[None, :, None, None] <= hi[:, None, None, :, 1]))
    d = jnp.where(inside, centre_depth[:, None, None, :], jnp.inf)                     # [N, h, w, G]
    front = jnp.argmin(d, -1)                                                          # [N, h, w]
    fg = inside.any(-1)
    labels = jnp.where(fg, gt_labels[front], -1).astype(jnp.int32)
    depth = jnp.where(fg, jnp.take_along_axis(d, front[..., None], -1)[..., 0], 0.0)
    if owner:
        return labels, depth, jnp.where(fg, front, -1).astype(jnp.int32)
    return labels, depth


def aux_2d_loss(image_logits, labels, depth, *, alpha: float = 0.25, gamma: float = 2.0):
    """image_logits [N, h, w, C + 1] (class logits, log depth), labels / depth from
    ``aux_2d_targets`` -> scalar (focal + log-depth L1, per foreground token)."""
    num_classes = image_logits.shape[-1] - 1
    fg = labels >= 0
    num_fg = jnp.maximum(fg.sum(), 1).astype(jnp.float32)
    cls = sigmoid_focal_loss(image_logits[..., :num_classes], jax.nn.one_hot(labels, num_classes),
                             alpha=alpha, gamma=gamma).sum() / num_fg
    log_depth = jnp.log(jnp.where(fg, depth, 1.0))
    l1 = jnp.where(fg, jnp.abs(image_logits[..., num_classes] - log_depth), 0.0).sum() / num_fg
    return cls + l1
