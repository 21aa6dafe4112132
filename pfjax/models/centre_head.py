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

Depth from the ground (``model.ground_depth``; MonoGround / SMOKE / MonoFlex): nine more numbers per
slot (``GROUND_FIELDS``),

    contact pixel (du, dv, in cells from the cell centre; refined) | direct log depth | ground log depth |
    log b of both (Laplace scale of each log depth) | depth behind the contact (m) | coarse contact (du, dv)

The contact is the visible ground contact under the object's centre: where the image column of its
projected centre leaves the projection of the box's bottom face (the lowest point of the vehicle's
silhouette in that column, a sharp edge against the road). The head regresses it coarsely, as a
residual from where the slot's own direct depth and height put its bottom centre (``contact_prior``);
for the ``REFINE_K`` best-scoring slots of a frame a small MLP reads the image itself, 17 rows x 3
columns of pixels around it, and moves its row to sub-pixel precision (``ContactRefinement``). The
ground fields read the trunk's features detached, so their terms do not move the rest of the head.
The refined contact's ray meets the frame's ground plane (``ground`` [4]: n, d with n . p = d in the
LiDAR frame, from the calibration, each camera's d moved by a learned height) in front of the camera
at camera depth t (``ground_lift``); the
regressed depth of the centre behind that contact gives the ground log depth log(t + delta)
(``NO_GROUND`` where the ray misses the ground). The DEPTH field then holds the direct and the ground
depth fused by inverse variance (1 / b^2), so every reader of DEPTH (decoding, proposals) uses the
fused depth. The uncertainty head starts at b = e^5 for the ground depth, so a model trained without
the option starts where it was.

    out = CentreHead(cfg)(fmap, lidar2img, fine, fine4, ground, images)   # [N, h, w, A * F + 1], F = 20 (29)
    props = lift_proposals(out, lidar2img, k=, stride=, owners=)   # top-k peak slots as 3-D boxes
"""
from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp
from jax.lax import stop_gradient as sg

from pfjax.geometry import encode_boxes, project_points
from pfjax.models.backbone import Conv3x3

NUM_CLASSES = 10
# per-slot layout: [0:10] class logits, 10 log depth, 11:13 offset, 13:16 log wlh, 16:18 sin/cos alpha, 18:20 velocity
SLOT_FIELDS = NUM_CLASSES + 10
DEPTH, OFFSET, SIZE, ALPHA, VELOCITY = 10, slice(11, 13), slice(13, 16), slice(16, 18), slice(18, 20)
# model.ground_depth's fields after those: [20:22] contact offset (refined), 22 direct log depth, 23 ground log depth,
# 24:26 log b, 26 depth of the centre behind the contact, 27:29 coarse contact offset
GROUND_FIELDS = 9
CONTACT, DIRECT, GROUND, LOG_B, BEHIND, COARSE = slice(20, 22), 22, 23, slice(24, 26), 26, slice(27, 29)
WINDOW = 8            # ContactRefinement reads rows -WINDOW..WINDOW around the coarse contact's
COLUMNS = (-2, 0, 2)  # ... in these columns around its column
REFINE_K = 1024       # ... for the best-scoring slots of a frame (the others keep the coarse contact)
MIN_DEPTH, MAX_DEPTH = 0.5, 200.0
GROUND_LOG_B0 = 5.0   # the ground depth's initial log b: weight e^-10 against the direct depth's (b = 1)
NO_GROUND = -10.0     # the ground log depth of a slot whose contact ray misses the ground in front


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


def ground_lift(lidar2img, uv, plane):
    """Where each pixel's ray meets the ground: lidar2img [N, 4, 4], uv [N, ..., 2] pixels, plane [N, 4] or
    [N, ..., 4] (n, d: n . p = d, LiDAR frame, n up) -> (camera depth [N, ...] of the hit, bool [N, ...] the ray
    meets the plane in front of the camera). The depth is the ray parameter t of o + t (p(depth 2) - p(depth 1))."""
    inv = jnp.linalg.inv(lidar2img.astype(jnp.float32))
    one = jnp.ones(uv.shape[:-1], jnp.float32)
    p1, p2 = _lift(inv, uv, one), _lift(inv, uv, 2 * one)
    d, o = p2 - p1, 2 * p1 - p2                                                        # [N, ..., 3] per unit depth, camera
    expand = (slice(None),) + (None,) * (uv.ndim - 2)
    plane = plane[expand] if plane.ndim == 2 else plane
    n, off = plane[..., :3], plane[..., 3]
    down = jnp.sum(d * n, -1)                                                          # < 0: the ray descends
    t = (off - jnp.sum(o * n, -1)) / jnp.where(down < 0, down, -1.0)
    hit = (down < -1e-6) & (t > MIN_DEPTH)
    return jnp.where(hit, t, MIN_DEPTH), hit


def contact_window(images, cam, uv):
    """images [N, H, W, C] (normalised), cam [...] camera index and uv [..., 2] pixels of each point -> ([..., 3 *
    (2 WINDOW + 1) * C] the pixels of rows round(v) - WINDOW .. + WINDOW in the columns round(u) + COLUMNS
    (edge-clamped), the rounded row [...], bool [...] the window lies inside the image)."""
    n, hh, ww, c = images.shape
    row, col = jnp.round(uv[..., 1]), jnp.round(uv[..., 0])
    dv = jnp.arange(-WINDOW, WINDOW + 1)
    rows = jnp.clip(row[..., None, None].astype(jnp.int32) + dv[:, None], 0, hh - 1)          # [..., R, 1]
    cols = jnp.clip(col[..., None, None].astype(jnp.int32) + jnp.asarray(COLUMNS), 0, ww - 1)  # [..., 1, 3]
    pix = images[cam[..., None, None], rows, cols]                                            # [..., R, 3, C]
    inside = (row - WINDOW >= 0) & (row + WINDOW < hh) & (col >= 0) & (col < ww)
    return pix.reshape(uv.shape[:-1] + (-1,)), row, inside


def fuse_depths(direct, ground, log_b, hit):
    """Inverse-variance fusion of two log depths [...] with log Laplace scales log_b [..., 2]; hit [...] False: the
    ground one is left out."""
    w = jnp.exp(-2 * jnp.clip(log_b, -6.0, 8.0)) * jnp.stack([jnp.ones_like(direct), hit.astype(direct.dtype)], -1)
    return (w[..., 0] * direct + w[..., 1] * ground) / (w[..., 0] + w[..., 1])


def viewing_rays(lidar2img, h: int, w: int, stride: int):
    """-> ([N, h, w, 3] unit ray directions, [N, 3] camera centres), LiDAR frame."""
    n = lidar2img.shape[0]
    inv = jnp.linalg.inv(lidar2img.astype(jnp.float32))
    uv = jnp.broadcast_to(grid_centres(h, w, stride), (n, h, w, 2))
    p1 = _lift(inv, uv, jnp.ones((n, h, w)))
    p2 = _lift(inv, uv, jnp.full((n, h, w), 2.0))
    d = p2 - p1
    return d / jnp.linalg.norm(d, axis=-1, keepdims=True), 2 * p1[:, 0, 0] - p2[:, 0, 0]


def contact_prior(slots, lidar2img, stride: int):
    """slots [N, h, w, A, 20+] -> [N, h, w, A, 2] pixels, detached: the centre pixel's column and the row of the bottom
    centre the slot's own direct depth and height put there (where the coarse contact starts)."""
    n, h, w = slots.shape[:3]
    s = sg(slots)
    uv = grid_centres(h, w, stride)[None, :, :, None] + s[..., OFFSET] * stride
    depth = jnp.exp(jnp.clip(s[..., DEPTH], math.log(MIN_DEPTH), math.log(MAX_DEPTH)))
    centre = unproject(lidar2img, uv, depth)                                           # [N, h, w, A, 3]
    half = jnp.exp(jnp.clip(s[..., SIZE.stop - 1], -3.0, 3.5)) / 2
    bottom = centre - jnp.stack([0 * half, 0 * half, half], -1)
    pix, _ = project_points(lidar2img.astype(jnp.float32), bottom.reshape(n, -1, 3), xp=jnp)
    return jnp.stack([uv[..., 0], pix[..., 1].reshape(uv.shape[:-1])], -1)


class ContactRefinement(nn.Module):
    """(images [N, H, W, 3] normalised, cam [...] and coarse [..., 2] contact pixels, detached) -> the same with each
    row moved by an MLP of the pixels around it (``contact_window``; its last layer zero-initialised: the rounded
    coarse row; outside the image the coarse row stays)."""
    width: int = 64

    @nn.compact
    def __call__(self, images, cam, coarse):
        pix, row, inside = contact_window(images.astype(jnp.float32), cam, coarse)
        y = nn.relu(nn.Dense(self.width, name="fc1")(pix))
        y = nn.relu(nn.Dense(self.width, name="fc2")(y))
        dv = nn.Dense(1, kernel_init=nn.initializers.zeros, name="out")(y)[..., 0]
        dv = jnp.clip(dv, -WINDOW - 0.5, WINDOW + 0.5)
        return jnp.stack([coarse[..., 0], jnp.where(inside, row + dv, coarse[..., 1])], -1)


class CentreHead(nn.Module):
    """(fmap [N, h16, w16, C], lidar2img [N, 4, 4]) -> [N, 2 h16, 2 w16, A * F + 1] (stride 8; F = SLOT_FIELDS,
    + GROUND_FIELDS with ``ground_depth``)."""
    owners: int = 2
    width: int = 64
    stride: int = 8
    ground_depth: bool = False
    b_gain: float = 50.0         # log b = b_gain x the head's output (model.ground_b_gain)

    @nn.compact
    def __call__(self, fmap, lidar2img, fine=None, fine4=None, ground=None, images=None):
        """``fine`` [N, h, w, C8]: the backbone's stride-8 features (``model.centre_skip``), ``fine4`` [N, 2h, 2w, C4]
        its stride-4 ones (``model.centre_skip4``, space-to-depth x2), each added through a zero-initialised
        projection (a model trained without them starts where it was); ``ground`` [4] the frame's ground plane and
        ``images`` [N, H, W, 3] the normalised images (``ground_depth``)."""
        n, h16, w16, _ = fmap.shape
        up = 16 // self.stride
        x = nn.Dense(self.width, name="in_proj")(fmap)
        x = jnp.repeat(jnp.repeat(x, up, 1), up, 2)                              # [N, h, w, width]
        if fine is not None:
            x = x + nn.Dense(self.width, kernel_init=nn.initializers.zeros, name="fine_proj")(fine)
        if fine4 is not None:
            from pfjax.models.backbone import space_to_depth
            x = x + nn.Dense(self.width, kernel_init=nn.initializers.zeros, name="fine4_proj")(space_to_depth(fine4, 2))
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
        out = nn.Dense(self.owners * SLOT_FIELDS + 1, bias_init=bias, name="out")(x)
        if not self.ground_depth:
            return out
        return self._ground(x, out, lidar2img, ground, images)

    def _ground(self, x, out, lidar2img, ground, images):
        """The ground fields of every slot, DEPTH replaced by the fused depth -> [N, h, w, A * 29 + 1]."""
        n, h, w, _ = x.shape
        a = self.owners
        slots, surface = split_outputs(out.astype(jnp.float32), a)               # [N, h, w, A, 20], [N, h, w]

        def bias(key, shape, dtype=jnp.float32):   # contact at the prior, 1.5 m behind it; b = 1, e^5
            return jnp.tile(jnp.array([0.0, 0.0, 1.5, 0.0, GROUND_LOG_B0 / self.b_gain]), a).astype(dtype)
        # the ground fields read the trunk's features without moving them (their terms would swamp its gradients)
        extra = nn.Dense(5 * a, kernel_init=nn.initializers.zeros, bias_init=bias, name="ground_out")(sg(x))
        extra = extra.astype(jnp.float32).reshape(n, h, w, a, 5)   # coarse contact du, dv | behind | log b direct, ground
        extra = extra.at[..., 3:].multiply(self.b_gain)
        cell = grid_centres(h, w, self.stride)[None, :, :, None]
        coarse = contact_prior(slots, lidar2img, self.stride) + extra[..., :2] * self.stride       # [N, h, w, A, 2] px
        score = sg(slots[..., :NUM_CLASSES].max(-1)).reshape(-1)
        _, idx = jax.lax.top_k(score, min(REFINE_K, score.size))                    # the slots worth refining
        flat = coarse.reshape(-1, 2)
        refined = ContactRefinement(name="refine_contact")(images, idx // (h * w * a), sg(flat[idx]))
        contact = flat.at[idx].set(refined).reshape(coarse.shape)
        height = self.param("ground_height", nn.initializers.zeros, (n,))        # per camera, metres (learned)
        plane = jnp.concatenate([jnp.broadcast_to(ground[:3], (n, 3)), (ground[3] + height)[:, None]], -1)
        t, hit = ground_lift(lidar2img, contact.reshape(n, -1, 2), plane)
        behind = extra[..., 2]
        log_g = jnp.log(jnp.clip(t.reshape(n, h, w, a) + behind, MIN_DEPTH, MAX_DEPTH))
        hit = hit.reshape(n, h, w, a)
        direct = slots[..., DEPTH]
        fused = fuse_depths(direct, log_g, extra[..., 3:], hit)
        slots = jnp.concatenate([slots[..., :DEPTH], fused[..., None], slots[..., DEPTH + 1:],
                                 (contact - cell) / self.stride, direct[..., None],
                                 jnp.where(hit, log_g, NO_GROUND)[..., None], extra[..., 3:], behind[..., None],
                                 (coarse - cell) / self.stride], -1)
        return jnp.concatenate([slots.reshape(n, h, w, -1), surface[..., None]], -1)


def split_outputs(out, owners: int):
    """[N, h, w, A * F + 1] -> (slots [N, h, w, A, F], log surface depth [N, h, w]); F = 20, or 26 with
    ``model.ground_depth``."""
    return out[..., :-1].reshape(out.shape[:-1] + (owners, (out.shape[-1] - 1) // owners)), out[..., -1]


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
    depth = jnp.exp(jnp.clip(slots[..., DEPTH], math.log(MIN_DEPTH), math.log(MAX_DEPTH)))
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
    dec = _decode(slots.reshape(-1, slots.shape[-1])[idx][:, None], grid_centres(h, w, stride)[y, x][:, None], inv, stride)
    return {key: val[:, 0] for key, val in dec.items()}
