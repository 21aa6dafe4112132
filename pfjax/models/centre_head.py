"""The centre head: a dense, camera-aware image head that names every visible object at the
location under its projected 3-D centre and measures depth everywhere (pfjax option
``model.centre_head``, not in PF-Track; CenterNet / FCOS3D's centre targets, BEVDepth's
camera-aware depth trained on LiDAR, MV2D / Far3D's image proposals).

On a grid of stride ``centre_stride`` (8: twice the decoder's key grid) every location has
``centre_owners`` slots A, slot a owned by the a-th nearest object whose centre projects into that
location (pfjax.train.centre_targets). Per slot (``SLOT_FIELDS``, 20 numbers):

    class logits (10) | log centre depth | centre offset in the cell (du, dv, in cells) |
    log size (w, l, h) | observation angle (sin, cos of yaw - ray azimuth) | velocity along / across the ray

and per location one log surface depth (the nearest LiDAR return there). Input: the stride-16
feature map, upsampled x2, plus an embedding of each location's viewing ray (origin and
direction in the LiDAR frame, from ``lidar2img``): depth from the ground-contact row or the
apparent size needs to know where the camera looks.

    out = CentreHead(cfg)(fmap, lidar2img, image_size)      # [N, h, w, A * 20 + 1]
    props = lift_proposals(out, lidar2img, k=, stride=, owners=)   # top-k peak slots as 3-D boxes
"""
from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from pfjax.geometry import encode_boxes
from pfjax.models.backbone import Conv3x3

NUM_CLASSES = 10
# per-slot layout: [0:10] class logits, 10 log depth, 11:13 offset, 13:16 log wlh, 16:18 sin/cos alpha, 18:20 velocity
SLOT_FIELDS = NUM_CLASSES + 10
DEPTH, OFFSET, SIZE, ALPHA, VELOCITY = 10, slice(11, 13), slice(13, 16), slice(16, 18), slice(18, 20)
MIN_DEPTH = 0.5


def grid_centres(h: int, w: int, stride: int):
    """[h, w, 2] pixel (u, v) of each grid location's centre."""
    v, u = jnp.meshgrid((jnp.arange(h) + 0.5) * stride, (jnp.arange(w) + 0.5) * stride, indexing="ij")
    return jnp.stack([u, v], -1)


def unproject(lidar2img, uv, depth):
    """lidar2img [N, 4, 4], uv [N, ..., 2] pixels, depth [N, ...] metres -> [N, ..., 3] LiDAR-frame points."""
    return _lift(jnp.linalg.inv(lidar2img.astype(jnp.float32)), uv, depth)


def _lift(img2lidar, uv, depth):
    """``unproject`` with the inverse given: img2lidar [N, 4, 4]."""
    hom = jnp.concatenate([uv * depth[..., None], depth[..., None], jnp.ones_like(depth)[..., None]], -1)
    flat = hom.reshape(hom.shape[0], -1, 4)
    pts = jnp.einsum("nij,npj->npi", img2lidar, flat)[..., :3]
    return pts.reshape(uv.shape[:-1] + (3,))


def viewing_rays(lidar2img, h: int, w: int, stride: int):
    """-> ([N, h, w, 3] unit ray directions, [N, 3] camera centres), LiDAR frame."""
    n = lidar2img.shape[0]
    inv = jnp.linalg.inv(lidar2img.astype(jnp.float32))
    uv = jnp.broadcast_to(grid_centres(h, w, stride), (n, h, w, 2))
    p1 = _lift(inv, uv, jnp.ones((n, h, w)))
    p2 = _lift(inv, uv, jnp.full((n, h, w), 2.0))
    d = p2 - p1
    return d / jnp.linalg.norm(d, axis=-1, keepdims=True), 2 * p1[:, 0, 0] - p2[:, 0, 0]


class CentreHead(nn.Module):
    """(fmap [N, h16, w16, C], lidar2img [N, 4, 4]) -> [N, 2 h16, 2 w16, A * SLOT_FIELDS + 1] (stride 8)."""
    owners: int = 2
    width: int = 64
    stride: int = 8

    @nn.compact
    def __call__(self, fmap, lidar2img, fine=None):
        """``fine`` [N, h, w, C8]: the backbone's stride-8 features (``model.centre_skip``), added through a
        zero-initialised projection (a model trained without them starts where it was)."""
        n, h16, w16, _ = fmap.shape
        up = 16 // self.stride
        x = nn.Dense(self.width, name="in_proj")(fmap)
        x = jnp.repeat(jnp.repeat(x, up, 1), up, 2)                              # [N, h, w, width]
        if fine is not None:
            x = x + nn.Dense(self.width, kernel_init=nn.initializers.zeros, name="fine_proj")(fine)
        h, w = x.shape[1:3]
        dirs, origin = viewing_rays(lidar2img, h, w, self.stride)
        ray = jnp.concatenate([dirs, jnp.broadcast_to(origin[:, None, None] / 10.0, dirs.shape)], -1)
        x = x + nn.Dense(self.width, name="ray2")(nn.relu(nn.Dense(self.width, name="ray1")(ray)))
        for i in range(2):
            x = nn.relu(nn.GroupNorm(num_groups=8, name=f"gn{i}")(Conv3x3(self.width, name=f"conv{i}")(x)))
        prior = -math.log((1 - 0.01) / 0.01)

        def bias(key, shape, dtype=jnp.float32):   # class prior 0.01, depths 20 m, the rest 0
            slot = jnp.zeros((SLOT_FIELDS,)).at[:NUM_CLASSES].set(prior).at[DEPTH].set(math.log(20.0))
            return jnp.concatenate([jnp.tile(slot, self.owners), jnp.full((1,), math.log(20.0))]).astype(dtype)
        return nn.Dense(self.owners * SLOT_FIELDS + 1, bias_init=bias, name="out")(x)


