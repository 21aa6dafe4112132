"""The sensor rig: six nuScenes-like cameras and a LIDAR_TOP, as sensor -> ego poses.

Camera frame: x right, y down, z forward (optical axis), as in nuScenes. The LiDAR frame
is the nuScenes one: x right, y forward, z up, 1.84 m above the ground (lidar2ego yaw
-90 deg). Intrinsics are those of a 1600x900 camera scaled to the written resolution:
front and side cameras 70 deg horizontal FOV, CAM_BACK 110 deg.
"""
from __future__ import annotations

import numpy as np

from pfjax.classes import CAMERAS
from pfjax.geometry import make_transform, matrix_to_quaternion, yaw_to_quaternion

FULL_SIZE = (1600, 900)
# channel -> (translation in ego (m), yaw (deg), horizontal FOV (deg)); nuScenes-like mounting.
RIG = {
    "CAM_FRONT": ((1.70, 0.02, 1.51), 0.0, 70.0),
    "CAM_FRONT_RIGHT": ((1.55, -0.49, 1.50), -55.0, 70.0),
    "CAM_FRONT_LEFT": ((1.52, 0.49, 1.51), 55.0, 70.0),
    "CAM_BACK": ((0.03, 0.00, 1.58), 180.0, 110.0),
    "CAM_BACK_LEFT": ((1.04, 0.81, 1.56), 110.0, 70.0),
    "CAM_BACK_RIGHT": ((1.04, -0.81, 1.56), -110.0, 70.0),
}
LIDAR = ((0.943, 0.0, 1.84), -90.0)
# camera axes (x right, y down, z forward) expressed in an ego frame looking along +x.
_CAM_AXES = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def intrinsic(fov_deg: float, resolution: tuple[int, int], principal=(0.0, 0.0)) -> np.ndarray:
    """3x3 K of a 1600x900 camera with the given horizontal FOV, scaled to `resolution`."""
    f = FULL_SIZE[0] / 2 / np.tan(np.radians(fov_deg) / 2)
    sx, sy = resolution[0] / FULL_SIZE[0], resolution[1] / FULL_SIZE[1]
    return np.array([[f * sx, 0.0, (800.0 + principal[0]) * sx],
                     [0.0, f * sy, (450.0 + principal[1]) * sy],
                     [0.0, 0.0, 1.0]])


def make_rig(rng: np.random.Generator, resolution: tuple[int, int]) -> dict:
    """Per-log calibration with small mounting jitter (a few mm, a few tenths of a degree).

    Returns channel -> dict(translation [3], rotation quaternion [4], camera_intrinsic
    3x3 list or [], sensor2ego [4, 4]).
    """
    rig = {}
    for ch in CAMERAS:
        t, yaw, fov = RIG[ch]
        jit = rng.normal(0, np.radians(0.3), 3)
        r = _rot(2, np.radians(yaw) + jit[0]) @ _rot(1, jit[1]) @ _rot(0, jit[2]) @ _CAM_AXES
        q = matrix_to_quaternion(r)
        t = np.asarray(t) + rng.normal(0, 0.005, 3)
        k = intrinsic(fov, resolution, principal=rng.normal(0, 8, 2))
        rig[ch] = dict(translation=t, rotation=q, camera_intrinsic=k, sensor2ego=make_transform(t, q))
    t, yaw = LIDAR
    q = matrix_to_quaternion(_rot(2, np.radians(yaw) + rng.normal(0, 0.002)) @ _rot(0, rng.normal(0, 0.002)))
    t = np.asarray(t) + rng.normal(0, 0.005, 3)
    rig["LIDAR_TOP"] = dict(translation=t, rotation=q, camera_intrinsic=None, sensor2ego=make_transform(t, q))
    return rig


def ego_pose_matrix(translation, yaw) -> np.ndarray:
    """ego -> global [4, 4] for a flat ground pose."""
    return make_transform(np.asarray(translation, np.float64), yaw_to_quaternion(np.float64(yaw)))
