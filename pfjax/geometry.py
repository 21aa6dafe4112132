"""Pure geometry shared by host (NumPy) and device (jax.numpy) code.

Conventions follow nuScenes:
  * quaternions are (w, x, y, z), as in the JSON tables;
  * a box is centre (x, y, z) at the gravity centre, size (w, l, h), yaw about +z,
    with the box's length along its local +x axis;
  * a pose (translation t, rotation q) maps sensor -> parent: p_parent = R(q) p + t.

Every function takes ``xp`` (``numpy`` or ``jax.numpy``), default NumPy, so the same
code serves the world generator, the loader, the tracker and the evaluation.
"""
from __future__ import annotations

import numpy as np

# Box code of docs/METHOD.md §1.3: (cx, cy, log w, log l, cz, log h, sin yaw, cos yaw, vx, vy).
CODE_SIZE = 10


def quaternion_to_matrix(q, xp=np):
    """(..., 4) quaternion (w, x, y, z), any norm -> (..., 3, 3) rotation matrix."""
    q = xp.asarray(q)
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return xp.stack([xp.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> quaternion (w, x, y, z) with w >= 0 (host only)."""
    m = np.asarray(m, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def yaw_to_quaternion(yaw, xp=np):
    """(...) yaw about +z -> (..., 4) quaternion (w, x, y, z)."""
    yaw = xp.asarray(yaw)
    zero = xp.zeros_like(yaw)
    return xp.stack([xp.cos(yaw / 2), zero, zero, xp.sin(yaw / 2)], axis=-1)


def quaternion_yaw(q, xp=np):
    """(..., 4) quaternion -> (...) yaw of its rotated x axis projected on the xy plane.

    Same as the devkit's ``quaternion_yaw``: the heading of R(q) @ [1, 0, 0].
    """
    r = quaternion_to_matrix(q, xp)
    return xp.arctan2(r[..., 1, 0], r[..., 0, 0])


def make_transform(translation, rotation, xp=np):
    """translation (..., 3), quaternion (..., 4) -> (..., 4, 4) homogeneous transform."""
    r = quaternion_to_matrix(rotation, xp)
    t = xp.asarray(translation, dtype=r.dtype)
    top = xp.concatenate([r, t[..., :, None]], axis=-1)
    bottom = xp.broadcast_to(xp.asarray([0.0, 0.0, 0.0, 1.0], dtype=r.dtype), top.shape[:-2] + (1, 4))
    return xp.concatenate([top, bottom], axis=-2)


def invert_transform(m, xp=np):
    """(..., 4, 4) rigid transform -> its inverse, using R^T (exact for rigid motions)."""
    r = m[..., :3, :3]
    t = m[..., :3, 3]
    rt = xp.swapaxes(r, -1, -2)
    ti = -xp.einsum("...ij,...j->...i", rt, t)
    top = xp.concatenate([rt, ti[..., :, None]], axis=-1)
    bottom = xp.broadcast_to(xp.asarray([0.0, 0.0, 0.0, 1.0], dtype=m.dtype), top.shape[:-2] + (1, 4))
    return xp.concatenate([top, bottom], axis=-2)


def transform_points(m, p, xp=np):
    """(..., 4, 4) transform applied to (..., N, 3) points -> (..., N, 3)."""
    return xp.einsum("...ij,...nj->...ni", m[..., :3, :3], p) + m[..., None, :3, 3]


def rotate_vectors(m, v, xp=np):
    """Rotation part of (..., 4, 4) applied to (..., N, 3) vectors (velocities)."""
    return xp.einsum("...ij,...nj->...ni", m[..., :3, :3], v)


def box_corners(center, size_wlh, yaw, xp=np):
    """Box corners, devkit ``Box.corners()`` order.

    center (..., 3), size_wlh (..., 3), yaw (...) -> (..., 8, 3). Corners 0-3 are the
    front face (+x, heading side), 4-7 the back; within each face: top-left, top-right,
    bottom-right, bottom-left seen from outside, exactly like the devkit.
    """
    center = xp.asarray(center)
    w, l, h = size_wlh[..., 0], size_wlh[..., 1], size_wlh[..., 2]
    sx = xp.asarray([1, 1, 1, 1, -1, -1, -1, -1], dtype=center.dtype)
    sy = xp.asarray([1, -1, -1, 1, 1, -1, -1, 1], dtype=center.dtype)
    sz = xp.asarray([1, 1, -1, -1, 1, 1, -1, -1], dtype=center.dtype)
    x = l[..., None] / 2 * sx
    y = w[..., None] / 2 * sy
    z = h[..., None] / 2 * sz
    c, s = xp.cos(yaw)[..., None], xp.sin(yaw)[..., None]
    rx = c * x - s * y
    ry = s * x + c * y
    return xp.stack([rx, ry, z], axis=-1) + center[..., None, :]


def encode_boxes(center, size_wlh, yaw, velocity_xy, xp=np):
    """Boxes -> (..., 10) box code of docs/METHOD.md §1.3 (nuScenes yaw, no mmdet3d offset)."""
    size = xp.log(xp.maximum(xp.asarray(size_wlh), 1e-3))
    return xp.concatenate(
        [
            center[..., 0:2],
            size[..., 0:1],
            size[..., 1:2],
            center[..., 2:3],
            size[..., 2:3],
            xp.sin(yaw)[..., None],
            xp.cos(yaw)[..., None],
            velocity_xy[..., 0:2],
        ],
        axis=-1,
    )


def decode_boxes(code, xp=np):
    """(..., 10) box code -> dict(center (...,3), size_wlh (...,3), yaw (...), velocity (...,2))."""
    center = xp.stack([code[..., 0], code[..., 1], code[..., 4]], axis=-1)
    size = xp.exp(xp.stack([code[..., 2], code[..., 3], code[..., 5]], axis=-1))
    yaw = xp.arctan2(code[..., 6], code[..., 7])
    return dict(center=center, size_wlh=size, yaw=yaw, velocity=code[..., 8:10])


def project_points(lidar2img, p, xp=np, eps=1e-5):
    """(..., 4, 4) lidar2img applied to (..., N, 3) points -> (uv (..., N, 2), depth (..., N))."""
    h = transform_points(lidar2img, p, xp)
    depth = h[..., 2]
    uv = h[..., :2] / xp.maximum(depth, eps)[..., None]
    return uv, depth
