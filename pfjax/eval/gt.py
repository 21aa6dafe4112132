"""Ground truth the way the nuScenes devkit reads it: tables, splits, GT boxes, eval filters.

Mirrors ``nuscenes.eval.common.loaders`` (``load_gt``, ``add_center_dist``, ``filter_eval_boxes``)
and ``NuScenes.box_velocity`` of nuscenes-devkit 1.2.0, reading the JSON tables directly:

  * GT boxes are ``sample_annotation`` records (global frame) in table order per sample, class
    from ``instance -> category`` (tracking or detection mapping), ``num_pts = lidar + radar``;
  * a split is read by ``pfjax.data.splits`` (as the loader reads it): ``DATAROOT/VERSION/splits.json``
    (the devkit's custom splits), ``DATAROOT/splits.json`` (``pfjax world``'s), else the official
    scene lists (``pfjax/world/nuscenes_splits.json``, the devkit's ``create_splits_scenes``);
  * filters (GT and predictions separately): xy distance to the LIDAR_TOP ego pose
    ``< class_range``, ``num_pts != 0`` (predictions carry -1 unless they give ``num_pts``),
    bicycles/motorcycles whose centre lies in a ``static_object.bicycle_rack`` box.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from pfjax.classes import category_to_detection_name
from pfjax.data.splits import split_source
from pfjax.data.tables import version_dir
from pfjax.data.validate import record_names
from pfjax.errors import DatasetError

TRACKING_NAMES = ("bicycle", "bus", "car", "motorcycle", "pedestrian", "trailer", "truck")  # devkit order (sorted)
PREDEFINED_SPLITS = ("train", "val", "test", "mini_train", "mini_val", "train_detect", "train_track")


def category_to_tracking_name(category_name: str) -> str | None:
    """As the devkit's ``category_to_tracking_name``: detection mapping restricted to the 7 tracking classes."""
    name = category_to_detection_name(category_name)
    return name if name in TRACKING_NAMES else None


class Box:
    """One evaluation box (GT or prediction), global frame. Plain Python floats, as the devkit."""

    __slots__ = ("sample_token", "translation", "size", "rotation", "velocity", "num_pts", "name", "score",
                 "tracking_id", "attribute_name", "ego_dist")

    def __init__(self, sample_token, translation, size, rotation, velocity, num_pts, name, score,
                 tracking_id=None, attribute_name=""):
        self.sample_token = sample_token
        self.translation = translation  # (3,) tuple
        self.size = size                # (3,) w, l, h
        self.rotation = rotation        # (4,) w, x, y, z
        self.velocity = velocity        # (2,)
        self.num_pts = num_pts
        self.name = name                # tracking_name or detection_name
        self.score = score
        self.tracking_id = tracking_id
        self.attribute_name = attribute_name
        self.ego_dist = 0.0


