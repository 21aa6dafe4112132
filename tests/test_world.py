"""The synthetic world: determinism, tracking difficulty actually present, table consistency,
and the official nuScenes devkit loading it and scoring its GT at AMOTA 1.0 (and NDS 1.0)."""
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from pfjax.classes import CAMERAS, TRACKING_CLASSES, category_to_detection_name

SPLITS = json.loads((Path(__file__).parents[1] / "pfjax" / "world" / "nuscenes_splits.json").read_text())
# sha256 (first 16 hex) of build_scene(3, "val", 1, ..., samples=6)'s arrays, written before the easy tier changed
DEFAULT_DIGEST, HARD_DIGEST = "1c396df5018a614a", "a36e2054c04f119d"


def _tables(root):
    return {p.stem: json.loads(p.read_text()) for p in (Path(root) / "v1.0-trainval").glob("*.json")}


def _tracks(tables):
    """instance token -> list of its annotations in prev/next order."""
    anns = {a["token"]: a for a in tables["sample_annotation"]}
    out = {}
    for inst in tables["instance"]:
        tok, seq = inst["first_annotation_token"], []
        while tok:
            seq.append(anns[tok])
            tok = anns[tok]["next"]
        out[inst["token"]] = seq
    return out


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + p.read_bytes())
    return h.hexdigest()


def test_deterministic(tmp_path):
    from pfjax.world import generate

    kw = dict(scenes=1, val_scenes=1, samples=4, seed=3, resolution=(96, 54), progress=False)
    a, b = generate(tmp_path / "a", **kw), generate(tmp_path / "b", **kw, workers=2)  # parallel == serial
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert a["annotations"] == b["annotations"] > 0
    generate(tmp_path / "c", **{**kw, "seed": 4})
    assert _digest(tmp_path / "c") != _digest(tmp_path / "a")


def test_tables_complete_and_consistent(tiny_world):
    root, version = tiny_world
    t = _tables(root)
    assert set(t) == {"category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose",
                      "log", "scene", "sample", "sample_data", "sample_annotation", "map"}
    assert len(t["category"]) == 23 and len(t["visibility"]) == 4
    samples = {s["token"]: s for s in t["sample"]}
    for sc in t["scene"]:  # sample chains cover the scene, time steps 0.5 s
        tok, n, last = sc["first_sample_token"], 0, None
        while tok:
            s = samples[tok]
            assert s["scene_token"] == sc["token"]
            if last is not None:
                assert s["timestamp"] - last == 500_000
            last, tok, n = s["timestamp"], s["next"], n + 1
        assert n == sc["nbr_samples"] == 10
    per_sample = {}
    for sd in t["sample_data"]:
        per_sample.setdefault(sd["sample_token"], set()).add(sd["filename"].split("/")[1])
        assert (root / sd["filename"]).is_file()
        assert sd["ego_pose_token"] == sd["token"] and sd["is_key_frame"]
    assert all(chs == set(CAMERAS) | {"LIDAR_TOP"} for chs in per_sample.values())
    assert len(per_sample) == len(samples)
    anns = {a["token"]: a for a in t["sample_annotation"]}
    for inst, seq in _tracks(t).items():
        i = next(x for x in t["instance"] if x["token"] == inst)
        assert len(seq) == i["nbr_annotations"] and seq[-1]["token"] == i["last_annotation_token"]
        assert all(a["instance_token"] == inst for a in seq)
        assert all(anns[b["prev"]] is a for a, b in zip(seq, seq[1:]))
        stamps = [samples[a["sample_token"]]["timestamp"] for a in seq]
        assert np.all(np.diff(stamps) == 500_000)  # one annotation per keyframe, no gaps
    for a in t["sample_annotation"]:
        assert np.isclose(np.linalg.norm(a["rotation"]), 1, atol=1e-6) and min(a["size"]) > 0
        assert len(a["attribute_tokens"]) <= 1 and a["visibility_token"] in "1234"
    assert json.loads((root / "splits.json").read_text()) == {
        "train": [s["name"] for s in t["scene"]][:2], "val": [s["name"] for s in t["scene"]][2:]}
    assert all(n in SPLITS["train"] for n in json.loads((root / "splits.json").read_text())["train"])
    assert all(n in SPLITS["val"] for n in json.loads((root / "splits.json").read_text())["val"])


