"""The f1 detector alone (pfjax.tracker.detect_sequence): shapes, agreement with a per-frame
loop of frame_forward, frame-order independence, a valid detection submission (tiny config)."""
import jax
import numpy as np
import pytest

from pfjax import tracker
from pfjax import models
from pftrack_helpers import jitted_forward, random_frames, tiny_cfg, zero_outputs

CFG = tiny_cfg()
M = CFG.model.num_queries
T = 10  # = the tiny_world scenes' length: one compile of the scan for the whole file
KEYS = {"boxes", "scores", "labels", "ids", "forecast", "valid"}
_BOX = np.array([102.4, 102.4, 8.0, 1, 1, 1, 1, 1, 1, 1])   # positions compared in pc_range units


@pytest.fixture(scope="module")
def params():
    return models.init(jax.random.PRNGKey(0), CFG)


@pytest.fixture(scope="module")
def frames():
    return random_frames(CFG, T, seed=3)


@pytest.fixture(scope="module")
def dets(params, frames):
    return jax.device_get(tracker.detect_sequence(params, CFG, frames))


def _close(a, b, name, scale=1.0):
    np.testing.assert_allclose(np.asarray(a) / scale, np.asarray(b) / scale, atol=2e-5, rtol=1e-5, err_msg=name)


def test_shapes_and_validity(dets):
    F = CFG.model.fut_len
    K = 300                                           # default k_det > M: the tail is padding
    assert set(dets) == KEYS
    assert dets["boxes"].shape == (T, K, 10) and dets["forecast"].shape == (T, K, F, 2)
    for k in ("scores", "labels", "ids", "valid"):
        assert dets[k].shape == (T, K), k
    assert dets["labels"].dtype == np.int32 and dets["ids"].dtype == np.int32 and dets["valid"].dtype == bool
    assert dets["valid"][:, :M].all() and not dets["valid"][:, M:].any()
    assert (dets["ids"] == -1).all()
    v = dets["valid"]
    assert ((dets["labels"][v] >= 0) & (dets["labels"][v] < CFG.model.num_classes)).all()
    assert np.isfinite(dets["boxes"]).all() and np.isfinite(dets["forecast"]).all()
    s = dets["scores"][:, :M]
    assert (np.diff(s, axis=1) <= 0).all() and ((s > 0) & (s < 1)).all()   # sorted, probabilities
    assert (dets["scores"][:, M:] == 0).all()


def test_select_keeps_every_class_and_ignores_track_slots():
    """On scripted outputs: top-k of the M fresh queries over all 10 classes; slots never enter."""
    from pfjax.tracker.detect import select
    rng = np.random.default_rng(0)
    out = zero_outputs(CFG)
    Q = out.refined_logits.shape[0]
    logits = rng.normal(0, 2, (Q, 10)).astype(np.float32)
    logits[M:] = 50.0                               # confident track slots: must not appear
    motion = rng.normal(0, 1, out.motion.shape).astype(np.float32)
    boxes = rng.normal(0, 10, (Q, 10)).astype(np.float32)
    out = out.replace(refined_logits=logits, motion=motion, refined_boxes=boxes)
    det = jax.device_get(select(CFG, out, k_det=M - 3))
    score = 1 / (1 + np.exp(-logits[:M].max(-1)))
    order = np.argsort(-score)[:M - 3]
    _close(det["scores"], score[order], "scores")
    np.testing.assert_array_equal(det["labels"], logits[:M].argmax(-1)[order])
    assert len(np.unique(det["labels"])) >= 5 and det["valid"].all() and (det["ids"] == -1).all()
    _close(det["forecast"], boxes[order, None, :2] + np.cumsum(motion[order], 1), "forecast", 102.4)


def test_equals_per_frame_loop_of_frame_forward(params, frames, dets):
    fwd = jitted_forward(CFG)
    for t in range(T):
        frame = jax.tree_util.tree_map(lambda x: x[t], frames)
        out, _ = fwd(params, tracker.init_state(CFG), frame)
        s = np.asarray(out.scores[:M])
        idx = np.argsort(-s, kind="stable")
        boxes = np.asarray(out.refined_boxes[:M])[idx]
        _close(dets["scores"][t, :M], s[idx], "scores")
        np.testing.assert_array_equal(dets["labels"][t, :M], np.asarray(out.labels[:M])[idx])
        _close(dets["boxes"][t, :M], boxes, "boxes", _BOX)
        forecast = boxes[:, None, :2] + np.cumsum(np.asarray(out.motion[:M])[idx], axis=1)
        _close(dets["forecast"][t, :M], forecast, "forecast", 102.4)


def test_frame_order_and_ego_motion_do_not_matter(params, frames, dets):
    perm = np.random.default_rng(0).permutation(T)
    shuffled = {k: v[perm] for k, v in frames.items()}
    # an empty state has nothing to propagate: prev2cur / timestamp are never read
    shuffled["prev2cur"] = np.tile(np.eye(4, dtype=np.float32), (T, 1, 1))
    shuffled["prev2cur"][:, 0, 3] = 7.0
    shuffled["timestamp"] = np.zeros(T, np.float32)
    out = jax.device_get(tracker.detect_sequence(params, CFG, shuffled))
    for k in KEYS:
        scale = _BOX if k == "boxes" else (102.4 if k == "forecast" else 1.0)
        _close(out[k], dets[k][perm], k, scale)


