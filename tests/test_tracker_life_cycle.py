"""Life cycle, propagation and overflow, scripted through the life-cycle functions with
controlled scores (no model compute): docs/METHOD.md §4-5, paper Alg. B."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfjax import geometry, tracker
from pfjax.models.heads import denormalize_centre, normalize_centre
from pftrack_helpers import logit, tiny_cfg, zero_outputs

CFG = tiny_cfg()
M, K = CFG.model.num_queries, CFG.tracker.num_slots
F = CFG.model.fut_len
IDENTITY = dict(prev2cur=np.eye(4, dtype=np.float32), timestamp=np.float32(0.0))


def make_outputs(cfg=CFG, dets=(), tracks=(), base_p=0.05):
    """dets / tracks: (index, p, centre xyz, per-step motion xy, cls) -> FrameOutputs."""
    out = zero_outputs(cfg)
    Q = out.refined_logits.shape[0]
    logits = np.full((Q, 10), logit(base_p), np.float32)
    boxes = np.zeros((Q, 10), np.float32)
    boxes[:, 7] = 1.0
    motion = np.zeros((Q, cfg.model.fut_len, 2), np.float32)
    for offset, items in ((0, dets), (M, tracks)):
        for item in items:
            i, p, centre, step = item[:4]
            cls = item[4] if len(item) > 4 else 0
            q = offset + i
            logits[q, cls] = logit(p)
            boxes[q, [0, 1, 4]] = centre
            motion[q] = step
    ref = normalize_centre(jnp.asarray(boxes[:, [0, 1, 4]]), cfg.model.pc_range)
    return out.replace(refined_logits=jnp.asarray(logits), refined_boxes=jnp.asarray(boxes),
                       motion=jnp.asarray(motion), refined_ref=ref, valid=out.valid.at[:cfg.model.num_queries].set(True),
                       features=jnp.asarray(np.random.default_rng(0).normal(size=out.features.shape), jnp.float32),
                       queue_mask=jnp.ones_like(out.queue_mask))


@functools.partial(jax.jit, static_argnums=0)
def _run_frame(cfg, state, out, frame):
    state = tracker.propagate(cfg, state, frame)
    state, aux = tracker.life_cycle(cfg, state, out)
    return state, tracker.emit(cfg, state), aux


def run_frame(cfg, state, out, frame=IDENTITY):
    return _run_frame(cfg, state, out, frame)


propagate = jax.jit(tracker.propagate, static_argnums=0)


def valid_rows(outputs):
    v = np.asarray(outputs["valid"])
    return {k: np.asarray(x)[v] for k, x in outputs.items()}


emit = jax.jit(tracker.emit, static_argnums=0)


def test_track_extension_keeps_id_moves_along_forecast_then_dies():
    cfg = CFG
    hide_extended = tiny_cfg(emit_extended=False)
    max_age = cfg.tracker.max_age
    state = tracker.init_state(cfg)
    # frame 0: a confident fresh query -> birth, id 0
    state, outs, _ = run_frame(cfg, state, make_outputs(cfg, dets=[(3, 0.9, (10.0, 0.0, 0.0), (1.0, 0.0))]))
    rows = valid_rows(outs)
    assert rows["ids"].tolist() == [0]
    np.testing.assert_allclose(rows["forecast"][0, :, 0], 10.0 + np.arange(1, F + 1))
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    # frames 1 .. max_age-1: low score (0.3 < record 0.4) -> extended along the stored forecast
    for t in range(1, max_age):
        state, outs, aux = run_frame(cfg, state, make_outputs(cfg, tracks=[(slot, 0.3, (50.0, 50.0, 0.0), (9.0, 9.0))]))
        assert bool(state.live[slot]) and int(state.ids[slot]) == 0 and int(state.misses[slot]) == t
        np.testing.assert_allclose(float(state.box[slot, 0]), 10.0 + t, atol=1e-5)   # moved along forecast
        np.testing.assert_allclose(float(state.box[slot, 1]), 0.0, atol=1e-5)        # ignored the noisy box
        rows = valid_rows(outs)
        assert rows["ids"].tolist() == [0] and rows["scores"][0] == pytest.approx(0.3)
        np.testing.assert_allclose(rows["boxes"][0, 0], 10.0 + t, atol=1e-5)
        np.testing.assert_allclose(rows["forecast"][0, 0, 0], 10.0 + t + 1, atol=1e-5)
        assert valid_rows(emit(hide_extended, state))["ids"].size == 0   # emit_extended=False
    # frame max_age: one more miss -> dies
    state, outs, aux = run_frame(cfg, state, make_outputs(cfg, tracks=[(slot, 0.3, (0.0, 0.0, 0.0), (0.0, 0.0))]))
    assert not bool(np.asarray(state.live).any()) and valid_rows(outs)["ids"].size == 0
    # the object reappears: a new id
    state, outs, _ = run_frame(cfg, state, make_outputs(cfg, dets=[(0, 0.9, (10.0 + max_age + 1, 0, 0), (1.0, 0.0))]))
    assert valid_rows(outs)["ids"].tolist() == [1]


def test_confident_frame_resets_extension_and_commits():
    cfg = CFG
    state = tracker.init_state(cfg)
    state, _, _ = run_frame(cfg, state, make_outputs(dets=[(0, 0.9, (5.0, 5.0, 0.0), (1.0, 0.0))]))
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    state, _, _ = run_frame(cfg, state, make_outputs(tracks=[(slot, 0.1, (0.0, 0.0, 0.0), (0.0, 0.0))]))
    assert int(state.misses[slot]) == 1 and bool(state.extended[slot])
    state, outs, _ = run_frame(cfg, state, make_outputs(tracks=[(slot, 0.8, (7.5, 5.0, 0.0), (0.0, 1.0))]))
    assert int(state.misses[slot]) == 0 and not bool(state.extended[slot]) and int(state.ids[slot]) == 0
    np.testing.assert_allclose(np.asarray(state.box[slot, :2]), [7.5, 5.0], atol=1e-5)
    np.testing.assert_allclose(valid_rows(outs)["forecast"][0, :, 1], 5.0 + np.arange(1, F + 1), atol=1e-5)


def test_no_extension_dies_after_max_age_taking_noisy_boxes():
    cfg = tiny_cfg(extension=False)
    state = tracker.init_state(cfg)
    state, _, _ = run_frame(cfg, state, make_outputs(cfg, dets=[(0, 0.9, (5.0, 5.0, 0.0), (1.0, 0.0))]))
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    for t in range(1, cfg.tracker.max_age):
        state, _, _ = run_frame(cfg, state, make_outputs(cfg, tracks=[(slot, 0.3, (2.0 * t, 0.0, 0.0), (0.0, 0.0))]))
        assert bool(state.live[slot]) and int(state.misses[slot]) == t
        np.testing.assert_allclose(float(state.box[slot, 0]), 2.0 * t, atol=1e-5)
    state, _, _ = run_frame(cfg, state, make_outputs(cfg, tracks=[(slot, 0.3, (0.0, 0.0, 0.0), (0.0, 0.0))]))
    assert not bool(state.live[slot])


def test_class_filter_removes_non_tracking_class_and_blocks_births():
    state = tracker.init_state(CFG)
    # barrier (class 5) is not a tracking class: no birth
    state, outs, _ = run_frame(CFG, state, make_outputs(dets=[(0, 0.9, (5.0, 0.0, 0.0), (0.0, 0.0), 5),
                                                              (1, 0.9, (9.0, 0.0, 0.0), (0.0, 0.0), 0)]))
    assert int(np.asarray(state.live).sum()) == 1
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    state, outs, _ = run_frame(CFG, state, make_outputs(tracks=[(slot, 0.9, (9.0, 0.0, 0.0), (0.0, 0.0), 9)]))
    assert not bool(np.asarray(state.live).any())


def test_ego_motion_static_object_keeps_global_position():
    cfg = CFG
    rng = np.random.default_rng(0)
    T = 12
    # ego path: driving and turning; l2g_t
    l2g, x, y, yaw = [], 0.0, 0.0, 0.3
    for t in range(T):
        l2g.append(geometry.make_transform(np.array([x + 1000.0, y - 500.0, 1.8]), geometry.yaw_to_quaternion(yaw)))
        x += 4.0 * np.cos(yaw)
        y += 4.0 * np.sin(yaw)
        yaw += rng.normal(0, 0.1)
    l2g = np.asarray(l2g)
    g_obj = np.array([1020.0, -490.0, 1.0])       # static object, global
    g_yaw = 0.7
    p0 = geometry.transform_points(geometry.invert_transform(l2g[0]), g_obj[None])[0]
    yaw0 = g_yaw - 0.3
    state = tracker.init_state(cfg)
    out = make_outputs(dets=[(0, 0.9, tuple(p0), (0.0, 0.0))])
    box = out.refined_boxes.at[0, 6].set(np.sin(yaw0)).at[0, 7].set(np.cos(yaw0))
    state, _, _ = run_frame(cfg, state, out.replace(refined_boxes=box))
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    for t in range(1, T):
        prev2cur = (geometry.invert_transform(l2g[t]) @ l2g[t - 1]).astype(np.float32)
        state = propagate(cfg, state, dict(prev2cur=prev2cur, timestamp=np.float32(0.5 * t)))
        c = np.asarray(state.box[slot, [0, 1, 4]], np.float64)
        g = geometry.transform_points(l2g[t], c[None])[0]
        np.testing.assert_allclose(g, g_obj, atol=2e-3)
        ref_m = np.asarray(denormalize_centre(state.ref[slot], cfg.model.pc_range))
        np.testing.assert_allclose(ref_m, c, atol=2e-3)
        yaw_l = np.arctan2(float(state.box[slot, 6]), float(state.box[slot, 7]))
        ego_yaw = np.arctan2(l2g[t][1, 0], l2g[t][0, 0])
        np.testing.assert_allclose(np.cos(yaw_l + ego_yaw - g_yaw), 1.0, atol=1e-4)


def test_overflow_keeps_highest_scoring_sets_flag_and_spares_other_slots():
    cfg = CFG
    state = tracker.init_state(cfg)
    n_live = 5
    state, _, _ = run_frame(cfg, state, make_outputs(
        dets=[(i, 0.9, (float(i), 1.0, 0.0), (0.0, 0.0)) for i in range(n_live)]))
    assert not bool(state.overflow)
    live_slots = np.flatnonzero(np.asarray(state.live))
    old_ids = np.asarray(state.ids)[live_slots]
    free = K - n_live
    n_cand = free + 4
    cand_scores = np.linspace(0.45, 0.95, n_cand)
    np.random.default_rng(1).shuffle(cand_scores)
    dets = [(i, float(cand_scores[i]), (20.0 + i, -3.0, 0.0), (0.0, 0.0)) for i in range(n_cand)]
    tracks = [(int(k), 0.8, (float(j) + 0.5, 1.0, 0.0), (0.1, 0.0)) for j, k in enumerate(live_slots)]
    out = make_outputs(dets=dets, tracks=tracks)
    new, _, aux = run_frame(cfg, state, out)
    assert bool(new.overflow) and bool(aux["overflow"])
    assert bool(np.asarray(new.live).all())
    # the old tracks: same ids, content = their own outputs
    np.testing.assert_array_equal(np.asarray(new.ids)[live_slots], old_ids)
    for k in live_slots:
        np.testing.assert_allclose(np.asarray(new.box[k]), np.asarray(out.refined_boxes[M + k]), atol=1e-6)
        np.testing.assert_allclose(np.asarray(new.feat[k]), np.asarray(out.features[M + k]), atol=1e-6)
    # births: exactly the `free` highest-scoring candidates
    born = np.setdiff1d(np.arange(K), live_slots)
    born_x = sorted(np.asarray(new.box)[born, 0] - 20.0)
    expect = sorted(np.argsort(-cand_scores)[:free])
    np.testing.assert_allclose(born_x, expect, atol=1e-5)
    ids = np.asarray(new.ids)
    assert len(set(ids.tolist())) == K and int(new.next_id) == n_live + free
    # the flag is sticky
    new2, _, _ = run_frame(cfg, new, make_outputs(tracks=[(int(k), 0.8, (0, 0, 0), (0, 0)) for k in range(K)]))
    assert bool(new2.overflow)


def test_write_tracks_training_interface_and_gradients():
    """Training's use: explicit slot sources; gradients reach features and ref points, not motion."""
    cfg = CFG
    out = make_outputs(dets=[(2, 0.9, (3.0, 4.0, 0.0), (1.0, 0.0))])
    state = tracker.init_state(cfg)
    source = jnp.full((K,), -1, jnp.int32).at[4].set(2)

    def loss(features, motion):
        o = out.replace(features=features, motion=motion)
        s = tracker.write_tracks(state, o, source, new_track=source >= 0)
        s = tracker.propagate(cfg, s, IDENTITY)
        return jnp.sum(s.feat[4]) + jnp.sum(s.ref[4]) + jnp.sum(s.motion)

    gf, gm = jax.jit(jax.grad(loss, argnums=(0, 1)))(out.features, out.motion)
    assert float(jnp.abs(gf[2]).sum()) > 0 and float(jnp.abs(gm).sum()) == 0
    s = tracker.write_tracks(state, out, source, new_track=source >= 0)
    assert np.asarray(s.ids).tolist() == [-1] * 4 + [0] + [-1] * (K - 5) and int(s.next_id) == 1


