"""Targets and loss of the centre head (``model.centre_head``, pfjax.models.centre_head).

Ownership (CenterNet / FCOS3D practice, with more than one owner per location): in every camera
where a GT box's projected 3-D centre lies inside the image at depth > 0.5 m, the box claims the
grid location (stride ``centre_stride``) under that centre; of the boxes claiming one location
the nearest takes slot 0, the next slot 1, ... up to ``centre_owners`` (ties: lower GT index).
Whatever its 2-D size or truncation, a box whose centre is in view owns a location unless more
than A nearer boxes crowd that same location.

Per owned slot: the box's class (sigmoid focal over all slots, background = all zeros), log depth
of its centre, the centre's offset inside the cell (in cells), log (w, l, h), sin / cos of the
observation angle (yaw minus the azimuth of the centre's ray) and velocity along / across that
ray (L1; velocity weighted like the decoder's code_weights, left out where unknown). Dense depth
(BEVDepth): every location with a projected LIDAR_TOP point gets the nearest such point's depth,
L1 on log depth.

    owner, geo = centre_owners(gt_boxes=, gt_mask=, lidar2img=, h=, w=, stride=, owners=)
    depth = lidar_depth_map(points, lidar2img, h=, w=, stride=)
    terms = centre_loss(out, gt_boxes=, gt_labels=, gt_mask=, lidar2img=, points=, stride=, owners=)
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.geometry import project_points
from pfjax.models.centre_head import ALPHA, DEPTH, MIN_DEPTH, NUM_CLASSES, OFFSET, SIZE, VELOCITY, split_outputs
from pfjax.train.losses import sigmoid_focal_loss


def centre_owners(*, gt_boxes, gt_mask, lidar2img, h: int, w: int, stride: int, owners: int):
    """gt_boxes [G, 10] box code, gt_mask [G] (boxes that own), lidar2img [N, 4, 4] ->
    (owner [N, h, w, A] int32 GT index or -1, geo dict of [N, G]: uv [.., 2], depth, in_view, owned)."""
    n, g = lidar2img.shape[0], gt_boxes.shape[0]
    centre = jnp.stack([gt_boxes[:, 0], gt_boxes[:, 1], gt_boxes[:, 4]], -1)           # [G, 3]
    uv, depth = project_points(lidar2img.astype(jnp.float32), centre, xp=jnp)   # [N, G, 2], [N, G]
    col, row = jnp.floor(uv[..., 0] / stride).astype(jnp.int32), jnp.floor(uv[..., 1] / stride).astype(jnp.int32)
    in_view = gt_mask[None] & (depth > MIN_DEPTH) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    cell = jnp.where(in_view, row * w + col, -1)                                        # [N, G]
    same = (cell[:, :, None] == cell[:, None, :]) & in_view[:, None, :]                 # [N, G, G'] g' claims g's cell
    gi = jnp.arange(g)
    nearer = (depth[:, None, :] < depth[:, :, None]) | ((depth[:, None, :] == depth[:, :, None]) & (gi[None, :] < gi[:, None])[None])
    rank = jnp.sum(same & nearer, -1)                                                    # [N, G]
    owned = in_view & (rank < owners)
    size = n * h * w * owners
    flat = ((jnp.arange(n)[:, None] * h + row) * w + col) * owners + rank
    owner = jnp.full((size,), -1, jnp.int32).at[jnp.where(owned, flat, size)].set(
        jnp.broadcast_to(gi, (n, g)).astype(jnp.int32), mode="drop")
    return owner.reshape(n, h, w, owners), dict(uv=uv, depth=depth, in_view=in_view, owned=owned)


def lidar_depth_map(points, lidar2img, *, h: int, w: int, stride: int):
    """points [P, 3] LiDAR frame (NaN rows: padding), lidar2img [N, 4, 4] -> [N, h, w] depth of the
    nearest point projecting into each location (0: none)."""
    n = lidar2img.shape[0]
    valid = jnp.isfinite(points).all(-1)
    uv, depth = project_points(lidar2img.astype(jnp.float32), jnp.where(valid[:, None], points, 0.0), xp=jnp)
    col, row = jnp.floor(uv[..., 0] / stride).astype(jnp.int32), jnp.floor(uv[..., 1] / stride).astype(jnp.int32)
    ok = valid[None] & (depth > MIN_DEPTH) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    size = n * h * w
    flat = jnp.where(ok, (jnp.arange(n)[:, None] * h + row) * w + col, size)
    near = jnp.full((size,), jnp.inf).at[flat].min(jnp.where(ok, depth, jnp.inf), mode="drop")
    return jnp.where(jnp.isfinite(near), near, 0.0).reshape(n, h, w)


def slot_targets(gt_boxes, geo, owner, stride: int):
    """Regression targets [N, h, w, A, 10] (log depth, offset 2, log wlh 3, sin / cos alpha, velocity 2)
    of each slot's owner (garbage where owner < 0)."""
    n, h, w, a = owner.shape
    g = jnp.maximum(owner, 0)
    cam = jnp.arange(n)[:, None, None, None]
    uv = geo["uv"][cam, g]                                                                # [N, h, w, A, 2]
    d = geo["depth"][cam, g]
    cell = jnp.stack(jnp.meshgrid(jnp.arange(w), jnp.arange(h), indexing="xy"), -1)[None, :, :, None]
    offset = uv / stride - (cell + 0.5)
    box = gt_boxes[g]                                                                     # [N, h, w, A, 10]
    azimuth = jnp.arctan2(box[..., 1], box[..., 0])
    alpha = jnp.arctan2(box[..., 6], box[..., 7]) - azimuth
    c, s = jnp.cos(azimuth), jnp.sin(azimuth)
    vx, vy = box[..., 8], box[..., 9]
    vel = jnp.stack([c * vx + s * vy, -s * vx + c * vy], -1)                              # along, across the ray
    return jnp.concatenate([jnp.log(jnp.maximum(d, MIN_DEPTH))[..., None], offset, box[..., jnp.array([2, 3, 5])],
                            jnp.sin(alpha)[..., None], jnp.cos(alpha)[..., None], vel], -1)


