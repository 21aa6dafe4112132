"""Shared plumbing of the tracking-by-detection baselines.

Read a nuScenes detection results file, group its boxes by scene in time order (from the
dataset tables), run a tracker over every scene, write a nuScenes tracking results file.

A frame's detections are a dict of arrays: ``box [N, 7]`` (x, y, z, yaw, w, l, h; global
frame, nuScenes size order), ``vel [N, 2]`` (m/s), ``score [N]``, ``name [N]`` (str).
A tracker has ``reset()`` and ``step(dets, t) -> list[dict(id, box, vel, score, name)]``
(``t`` in seconds); ids are ints unique within one tracker run.
"""
from __future__ import annotations

import json

import numpy as np

from pfjax.classes import TRACKING_CLASSES
from pfjax.errors import DatasetError
from pfjax.eval.gt import Tables
from pfjax.eval.validate import read_results
from pfjax.geometry import quaternion_yaw, yaw_to_quaternion


def empty_dets() -> dict:
    return {"box": np.zeros((0, 7)), "vel": np.zeros((0, 2)), "score": np.zeros(0), "name": np.zeros(0, dtype="<U16")}


def subset(dets: dict, mask) -> dict:
    return {k: v[mask] for k, v in dets.items()}


def frame_dets(boxes: list, score_threshold: float = 0.0) -> dict:
    """Detection boxes of one sample (results-file dicts) -> arrays; tracking classes only."""
    keep = [b for b in boxes if b["detection_name"] in TRACKING_CLASSES and b["detection_score"] >= score_threshold]
    if not keep:
        return empty_dets()
    tr = np.array([b["translation"] for b in keep], dtype=float)
    size = np.array([b["size"] for b in keep], dtype=float)
    yaw = quaternion_yaw(np.array([b["rotation"] for b in keep], dtype=float))
    vel = np.array([(b.get("velocity") or [0.0, 0.0])[:2] for b in keep], dtype=float)
    vel = np.where(np.isfinite(vel), vel, 0.0)
    return {"box": np.concatenate([tr, yaw[:, None], size], axis=1), "vel": vel,
            "score": np.array([b["detection_score"] for b in keep], dtype=float),
            "name": np.array([b["detection_name"] for b in keep])}


def load_detections(detections) -> dict:
    """A detection results path or dict -> its ``results`` (sample token -> list of boxes)."""
    data = detections if isinstance(detections, dict) else read_results(detections)
    res = data["results"]
    for boxes in res.values():
        for b in boxes:
            if "detection_name" not in b or "detection_score" not in b:
                raise DatasetError("not a detection results file (box without detection_name/detection_score)",
                                   token=b.get("sample_token"))
        break
    return res


def split_scenes(tables: Tables, split: str) -> list:
    """[(scene token, [sample tokens in time order])] of a split, in scene-table order."""
    names = set(tables.split_scene_names(split))
    return [(s["token"], tables.scene_sample_chain(s["token"])) for s in tables.scene if s["name"] in names]


def to_box(sample_token: str, trk: dict, tid: str) -> dict:
    x, y, z, yaw, w, l, h = (float(v) for v in trk["box"])
    return {"sample_token": sample_token, "translation": [x, y, z], "size": [max(w, 1e-3), max(l, 1e-3), max(h, 1e-3)],
            "rotation": [float(v) for v in yaw_to_quaternion(yaw)],
            "velocity": [float(v) for v in trk["vel"][:2]], "tracking_id": tid,
            "tracking_name": str(trk["name"]), "tracking_score": float(trk["score"])}


def track_split(make_tracker, tables: Tables, split: str, detections, score_threshold: float = 0.0,
                meta: dict | None = None) -> dict:
    """Run a fresh ``make_tracker()`` over each scene of ``split``; a tracking results dict.

    ``score_threshold`` drops detections below it before tracking. Samples the detections
    lack get no detections. Ids are ``"<scene index>-<track id>"`` strings, unique per sample.
    """
    res = load_detections(detections)
    out = {}
    for si, (_, tokens) in enumerate(split_scenes(tables, split)):
        tracker = make_tracker()
        for tok in tokens:
            t = 1e-6 * tables.samples[tok]["timestamp"]
            dets = frame_dets(res.get(tok, []), score_threshold)
            seen, boxes = set(), []
            for trk in tracker.step(dets, t):
                tid = f"{si}-{trk['id']}"
                if tid in seen:
                    continue
                seen.add(tid)
                boxes.append(to_box(tok, trk, tid))
            boxes.sort(key=lambda b: -b["tracking_score"])
            out[tok] = boxes[:500]
    meta = dict(meta or {})
    meta.setdefault("use_camera", True)
    for k in ("use_lidar", "use_radar", "use_map", "use_external"):
        meta.setdefault(k, False)
    return {"meta": meta, "results": out}


def write_results(results: dict, path) -> None:
    with open(path, "w") as f:
        json.dump(results, f)


# CenterPoint's NUSCENE_CLS_VELOCITY_ERROR: max centre distance (m) for a match, per class.
CLS_VELOCITY_ERROR = {"car": 4.0, "truck": 4.0, "bus": 5.5, "trailer": 3.0, "pedestrian": 1.0,
                      "motorcycle": 13.0, "bicycle": 3.0}