def test_track_propagated_out_of_range_dies():
    cfg = CFG
    state = tracker.init_state(cfg)
    state, _, _ = run_frame(cfg, state, make_outputs(dets=[(0, 0.9, (-50.0, 0.0, 0.0), (0.0, 0.0))]))
    assert int(np.asarray(state.live).sum()) == 1
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    move = np.eye(4, dtype=np.float32)
    move[0, 3] = -3.0                                    # ego drove 3 m forward: object now at -53 m
    state, outs, aux = run_frame(cfg, state, make_outputs(tracks=[(slot, 0.9, (-51.0, 0.0, 0.0), (0.0, 0.0))]),
                                 dict(prev2cur=move, timestamp=np.float32(0.5)))
    assert not bool(np.asarray(state.live).any()) and int(aux["deaths"]) == 1


def test_birth_needs_score_strictly_above_record_threshold_but_exact_threshold_is_confident():
    """docs/METHOD.md §5.1: a detection query is born at refined score > 0.4; §4.3: a live track is
    extended only when its score is *below* 0.4 (0.4 itself is a confident frame)."""
    thr = CFG.tracker.record_threshold
    out = make_outputs(dets=[(0, thr, (5.0, 0.0, 0.0), (0.0, 0.0)), (1, 0.9, (9.0, 0.0, 0.0), (0.0, 0.0))])
    assert float(out.scores[0]) == np.float32(thr)         # exactly at the threshold (float32)
    state, _, aux = run_frame(CFG, tracker.init_state(CFG), out)
    assert int(aux["births"]) == 1 and int(np.asarray(state.live).sum()) == 1
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    np.testing.assert_allclose(float(state.box[slot, 0]), 9.0, atol=1e-5)
    state, _, _ = run_frame(CFG, state, make_outputs(tracks=[(slot, thr, (9.5, 0.0, 0.0), (0.0, 0.0))]))
    assert bool(state.live[slot]) and not bool(state.extended[slot]) and int(state.misses[slot]) == 0
    np.testing.assert_allclose(float(state.box[slot, 0]), 9.5, atol=1e-5)   # committed


