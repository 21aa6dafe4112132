"""Tracking-by-detection baselines (pfjax/baselines): geometry, Kalman step, association, end to end."""
import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from pfjax.baselines import TRACKERS, make_factory, run_baseline
from pfjax.baselines.boxes import bev_corners, bev_giou, clip_polygon, convex_hull, iou_3d, polygon_area
from pfjax.baselines.common import frame_dets
from pfjax.baselines.kalman import KalmanBox, wrap
from pfjax.baselines.simpletrack import SimpleTracker
from pfjax.geometry import yaw_to_quaternion

VERSION = "v1.0-trainval"


def box(x, y, yaw=0.0, w=2.0, l=2.0, z=0.0, h=2.0):
    return np.array([x, y, z, yaw, w, l, h], dtype=float)


# --- geometry -------------------------------------------------------------------------------
def test_giou_analytic_cases():
    a = box(0, 0)
    assert bev_giou(a, a) == pytest.approx(1.0)
    assert bev_giou(box(0, 0, yaw=0.3, w=1.5, l=4), box(0, 0, yaw=0.3 + np.pi, w=1.5, l=4)) == pytest.approx(1.0)
    assert bev_giou(a, box(0, 0, yaw=np.pi / 2)) == pytest.approx(1.0)  # a square turned 90 deg
    assert bev_giou(a, box(1, 0)) == pytest.approx(2 / 6)  # inter 2, union 6, hull 6
    assert bev_giou(a, box(3, 0)) == pytest.approx(-(10 - 8) / 10)  # disjoint: hull 10, union 8
    # offset on both axes: inter 1, union 7, hull = 3x3 minus two unit right triangles = 8
    assert bev_giou(a, box(1, 1)) == pytest.approx(1 / 7 - 1 / 8)
    far = bev_giou(box(0, 0, w=1, l=1), box(1000, 3, w=1, l=1))
    assert -1.0 < far < -0.99


def test_giou_matches_rasterised_reference():
    rng = np.random.default_rng(0)
    for _ in range(6):
        a = box(*rng.uniform(-1, 1, 2), yaw=rng.uniform(-np.pi, np.pi), w=rng.uniform(1, 3), l=rng.uniform(1, 5))
        b = box(*rng.uniform(-1, 1, 2), yaw=rng.uniform(-np.pi, np.pi), w=rng.uniform(1, 3), l=rng.uniform(1, 5))
        xs = np.linspace(-5, 5, 801)
        gx, gy = np.meshgrid(xs, xs)
        pts = np.stack([gx.ravel(), gy.ravel()], 1)

        def inside(bx):
            c, s = np.cos(bx[3]), np.sin(bx[3])
            d = pts - bx[:2]
            u, v = d @ np.array([c, s]), d @ np.array([-s, c])
            return (np.abs(u) <= bx[5] / 2) & (np.abs(v) <= bx[4] / 2)

        cell = (xs[1] - xs[0]) ** 2
        inter = (inside(a) & inside(b)).sum() * cell
        pa, pb = bev_corners(a[0], a[1], a[3], a[4], a[5]), bev_corners(b[0], b[1], b[3], b[4], b[5])
        assert polygon_area(clip_polygon(pa, pb)) == pytest.approx(inter, abs=0.05)
        hull = ConvexHull(np.concatenate([pa, pb])).volume
        assert polygon_area(convex_hull(np.concatenate([pa, pb]))) == pytest.approx(hull, rel=1e-9)
        union = a[4] * a[5] + b[4] * b[5] - inter
        assert bev_giou(a, b) == pytest.approx(inter / union - (hull - union) / hull, abs=0.01)


def test_iou_3d():
    assert iou_3d(box(0, 0), box(0, 0)) == pytest.approx(1.0)
    assert iou_3d(box(0, 0), box(1, 0)) == pytest.approx(4 / 12)
    assert iou_3d(box(0, 0), box(0, 0, z=1.0)) == pytest.approx(4 / 12)
    assert iou_3d(box(0, 0), box(5, 0)) == 0.0


