"""Helpers for the eval tests: a small hand-made nuScenes-format world and submission makers.

The world has what the devkit's filters act on: zero-point annotations, objects beyond the class
ranges, a bicycle rack with bicycles in it, non-tracking classes, a train scene next to the val
scenes, global coordinates ~1 km from the origin. Submissions are built from the GT tables.
"""
from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np

CATEGORIES = (
    "animal", "human.pedestrian.adult", "human.pedestrian.child", "human.pedestrian.construction_worker",
    "human.pedestrian.personal_mobility", "human.pedestrian.police_officer", "human.pedestrian.stroller",
    "human.pedestrian.wheelchair", "movable_object.barrier", "movable_object.debris",
    "movable_object.pushable_pullable", "movable_object.trafficcone", "static_object.bicycle_rack", "vehicle.bicycle",
    "vehicle.bus.bendy", "vehicle.bus.rigid", "vehicle.car", "vehicle.construction", "vehicle.emergency.ambulance",
    "vehicle.emergency.police", "vehicle.motorcycle", "vehicle.trailer", "vehicle.truck",
)
ATTRIBUTES = ("vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider", "cycle.without_rider",
              "pedestrian.sitting_lying_down", "pedestrian.standing", "pedestrian.moving")
SIZES = {"vehicle.car": (1.9, 4.6, 1.7), "vehicle.truck": (2.5, 7.0, 3.0), "vehicle.bus.rigid": (2.9, 11.0, 3.5),
         "vehicle.trailer": (2.9, 12.0, 3.8), "human.pedestrian.adult": (0.7, 0.7, 1.8),
         "vehicle.bicycle": (0.6, 1.8, 1.3), "vehicle.motorcycle": (0.8, 2.1, 1.5),
         "movable_object.barrier": (2.5, 0.5, 1.0), "movable_object.trafficcone": (0.4, 0.4, 1.0),
         "vehicle.construction": (2.8, 6.5, 3.2), "animal": (0.5, 1.0, 0.7)}
MIX = ["vehicle.car"] * 9 + ["human.pedestrian.adult"] * 6 + ["vehicle.truck"] * 2 + [
    "vehicle.bus.rigid", "vehicle.trailer", "vehicle.bicycle", "vehicle.motorcycle", "movable_object.barrier",
    "movable_object.trafficcone", "vehicle.construction", "animal"]


def _tok(*parts) -> str:
    return "%032x" % (zlib.crc32("/".join(map(str, parts)).encode()) * 2654435761 % (1 << 128))