def test_world_has_tracking_difficulty(tiny_world):
    """Occlusion episodes (0 points between visible frames), objects entering/leaving, many classes."""
    root, _ = tiny_world
    t = _tables(root)
    first = {sc["first_sample_token"] for sc in t["scene"]}
    last = {sc["last_sample_token"] for sc in t["scene"]}
    cats = {c["token"]: c["name"] for c in t["category"]}
    inst_cat = {i["token"]: cats[i["category_token"]] for i in t["instance"]}
    occluded = entering = leaving = 0
    for inst, seq in _tracks(t).items():
        pts = [a["num_lidar_pts"] for a in seq]
        vis = np.flatnonzero(pts)
        if len(vis) and any(p == 0 for p in pts[vis[0]:vis[-1]]):
            occluded += 1
        entering += seq[0]["sample_token"] not in first
        leaving += seq[-1]["sample_token"] not in last
    assert occluded >= 5 and entering >= 5 and leaving >= 5, (occluded, entering, leaving)
    classes = {category_to_detection_name(c) for c in inst_cat.values()}
    assert len(classes & set(TRACKING_CLASSES)) >= 5, classes
    assert {"barrier", "traffic_cone"} <= classes
    vis_tokens = {a["visibility_token"] for a in t["sample_annotation"]}
    assert vis_tokens == set("1234")
    zero = [a for a in t["sample_annotation"] if a["num_lidar_pts"] == 0]
    assert 0 < len(zero) < len(t["sample_annotation"])
    assert all(a["num_radar_pts"] == 0 for a in zero)
    attrs = {a["name"] for a in t["attribute"]}
    assert {"vehicle.moving", "vehicle.parked", "pedestrian.moving", "cycle.with_rider"} <= attrs


def test_zero_points_iff_no_pixel_drawn(tiny_world):
    """num_lidar_pts == 0 exactly when no camera shows a pixel of the object (re-rendered ids)."""
    from pfjax.world import render_ids

    root, _ = tiny_world
    t = _tables(root)
    sc = t["scene"][2]
    sample = next(s for s in t["sample"] if s["token"] == sc["first_sample_token"])
    sample = next(s for s in t["sample"] if s["token"] == sample["next"])  # frame 1
    seen = set()
    for ch in CAMERAS:
        seen |= set(render_ids(root, sc["name"], 1, ch)["instance_tokens"].values())
    anns = [a for a in t["sample_annotation"] if a["sample_token"] == sample["token"]]
    assert anns and seen
    for a in anns:
        assert (a["num_lidar_pts"] > 0) == (a["instance_token"] in seen), a


def test_rig_like_nuscenes():
    from pfjax.geometry import quaternion_yaw
    from pfjax.world.cameras import make_rig

    rig = make_rig(np.random.default_rng(0), (800, 450))
    lidar = rig["LIDAR_TOP"]
    assert abs(np.degrees(quaternion_yaw(lidar["rotation"])) + 90) < 1 and abs(lidar["translation"][2] - 1.84) < 0.05
    for ch in CAMERAS:
        k = rig[ch]["camera_intrinsic"]
        fov = np.degrees(2 * np.arctan(400 / k[0, 0]))
        assert abs(fov - (110 if ch == "CAM_BACK" else 70)) < 1
        axis = rig[ch]["sensor2ego"][:3, 2]  # optical axis in ego
        assert abs(axis[2]) < 0.02  # level


