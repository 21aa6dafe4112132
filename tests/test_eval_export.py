"""Export round trip (GT -> LiDAR box code -> export -> the GT's global boxes) and forecasting metrics."""
from __future__ import annotations

import types

import numpy as np
import pytest

from pfjax.classes import CLASS_RANGE, DETECTION_CLASSES, TRACKING_CLASSES, category_to_detection_name
from pfjax.eval.export import detection_submission, tracking_submission
from pfjax.eval.forecasting import forecasting_metrics
from pfjax.eval.gt import Tables
from pfjax.geometry import encode_boxes, invert_transform, make_transform, quaternion_to_matrix, quaternion_yaw
from test_eval_helpers import make_world


def _scenes_from_tables(root, version, split="val"):
    """SceneData-like objects (sample_tokens, l2g, GT box code in LiDAR frames) built from the tables."""
    import json

    tb = Tables(root, version)
    table = lambda n: json.loads((root / version / f"{n}.json").read_text())
    sd = {r["sample_token"]: r for r in table("sample_data") if r["is_key_frame"]}
    calib = {r["token"]: r for r in table("calibrated_sensor")}
    pose = {r["token"]: r for r in table("ego_pose")}
    names = set(tb.split_scene_names(split))
    scenes, outputs, truth = [], [], []
    for sc in tb.scene:
        if sc["name"] not in names:
            continue
        tokens = tb.scene_sample_chain(sc["token"])
        l2g = []
        for t in tokens:
            c, p = calib[sd[t]["calibrated_sensor_token"]], pose[sd[t]["ego_pose_token"]]
            l2g.append(make_transform(p["translation"], p["rotation"]) @ make_transform(c["translation"], c["rotation"]))
        l2g = np.array(l2g)
        G = max(len(tb.anns[t]) for t in tokens)
        boxes, labels, ids, valid = np.zeros((len(tokens), G, 10)), -np.ones((len(tokens), G), int), \
            -np.ones((len(tokens), G), int), np.zeros((len(tokens), G), bool)
        inst = {}
        for ti, t in enumerate(tokens):
            g2l = invert_transform(l2g[ti])
            for gi, a in enumerate(tb.anns[t]):
                name = category_to_detection_name(a["category_name"])
                if name is None:
                    continue
                c = g2l[:3, :3] @ np.array(a["translation"]) + g2l[:3, 3]
                r = g2l[:3, :3] @ quaternion_to_matrix(np.array(a["rotation"]))
                v = tb.box_velocity(a)
                v = np.zeros(2) if not np.isfinite(v).all() else (g2l[:3, :3] @ np.r_[v, 0.0])[:2]
                boxes[ti, gi] = encode_boxes(c, np.array(a["size"]), np.arctan2(r[1, 0], r[0, 0]), v)
                labels[ti, gi], valid[ti, gi] = DETECTION_CLASSES.index(name), True
                ids[ti, gi] = inst.setdefault(a["instance_token"], len(inst))
                truth.append((t, a, name, v, float(np.hypot(c[0], c[1]))))
        scenes.append(types.SimpleNamespace(name=sc["name"], sample_tokens=tokens, l2g=l2g))
        outputs.append(dict(boxes=boxes.astype(np.float32), scores=np.full(labels.shape, 0.5, np.float32),
                            labels=labels, ids=ids, valid=valid, forecast=np.zeros(labels.shape + (6, 2))))
    return tb, scenes, outputs, truth


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root, version = make_world(tmp_path_factory.mktemp("eval_export"), n_val=2, samples=5, objects=16, seed=4)
    tb, scenes, outputs, truth = _scenes_from_tables(root, version)
    return root, version, tb, scenes, outputs, truth


@pytest.mark.parametrize("task", ["tracking", "detection"])
def test_export_round_trip(exported, task):
    """Every kept box equals its GT annotation in global coordinates; exactly the right boxes are kept."""
    root, version, tb, scenes, outputs, truth = exported
    sub = (tracking_submission if task == "tracking" else detection_submission)(scenes, outputs)
    assert set(sub["results"]) == {t for s in scenes for t in s.sample_tokens}
    got = {}
    for tok, bs in sub["results"].items():
        for b in bs:
            got.setdefault(tok, []).append(b)
    n_expected = 0
    for tok, a, name, v, radius in truth:
        keep = radius <= CLASS_RANGE[name] and (task == "detection" or name in TRACKING_CLASSES)
        n_expected += keep
        match = [b for b in got.get(tok, []) if np.allclose(b["translation"], a["translation"], atol=1e-4)]
        assert len(match) == int(keep), (name, radius)
        if not keep:
            continue
        b = match[0]
        assert b[f"{task}_name"] == name
        np.testing.assert_allclose(b["size"], a["size"], rtol=1e-5)
        q, qa = np.array(b["rotation"]), np.array(a["rotation"])
        assert min(np.abs(q - qa).max(), np.abs(q + qa).max()) < 1e-5
        gv = tb.box_velocity(a)
        np.testing.assert_allclose(b["velocity"], gv if np.isfinite(gv).all() else [0, 0], atol=1e-4)
    assert sum(len(v) for v in sub["results"].values()) == n_expected


def test_export_evaluates(exported):
    """An exported GT submission passes validation and scores high (its zero-point boxes are FPs)."""
    from pfjax.eval.tracking import evaluate_tracking

    root, version, tb, scenes, outputs, truth = exported
    s = evaluate_tracking(root, version, "val", tracking_submission(scenes, outputs))
    assert s["recall"] > 0.9 and s["ids"] == 0