class Tables:
    """The JSON tables evaluation needs, indexed by token (``NuScenes`` without the images)."""

    def __init__(self, dataroot, version: str):
        self.dataroot, self.version = Path(dataroot), version
        root = version_dir(dataroot, version)

        def load(name):
            path = root / f"{name}.json"
            try:
                with open(path) as f:
                    recs = json.load(f)
            except (OSError, json.JSONDecodeError) as e:
                raise DatasetError(f"cannot read table: {e}", file=str(path)) from None
            for i, r in enumerate(recs):   # (as pfjax.data's reader: tokens and scene names become file names)
                record_names(r, name, str(path), i)
            return recs

        self.scene = load("scene")
        self.sample = load("sample")
        self.sample_annotation = load("sample_annotation")
        sample_data, ego_pose = load("sample_data"), load("ego_pose")
        sensor = {r["token"]: r for r in load("sensor")}
        calib = {r["token"]: sensor[r["sensor_token"]]["channel"] for r in load("calibrated_sensor")}
        category = {r["token"]: r["name"] for r in load("category")}
        instance_cat = {r["token"]: category[r["category_token"]] for r in load("instance")}
        self.attribute = {r["token"]: r["name"] for r in load("attribute")}
        self.samples = {r["token"]: r for r in self.sample}
        self.scenes = {r["token"]: r for r in self.scene}
        self.anns_by_token = {}
        pose = {r["token"]: r["translation"] for r in ego_pose}
        self.ego_translation = {}  # sample token -> ego translation of its LIDAR_TOP keyframe
        for r in sample_data:
            if r["is_key_frame"] and calib[r["calibrated_sensor_token"]] == "LIDAR_TOP":
                self.ego_translation[r["sample_token"]] = pose[r["ego_pose_token"]]
        self.anns = {t: [] for t in self.samples}  # sample token -> annotations in table order
        for a in self.sample_annotation:
            a["category_name"] = instance_cat[a["instance_token"]]
            self.anns_by_token[a["token"]] = a
            self.anns[a["sample_token"]].append(a)

    # --- splits ---------------------------------------------------------------------------
    def split_scene_names(self, split: str) -> list:
        """Scene names of ``split``: the devkit's ``get_scenes_of_split`` for the official names and
        for DATAROOT/VERSION/splits.json, plus DATAROOT/splits.json (``pfjax.data.splits``, the
        reader the loader and ``pfjax data check`` use)."""
        if split in ("train_detect", "train_track"):
            raise DatasetError("split not supported by pfjax eval", field="split", value=split)
        return split_source(self.dataroot, self.version, split)[0]

    def split_sample_tokens(self, split: str) -> list:
        """Sample tokens of the split in ``sample`` table order (as ``load_gt`` selects them)."""
        names, source, official = split_source(self.dataroot, self.version, split)
        if official:
            want = {"train": "trainval", "val": "trainval", "mini_train": "mini", "mini_val": "mini", "test": "test"}
            if not self.version.endswith(want[split]):
                raise DatasetError(f"split {split} is not compatible with version {self.version}", file=source,
                                   field="split", value=split)
        names = set(names)
        return [s["token"] for s in self.sample if self.scenes[s["scene_token"]]["name"] in names]

    def scene_sample_chain(self, scene_token: str) -> list:
        """Sample tokens of a scene from first to last via ``next``."""
        scene = self.scenes[scene_token]
        tok, out = scene["first_sample_token"], []
        while True:
            out.append(tok)
            if tok == scene["last_sample_token"]:
                return out
            tok = self.samples[tok]["next"]

    # --- GT -------------------------------------------------------------------------------
    def box_velocity(self, ann: dict, max_time_diff: float = 1.5) -> tuple:
        """``NuScenes.box_velocity`` (x, y): centred difference when possible, NaN when too sparse."""
        has_prev, has_next = ann["prev"] != "", ann["next"] != ""
        if not has_prev and not has_next:
            return (float("nan"), float("nan"))
        first = self.anns_by_token[ann["prev"]] if has_prev else ann
        last = self.anns_by_token[ann["next"]] if has_next else ann
        time_diff = 1e-6 * self.samples[last["sample_token"]]["timestamp"] - 1e-6 * self.samples[first["sample_token"]]["timestamp"]
        if has_next and has_prev:
            max_time_diff *= 2
        if time_diff > max_time_diff:
            return (float("nan"), float("nan"))
        (x1, y1), (x0, y0) = last["translation"][:2], first["translation"][:2]
        if time_diff == 0:  # NumPy's x / 0 (inf or nan), as the devkit
            v = (np.array([x1, y1]) - np.array([x0, y0])) / time_diff
            return (float(v[0]), float(v[1]))
        return (float((x1 - x0) / time_diff), float((y1 - y0) / time_diff))  # the same IEEE operations

    def load_gt(self, sample_tokens, task: str) -> dict:
        """sample token -> list[Box] as ``load_gt`` / ``load_gt_of_sample_tokens`` (task 'tracking'|'detection')."""
        out = {}
        to_name = category_to_tracking_name if task == "tracking" else category_to_detection_name
        names = {}  # category -> class name (cached)
        for tok in sample_tokens:
            boxes = []
            for a in self.anns[tok]:
                cat = a["category_name"]
                name = names[cat] if cat in names else names.setdefault(cat, to_name(cat))
                if name is None:
                    continue
                attr = ""
                if task == "detection":
                    if len(a["attribute_tokens"]) > 1:
                        raise DatasetError("GT annotation has more than one attribute", token=a["token"])
                    attr = self.attribute[a["attribute_tokens"][0]] if a["attribute_tokens"] else ""
                boxes.append(Box(tok, tuple(a["translation"]), tuple(a["size"]), tuple(a["rotation"]),
                                 self.box_velocity(a) if task == "detection" else (0.0, 0.0),
                                 a["num_lidar_pts"] + a["num_radar_pts"], name, -1.0,
                                 tracking_id=a["instance_token"], attribute_name=attr))
            out[tok] = boxes
        return out

    # --- filters --------------------------------------------------------------------------
    def filter_boxes(self, boxes: dict, class_range: dict) -> dict:
        """``add_center_dist`` + ``filter_eval_boxes``: range, zero points, bike racks (in place)."""
        for tok, bs in boxes.items():
            ego = self.ego_translation.get(tok)
            if ego is None:
                raise DatasetError("sample has no LIDAR_TOP keyframe sample_data (needed for the ego pose)", token=tok)
            ex, ey = ego[0], ego[1]
            for b in bs:
                dx, dy = b.translation[0] - ex, b.translation[1] - ey
                # = float(np.sqrt(np.sum(np.array([dx, dy]) ** 2))): the same IEEE operations
                b.ego_dist = float(math.sqrt(dx * dx + dy * dy))
            bs = [b for b in bs if b.ego_dist < class_range[b.name]]
            bs = [b for b in bs if not b.num_pts == 0]
            racks = [a for a in self.anns[tok] if a["category_name"] == "static_object.bicycle_rack"]
            cyc = [i for i, b in enumerate(bs) if b.name in ("bicycle", "motorcycle")]
            if racks and cyc:
                pts = np.array([bs[i].translation for i in cyc], dtype=float)
                inside = np.zeros(len(cyc), bool)
                for r in racks:
                    inside |= points_in_box(r["translation"], r["size"], r["rotation"], pts)
                drop = {cyc[k] for k in np.flatnonzero(inside)}
                bs = [b for i, b in enumerate(bs) if i not in drop]
            boxes[tok] = bs
        return boxes


