"""The LIDAR_TOP sweep of a synthetic keyframe: rays of a 32-beam spinning LiDAR cast against the
ground plane and every drawn box (scene objects and occluders), nearest hit kept.

    points = lidar_sweep(scene, frame)   # float32 [P, 5]: x, y, z (LiDAR frame), intensity, ring

The beam layout is the nuScenes HDL-32E's: 32 rings evenly spaced from -30.67 to +10.67 degrees
elevation, ``AZIMUTHS`` steps per turn (nuScenes spins ~1,090; fewer here keep the files small), hits
up to ``MAX_RANGE`` m. The rig (sensor height 1.84 m, pose in the ego frame) is the one the tables
record, so the devkit's ``LidarPointCloud.from_file`` + ``calibrated_sensor`` / ``ego_pose`` place
the points where the images see the surfaces. Boxes are the ones the cameras draw (the same range
limits as ``render_view``), so what the images show and the points measure agree. Deterministic:
no noise, the same world gives the same files.
"""
from __future__ import annotations

import numpy as np

from pfjax.world.cameras import ego_pose_matrix

RINGS = np.deg2rad(np.linspace(-30.67, 10.67, 32))
AZIMUTHS = 360
MAX_RANGE = 80.0
GROUND_INTENSITY, OBJECT_INTENSITY = 10.0, 60.0


def ray_directions(azimuths: int = AZIMUTHS):
    """[R, 3] unit directions in the LiDAR frame (ring-major), [R] ring index."""
    az = np.arange(azimuths) * (2 * np.pi / azimuths)
    el, a = np.meshgrid(RINGS, az, indexing="ij")                                   # [32, A]
    d = np.stack([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el)], -1).reshape(-1, 3)
    return d, np.repeat(np.arange(len(RINGS)), azimuths)


def ray_box_hits(origin, dirs, centers, half, yaws):
    """origin [3], dirs [R, 3] (world), boxes centers [B, 3], half extents [B, 3] (along the box's
    heading, across, up), yaws [B] -> [R] distance of the nearest box entry (inf: none)."""
    c, s = np.cos(yaws), np.sin(yaws)
    rel = origin[None] - centers                                                     # [B, 3]
    o = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], -1)
    d = np.stack([c[None] * dirs[:, :1] + s[None] * dirs[:, 1:2], -s[None] * dirs[:, :1] + c[None] * dirs[:, 1:2],
                  np.broadcast_to(dirs[:, 2:3], (len(dirs), len(yaws)))], -1)       # [R, B, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t0, t1 = (-half[None] - o[None]) * inv, (half[None] - o[None]) * inv
    near = np.nanmax(np.minimum(t0, t1), -1)                                        # [R, B]
    far = np.nanmin(np.maximum(t0, t1), -1)
    hit = (far >= np.maximum(near, 0.0)) & (near > 0.0)                              # the sensor is outside every box
    return np.where(hit, near, np.inf).min(-1) if len(yaws) else np.full(len(dirs), np.inf)


def lidar_sweep(scene, frame: int, azimuths: int = AZIMUTHS) -> np.ndarray:
    """float32 [P, 5] (x, y, z in the LiDAR frame, intensity, ring) of keyframe ``frame``."""
    ego = ego_pose_matrix([*scene.ego_xy[frame], 0.0], scene.ego_yaw[frame])
    l2w = ego @ scene.rig["LIDAR_TOP"]["sensor2ego"]
    local, ring = ray_directions(azimuths)
    dirs, origin = local @ l2w[:3, :3].T, l2w[:3, 3]
    n_obj = len(scene.category)
    centers = np.concatenate([scene.center[frame], scene.occ_center.reshape(-1, 3)])
    wlh = np.concatenate([scene.wlh, scene.occ_wlh.reshape(-1, 3)])
    yaws = np.concatenate([scene.yaw[frame], scene.occ_yaw.reshape(-1)])
    dist = np.hypot(*(centers[:, :2] - origin[:2]).T)
    drawn = dist < MAX_RANGE + np.linalg.norm(wlh, axis=1)
    if scene.draw_range is not None:   # the easy tier draws objects only within their class range
        drawn[:n_obj] &= np.hypot(*(centers[:n_obj, :2] - scene.ego_xy[frame]).T) < scene.draw_range
    boxes = (centers[drawn], wlh[drawn][:, [1, 0, 2]] / 2, yaws[drawn])
    t_box = np.concatenate([ray_box_hits(origin, dirs[i:i + 2048], *boxes) for i in range(0, len(dirs), 2048)])
    with np.errstate(divide="ignore"):
        t_ground = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
    t = np.minimum(t_box, t_ground)
    keep = t < MAX_RANGE
    pts = local[keep] * t[keep, None]
    intensity = np.where(t_box[keep] < t_ground[keep], OBJECT_INTENSITY, GROUND_INTENSITY)
    return np.concatenate([pts, intensity[:, None], ring[keep, None]], 1).astype(np.float32)