def split_outputs(out, owners: int):
    """[N, h, w, A * 20 + 1] -> (slots [N, h, w, A, 20], log surface depth [N, h, w])."""
    return out[..., :-1].reshape(out.shape[:-1] + (owners, SLOT_FIELDS)), out[..., -1]


def read_out(out, owners: int):
    """What point sampling reads (the aux 2-D layout): [N, h, w, 10 + 1] = per-class max over slots, surface depth."""
    slots, surface = split_outputs(out, owners)
    return jnp.concatenate([slots[..., :NUM_CLASSES].max(-2), surface[..., None]], -1)


def decode_slots(slots, lidar2img, stride: int):
    """slots [N, h, w, A, 20] -> dict of [N, h, w, A, ...]: centre [3] (LiDAR frame), box code [10],
    logits [10]."""
    h, w = slots.shape[1:3]
    cell = grid_centres(h, w, stride)[None, :, :, None]                               # [1, h, w, 1, 2]
    return _decode(slots, cell, jnp.linalg.inv(lidar2img.astype(jnp.float32)), stride)


def _decode(slots, cell, img2lidar, stride: int):
    """slots [M, ..., 20], their cells' pixel centres (broadcasting to [M, ..., 2]), img2lidar [M, 4, 4] (of
    each one's camera)."""
    uv = cell + slots[..., OFFSET] * stride
    depth = jnp.exp(jnp.clip(slots[..., DEPTH], math.log(MIN_DEPTH), math.log(200.0)))
    centre = _lift(img2lidar, uv, depth)
    azimuth = jnp.arctan2(centre[..., 1], centre[..., 0])
    yaw = jnp.arctan2(slots[..., ALPHA.start], slots[..., ALPHA.start + 1]) + azimuth
    c, s = jnp.cos(azimuth), jnp.sin(azimuth)
    v = slots[..., VELOCITY]
    vel = jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)
    size = jnp.exp(jnp.clip(slots[..., SIZE], -3.0, 3.5))
    return dict(centre=centre, box=encode_boxes(centre, size, yaw, vel, xp=jnp), logits=slots[..., :NUM_CLASSES])


def peaks(score):
    """score [N, h, w, A] -> the same where a slot is the best of its 3x3 neighbourhood (all slots of the
    9 locations), -inf elsewhere: CenterNet's max-pool peak extraction, so the k best are k objects rather
    than one object's neighbouring cells."""
    best = score.max(-1)                                                             # [N, h, w]
    pooled = jax.lax.reduce_window(best, -jnp.inf, jax.lax.max, (1, 3, 3), (1, 1, 1), "SAME")
    return jnp.where(score >= pooled[..., None], score, -jnp.inf)


def lift_proposals(out, lidar2img, *, k: int, stride: int, owners: int):
    """The top-``k`` peak slots (``peaks``) over all cameras by max class logit, lifted to 3-D -> dict(centre
    [k, 3], box [k, 10], logits [k, 10]) (detached: proposals place queries, the head learns from its own loss).
    Fewer peaks than k: the rest are the best non-peak slots. Only the k chosen slots are decoded."""
    slots, _ = split_outputs(jax.lax.stop_gradient(out), owners)
    n, h, w, a, _ = slots.shape
    raw = slots[..., :NUM_CLASSES].max(-1)                                           # [N, h, w, A]
    score = jnp.where(jnp.isfinite(peaks(raw)), raw, raw - 1e4).reshape(-1)          # peaks first
    _, idx = jax.lax.top_k(score, k)
    cam, y, x = idx // (h * w * a), idx // (w * a) % h, idx // a % w
    inv = jnp.linalg.inv(lidar2img.astype(jnp.float32))[cam]                        # [k, 4, 4]
    dec = _decode(slots.reshape(-1, SLOT_FIELDS)[idx][:, None], grid_centres(h, w, stride)[y, x][:, None], inv, stride)
    return {key: val[:, 0] for key, val in dec.items()}