# --- Kalman ---------------------------------------------------------------------------------
def test_kalman_one_step_matches_hand_computation():
    z0 = np.array([1.0, 2.0, 0.5, 0.1, 1.8, 4.5, 1.6])
    kf = KalmanBox(z0, vel=[3.0, -1.0], p0=10.0, vel_var0=5.0, q=1.0, q_vel=0.01, r=1.0)
    dt = 0.5
    x = np.r_[z0, 3.0, -1.0, 0.0]
    P = np.diag([10.0] * 7 + [5.0] * 3)
    F = np.eye(10)
    for i in range(3):
        F[i, 7 + i] = dt
    Q = np.diag([1.0] * 7 + [0.01] * 3)
    x, P = F @ x, F @ P @ F.T + Q
    kf.predict(dt)
    np.testing.assert_allclose(kf.x, x, rtol=1e-12)
    np.testing.assert_allclose(kf.P, P, rtol=1e-12)
    z = np.array([2.7, 1.4, 0.55, 0.15, 1.9, 4.4, 1.6])
    Hm = np.hstack([np.eye(7), np.zeros((7, 3))])
    S = Hm @ P @ Hm.T + np.eye(7)
    K = P @ Hm.T @ np.linalg.inv(S)
    x = x + K @ (z - Hm @ x)
    P = (np.eye(10) - K @ Hm) @ P
    kf.update(z)
    np.testing.assert_allclose(kf.x, x, rtol=1e-10)
    np.testing.assert_allclose(kf.P, P, rtol=1e-10)
    # a backwards-facing measurement is turned round (AB3DMOT), not averaged through 90 degrees
    kf2 = KalmanBox(z0)
    kf2.update(np.r_[z0[:3], z0[3] + np.pi, z0[4:]])
    assert wrap(kf2.x[3] - z0[3]) == pytest.approx(0.0, abs=1e-12)


# --- association ----------------------------------------------------------------------------
def line_frame(k, score=0.9, dt=0.5, speed=10.0, name="car"):
    """A car driving along +x at ``speed`` m/s plus a parked one 8 m to the side."""
    boxes = []
    for x, y, v in ((speed * dt * k, 0.0, speed), (20.0, 8.0, 0.0)):
        boxes.append({"translation": [x, y, 0.8], "size": [1.9, 4.6, 1.6],
                      "rotation": yaw_to_quaternion(0.0).tolist(), "velocity": [v, 0.0],
                      "detection_name": name, "detection_score": score})
    return frame_dets(boxes)


@pytest.mark.parametrize("name", TRACKERS)
def test_straight_line_keeps_one_id(name):
    factory, _ = make_factory(name, 0.5)
    trk = factory()
    ids = []
    for k in range(20):
        out = trk.step(line_frame(k), 0.5 * k)
        assert len(out) == 2
        ids.append(tuple(o["id"] for o in sorted(out, key=lambda o: o["box"][1])))
    assert len(set(ids)) == 1
    if name != "greedy":  # the Kalman velocity converges to the truth
        mover = [o for o in out if o["box"][1] < 4][0]
        assert mover["vel"][0] == pytest.approx(10.0, abs=0.5)


@pytest.mark.parametrize("gap, same_id", [(1, True), (2, True), (3, False)])
def test_greedy_max_age_counts_as_centerpoints(gap, same_id):
    """CenterPoint's pub_tracker: age 1 when matched, +1 per missed frame, kept while age < max_age; so at
    max_age 3 a track survives 2 missed frames, and the moving car keeps its id across a gap of 2 frames
    (carried by the offset stored at its last detection), not of 3."""
    from pfjax.baselines.greedy import GreedyTracker

    trk = GreedyTracker(max_age=3)
    first = trk.step(line_frame(0), 0.0)
    for k in range(1, gap + 1):   # the cars are not detected: nothing is output, the tracks are carried
        assert trk.step(frame_dets([]), 0.5 * k) == []
    again = trk.step(line_frame(gap + 1), 0.5 * (gap + 1))
    ids = [sorted(o["id"] for o in out) for out in (first, again)]
    assert (ids[0] == ids[1]) == same_id


def test_two_stage_low_score_extends_but_never_starts():
    st = SimpleTracker(score_threshold=0.5, low_threshold=0.1, max_age=1)
    assert st.step(line_frame(0, score=0.3), 0.0) == [] and st.tracks == []
    st.reset()
    out0 = st.step(line_frame(0, score=0.9), 0.0)
    ids0 = {o["id"] for o in out0}
    for k in range(1, 6):  # longer than max_age: only the low-score detections keep the tracks alive
        out = st.step(line_frame(k, score=0.3), 0.5 * k)
        assert {o["id"] for o in out} == ids0
        assert all(o["score"] == pytest.approx(0.3) for o in out)
    assert len(st.tracks) == 2 and all(t.hits == 1 for t in st.tracks)
    # without the second stage (low threshold above the scores) the tracks die
    st2 = SimpleTracker(score_threshold=0.5, low_threshold=0.4, max_age=1)
    st2.step(line_frame(0, score=0.9), 0.0)
    for k in range(1, 4):
        assert st2.step(line_frame(k, score=0.3), 0.5 * k) == []
    assert st2.tracks == []