def _yawq(yaw):
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def make_world(root, n_val=3, n_train=1, samples=14, objects=24, seed=0) -> tuple:
    """Write a nuScenes-format dataset under ``root``; returns (dataroot, version)."""
    rng = np.random.default_rng(seed)
    root, version = Path(root), "v1.0-trainval"
    splits = json.loads((Path(__file__).parents[1] / "pfjax" / "world" / "nuscenes_splits.json").read_text())
    names = splits["val"][:n_val] + splits["train"][:n_train]
    t = {k: [] for k in ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
                         "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map")}
    t["category"] = [{"token": _tok("cat", c), "name": c, "description": ""} for c in CATEGORIES]
    t["attribute"] = [{"token": _tok("attr", a), "name": a, "description": ""} for a in ATTRIBUTES]
    t["visibility"] = [{"token": str(i), "level": lv, "description": ""} for i, lv in
                       enumerate(("v0-40", "v40-60", "v60-80", "v80-100"), 1)]
    t["sensor"] = [{"token": _tok("sensor"), "channel": "LIDAR_TOP", "modality": "lidar"}]
    t["calibrated_sensor"] = [{"token": _tok("calib"), "sensor_token": _tok("sensor"), "translation": [0.94, 0.0, 1.84],
                               "rotation": _yawq(0.01), "camera_intrinsic": []}]
    t["log"] = [{"token": _tok("log"), "logfile": "", "vehicle": "", "date_captured": "", "location": "boston-seaport"}]
    (root / "maps").mkdir(parents=True, exist_ok=True)
    import cv2

    cv2.imwrite(str(root / "maps" / "map.png"), np.zeros((8, 8), np.uint8))
    t["map"] = [{"token": _tok("map"), "log_tokens": [_tok("log")], "category": "semantic_prior", "filename": "maps/map.png"}]
    for si, name in enumerate(names):
        sc = _tok("scene", name)
        stoks = [_tok("sample", name, k) for k in range(samples)]
        ts0 = 1_533_000_000_000_000 + si * 100_000_000
        stamps = [ts0 + k * 500_000 + int(rng.integers(-20_000, 20_000)) for k in range(samples)]
        ego0 = np.array([1000.0 + 300 * si, 600.0 + 50 * si])
        eyaw = 0.3 + 0.2 * si
        edir = np.array([np.cos(eyaw), np.sin(eyaw)])
        for k in range(samples):
            ego = ego0 + edir * 4.0 * k
            ep = _tok("pose", name, k)
            t["ego_pose"].append({"token": ep, "timestamp": stamps[k], "translation": [float(ego[0]), float(ego[1]), 0.0],
                                  "rotation": _yawq(eyaw)})
            t["sample_data"].append({"token": _tok("sd", name, k), "sample_token": stoks[k], "ego_pose_token": ep,
                                     "calibrated_sensor_token": _tok("calib"), "timestamp": stamps[k],
                                     "fileformat": "pcd", "is_key_frame": True, "height": 0, "width": 0,
                                     "filename": f"samples/LIDAR_TOP/{name}_{k}.pcd.bin",
                                     "prev": _tok("sd", name, k - 1) if k else "",
                                     "next": _tok("sd", name, k + 1) if k + 1 < samples else ""})
            t["sample"].append({"token": stoks[k], "timestamp": stamps[k], "scene_token": sc,
                                "prev": stoks[k - 1] if k else "", "next": stoks[k + 1] if k + 1 < samples else ""})
        t["scene"].append({"token": sc, "log_token": _tok("log"), "nbr_samples": samples, "name": name,
                           "description": "", "first_sample_token": stoks[0], "last_sample_token": stoks[-1]})
        # objects: (category, start, end, position at start, velocity), plus a bicycle rack with two bicycles
        rack_c = ego0 + edir * 20 + np.array([-edir[1], edir[1] * 0 + edir[0]]) * 6
        objs = [("static_object.bicycle_rack", 0, samples - 1, rack_c, np.zeros(2), eyaw, (2.0, 6.0, 1.5))]
        objs += [("vehicle.bicycle", 0, samples - 1, rack_c + edir * d, np.zeros(2), eyaw, None) for d in (-1.5, 1.5)]
        for oi in range(objects):
            cat = MIX[(oi * 7) % len(MIX)]
            s0 = int(rng.integers(0, samples // 2))
            s1 = int(rng.integers(s0 + 1, samples))
            pos = ego0 + edir * rng.uniform(-30, 70) + np.array([-edir[1], edir[0]]) * rng.uniform(-45, 45)
            speed = 0.0 if rng.random() < 0.3 else (1.2 if "pedestrian" in cat else rng.uniform(2, 9))
            yaw = rng.uniform(-np.pi, np.pi)
            objs.append((cat, s0, s1, pos, speed * np.array([np.cos(yaw), np.sin(yaw)]), yaw, None))
        for oi, (cat, s0, s1, pos, vel, yaw, size) in enumerate(objs):
            inst = _tok("inst", name, oi)
            atoks = [_tok("ann", name, oi, k) for k in range(s0, s1 + 1)]
            t["instance"].append({"token": inst, "category_token": _tok("cat", cat), "nbr_annotations": len(atoks),
                                  "first_annotation_token": atoks[0], "last_annotation_token": atoks[-1]})
            w, l, h = size or SIZES[cat]
            for idx, k in enumerate(range(s0, s1 + 1)):
                dt = (stamps[k] - stamps[s0]) * 1e-6
                p = pos + vel * dt + rng.normal(0, 0.02, 2)
                moving = np.linalg.norm(vel) > 0
                attr = []
                if cat.startswith("vehicle.") and cat not in ("vehicle.bicycle", "vehicle.motorcycle"):
                    attr = [_tok("attr", "vehicle.moving" if moving else "vehicle.parked")]
                elif cat.startswith("human"):
                    attr = [_tok("attr", "pedestrian.moving" if moving else "pedestrian.standing")]
                elif cat in ("vehicle.bicycle", "vehicle.motorcycle"):
                    attr = [_tok("attr", "cycle.with_rider" if moving else "cycle.without_rider")]
                lidar = 0 if rng.random() < 0.15 else int(rng.integers(1, 200))
                t["sample_annotation"].append({
                    "token": atoks[idx], "sample_token": stoks[k], "instance_token": inst,
                    "visibility_token": str(int(rng.integers(1, 5))), "attribute_tokens": attr,
                    "translation": [float(p[0]), float(p[1]), 1.0 if oi < 3 else float(rng.uniform(0.5, 1.5))],
                    "size": [w, l, h], "rotation": _yawq(yaw), "prev": atoks[idx - 1] if idx else "",
                    "next": atoks[idx + 1] if idx + 1 < len(atoks) else "",
                    "num_lidar_pts": lidar, "num_radar_pts": int(rng.random() < 0.1) * int(lidar == 0)})
    out = root / version
    out.mkdir(parents=True, exist_ok=True)
    for k, v in t.items():
        (out / f"{k}.json").write_text(json.dumps(v))
    return root, version


# --- submissions ------------------------------------------------------------------------------
TRACKING = {"vehicle.car": "car", "vehicle.truck": "truck", "vehicle.bus.rigid": "bus", "vehicle.bus.bendy": "bus",
            "vehicle.trailer": "trailer", "vehicle.bicycle": "bicycle", "vehicle.motorcycle": "motorcycle",
            "human.pedestrian.adult": "pedestrian", "human.pedestrian.child": "pedestrian",
            "human.pedestrian.construction_worker": "pedestrian", "human.pedestrian.police_officer": "pedestrian"}


def gt_records(dataroot, version, split="val"):
    """GT annotations of a split as plain dicts with tracking/detection names, in time order per scene."""
    from pfjax.eval.gt import Tables

    tb = Tables(dataroot, version)
    tokens = tb.split_sample_tokens(split)
    recs = []
    for tok in tokens:
        for a in tb.anns[tok]:
            recs.append(dict(a, scene=tb.samples[tok]["scene_token"], ts=tb.samples[tok]["timestamp"]))
    return tb, tokens, recs


def tracking_submission(tokens, recs, rng, *, noise=0.0, drop_box=0.0, drop_track=0.0, truncate=False,
                        split_ids=False, swap_ids=False, fp=0, fp_score=(0.0, 0.3), zero_pts=False,
                        wrong_class=0.0, score_noise=0.2, drop_class=None, int_ids=False):
    """A tracking submission from GT with the named corruptions."""
    res = {t: [] for t in tokens}
    inst = sorted({r["instance_token"] for r in recs})
    dropped = {i for i in inst if rng.random() < drop_track}
    life = {}
    for r in recs:
        life.setdefault(r["instance_token"], []).append(r["ts"])
    swap_pairs = {}  # instance -> (other instance, time from which they trade ids)
    if swap_ids:
        scene_of = {r["instance_token"]: r["scene"] for r in recs}
        free = [i for i in inst if len(life[i]) > 3]
        while free:
            a = free.pop(0)
            for b in free:
                both = sorted(set(life[a]) & set(life[b]))
                if scene_of[a] == scene_of[b] and len(both) >= 2:
                    free.remove(b)
                    swap_pairs[a], swap_pairs[b] = (b, both[len(both) // 2]), (a, both[len(both) // 2])
                    break
    base = {i: float(np.clip(rng.uniform(0.3, 1.0), 0, 1)) for i in inst}
    for r in recs:
        name = TRACKING.get(r["category_name"])
        i = r["instance_token"]
        if name is None or name == drop_class or i in dropped or rng.random() < drop_box:
            continue
        if not zero_pts and r["num_lidar_pts"] + r["num_radar_pts"] == 0:
            continue
        ts = sorted(life[i])
        mid = ts[len(ts) // 2]
        if truncate and r["ts"] > mid:
            continue
        tid = i
        if split_ids and r["ts"] >= mid:
            tid = i + "-b"
        if i in swap_pairs and r["ts"] >= swap_pairs[i][1]:
            tid = swap_pairs[i][0]
        if rng.random() < wrong_class:
            name = "car" if name != "car" else "truck"
        p = np.array(r["translation"], float)
        p[:2] += rng.normal(0, noise, 2) if noise else 0.0
        res[r["sample_token"]].append(dict(
            sample_token=r["sample_token"], translation=p.tolist(), size=r["size"], rotation=r["rotation"],
            velocity=[0.0, 0.0], tracking_id=tid, tracking_name=name,
            tracking_score=float(np.clip(base[i] + rng.normal(0, score_noise), 0.01, 1.0))))
    by_sample = {}
    for r in recs:
        by_sample.setdefault(r["sample_token"], r)
    for k in range(fp):
        tok = tokens[int(rng.integers(len(tokens)))]
        ref = by_sample.get(tok)
        c = np.array(ref["translation"] if ref else [1000.0, 600.0, 1.0]) + np.r_[rng.uniform(-30, 30, 2), 0]
        res[tok].append(dict(sample_token=tok, translation=c.tolist(), size=[1.9, 4.6, 1.7], rotation=[1, 0, 0, 0],
                             velocity=[0.0, 0.0], tracking_id=f"fp{k}",
                             tracking_name=["car", "pedestrian", "truck"][k % 3],
                             tracking_score=float(rng.uniform(*fp_score))))
    if int_ids:  # the devkit takes any tracking_id; integers must work the same
        ids = {}
        for bs in res.values():
            for b in bs:
                b["tracking_id"] = ids.setdefault(b["tracking_id"], len(ids))
    return {"meta": {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False,
                     "use_external": False}, "results": res}


DETECTION = {**TRACKING, "movable_object.barrier": "barrier", "movable_object.trafficcone": "traffic_cone",
             "vehicle.construction": "construction_vehicle"}


def detection_submission(tokens, recs, tables, rng, *, noise=0.0, fp=0, drop=0.0, wrong_attr=0.0):
    """A detection submission from GT: noisy centres/sizes/yaws/velocities, FPs, drops."""
    res = {t: [] for t in tokens}
    for r in recs:
        name = DETECTION.get(r["category_name"])
        if name is None or rng.random() < drop:
            continue
        p = np.array(r["translation"], float)
        p[:2] += rng.normal(0, noise, 2) if noise else 0.0
        yaw = 2 * np.arctan2(r["rotation"][3], r["rotation"][0]) + rng.normal(0, noise * 0.3)
        attr = tables.attribute[r["attribute_tokens"][0]] if r["attribute_tokens"] else ""
        if rng.random() < wrong_attr and attr:
            attr = "vehicle.stopped" if attr.startswith("vehicle") else attr
        v = tables.box_velocity(r)
        v = [0.0, 0.0] if not np.isfinite(v).all() else (np.array(v) + rng.normal(0, noise, 2)).tolist()
        res[r["sample_token"]].append(dict(
            sample_token=r["sample_token"], translation=p.tolist(),
            size=(np.array(r["size"]) * np.exp(rng.normal(0, noise * 0.1, 3))).tolist(), rotation=_yawq(yaw),
            velocity=v, detection_name=name, detection_score=float(rng.uniform(0.2, 1.0)), attribute_name=attr))
    for k in range(fp):
        tok = tokens[int(rng.integers(len(tokens)))]
        ref = res[tok][0]["translation"] if res[tok] else [1000.0, 600.0, 1.0]
        c = np.array(ref) + np.r_[rng.uniform(-20, 20, 2), 0]
        res[tok].append(dict(sample_token=tok, translation=c.tolist(), size=[1.9, 4.6, 1.7], rotation=[1, 0, 0, 0],
                             velocity=[0.0, 0.0], detection_name=["car", "pedestrian", "barrier"][k % 3],
                             detection_score=float(rng.uniform(0, 0.6)), attribute_name=""))
    return {"meta": {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False,
                     "use_external": False}, "results": res}
