"""A Rerun recording (``.rrd``) of scenes and a results file, laid out the way Rerun's own nuScenes example
logs a drive: open it with ``rerun OUT.rrd`` (``pip install -e ".[rerun]"`` brings the SDK and viewer).

    from pfjax.viz.rerun import write_recording
    write_recording("scene.rrd", [scene], results, lidar=[points])     # scene: SceneData, LiDAR frame

Entities, on the timelines ``frame`` (keyframe number, from 1) and ``time`` (seconds since the scene's
first keyframe), one recording per call, scene after scene:

* ``world/ego``: the LiDAR pose in the world (``l2g``); everything below is in that frame;
* ``world/ego/CAM_*``: each camera at its calibrated pose (``Transform3D``) as a ``Pinhole`` with its
  JPEG-encoded image per frame; ``world/ego/CAM_*/boxes``: the result boxes (and ``/gt``) projected into it
  as 2-D outlines, so a camera view shows what the 3-D view shows;
* ``world/ego/lidar``: the LIDAR_TOP points, coloured by range;
* ``world/ego/gt``: ground-truth boxes (``Boxes3D``, coloured by class); ``world/ego/tracks`` (tracking
  results: coloured by id, labelled "id class score") or ``world/ego/detections`` (coloured by class,
  labelled "class score"); ``world/ego/trails`` and ``world/ego/forecasts``: each track's past centres and
  its forecast (``LineStrips3D``).

The blueprint opens on a 3-D view beside the six cameras.
"""
from __future__ import annotations

import numpy as np

from pfjax.geometry import box_corners, decode_boxes

EXTRA = 'pip install -e ".[rerun]"'
# box edges as corner index pairs (devkit corner order)
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def import_rerun():
    """``rerun`` or a one-line error naming the extra."""
    try:
        import rerun
        import rerun.blueprint  # noqa: F401
    except ImportError:
        from pfjax.errors import DatasetError
        raise DatasetError(f"writing a Rerun recording needs the rerun-sdk package: {EXTRA}") from None
    return rerun


def camera_from_lidar2img(lidar2img):
    """[4, 4] lidar2img = K [R | t] (pixels of the image as stored) -> (K [3, 3], camera -> LiDAR [4, 4])."""
    from scipy.linalg import rq

    p = np.asarray(lidar2img, np.float64)[:3, :4]
    k, r = rq(p[:, :3])
    sign = np.diag(np.sign(np.diag(k)))           # positive focal lengths
    k, r = k @ sign, sign @ r
    t = np.linalg.solve(k, p[:, 3])
    cam2lidar = np.eye(4)
    cam2lidar[:3, :3], cam2lidar[:3, 3] = r.T, -r.T @ t
    return k / k[2, 2], cam2lidar


def _quaternions_xyzw(yaw):
    return np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], -1)


def _boxes3d(rr, center, size_wlh, yaw, colors, labels=None):
    return rr.Boxes3D(centers=center, sizes=np.asarray(size_wlh)[:, [1, 0, 2]], quaternions=_quaternions_xyzw(yaw),
                      colors=colors, labels=labels)


def _outlines(lidar2img, center, size_wlh, yaw, w, h, near=0.5):
    """The 12 edges of every box wholly in front of the camera and touching the image -> list of [2, 2] strips."""
    if not len(center):
        return [], []
    corners = box_corners(center, size_wlh, yaw)                                    # [K, 8, 3]
    m = np.asarray(lidar2img, np.float64)
    hc = corners @ m[:3, :3].T + m[:3, 3]
    strips, owner = [], []
    for k in range(len(center)):
        if (hc[k, :, 2] < near).any():
            continue
        uv = hc[k, :, :2] / hc[k, :, 2:3]
        if uv[:, 0].max() < 0 or uv[:, 0].min() > w or uv[:, 1].max() < 0 or uv[:, 1].min() > h:
            continue
        strips += [uv[[a, b]] for a, b in EDGES]
        owner += [k] * len(EDGES)
    return strips, owner


def blueprint(rr, cameras):
    rrb = rr.blueprint
    return rrb.Blueprint(rrb.Vertical(
        rrb.Spatial3DView(name="3-D", origin="world"),
        rrb.Grid(*[rrb.Spatial2DView(name=ch, origin=f"world/ego/{ch}") for ch in cameras]),
        row_shares=[3, 2]))


def write_recording(path, scenes, results, *, lidar=None, min_score: float = 0.0, max_frames: int | None = None,
                    app_id: str = "pfjax"):
    """Write ``path`` (.rrd): ``scenes`` (SceneData, images as stored), ``results`` (a results dict, tracking or
    detection, global frame), ``lidar`` (per scene [T, P, 3] LiDAR-frame points, NaN padding, or None); the first
    ``max_frames`` keyframes of each scene. Whole or not at all: written beside ``path`` and renamed at the end."""
    import os
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from pfjax.interrupt import on_interrupt

    part = path.with_name(f".{path.name}.part")
    try:
        with on_interrupt(lambda: part.unlink(missing_ok=True)):
            _write(part, scenes, results, lidar, min_score, max_frames, app_id)
            os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)
    return path