def centre_loss(out, *, gt_boxes, gt_labels, gt_mask, lidar2img, points=None, stride: int, owners: int,
                alpha: float = 0.25, gamma: float = 2.0, velocity_weight: float = 0.2):
    """The centre head's terms of one frame: dict(centre=focal + box L1 per owned slot,
    depth=log-depth L1 per location with a LiDAR point (0 without ``points``))."""
    slots, surface = split_outputs(out, owners)
    n, h, w = surface.shape
    owner, geo = centre_owners(gt_boxes=gt_boxes, gt_mask=gt_mask & (gt_labels >= 0), lidar2img=lidar2img,
                               h=h, w=w, stride=stride, owners=owners)
    fg = owner >= 0
    num_fg = jnp.maximum(fg.sum(), 1).astype(jnp.float32)
    onehot = jax.nn.one_hot(jnp.where(fg, gt_labels[jnp.maximum(owner, 0)], -1), NUM_CLASSES)
    cls = sigmoid_focal_loss(slots[..., :NUM_CLASSES], onehot, alpha=alpha, gamma=gamma).sum() / num_fg
    target = jax.lax.stop_gradient(slot_targets(gt_boxes, geo, owner, stride))
    pred = jnp.concatenate([slots[..., DEPTH:DEPTH + 1], slots[..., OFFSET], slots[..., SIZE], slots[..., ALPHA],
                            slots[..., VELOCITY]], -1)
    weight = jnp.asarray([1.0] * 8 + [velocity_weight] * 2)
    err = jnp.where(jnp.isfinite(target), jnp.abs(pred - jnp.nan_to_num(target)), 0.0) * weight
    box = jnp.where(fg[..., None], err, 0.0).sum() / num_fg
    depth = jnp.zeros((), jnp.float32)
    if points is not None:
        d = jax.lax.stop_gradient(lidar_depth_map(points, lidar2img, h=h, w=w, stride=stride))
        has = d > 0
        depth = jnp.where(has, jnp.abs(surface - jnp.log(jnp.where(has, d, 1.0))), 0.0).sum() / jnp.maximum(has.sum(), 1)
    return dict(centre=cls + box, depth=depth)