def test_export_filters_ids_with_boxes():
    """Invalid boxes, boxes without ids (tracking), far boxes and non-tracking classes go, ids with them."""
    scene = types.SimpleNamespace(sample_tokens=["s0"], l2g=np.eye(4)[None])
    boxes = np.zeros((1, 5, 10), np.float32)
    boxes[0, :, 0] = [1, 2, 3, 60, 4]
    boxes[0, :, 7] = 1.0
    out = dict(boxes=boxes, scores=np.array([[0.9, 0.8, 0.7, 0.6, 0.5]]), labels=np.array([[0, 0, 5, 0, 8]]),
               ids=np.array([[7, -1, 3, 4, 9]]), valid=np.array([[True, True, True, True, False]]))
    res = tracking_submission([scene], [out])["results"]["s0"]
    assert [(b["tracking_id"], b["translation"][0]) for b in res] == [("7", 1.0)]
    det = detection_submission([scene], [out])["results"]["s0"]
    assert [b["translation"][0] for b in det] == [1.0, 2.0, 3.0]


def test_forecasting_metrics():
    """Exact forecasts score 0; the constant-velocity baseline is exact for constant motion and is
    off by the acceleration term otherwise; unmatched and short-future boxes do not count."""
    T, G, F = 6, 3, 8
    ts = np.arange(T) * 0.5
    v = np.array([[2.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    acc = np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    gt_boxes = np.zeros((T, G, 10), np.float32)
    fut = np.zeros((T, G, F, 2), np.float32)
    fmask = np.zeros((T, G, F), bool)
    for t in range(T):
        for k in range(F):
            dt = 0.5 * (k + 1)
            fut[t, :, k] = v * dt + 0.5 * acc * dt ** 2 + gt_boxes[t, :, :2]
        fmask[t] = True
    fmask[:, 2, -1] = False  # object 2 has a short future: never scored
    gt_boxes[..., 8:10] = v
    scene = types.SimpleNamespace(timestamp=ts, gt_boxes=gt_boxes, gt_future=fut,
                                  gt_future_mask=fmask, gt_mask=np.ones((T, G), bool),
                                  gt_labels=np.array([[0, 8, 7]] * T))
    out = dict(boxes=gt_boxes.copy(), labels=np.array([[0, 8, 7]] * T), ids=np.array([[1, 2, 3]] * T),
               valid=np.ones((T, G), bool), forecast=fut.copy(), scores=np.ones((T, G)))
    m = forecasting_metrics([scene], [out])
    assert m["num_pairs"] == 2 * T and m["ade"] == 0 and m["fde"] == 0 and m["cv_fde"] < 1e-6
    fmask[:, 2, -1] = True
    out["forecast"][:, 0] += 1.0  # 1 m off in x and y at every step for object 0
    m = forecasting_metrics([scene], [out])
    assert m["num_pairs"] == 3 * T
    np.testing.assert_allclose(m["ade"], np.sqrt(2) / 3, rtol=1e-6)
    np.testing.assert_allclose(m["cv_fde"], 0.5 * 0.5 * 4.0 ** 2 / 3, rtol=1e-5)
    out["boxes"][:, :, 0] += 5.0  # beyond the 2 m match: nothing counts
    assert forecasting_metrics([scene], [out])["num_pairs"] == 0


def test_export_round_trip_loader(tmp_path):
    """The loader's SceneData GT (LiDAR box code) exported equals the annotations' global boxes."""
    from pfjax.data import LoaderConfig, load_scenes
    from pfjax.world import generate

    generate(tmp_path, scenes=0, val_scenes=1, samples=4, seed=5, resolution=(64, 36), progress=False)
    scenes = load_scenes(tmp_path, "v1.0-trainval", "val", LoaderConfig(final_size=(64, 32), cache=False),
                         progress=False)
    tb = Tables(tmp_path, "v1.0-trainval")
    outputs, expected = [], 0
    for s in scenes:
        ids = np.where(s.gt_mask, s.gt_ids, -1)
        outputs.append(dict(boxes=s.gt_boxes, scores=np.ones(s.gt_mask.shape), labels=s.gt_labels, ids=ids,
                            valid=s.gt_mask))
    sub = detection_submission(scenes, outputs)
    for s in scenes:
        for t, tok in enumerate(s.sample_tokens):
            got = sub["results"][tok]
            for g in np.flatnonzero(s.gt_mask[t]):
                a = tb.anns_by_token[s.gt_tokens[t, g]]
                name = DETECTION_CLASSES[s.gt_labels[t, g]]
                if np.hypot(*s.gt_boxes[t, g, :2]) > CLASS_RANGE[name]:
                    continue
                expected += 1
                b = min(got, key=lambda b: np.linalg.norm(np.subtract(b["translation"], a["translation"])))
                np.testing.assert_allclose(b["translation"], a["translation"], atol=2e-3)  # float32 box code
                np.testing.assert_allclose(b["size"], a["size"], rtol=1e-4)
                # the LiDAR frame is tilted against the ground: the box keeps its yaw, as mmdet3d's export
                dyaw = quaternion_yaw(np.array(b["rotation"])) - quaternion_yaw(np.array(a["rotation"]))
                assert abs((dyaw + np.pi) % (2 * np.pi) - np.pi) < 1e-4
                assert b["detection_name"] == name
    assert expected > 0 and expected == sum(len(v) for v in sub["results"].values())