def _rotation_matrix(q) -> np.ndarray:
    """pyquaternion's ``rotation_matrix`` (normalised q, Q(q) @ conj(Qbar(q)).T)."""
    q = np.asarray(q, dtype=float)
    ss = np.dot(q, q)
    if not abs(1.0 - ss) < 1e-14 and ss > 0:  # pyquaternion's is_unit, then q / norm
        q = q / np.sqrt(ss)
    w, x, y, z = q
    qm = np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])
    qb = np.array([[w, -x, -y, -z], [x, w, z, -y], [y, -z, w, x], [z, y, -x, w]])
    return np.dot(qm, qb.conj().transpose())[1:][:, 1:]


def points_in_box(translation, size, rotation, points: np.ndarray) -> np.ndarray:
    """devkit ``points_in_box(Box(...), points.T)`` for (n, 3) points -> (n,) bool."""
    w, l, h = size
    xc = l / 2 * np.array([1, 1, 1, 1, -1, -1, -1, -1])
    yc = w / 2 * np.array([1, -1, -1, 1, 1, -1, -1, 1])
    zc = h / 2 * np.array([1, 1, -1, -1, 1, 1, -1, -1])
    corners = np.dot(_rotation_matrix(rotation), np.vstack((xc, yc, zc)))
    corners = corners + np.asarray(translation, dtype=float)[:, None]
    p1, i, j, k = corners[:, 0], corners[:, 4] - corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0]
    v = points.T - p1.reshape((-1, 1))
    iv, jv, kv = np.dot(i, v), np.dot(j, v), np.dot(k, v)
    return ((0 <= iv) & (iv <= np.dot(i, i)) & (0 <= jv) & (jv <= np.dot(j, j)) & (0 <= kv) & (kv <= np.dot(k, k)))
