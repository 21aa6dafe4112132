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
L1 on log depth. With ``model.ground_depth`` (the slots' ground fields, pfjax.models.centre_head)
also the box's visible ground contact (``visible_contact``: where the column of its projected centre
leaves the projection of its bottom face): the coarse contact in cells (L1), the refined row in pixels
(L1, where the coarse row is within the refinement's window), the depth of the centre behind the
contact (L1, metres), and a Laplace negative log-likelihood of the direct and the ground log depth,
each with its own log b (the latter only where the contact's ray meets the ground); the L1 on log
depth then trains the fused depth.

    owner, geo = centre_owners(gt_boxes=, gt_mask=, lidar2img=, h=, w=, stride=, owners=)
    depth = lidar_depth_map(points, lidar2img, h=, w=, stride=)
    terms = centre_loss(out, gt_boxes=, gt_labels=, gt_mask=, lidar2img=, points=, stride=, owners=)
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.geometry import box_corners, project_points
from pfjax.models.centre_head import (ALPHA, BEHIND, COARSE, CONTACT, DEPTH, DIRECT, GROUND, LOG_B, MIN_DEPTH, NO_GROUND,
                                      NUM_CLASSES, OFFSET, SIZE, SLOT_FIELDS, VELOCITY, WINDOW, ground_lift, split_outputs)
from pfjax.train.losses import sigmoid_focal_loss


def centre_owners(*, gt_boxes, gt_mask, lidar2img, h: int, w: int, stride: int, owners: int, ground=None):
    """gt_boxes [G, 10] box code, gt_mask [G] (boxes that own), lidar2img [N, 4, 4], ground [4] or None ->
    (owner [N, h, w, A] int32 GT index or -1, geo dict of [N, G]: uv [.., 2], depth, in_view, owned; with ``ground``
    also contact [.., 2] and behind, ``visible_contact``'s)."""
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
    geo = dict(uv=uv, depth=depth, in_view=in_view, owned=owned)
    if ground is not None:
        geo["contact"], geo["behind"] = visible_contact(gt_boxes, lidar2img, uv, depth, ground)   # [N, G, 2], [N, G]
    return owner.reshape(n, h, w, owners), geo


def visible_contact(gt_boxes, lidar2img, uv, depth, ground):
    """gt_boxes [G, 10], lidar2img [N, 4, 4], the centres' pixels uv [N, G, 2] and camera depths [N, G], the frame's
    ground plane [4] -> (contact [N, G, 2]: where the image column of each centre leaves the projection of the box's
    bottom face, i.e. the lowest point of the box's silhouette in that column, on the ground; behind [N, G]: the
    centre's camera depth minus that ground point's). The bottom face is the box's footprint on the plane parallel to
    the ground through its bottom centre (a box code carries yaw only; on a tilted LiDAR the boxes tilt with the
    ground). NaN where the column misses the face's projection or a bottom corner is behind the camera."""
    l2i = lidar2img.astype(jnp.float32)
    n, g = uv.shape[:2]
    size, yaw = jnp.exp(gt_boxes[:, jnp.array([2, 3, 5])]), jnp.arctan2(gt_boxes[:, 6], gt_boxes[:, 7])
    centre = jnp.stack([gt_boxes[:, 0], gt_boxes[:, 1], gt_boxes[:, 4]], -1)
    normal = ground[:3].astype(jnp.float32)
    level = (centre - jnp.stack([0 * size[:, 2], 0 * size[:, 2], size[:, 2] / 2], -1)) @ normal     # [G] n . bottom centre
    bottom = box_corners(centre, size, yaw, xp=jnp)[:, jnp.array([2, 3, 7, 6])]       # [G, 4, 3] around the face
    bottom = bottom.at[..., 2].set((level[:, None] - bottom[..., :2] @ normal[:2]) / normal[2])   # onto that plane
    cuv, cz = project_points(l2i, bottom.reshape(-1, 3), xp=jnp)
    cuv, cz = cuv.reshape(n, g, 4, 2), cz.reshape(n, g, 4)
    a, b = cuv, jnp.roll(cuv, -1, axis=2)                                               # the face's 4 edges
    u = uv[..., 0][..., None]                                                            # [N, G, 1]
    span = b[..., 0] - a[..., 0]
    crosses = ((u - a[..., 0]) * (u - b[..., 0]) <= 0) & (jnp.abs(span) > 1e-6)
    v = a[..., 1] + (u - a[..., 0]) / jnp.where(crosses, span, 1.0) * (b[..., 1] - a[..., 1])
    ok = crosses.any(-1) & (cz > MIN_DEPTH).all(-1)
    v_edge = jnp.where(ok, jnp.max(jnp.where(crosses, v, -jnp.inf), -1), jnp.nan)
    contact = jnp.stack([uv[..., 0], v_edge], -1)
    floor = jnp.concatenate([jnp.broadcast_to(normal, (n, g, 3)), jnp.broadcast_to(level, (n, g))[..., None]], -1)
    t, hit = ground_lift(l2i, jnp.nan_to_num(contact), floor)                          # the bottom face's plane
    return contact, jnp.where(ok & hit, depth - t, jnp.nan)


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
    """Regression targets [N, h, w, A, 10] (log depth, offset 2, log wlh 3, sin / cos alpha, velocity 2) of each slot's
    owner (garbage where owner < 0); [.., 13] with the contact (``geo`` of ``centre_owners(ground=)``): + contact offset
    2 (cells), depth behind the contact (NaN: no contact)."""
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
    parts = [jnp.log(jnp.maximum(d, MIN_DEPTH))[..., None], offset, box[..., jnp.array([2, 3, 5])],
             jnp.sin(alpha)[..., None], jnp.cos(alpha)[..., None], vel]
    if "contact" in geo:
        parts += [geo["contact"][cam, g] / stride - (cell + 0.5), geo["behind"][cam, g][..., None]]
    return jnp.concatenate(parts, -1)


def ground_terms(slots, target, stride: int):
    """``model.ground_depth``'s terms per slot [N, h, w, A] (targets NaN: that term left out): L1 of the coarse contact
    (cells), of the refined row (pixels; where the coarse row is inside the refinement's window) and of the depth
    behind the contact (metres), + the Laplace negative log-likelihood |log d - log d*| / b + log b of the direct (its b
    alone) and (where its ray meets the ground) the ground depth."""
    tc, behind = target[..., 10:12], target[..., 12]
    has = jnp.isfinite(tc).all(-1) & jnp.isfinite(behind)
    tc, behind = jnp.nan_to_num(tc), jnp.nan_to_num(behind)
    coarse = jnp.abs(slots[..., COARSE] - tc).sum(-1)
    window = jnp.abs(slots[..., COARSE.start + 1] - tc[..., 1]) * stride < WINDOW
    row = jnp.where(window, jnp.abs(slots[..., CONTACT.start + 1] - tc[..., 1]) * stride, 0.0)
    log_b = jnp.clip(slots[..., LOG_B], -6.0, 8.0)
    # the direct depth is trained by the L1 of the fused one: its likelihood trains only its b
    depths = jnp.stack([jax.lax.stop_gradient(slots[..., DIRECT]), slots[..., GROUND]], -1)
    nll = jnp.abs(depths - target[..., :1]) * jnp.exp(-log_b) + log_b
    hit = slots[..., GROUND] > NO_GROUND
    contact = jnp.where(has, coarse + row + jnp.abs(slots[..., BEHIND] - behind), 0.0)
    return contact + nll[..., 0] + jnp.where(hit, nll[..., 1], 0.0)


def centre_loss(out, *, gt_boxes, gt_labels, gt_mask, lidar2img, points=None, stride: int, owners: int,
                alpha: float = 0.25, gamma: float = 2.0, velocity_weight: float = 0.2, ground=None):
    """The centre head's terms of one frame: dict(centre=focal + box L1 per owned slot,
    depth=log-depth L1 per location with a LiDAR point (0 without ``points``))."""
    slots, surface = split_outputs(out, owners)
    n, h, w = surface.shape
    owner, geo = centre_owners(gt_boxes=gt_boxes, gt_mask=gt_mask & (gt_labels >= 0), lidar2img=lidar2img,
                               h=h, w=w, stride=stride, owners=owners, ground=ground)
    fg = owner >= 0
    num_fg = jnp.maximum(fg.sum(), 1).astype(jnp.float32)
    onehot = jax.nn.one_hot(jnp.where(fg, gt_labels[jnp.maximum(owner, 0)], -1), NUM_CLASSES)
    cls = sigmoid_focal_loss(slots[..., :NUM_CLASSES], onehot, alpha=alpha, gamma=gamma).sum() / num_fg
    target = jax.lax.stop_gradient(slot_targets(gt_boxes, geo, owner, stride))
    pred = jnp.concatenate([slots[..., DEPTH:DEPTH + 1], slots[..., OFFSET], slots[..., SIZE], slots[..., ALPHA],
                            slots[..., VELOCITY]], -1)
    weight = jnp.asarray([1.0] * 8 + [velocity_weight] * 2)
    err = jnp.where(jnp.isfinite(target[..., :10]), jnp.abs(pred - jnp.nan_to_num(target[..., :10])), 0.0) * weight
    box = jnp.where(fg[..., None], err, 0.0).sum() / num_fg
    if slots.shape[-1] > SLOT_FIELDS:   # model.ground_depth: the contact pixel and both depths' likelihoods
        if ground is None:
            raise ValueError("centre_loss: the slots carry model.ground_depth's fields; give the frame's ground plane")
        box = box + jnp.where(fg, ground_terms(slots, target, stride), 0.0).sum() / num_fg
    depth = jnp.zeros((), jnp.float32)
    if points is not None:
        d = jax.lax.stop_gradient(lidar_depth_map(points, lidar2img, h=h, w=w, stride=stride))
        has = d > 0
        depth = jnp.where(has, jnp.abs(surface - jnp.log(jnp.where(has, d, 1.0))), 0.0).sum() / jnp.maximum(has.sum(), 1)
    return dict(centre=cls + box, depth=depth)