# --- end to end on tiny_world ---------------------------------------------------------------
def gt_detections(tables, split, noise=0.0, drop=0.0, fp=0, seed=0):
    from pfjax.eval.gt import category_to_tracking_name
    rng = np.random.default_rng(seed)
    out = {}
    for tok in tables.split_sample_tokens(split):
        boxes = []
        for a in tables.anns[tok]:
            name = category_to_tracking_name(a["category_name"])
            # (the devkit drops GT boxes no LiDAR or radar point hits: a detection of one is a false positive)
            if name is None or a["num_lidar_pts"] + a["num_radar_pts"] == 0 or rng.random() < drop:
                continue
            v = np.asarray(tables.box_velocity(a))
            v = v if np.all(np.isfinite(v)) else np.zeros(2)
            t = np.asarray(a["translation"], float) + np.r_[rng.normal(0, noise, 2), 0.0]
            boxes.append({"sample_token": tok, "translation": t.tolist(), "size": a["size"], "rotation": a["rotation"],
                          "velocity": v.tolist(), "detection_name": name, "detection_score": 0.9, "attribute_name": ""})
        ego = tables.ego_translation[tok]
        for _ in range(fp):
            boxes.append({"sample_token": tok, "translation": [ego[0] + rng.uniform(-30, 30), ego[1] + rng.uniform(-30, 30),
                                                               ego[2]], "size": [1.9, 4.6, 1.6], "rotation": [1, 0, 0, 0],
                          "velocity": [0.0, 0.0], "detection_name": "car", "detection_score": 0.15,
                          "attribute_name": ""})
        out[tok] = boxes
    return {"meta": {"use_camera": True}, "results": out}


@pytest.fixture(scope="module")
def world(tiny_world):
    from pfjax.eval.gt import Tables
    dataroot, version = tiny_world
    return dataroot, version, Tables(dataroot, version)


@pytest.mark.parametrize("name", TRACKERS)
def test_trackers_on_tiny_world(world, name, capsys):
    from pfjax.eval.tracking import evaluate_tracking
    from pfjax.eval.validate import parse_results
    dataroot, version, tables = world
    tokens = tables.split_sample_tokens("val")
    amotas = []
    for cfg in ({}, {"noise": 0.2, "drop": 0.1, "fp": 2}):
        dets = gt_detections(tables, "val", **cfg)
        res = run_baseline(name, dataroot, version, "val", dets, score_threshold=0.5, tables=tables)
        parse_results(json.loads(json.dumps(res)), tokens, "tracking")  # validation (raises on problems)
        for tok, boxes in res["results"].items():
            assert len({b["tracking_id"] for b in boxes}) == len(boxes)
        s = evaluate_tracking(dataroot, version, "val", res, tables=tables)
        amotas.append(s["amota"])
        with capsys.disabled():
            print(f"\n[baselines] {name} {cfg or 'perfect'}: AMOTA {s['amota']:.3f} IDS {s['ids']:.0f} "
                  f"recall {s['recall']:.3f}")
    assert amotas[0] > 0.99   # perfect detections of what the devkit scores
    assert 0.5 < amotas[1] <= amotas[0] + 0.02


def test_tune_and_cli(world, tmp_path, capsys):
    from pfjax.baselines.__main__ import main
    from pfjax.baselines.tune import tune_threshold
    dataroot, version, tables = world
    dets = gt_detections(tables, "train", noise=0.2, drop=0.1, fp=2)
    dets["results"].update(gt_detections(tables, "val", noise=0.2, drop=0.1, fp=2, seed=1)["results"])
    best, table = tune_threshold("greedy", dataroot, version, "train", dets, (0.0, 0.5), tables=tables)
    assert best in (0.0, 0.5) and len(table) == 2 and all(np.isfinite(a) for _, a, _ in table)
    det_path, out = tmp_path / "det.json", tmp_path / "trk.json"
    det_path.write_text(json.dumps(dets))
    rc = main(["--tracker", "simpletrack", "--dataroot", str(dataroot), "--version", version, "--split", "val",
               "--detections", str(det_path), "--out", str(out), "--tune-split", "train", "--thresholds", "0.2,0.5"])
    assert rc == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert json.loads(line)["amota"] > 0.5
    assert set(json.loads(out.read_text())["results"]) == set(tables.split_sample_tokens("val"))
    assert main(["--tracker", "kalman", "--dataroot", str(tmp_path / "nope"), "--split", "val",
                 "--detections", str(det_path), "--out", str(out)]) == 2
