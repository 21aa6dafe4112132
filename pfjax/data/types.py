"""What the loader hands to the model, training and evaluation: one scene as fixed-shape arrays.

All geometry of frame t is in that frame's LiDAR (LIDAR_TOP) coordinates (docs/METHOD.md §1.2);
frames are linked only through ``l2g``.
"""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class SceneData:
    """One scene of T keyframes, N cameras, G GT slots, F future steps. NumPy, host side."""

    name: str
    token: str
    sample_tokens: list            # [T] str, keyframe sample tokens in time order
    camera_names: tuple            # [N] str, pfjax.classes.CAMERAS order
    images: np.ndarray             # [T, N, H, W, 3] uint8 RGB, resized + cropped as configured
    lidar2img: np.ndarray          # [T, N, 4, 4] float32, LiDAR -> pixel of the resized/cropped image
    l2g: np.ndarray                # [T, 4, 4] float64, LiDAR -> global (ego2global @ lidar2ego)
    timestamp: np.ndarray          # [T] float64 seconds
    gt_boxes: np.ndarray           # [T, G, 10] float32 box code (pfjax.geometry.encode_boxes), LiDAR frame
    gt_labels: np.ndarray          # [T, G] int32 detection class index (pfjax.classes), -1 padding
    gt_ids: np.ndarray             # [T, G] int32 instance index, stable within the scene, -1 padding
    gt_mask: np.ndarray            # [T, G] bool, real GT slot
    gt_future: np.ndarray          # [T, G, F, 2] float32 future centres (x, y) of the same instance at t+1..t+F, frame t LiDAR
    gt_future_mask: np.ndarray     # [T, G, F] bool, that future box exists
    gt_visibility: np.ndarray      # [T, G] int32 nuScenes visibility level 1..4 (0 padding)
    gt_num_lidar_pts: np.ndarray   # [T, G] int32
    gt_num_radar_pts: np.ndarray   # [T, G] int32
    gt_tokens: np.ndarray          # [T, G] object: sample_annotation token ('' padding)
    instance_tokens: list          # [num instances] str, index = gt_ids value
    # Appended by the loader (data/): defaults keep older constructors working.
    gt_velocity_valid: np.ndarray | None = None  # [T, G] bool, devkit box_velocity was finite (else velocity 0)
    gt_dropped: int = 0            # GT boxes left out because a frame had more than G (the farthest go)
    lidar_points: np.ndarray | None = None  # [T, P, 3] float32 LIDAR_TOP keyframe points (LiDAR frame), NaN padding;
                                            # only when LoaderConfig.lidar_points > 0 (dense depth targets)
    ground: np.ndarray | None = None        # [T, 4] float32 ground plane (n, d: n . p = d) in the LiDAR frame, from the
                                            # LiDAR's calibration (pfjax.data.calib.ground_plane; model.ground_depth)

    @property
    def num_frames(self) -> int:
        return int(self.images.shape[0])

    @property
    def prev2cur(self) -> np.ndarray:
        """[T, 4, 4] float32: frame t-1 LiDAR -> frame t LiDAR, inv(l2g_t) @ l2g_{t-1}, made in
        float64 (global coordinates are large); identity at t = 0."""
        from pfjax.geometry import invert_transform

        out = np.repeat(np.eye(4)[None], self.num_frames, axis=0)
        out[1:] = invert_transform(self.l2g[1:]) @ self.l2g[:-1]
        return out.astype(np.float32)

    def frames(self) -> dict:
        """The model's input for the whole scene as one pytree of [T, ...] arrays (for lax.scan); ``ground`` only
        where the scene has it."""
        out = dict(
            images=self.images,
            lidar2img=self.lidar2img,
            prev2cur=self.prev2cur,
            timestamp=(self.timestamp - self.timestamp[0]).astype(np.float32),
        )
        if self.ground is not None:
            out["ground"] = self.ground
        return out
