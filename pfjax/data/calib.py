"""Sensor geometry of one keyframe: LiDAR->global and each camera's lidar2img after resize/crop.

The chain is mmdet3d's nuScenes converter (``obtain_sensor2top``), which PF-Track uses:

    lidar2img = A @ K @ inv(cam2ego) @ inv(ego2global at the camera timestamp)
                  @ ego2global at the LiDAR timestamp @ lidar2ego

with K the 4x4-padded intrinsics and A the image augmentation (resize, then crop) matrix.
Everything is float64; the loader casts lidar2img to float32 at the end.
"""
from __future__ import annotations

import numpy as np

from pfjax.geometry import invert_transform


def pose_matrix(translation, rotation) -> np.ndarray:
    """(3,), quaternion (w, x, y, z) -> 4x4 float64 sensor -> parent transform.

    Same as ``pfjax.geometry.make_transform`` (normalises q), written out in scalars because
    the loader builds a few per camera and keyframe and NumPy's per-call overhead dominates."""
    w, x, y, z = (float(v) for v in rotation)
    n = (w * w + x * x + y * y + z * z) ** 0.5
    w, x, y, z = w / n, x / n, y / n, z / n
    tx, ty, tz = (float(v) for v in translation)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), tx],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), ty],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), tz],
        [0.0, 0.0, 0.0, 1.0]])


def resize_crop(width: int, height: int, final_size, resize_scale=None):
    """PF-Track's test-time ``ResizeCropFlipImage`` for one image.

    Returns ``(resized_wh, crop_xy, aug)``: the image is resized to ``resized_wh`` (a factor
    ``resize_scale``, default ``max(fH/H, fW/W)``), then the window ``[x0, x0+fW) x [y0, y0+fH)``
    is kept: the bottom ``fH`` rows, centred horizontally (``bot_pct_lim = (0, 0)``).
    ``aug`` (4x4) maps original pixels to final pixels, ``u' = sx*u - x0``, ``v' = sy*v - y0``, acting on
    homogeneous image points (u*d, v*d, d, 1)
    (sx = new_W/W, sy = new_H/H, the exact factors of the integer resized size).
    """
    fw, fh = int(final_size[0]), int(final_size[1])
    s = float(resize_scale) if resize_scale is not None else max(fh / height, fw / width)
    new_w, new_h = int(width * s), int(height * s)
    x0 = int(max(0, new_w - fw) / 2)
    y0 = new_h - fh
    aug = np.eye(4)  # PF-Track's 3x3 ida_mat in the top-left: it acts on (u*d, v*d, d)
    aug[0, 0], aug[1, 1] = new_w / width, new_h / height
    aug[0, 2], aug[1, 2] = -x0, -y0
    return (new_w, new_h), (x0, y0), aug


def intrinsic4(k) -> np.ndarray:
    """3x3 intrinsics -> 4x4 ``viewpad`` as mmdet3d builds it."""
    out = np.eye(4)
    out[:3, :3] = np.asarray(k, np.float64)
    return out


def lidar_to_global(lidar_calib: dict, lidar_pose: dict) -> np.ndarray:
    """l2g = ego2global (LiDAR timestamp) @ lidar2ego."""
    return pose_matrix(lidar_pose["translation"], lidar_pose["rotation"]) @ pose_matrix(
        lidar_calib["translation"], lidar_calib["rotation"])


def ground_plane(lidar_calib: dict) -> np.ndarray:
    """The ego frame's z = 0 plane in LiDAR coordinates -> [4] (n, d) with n . p = d, n up (unit): the prior of the
    ground a vehicle stands on (``model.ground_depth``). On the synthetic world it is the plane through the GT boxes'
    bottoms; on nuScenes the road is only near it, which the model's learned per-camera height absorbs."""
    m = pose_matrix(lidar_calib["translation"], lidar_calib["rotation"])     # LiDAR -> ego
    return np.concatenate([m[2, :3], [-m[2, 3]]]).astype(np.float32)


def lidar_to_image(l2g: np.ndarray, cam_calib: dict, cam_pose: dict, aug: np.ndarray) -> np.ndarray:
    """4x4 LiDAR -> pixel (homogeneous; divide by row 2) for one camera."""
    cam2global = pose_matrix(cam_pose["translation"], cam_pose["rotation"]) @ pose_matrix(
        cam_calib["translation"], cam_calib["rotation"])
    lidar2cam = invert_transform(cam2global) @ l2g
    return aug @ intrinsic4(cam_calib["camera_intrinsic"]) @ lidar2cam