def test_vmap_mode_and_small_k(params, frames, dets):
    out = jax.device_get(tracker.detect_sequence(params, CFG, frames, mode="vmap"))
    for k in KEYS:
        scale = _BOX if k == "boxes" else (102.4 if k == "forecast" else 1.0)
        _close(out[k], dets[k], k, scale)
    few = jax.device_get(tracker.detect_sequence(params, CFG, frames, k_det=5))
    assert few["boxes"].shape == (T, 5, 10) and few["valid"].all()
    _close(few["scores"], dets["scores"][:, :5], "scores")
    with pytest.raises(ValueError):
        tracker.detect_sequence(params, CFG, frames, mode="loop")


def test_detection_submission_is_valid(tiny_world, params):
    from pfjax.classes import CAMERAS
    from pfjax.data import LoaderConfig, load_scenes
    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.export import detection_submission
    from pfjax.eval.gt import Tables
    from pfjax.eval.validate import parse_results

    root, version = tiny_world
    scenes = load_scenes(root, version, "val", LoaderConfig(final_size=tuple(CFG.model.image_size),
                                                            cameras=CAMERAS[:CFG.model.num_cameras]), progress=False)
    assert all(s.num_frames == T for s in scenes)
    outputs = [jax.device_get(tracker.detect_sequence(params, CFG, s.frames())) for s in scenes]
    sub = detection_submission(scenes, outputs)
    tables = Tables(root, version)
    tokens = tables.split_sample_tokens("val")
    parsed = parse_results(sub, tokens, "detection")      # raises DatasetError on any problem
    assert set(parsed) == set(tokens)
    assert sum(len(v) for v in parsed.values()) > 0
    assert all(len(v) <= M for v in sub["results"].values())
    summary = evaluate_detection(root, version, "val", sub, tables=tables)
    assert 0.0 <= summary["mean_ap"] <= 1.0 and 0.0 <= summary["nd_score"] <= 1.0


def _greedy_nms(xy, labels, valid, radius):
    """Reference: CenterPoint's circle NMS as a plain loop over boxes, best first."""
    kept = []
    for i in range(len(xy)):
        if valid[i] and all(labels[j] != labels[i] or np.hypot(*(xy[i] - xy[j])) >= radius[labels[i]] for j in kept):
            kept.append(i)
    return np.isin(np.arange(len(xy)), kept)


def test_circle_nms_equals_greedy_loop():
    from pfjax.tracker.nms import circle_nms
    rng = np.random.default_rng(1)
    radius = (3.0,) * 5 + (2.0,) * 5
    for trial in range(5):
        n = 60
        xy = rng.uniform(-8, 8, (n, 2)).astype(np.float32)           # crowded: chains of suppression
        labels = rng.integers(0, 10 if trial else 2, n).astype(np.int32)
        valid = rng.random(n) > 0.1
        got = np.asarray(circle_nms(xy, labels, valid, radius))
        want = _greedy_nms(xy, labels, valid, radius)
        np.testing.assert_array_equal(got, want)
        assert want.sum() < valid.sum()                                # something was suppressed


def test_select_applies_nms_radius():
    """tracker.nms_radius drops the lower-scored of two same-class boxes closer than the radius, and only those."""
    from pfjax.tracker.detect import select
    out = zero_outputs(CFG)
    Q = out.refined_logits.shape[0]
    logits = np.full((Q, 10), -20.0, np.float32)
    logits[:4, 0] = [3.0, 2.0, 1.0, 0.5]              # four cars, best first
    logits[4, 1] = 2.5                                # a truck on top of the best car
    boxes = np.zeros((Q, 10), np.float32)
    boxes[:, :2] = 50.0 + 10.0 * np.arange(Q)[:, None]    # the rest far apart
    boxes[:5, :2] = [[0, 0], [1, 0], [5, 0], [5.5, 0], [0, 0.5]]
    out = out.replace(refined_logits=logits, refined_boxes=boxes)
    plain = jax.device_get(select(CFG, out, k_det=8))
    assert plain["valid"].all()
    det = jax.device_get(select(CFG.replace(tracker=CFG.tracker.replace(nms_radius=(2.0,) * 10)), out, k_det=8))
    kept = {tuple(b[:2]) for b, v in zip(det["boxes"], det["valid"]) if v}
    assert (1.0, 0.0) not in kept and (5.5, 0.0) not in kept       # the weaker car of each close pair
    assert {(0.0, 0.0), (5.0, 0.0), (0.0, 0.5)} <= kept             # the truck is another class
    assert det["valid"].sum() == 6


def test_nms_radius_is_checked():
    with pytest.raises(ValueError, match="nms_radius"):
        CFG.tracker.replace(nms_radius=(1.0, 2.0))