def test_birth_threshold_moves_births_only():
    """``tracker.birth_threshold``: fresh queries are born above it, while a live track's confident / extended
    decision still reads record_threshold."""
    cfg = tiny_cfg(record_threshold=0.4, birth_threshold=0.2)
    out = make_outputs(cfg, dets=[(0, 0.3, (5.0, 0.0, 0.0), (0.0, 0.0)), (1, 0.15, (9.0, 0.0, 0.0), (0.0, 0.0))])
    state, _, aux = run_frame(cfg, tracker.init_state(cfg), out)
    assert int(aux["births"]) == 1                           # 0.3 > 0.2 is born, 0.15 is not
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    np.testing.assert_allclose(float(state.box[slot, 0]), 5.0, atol=1e-5)
    state, _, _ = run_frame(cfg, state, make_outputs(cfg, tracks=[(slot, 0.3, (5.5, 0.0, 0.0), (0.0, 0.0))]))
    assert bool(state.extended[slot]) and int(state.misses[slot]) == 1   # 0.3 < record 0.4: extended
    _, _, aux = run_frame(tiny_cfg(record_threshold=0.4), tracker.init_state(CFG), out)
    assert int(aux["births"]) == 0                           # without it: born above 0.4 only
    with pytest.raises(ValueError, match="birth_threshold"):
        tiny_cfg(birth_threshold=1.5)


