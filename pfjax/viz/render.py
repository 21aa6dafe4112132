"""One scene + results -> its frames, an mp4 and a png summary (``render_scene``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pfjax.geometry import decode_boxes, transform_points
from pfjax.viz import draw


def _scaled(img, lidar2img, tile_w):
    """Resize one camera image to ``tile_w`` wide and scale its lidar2img to match."""
    import cv2

    h, w = img.shape[:2]
    th = int(round(h * tile_w / w))
    m = np.asarray(lidar2img, dtype=np.float64).copy()
    if (w, h) != (tile_w, th):
        s = np.diag([tile_w / w, th / h, 1.0, 1.0])
        m = s @ m
        img = cv2.resize(img, (tile_w, th), interpolation=cv2.INTER_AREA if tile_w < w else cv2.INTER_LINEAR)
    return np.ascontiguousarray(img, dtype=np.uint8).copy(), m


def _gt(scene, t):
    mask = np.asarray(scene.gt_mask[t]).astype(bool)
    d = decode_boxes(np.asarray(scene.gt_boxes[t], dtype=np.float64)[mask])
    return d["center"], d["size_wlh"], d["yaw"]


def _forward(scene, t):
    names = list(scene.camera_names)
    return draw.forward_axis(scene.lidar2img[t, names.index("CAM_FRONT")] if "CAM_FRONT" in names else None)


class SceneRenderer:
    """Draws frame t of a scene with its result boxes (in every frame's LiDAR frame)."""

    def __init__(self, scene, results, tile_width=480, range_m=55.0, trail=20, min_score=0.0, gt=True,
                 gt_cameras=False):
        self.scene, self.tile_width, self.range_m, self.trail, self.gt = scene, int(tile_width), range_m, trail, gt
        self.gt_cameras = gt_cameras   # also draw the ground truth in the camera views
        self.frames = draw.scene_boxes(scene, results, min_score=min_score)
        self.tracking = any(k is not None for f in self.frames for k in f.keys)

    def trails(self, t) -> dict:
        """key -> (past centres xy in frame t's LiDAR frame, colour) for the ids present at t."""
        if not self.tracking:
            return {}
        g2l = np.linalg.inv(np.asarray(self.scene.l2g[t], dtype=np.float64))
        out = {}
        cur = self.frames[t]
        for k, key in enumerate(cur.keys):
            if key is None:
                continue
            pts = []
            for s in range(max(0, t - self.trail), t + 1):
                f = self.frames[s]
                if key in f.keys:
                    pts.append(f.center_global[f.keys.index(key)])
            if len(pts) >= 2:
                out[key] = (transform_points(g2l, np.asarray(pts))[:, :2], cur.colors[k])
        return out

    def bev(self, t, size=None, title=None, legend=True):
        size = size or 2 * int(round(self.scene.images.shape[2] * self.tile_width / self.scene.images.shape[3]))
        return draw.draw_bev(self.frames[t], gt=_gt(self.scene, t) if self.gt else None, trails=self.trails(t),
                             size=size, range_m=self.range_m, forward=_forward(self.scene, t), title=title,
                             legend=self.tracking if legend else None)

    def cameras(self, t) -> dict:
        out = {}
        for n, ch in enumerate(self.scene.camera_names):
            img, m = _scaled(self.scene.images[t, n], self.scene.lidar2img[t, n], self.tile_width)
            if self.gt_cameras:
                draw.draw_gt_camera(img, m, _gt(self.scene, t))
            out[ch] = draw.draw_camera(img, m, self.frames[t], name=ch)
        return out

    def frame(self, t):
        cams = self.cameras(t)
        th = next(iter(cams.values())).shape[0]
        ts = float(self.scene.timestamp[t] - self.scene.timestamp[0])
        f = self.frames[t]
        what = f"{len(set(k for k in f.keys if k is not None))} tracks" if self.tracking else f"{len(f)} boxes"
        header = f"{self.scene.name}   frame {t + 1}/{self.scene.num_frames}   t={ts:.1f}s   {what}"
        return draw.compose_frame(cams, self.bev(t, size=2 * th, title="bird's-eye view, ego forward up"), header,
                                  tile_wh=(self.tile_width, th))


def render_scene(scene, results, out_dir, *, fps: float = 2.0, max_frames: int | None = None, tile_width: int = 480,
                 range_m: float = 55.0, min_score: float = 0.0, metrics: dict | None = None, name: str | None = None,
                 progress: bool = True, title: str | None = None, gt_cameras: bool = False):
    """Write ``out_dir/NAME.mp4`` (6 cameras + BEV per frame) and ``out_dir/NAME.png`` (summary).

    ``scene``: a SceneData; ``results``: nuScenes results (global frame) covering all its samples
    (else DatasetError). ``metrics``: optional metrics summary (``pfjax eval --json``'s dict) for
    the summary's per-class bars; ``gt_cameras``: ground truth in the camera views too (always in the
    bird's-eye view). Returns (mp4_path, png_path).
    """
    from pfjax.viz.summary import write_summary
    from pfjax.viz.video import write_video

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = name or scene.name
    r = SceneRenderer(scene, results, tile_width=tile_width, range_m=range_m, min_score=min_score,
                      gt_cameras=gt_cameras)
    T = scene.num_frames if max_frames is None else max(1, min(int(max_frames), scene.num_frames))
    it = range(T)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc=f"viz {name}", unit="frame")
    mp4 = write_video(out_dir / f"{name}.mp4", (r.frame(t) for t in it), fps=fps, num_frames=T)
    png = write_summary(out_dir / f"{name}.png", r, T, metrics=metrics, title=title)
    return mp4, png