def test_cli(tmp_path, capsys):
    from pfjax.cli import main

    with pytest.raises(SystemExit):
        main(["world", "--out", str(tmp_path), "--resolution", "wide"])
    assert "resolution" in capsys.readouterr().err
    assert main(["world", "--out", str(tmp_path / "w"), "--scenes", "0", "--val-scenes", "0"]) == 2
    assert "at least one scene" in capsys.readouterr().err
    assert main(["world", "--out", str(tmp_path / "w"), "--scenes", "1", "--val-scenes", "0", "--samples", "2",
                 "--resolution", "64x36", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["scenes"] == 1 and summary["samples"] == 2 and summary["images"] == 12
    assert len(list((tmp_path / "w" / "samples" / "CAM_BACK").glob("*.jpg"))) == 2


DEVKIT_SCRIPT = r'''
import json, os, sys
from nuscenes import NuScenes
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.eval.detection.utils import category_to_detection_name
from nuscenes.eval.tracking.evaluate import TrackingEval
from nuscenes.eval.tracking.utils import category_to_tracking_name
from nuscenes.utils.data_classes import LidarPointCloud
from nuscenes.utils.splits import create_splits_scenes
dataroot, version, outdir = sys.argv[1:4]
nusc = NuScenes(version, dataroot, verbose=False)
val = set(create_splits_scenes()["val"])
results = {}
for sc in nusc.scene:
    if sc["name"] not in val:
        continue
    tok = sc["first_sample_token"]
    while tok:
        s = nusc.get("sample", tok)
        boxes = []
        for a in s["anns"]:
            ann = nusc.get("sample_annotation", a)
            name = category_to_tracking_name(ann["category_name"])
            if name is None or ann["num_lidar_pts"] + ann["num_radar_pts"] == 0:
                continue
            v = nusc.box_velocity(a)[:2]
            boxes.append(dict(sample_token=tok, translation=ann["translation"], size=ann["size"],
                              rotation=ann["rotation"], velocity=[0.0, 0.0] if any(x != x for x in v) else list(v),
                              tracking_id=ann["instance_token"], tracking_name=name, tracking_score=1.0))
        results[tok] = boxes
        tok = s["next"]
lidar_path = nusc.get_sample_data_path(nusc.sample[0]["data"]["LIDAR_TOP"])
pc = LidarPointCloud.from_file(lidar_path)
mask = nusc.map[0]["mask"].mask()
path = os.path.join(outdir, "gt_submission.json")
with open(path, "w") as f:
    json.dump(dict(meta=dict(use_camera=True, use_lidar=False, use_radar=False, use_map=False, use_external=False),
                   results=results), f)
ev = TrackingEval(config_factory("tracking_nips_2019"), path, "val", outdir, version, dataroot, verbose=False)
m = ev.evaluate()[0].serialize()
# detection: all 10 classes, attributes and velocities from the GT
attr = {a["token"]: a["name"] for a in nusc.attribute}
det = {}
for tok, boxes in results.items():
    det[tok] = []
    for a in nusc.get("sample", tok)["anns"]:
        ann = nusc.get("sample_annotation", a)
        name = category_to_detection_name(ann["category_name"])
        if name is None or ann["num_lidar_pts"] + ann["num_radar_pts"] == 0:
            continue
        v = nusc.box_velocity(a)[:2]
        det[tok].append(dict(sample_token=tok, translation=ann["translation"], size=ann["size"],
                             rotation=ann["rotation"], velocity=[0.0, 0.0] if any(x != x for x in v) else list(v),
                             detection_name=name, detection_score=1.0,
                             attribute_name=attr[ann["attribute_tokens"][0]] if ann["attribute_tokens"] else ""))
dpath = os.path.join(outdir, "gt_detection.json")
with open(dpath, "w") as f:
    json.dump(dict(meta=dict(use_camera=True, use_lidar=False, use_radar=False, use_map=False, use_external=False),
                   results=det), f)
dm = DetectionEval(nusc, config_factory("detection_cvpr_2019"), dpath, "val", outdir, verbose=False).evaluate()[0]
dm = dm.serialize()
print(json.dumps(dict(amota=m["amota"], per_class=m["label_metrics"]["amota"], samples=len(results),
                      boxes=sum(map(len, results.values())), lidar_points=pc.points.shape[1],
                      lidar_file_points=os.path.getsize(lidar_path) // 20, lidar_z=[float(pc.points[2].min()), float(pc.points[2].max())],
                      map_shape=list(mask.shape), mAP=dm["mean_ap"], NDS=dm["nd_score"], ap=dm["mean_dist_aps"])))
'''


def test_devkit_loads_world_and_scores_gt_at_amota_1(tiny_world, tmp_path):
    """TrackingEval (tracking_nips_2019) AMOTA 1.0 and DetectionEval (detection_cvpr_2019) NDS 1.0."""
    from pfjax.eval.devkit import run_devkit

    root, version = tiny_world
    proc = run_devkit(DEVKIT_SCRIPT, str(root), version, str(tmp_path))
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["samples"] == 20 and res["boxes"] > 50, res
    assert res["amota"] == pytest.approx(1.0), res
    scored = {k: v for k, v in res["per_class"].items() if v == v}  # NaN = class absent from val GT
    assert len(scored) >= 4 and all(v == pytest.approx(1.0) for v in scored.values()), res
    # the simulated 32-beam sweep, read by the devkit's own reader: every stored point, ground to roof height
    assert res["lidar_points"] == res["lidar_file_points"] > 5000, res
    assert -2.5 < res["lidar_z"][0] < -1.0 and res["lidar_z"][1] < 20.0, res
    assert min(res["map_shape"]) > 100
    assert res["mAP"] == pytest.approx(1.0) and res["NDS"] == pytest.approx(1.0), res  # all 10 classes present


def test_difficulty_knob_scales_density_occluders_and_range():
    from pfjax.world import build_scene

    easy, default, hard = (build_scene(0, "train", 0, "scene-0001", samples=4, difficulty=d)
                           for d in ("easy", "default", "hard"))
    assert len(hard.category) > 1.15 * len(default.category)
    assert len(hard.occ_center) > len(default.occ_center) > len(easy.occ_center)
    assert hard.annotation_range > default.annotation_range > easy.annotation_range
    assert hard.style["haze"] < default.style["haze"] < easy.style["haze"] == np.inf


def test_default_and_hard_scenarios_unchanged():
    """The easy tier's detection aids leave default and hard as they were (pinned digests of the
    scenario arrays, so earlier benchmark numbers stay comparable)."""
    from pfjax.world import build_scene

    digests = {}
    for d in ("default", "hard"):
        sc = build_scene(3, "val", 1, "scene-0003", samples=6, difficulty=d)
        assert sc.draw_range is None and not sc.style["front_marks"]
        h = hashlib.sha256()
        for a in (sc.center, sc.yaw, sc.wlh, sc.color, sc.occ_center, sc.occ_wlh, sc.ego_xy, np.array(sc.category)):
            h.update(np.ascontiguousarray(np.round(a, 6) if a.dtype.kind == "f" else a).tobytes())
        digests[d] = h.hexdigest()[:16]
    assert digests == {"default": DEFAULT_DIGEST, "hard": HARD_DIGEST}, digests


def test_easy_tier_eases_detection():
    """Class-coded colours, front marks, objects drawn only within their class range."""
    from pfjax.classes import CLASS_RANGE, category_to_detection_name
    from pfjax.world import build_scene, render_view
    from pfjax.world.scenario import CLASS_COLOURS

    sc = build_scene(0, "val", 0, "scene-0003", samples=4, difficulty="easy", resolution=(320, 180))
    assert sc.style["front_marks"] and np.isfinite(sc.style["sun"]).all()
    families = {c: np.asarray(v, float) for c, v in CLASS_COLOURS.items()}
    for cat, col in zip(sc.category, sc.color):   # each object's colour is nearest its own class's family
        nearest = min(families, key=lambda c: np.min(np.linalg.norm(families[c] - col, axis=1)))
        assert nearest == cat, (cat, col)
    assert np.array_equal(sc.draw_range, [CLASS_RANGE[category_to_detection_name(c)] for c in sc.category])
    dist = np.hypot(*(sc.center[2, :, :2] - sc.ego_xy[2]).T)
    far = np.flatnonzero(dist > sc.draw_range)
    assert len(far) > 5
    drawn = set()
    for ch in ("CAM_FRONT", "CAM_BACK", "CAM_FRONT_LEFT", "CAM_BACK_RIGHT"):
        drawn |= set((np.flatnonzero(render_view(sc, 2, ch)["visible_px"]) + 0).tolist())
    assert drawn and not drawn & set(far.tolist())


def test_easy_tier_keeps_the_tracking_problem(tmp_path):
    """The easy tier still asks for tracking (issue: all 7 classes, >= 15 scored boxes per keyframe,
    >= 25% of vehicles moving, walking and crossing pedestrians, occlusion episodes, ego stops and turns)."""
    from pfjax.world import generate
    from pfjax.world.stats import world_stats

    generate(tmp_path, scenes=0, val_scenes=3, samples=24, seed=7, resolution=(160, 90), difficulty="easy",
             progress=False)
    st = world_stats(tmp_path, "v1.0-trainval", "val")
    assert st["missing_tracking_classes"] == [], st
    assert st["boxes_per_keyframe"] >= 15 and st["min_boxes_per_keyframe"] >= 10, st
    assert st["moving_vehicle_fraction"] >= 0.25 and st["walking_pedestrian_fraction"] > 0.2, st
    assert st["crossing_pedestrians"] >= 1 and st["occlusion_episodes"] >= 3, st
    assert st["scenes_with_ego_stop"] >= 1 and st["scenes_with_ego_turn"] >= 1, st
