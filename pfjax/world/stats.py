"""What a nuScenes-format dataset asks of a tracker, read from its tables alone (so it runs on
real nuScenes too): scored boxes per keyframe, classes present, moving vehicles, walking and
crossing pedestrians, occlusion episodes, ego turns and stops.

    from pfjax.world.stats import world_stats
    world_stats("/data/world", "v1.0-trainval", "val")

A box is *scored* as the devkit scores it: one of the 10 detection classes, at least one
LiDAR or radar point, within its class range of the ego (``pfjax.classes.CLASS_RANGE``).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pfjax.classes import CLASS_RANGE, TRACKING_CLASSES, category_to_detection_name
from pfjax.data.splits import split_source
from pfjax.geometry import quaternion_yaw

VEHICLES = ("car", "truck", "bus", "trailer", "construction_vehicle")


def _yaw(q) -> float:
    return float(quaternion_yaw(np.asarray(q, float)))


def world_stats(dataroot, version: str = "v1.0-trainval", split: str | None = None) -> dict:
    """Summary of ``split``'s scenes (all scenes if None); see the module docstring."""
    root = Path(dataroot) / version
    load = lambda t: json.loads((root / f"{t}.json").read_text())  # noqa: E731
    scenes = load("scene")
    if split is not None:   # (the loader's reader: VERSION/splits.json, splits.json, the official lists)
        wanted = set(split_source(dataroot, version, split)[0])
        scenes = [s for s in scenes if s["name"] in wanted]
    samples = {s["token"]: s for s in load("sample")}
    ego = {e["token"]: e for e in load("ego_pose")}
    sample_ego = {}
    for sd in load("sample_data"):
        if sd["is_key_frame"] and sd["filename"].startswith("samples/LIDAR_TOP"):
            sample_ego[sd["sample_token"]] = ego[sd["ego_pose_token"]]
    cat = {c["token"]: c["name"] for c in load("category")}
    inst_cls = {i["token"]: category_to_detection_name(cat[i["category_token"]]) for i in load("instance")}
    attr = {a["token"]: a["name"] for a in load("attribute")}
    by_sample: dict[str, list] = {}
    for a in load("sample_annotation"):
        by_sample.setdefault(a["sample_token"], []).append(a)

    per_keyframe, tracking_per_keyframe = [], []
    classes, moving, vehicles, walking, peds = set(), 0, 0, 0, 0
    crossing, stops, turns = set(), 0, 0
    scored_seq: dict[str, list] = {}   # instance -> [(keyframe index, scored, in range)]
    k = 0
    for sc in scenes:
        tok, headings, speeds, prev = sc["first_sample_token"], [], [], None
        while tok:
            s, e = samples[tok], sample_ego[tok]
            exy, eyaw = np.asarray(e["translation"][:2]), _yaw(e["rotation"])
            if prev is not None:
                speeds.append(np.hypot(*(exy - prev[0])) / max((s["timestamp"] - prev[1]) * 1e-6, 1e-6))
            prev = (exy, s["timestamp"])
            headings.append(eyaw)
            n = n_trk = 0
            for a in by_sample.get(tok, []):
                cls = inst_cls[a["instance_token"]]
                if cls is None:
                    continue
                in_range = np.hypot(*(np.asarray(a["translation"][:2]) - exy)) < CLASS_RANGE[cls]
                scored = in_range and a["num_lidar_pts"] + a["num_radar_pts"] > 0
                scored_seq.setdefault(a["instance_token"], []).append((k, scored, in_range))
                if not scored:
                    continue
                n += 1
                n_trk += cls in TRACKING_CLASSES
                classes.add(cls)
                names = {attr[t] for t in a["attribute_tokens"]}
                if cls in VEHICLES:
                    vehicles += 1
                    moving += "vehicle.moving" in names
                if cls == "pedestrian":
                    peds += 1
                    if "pedestrian.moving" in names:
                        walking += 1
                        if abs(np.sin(_yaw(a["rotation"]) - eyaw)) > 0.8:
                            crossing.add(a["instance_token"])
            per_keyframe.append(n)
            tracking_per_keyframe.append(n_trk)
            tok, k = s["next"], k + 1
        speeds = np.asarray(speeds)
        stops += bool(len(speeds) and speeds.min() < 0.3 and speeds.max() > 2.0)  # drives, and stands still
        turn = np.abs(np.diff(np.unwrap(headings))).sum() if len(headings) > 1 else 0.0
        turns += bool(np.degrees(turn) > 20.0)
    # an occlusion episode: scored, then >= 2 keyframes in range without a point, then scored again
    episodes = 0
    for seq in scored_seq.values():
        hidden, seen = 0, False
        for _, scored, in_range in seq:
            if scored:
                episodes += seen and hidden >= 2
                hidden, seen = 0, True
            elif in_range and seen:
                hidden += 1
            else:
                hidden, seen = 0, False
    frames = max(len(per_keyframe), 1)
    return dict(
        scenes=len(scenes), keyframes=len(per_keyframe),
        boxes_per_keyframe=round(float(np.mean(per_keyframe)) if per_keyframe else 0.0, 2),
        tracking_boxes_per_keyframe=round(float(np.mean(tracking_per_keyframe)) if per_keyframe else 0.0, 2),
        min_boxes_per_keyframe=int(min(per_keyframe, default=0)),
        tracking_classes=sorted(classes & set(TRACKING_CLASSES)),
        missing_tracking_classes=sorted(set(TRACKING_CLASSES) - classes),
        moving_vehicle_fraction=round(moving / max(vehicles, 1), 3),
        walking_pedestrian_fraction=round(walking / max(peds, 1), 3),
        crossing_pedestrians=len(crossing), occlusion_episodes=episodes,
        occlusion_episodes_per_100_keyframes=round(100 * episodes / frames, 2),
        scenes_with_ego_stop=stops, scenes_with_ego_turn=turns,
    )
