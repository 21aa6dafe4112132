"""Tracker outputs (fixed shape, LiDAR frame of each frame) -> nuScenes results JSON (global frame).

    from pfjax.eval.export import tracking_submission
    sub = tracking_submission(scenes, outputs)          # scenes: list[SceneData]
    json.dump(sub, open("results.json", "w"))           # then: pfjax eval --results results.json

``outputs[i]`` is scene i's dict of ``[T, K, ...]`` arrays (docs/INTERFACES.md): ``boxes [T,K,10]``
box code (pfjax.geometry), ``scores [T,K]``, ``labels [T,K]`` detection class index, ``ids [T,K]``
(-1 none), ``valid [T,K]``; ``forecast`` is not part of a nuScenes submission and is ignored.

Per box: centre ``l2g @ c``; rotation = quaternion of ``R(l2g) @ Rz(yaw)``; velocity
``R(l2g) @ (vx, vy, 0)``, xy kept. A box is kept when valid, within its class range
(``pfjax.classes.CLASS_RANGE``, measured in the xy plane of the LiDAR frame, i.e. from the
sensor; the devkit measures from the ego pose, ~1 m away, and filters again), and, for tracking,
of a tracking class with an id. At most 500 boxes per sample (highest scores first). Every
sample token of every scene appears, with an empty list when nothing is kept.
"""
from __future__ import annotations

import numpy as np

from pfjax.classes import CLASS_RANGE, DETECTION_CLASSES, TRACKING_LABELS
from pfjax.geometry import decode_boxes, matrix_to_quaternion

MAX_BOXES = 500
META = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False, "use_external": False}
_RANGE = np.array([CLASS_RANGE[c] for c in DETECTION_CLASSES], dtype=float)  # by label index
# mmdet3d's NuScenesDataset default attributes (moving above 0.2 m/s for vehicles and cycles).
_ATTR_STILL = {"car": "vehicle.parked", "truck": "vehicle.parked", "construction_vehicle": "vehicle.parked",
               "bus": "vehicle.moving", "trailer": "vehicle.parked", "motorcycle": "cycle.without_rider",
               "bicycle": "cycle.without_rider", "pedestrian": "pedestrian.moving", "barrier": "", "traffic_cone": ""}
_ATTR_MOVING = dict(_ATTR_STILL, car="vehicle.moving", truck="vehicle.moving", construction_vehicle="vehicle.moving",
                    trailer="vehicle.moving", motorcycle="cycle.with_rider", bicycle="cycle.with_rider")


def boxes_to_global(boxes: np.ndarray, l2g: np.ndarray) -> dict:
    """[K, 10] box code in a LiDAR frame, [4, 4] LiDAR -> global -> dict of global boxes (float64)."""
    d = decode_boxes(np.asarray(boxes, dtype=np.float64))
    r, t = np.asarray(l2g, dtype=np.float64)[:3, :3], np.asarray(l2g, dtype=np.float64)[:3, 3]
    center = d["center"] @ r.T + t
    c, s = np.cos(d["yaw"]), np.sin(d["yaw"])
    rz = np.zeros((len(c), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    rot = np.array([matrix_to_quaternion(r @ m) for m in rz]).reshape(-1, 4)
    vel = np.concatenate([d["velocity"], np.zeros((len(c), 1))], axis=-1) @ r.T
    return dict(translation=center, size=d["size_wlh"], rotation=rot, velocity=vel[:, :2])


def _frame_keep(frame: dict, tracking: bool) -> np.ndarray:
    """Indices of the boxes of one frame that go into the submission, best score first."""
    boxes, labels = np.asarray(frame["boxes"]), np.asarray(frame["labels"]).astype(int)
    keep = np.asarray(frame["valid"]).astype(bool) & (labels >= 0) & (labels < len(DETECTION_CLASSES))
    radius = np.hypot(boxes[:, 0], boxes[:, 1])
    keep &= radius <= _RANGE[np.clip(labels, 0, len(DETECTION_CLASSES) - 1)]
    keep &= np.all(np.isfinite(boxes), axis=-1) & np.isfinite(np.asarray(frame["scores"], dtype=float))
    if tracking:
        keep &= np.isin(labels, TRACKING_LABELS) & (np.asarray(frame["ids"]) >= 0)
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(-np.asarray(frame["scores"], dtype=float)[idx], kind="stable")]
    if tracking:  # one box per id and frame (the best), as the results format requires
        _, first = np.unique(np.asarray(frame["ids"])[idx], return_index=True)
        idx = idx[np.sort(first)]
    return idx[:MAX_BOXES]


def _submission(scenes, outputs, tracking: bool) -> dict:
    results = {}
    for scene, out in zip(scenes, outputs, strict=True):
        out = {k: np.asarray(v) for k, v in out.items()}
        for t, token in enumerate(scene.sample_tokens):
            frame = {k: v[t] for k, v in out.items()}
            idx = _frame_keep(frame, tracking)
            g = boxes_to_global(frame["boxes"][idx], scene.l2g[t])
            boxes = []
            for n, i in enumerate(idx):
                name = DETECTION_CLASSES[int(frame["labels"][i])]
                box = dict(sample_token=token, translation=g["translation"][n].tolist(), size=g["size"][n].tolist(),
                           rotation=g["rotation"][n].tolist(), velocity=g["velocity"][n].tolist())
                score = float(frame["scores"][i])
                if tracking:
                    box.update(tracking_id=str(int(frame["ids"][i])), tracking_name=name, tracking_score=score)
                else:
                    moving = float(np.hypot(*g["velocity"][n])) > 0.2
                    box.update(detection_name=name, detection_score=score,
                               attribute_name=(_ATTR_MOVING if moving else _ATTR_STILL)[name])
                boxes.append(box)
            results[token] = boxes
    return {"meta": dict(META), "results": results}


def tracking_submission(scenes, outputs) -> dict:
    """nuScenes tracking results (7 tracking classes, boxes with ids) for scenes and their outputs."""
    return _submission(scenes, outputs, tracking=True)


def detection_submission(scenes, outputs) -> dict:
    """nuScenes detection results (10 classes, mmdet3d default attributes) for scenes and their outputs."""
    return _submission(scenes, outputs, tracking=False)
