"""nuScenes v1.0 table records for the synthetic world (every field the devkit reads).

Tokens are 32-hex md5 digests of (seed, kind, key), so they are stable across runs;
ego_pose tokens equal their sample_data tokens, as in nuScenes.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose",
          "log", "scene", "sample", "sample_data", "sample_annotation", "map")
CATEGORIES = (
    "human.pedestrian.adult", "human.pedestrian.child", "human.pedestrian.wheelchair",
    "human.pedestrian.stroller", "human.pedestrian.personal_mobility", "human.pedestrian.police_officer",
    "human.pedestrian.construction_worker", "animal", "vehicle.car", "vehicle.motorcycle", "vehicle.bicycle",
    "vehicle.bus.bendy", "vehicle.bus.rigid", "vehicle.truck", "vehicle.construction",
    "vehicle.emergency.ambulance", "vehicle.emergency.police", "vehicle.trailer", "movable_object.barrier",
    "movable_object.trafficcone", "movable_object.pushable_pullable", "movable_object.debris",
    "static_object.bicycle_rack",
)
ATTRIBUTES = ("vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider", "cycle.without_rider",
              "pedestrian.sitting_lying_down", "pedestrian.standing", "pedestrian.moving")
# visibility token -> (level, lower bound of the visible fraction)
VISIBILITY = (("1", "v0-40", 0.0), ("2", "v40-60", 0.4), ("3", "v60-80", 0.6), ("4", "v80-100", 0.8))
BASE_TIMESTAMP = 1_533_000_000_000_000  # microseconds


def token(seed: int, kind: str, *key) -> str:
    return hashlib.md5("/".join(["pfjax-world", str(seed), kind, *map(str, key)]).encode()).hexdigest()


def visibility_token(fraction: float) -> str:
    for tok, _, lo in reversed(VISIBILITY):
        if fraction > lo or tok == "1":
            return tok
    return "1"


def fixed_tables(seed: int) -> dict:
    """category, attribute, visibility and sensor tables (the same for every scene)."""
    from pfjax.classes import CAMERAS
    return dict(
        category=[dict(token=token(seed, "category", n), name=n, description=f"nuScenes category {n}")
                  for n in CATEGORIES],
        attribute=[dict(token=token(seed, "attribute", n), name=n, description=f"nuScenes attribute {n}")
                   for n in ATTRIBUTES],
        visibility=[dict(token=t, level=lv, description=f"visibility of whole object is {lv[1:]}%")
                    for t, lv, _ in VISIBILITY],
        sensor=[dict(token=token(seed, "sensor", ch), channel=ch, modality="camera") for ch in CAMERAS]
        + [dict(token=token(seed, "sensor", "LIDAR_TOP"), channel="LIDAR_TOP", modality="lidar")],
    )


def _r(a, n=4):
    return [round(float(x), n) for x in np.asarray(a).ravel()]


def scene_records(scene, seed: int, resolution, ts0: int, ann: dict) -> tuple[dict, dict]:
    """Records of one scene. ``ann`` holds per-frame annotation data from the renderer:
    ``active`` bool [T, N], ``visibility`` float [T, N], ``lidar`` int [T, N], ``radar`` int [T, N].
    Returns (tables dict of lists, files: sample_data token -> relative filename)."""
    from pfjax.classes import CAMERAS
    from pfjax.geometry import yaw_to_quaternion
    name, T = scene.name, len(scene.times)
    out = {t: [] for t in TABLES}
    log_tok = token(seed, "log", name)
    logfile = f"pfjax-{seed}-{name}"
    out["log"].append(dict(token=log_tok, logfile=logfile, vehicle="pfjax-ego", date_captured="2018-08-01",
                           location="pfjax-synthetic-city"))
    map_tok = token(seed, "map", name)
    out["map"].append(dict(token=map_tok, log_tokens=[log_tok], category="semantic_prior",
                           filename=f"maps/{map_tok}.png"))
    channels = list(CAMERAS) + ["LIDAR_TOP"]
    calib = {}
    for ch in channels:
        cal = scene.rig[ch]
        calib[ch] = token(seed, "calibrated_sensor", name, ch)
        k = cal["camera_intrinsic"]
        out["calibrated_sensor"].append(dict(
            token=calib[ch], sensor_token=token(seed, "sensor", ch), translation=_r(cal["translation"]),
            rotation=_r(cal["rotation"], 10), camera_intrinsic=[] if k is None else [_r(row, 6) for row in k]))
    samples = [token(seed, "sample", name, k) for k in range(T)]
    stamps = [ts0 + int(round(t * 1e6)) for t in scene.times]
    scene_tok = token(seed, "scene", name)
    out["scene"].append(dict(token=scene_tok, log_token=log_tok, nbr_samples=T, first_sample_token=samples[0],
                             last_sample_token=samples[-1], name=name,
                             description=f"pfjax synthetic scene ({scene.split} #{scene.index}, {scene.difficulty})"))
    files = {}
    w, h = resolution
    for k in range(T):
        out["sample"].append(dict(token=samples[k], timestamp=stamps[k], prev=samples[k - 1] if k else "",
                                  next=samples[k + 1] if k + 1 < T else "", scene_token=scene_tok))
        for ch in channels:
            sd = lambda kk: token(seed, "sample_data", name, ch, kk) if 0 <= kk < T else ""
            cam = ch != "LIDAR_TOP"
            fn = f"samples/{ch}/{logfile}__{ch}__{stamps[k]}." + ("jpg" if cam else "pcd.bin")
            files[sd(k)] = fn
            out["sample_data"].append(dict(
                token=sd(k), sample_token=samples[k], ego_pose_token=sd(k), calibrated_sensor_token=calib[ch],
                timestamp=stamps[k], fileformat="jpg" if cam else "pcd", is_key_frame=True,
                height=h if cam else 0, width=w if cam else 0, filename=fn, prev=sd(k - 1), next=sd(k + 1)))
            out["ego_pose"].append(dict(token=sd(k), timestamp=stamps[k],
                                        rotation=_r(yaw_to_quaternion(scene.ego_yaw[k]), 10),
                                        translation=_r([*scene.ego_xy[k], 0.0])))
    cat_tok = {n: token(seed, "category", n) for n in CATEGORIES}
    att_tok = {n: token(seed, "attribute", n) for n in ATTRIBUTES}
    active = ann["active"]
    for i, cat in enumerate(scene.category):
        frames = np.flatnonzero(active[:, i])
        if len(frames) == 0:
            continue
        inst = token(seed, "instance", name, i)
        atok = [token(seed, "sample_annotation", name, i, k) for k in frames]
        out["instance"].append(dict(token=inst, category_token=cat_tok[cat], nbr_annotations=len(frames),
                                    first_annotation_token=atok[0], last_annotation_token=atok[-1]))
        for j, k in enumerate(frames):
            attr = scene.attribute[k, i]
            out["sample_annotation"].append(dict(
                token=atok[j], sample_token=samples[k], instance_token=inst, visibility_token=visibility_token(
                    ann["visibility"][k, i]), attribute_tokens=[att_tok[attr]] if attr else [],
                translation=_r(scene.center[k, i]), size=_r(scene.wlh[i], 3),
                rotation=_r(yaw_to_quaternion(scene.yaw[k, i]), 10),
                prev=atok[j - 1] if j else "", next=atok[j + 1] if j + 1 < len(frames) else "",
                num_lidar_pts=int(ann["lidar"][k, i]), num_radar_pts=int(ann["radar"][k, i])))
    return out, files


def write_tables(root: Path, tables: dict) -> None:
    root.mkdir(parents=True, exist_ok=True)
    for name in TABLES:
        # json.dumps (not dump) on one line runs the C encoder: ~10x faster than indented output.
        (root / f"{name}.json").write_text(json.dumps(tables[name], separators=(",", ":")))