def test_no_extension_low_score_non_tracking_class_is_removed():
    """docs/METHOD.md §5.2: a track whose argmax class leaves the 7 tracking classes is removed, also
    when (extension off) a low-score frame's noisy outputs are taken."""
    cfg = tiny_cfg(extension=False)
    state, _, _ = run_frame(cfg, tracker.init_state(cfg), make_outputs(cfg, dets=[(0, 0.9, (5.0, 5.0, 0.0), (0.0, 0.0))]))
    slot = int(np.flatnonzero(np.asarray(state.live))[0])
    # low score, tracking class: kept (noisy outputs taken)
    state, _, _ = run_frame(cfg, state, make_outputs(cfg, tracks=[(slot, 0.3, (6.0, 5.0, 0.0), (0.0, 0.0), 0)]))
    assert bool(state.live[slot]) and int(state.misses[slot]) == 1
    # low score, argmax barrier (class 5): removed
    state, _, aux = run_frame(cfg, state, make_outputs(cfg, tracks=[(slot, 0.3, (6.0, 5.0, 0.0), (0.0, 0.0), 5)]))
    assert not bool(np.asarray(state.live).any()) and int(aux["deaths"]) == 1


def test_birth_nms_drops_births_on_a_live_track_and_worse_duplicates():
    """tracker.birth_nms: a fresh query within its class's radius of a live track, or of a better birth of its
    class, is not born; another class at the same place is; without the option every confident one is."""
    plain = tiny_cfg(nms_radius=(2.0,) * 10)
    nms = tiny_cfg(nms_radius=(2.0,) * 10, birth_nms=True)
    with pytest.raises(ValueError, match="birth_nms"):
        tiny_cfg(birth_nms=True)
    births = {}
    for name, cfg in (("plain", plain), ("nms", nms)):
        state, _, _ = run_frame(cfg, tracker.init_state(cfg), make_outputs(cfg, dets=[(3, 0.9, (10.0, 0.0, 0.0), (0.0, 0.0))]))
        slot = int(np.flatnonzero(np.asarray(state.live))[0])
        dets = [(5, 0.8, (10.5, 0.0, 0.0), (0.0, 0.0)),        # on the live track
                (6, 0.7, (20.0, 0.0, 0.0), (0.0, 0.0)),        # kept
                (7, 0.6, (21.0, 0.0, 0.0), (0.0, 0.0)),        # duplicate of 6
                (8, 0.6, (21.0, 0.0, 0.0), (0.0, 0.0), 1),     # another class
                (9, 0.6, (23.0, 0.0, 0.0), (0.0, 0.0))]        # 3 m from 6: kept
        out = make_outputs(cfg, dets=dets, tracks=[(slot, 0.9, (10.0, 0.0, 0.0), (0.0, 0.0))])
        state, _, aux = run_frame(cfg, state, out)
        births[name] = int(aux["births"])
        assert bool(state.live[slot]) and int(state.ids[slot]) == 0
    assert births == {"plain": 5, "nms": 3}