def _write(path, scenes, results, lidar, min_score, max_frames, app_id):
    import cv2

    from pfjax.viz.draw import class_color
    from pfjax.viz.render import SceneRenderer

    from pfjax.classes import DETECTION_CLASSES

    rr = import_rerun()

    rec = rr.RecordingStream(app_id)
    rec.save(str(path), default_blueprint=blueprint(rr, scenes[0].camera_names))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for i, sc in enumerate(scenes):
        renderer = SceneRenderer(sc, results, min_score=min_score)
        frames, tracking = renderer.frames, renderer.tracking
        kind = "tracks" if tracking else "detections"
        h, w = sc.images.shape[2:4]
        for t in range(sc.num_frames if max_frames is None else min(max_frames, sc.num_frames)):
            rec.set_time("frame", sequence=t + 1)
            rec.set_time("time", duration=float(sc.timestamp[t] - sc.timestamp[0]))
            l2g = np.asarray(sc.l2g[t], np.float64)
            rec.log("world/ego", rr.Transform3D(translation=l2g[:3, 3], mat3x3=l2g[:3, :3]))
            gt = decode_boxes(np.asarray(sc.gt_boxes[t], np.float64)[np.asarray(sc.gt_mask[t], bool)])
            gt_names = [DETECTION_CLASSES[c] for c in np.asarray(sc.gt_labels[t])[np.asarray(sc.gt_mask[t], bool)]]
            gt_colors = np.asarray([class_color(n) for n in gt_names], np.uint8).reshape(-1, 3)
            rec.log("world/ego/gt", _boxes3d(rr, gt["center"], gt["size_wlh"], gt["yaw"], gt_colors, gt_names))
            f = frames[t]
            colors = np.asarray(f.colors, np.uint8).reshape(-1, 3)
            labels = [(f"{k} " if k is not None else "") + f"{n} {s:.2f}" for k, n, s in zip(f.keys, f.names, f.scores)]
            rec.log(f"world/ego/{kind}", _boxes3d(rr, f.center, f.size, f.yaw, colors, labels))
            if tracking:
                trails = renderer.trails(t)
                rec.log("world/ego/trails", rr.LineStrips3D(
                    [np.c_[xy, np.full(len(xy), f.center[f.keys.index(key), 2])] for key, (xy, _) in trails.items()],
                    colors=[c for _, c in trails.values()]))
                fc = [(k, x) for k, x in enumerate(f.forecast) if x is not None and len(x)]
                rec.log("world/ego/forecasts", rr.LineStrips3D(
                    [np.r_[f.center[k][None], np.c_[x, np.full(len(x), f.center[k, 2])]] for k, x in fc],
                    colors=[f.colors[k] for k, _ in fc]))
            if lidar is not None and lidar[i] is not None:
                pts = np.asarray(lidar[i][t])
                pts = pts[np.isfinite(pts).all(1)]
                rng = np.linalg.norm(pts[:, :2], axis=1)
                col = cv2.applyColorMap(np.clip(rng / 60 * 255, 0, 255).astype(np.uint8)[:, None], cv2.COLORMAP_TURBO)
                rec.log("world/ego/lidar", rr.Points3D(pts, colors=col[:, 0, ::-1], radii=0.05))
            for n, ch in enumerate(sc.camera_names):
                k, cam2lidar = camera_from_lidar2img(sc.lidar2img[t, n])
                rec.log(f"world/ego/{ch}", rr.Transform3D(translation=cam2lidar[:3, 3], mat3x3=cam2lidar[:3, :3]))
                rec.log(f"world/ego/{ch}", rr.Pinhole(image_from_camera=k, width=w, height=h))
                ok, jpg = cv2.imencode(".jpg", np.ascontiguousarray(sc.images[t, n][..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 90])
                rec.log(f"world/ego/{ch}", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
                strips, owner = _outlines(sc.lidar2img[t, n], f.center, f.size, f.yaw, w, h)
                rec.log(f"world/ego/{ch}/boxes", rr.LineStrips2D(strips, colors=[f.colors[o] for o in owner]))
                strips, owner = _outlines(sc.lidar2img[t, n], gt["center"], gt["size_wlh"], gt["yaw"], w, h)
                rec.log(f"world/ego/{ch}/gt", rr.LineStrips2D(strips, colors=[tuple(gt_colors[o]) for o in owner]))
    rec.flush()
    rec.disconnect()