def test_unduplicated_births_equals_a_float64_loop():
    from pfjax.tracker.life_cycle import unduplicated_births

    rng = np.random.default_rng(0)
    m, k, radius = 40, 12, tuple(float(r) for r in rng.uniform(0.5, 3.0, 10))
    for trial in range(5):
        cand, score = rng.random(m) < 0.7, rng.random(m)
        centre, label = rng.uniform(-8, 8, (m, 2)), rng.integers(0, 3, m)
        live, tc, tl = rng.random(k) < 0.6, rng.uniform(-8, 8, (k, 2)), rng.integers(0, 3, k)
        got = np.asarray(unduplicated_births(jnp.asarray(cand), jnp.asarray(score, jnp.float32),
                                             jnp.asarray(centre, jnp.float32), jnp.asarray(label), jnp.asarray(live),
                                             jnp.asarray(tc, jnp.float32), jnp.asarray(tl), radius))
        want, kept = np.zeros(m, bool), []
        for i in sorted(np.flatnonzero(cand), key=lambda i: -score[i]):
            r = radius[label[i]]
            on_track = any(live[j] and tl[j] == label[i] and np.hypot(*(centre[i] - tc[j])) < r for j in range(k))
            dup = any(label[j] == label[i] and np.hypot(*(centre[i] - centre[j])) < r for j in kept)
            if not (on_track or dup):
                want[i] = True
                kept.append(i)
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")
