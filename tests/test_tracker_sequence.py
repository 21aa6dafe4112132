"""The model inside the tracker: masking, permutation equivariance, scan == loop, vmap ==
loop, one trace per sequence, soak (tiny config, synthetic frames)."""
import resource

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfjax import tracker
from pfjax.tracker import sequence
from pftrack_helpers import jitted_forward, lively_params, random_frames, tiny_cfg

CFG = tiny_cfg()
M, K = CFG.model.num_queries, CFG.tracker.num_slots
T = 8  # every scan in this file has this length: one compile


# Positions are compared in pc_range-normalised units (metres / 102.4 for x, y; / 8 for z):
# a box centre is sigmoid(.) * 102.4 m, so 1 float32 ulp of the sigmoid is ~1e-5 m, and vmap /
# scan reorder reductions at that level. Everything else is compared absolutely.
_BOX = np.array([102.4, 102.4, 1, 1, 8.0, 1, 1, 1, 1, 1])
SCALE = {"boxes": _BOX, "box": _BOX, "refined_boxes": _BOX, "forecast": 102.4, "motion": 102.4}


def assert_close(name, x, y, atol=1e-5, rtol=1e-6):
    s = SCALE.get(name, 1.0)
    np.testing.assert_allclose(np.asarray(x) / s, np.asarray(y) / s, atol=atol, rtol=rtol, err_msg=name)


def _max_diff(a, b):
    """max |a - b| over all leaves of two dicts, positions normalised (see SCALE)."""
    return max(float(np.max(np.abs(np.asarray(a[k], np.float64) - np.asarray(b[k], np.float64))
                            / SCALE.get(k, 1.0), initial=0.0))
               for k in a)


@pytest.fixture(scope="module")
def params():
    return lively_params(CFG)


@pytest.fixture(scope="module")
def frames():
    return random_frames(CFG, T, seed=1)


def traced_at_most_once(run, jitted):
    """``run()`` with ``sequence.step`` wrapped in ``chex.assert_max_traces(n=1)`` and the cache of ``jitted``
    (the jit ``run`` goes through) emptied first, so ``run`` compiles afresh and a second trace of ``step`` raises."""
    jitted.clear_cache()
    chex.clear_trace_counter()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sequence, "step", chex.assert_max_traces(sequence.step, n=1))
        return run()


@pytest.fixture(scope="module")
def scan_run(params, frames):
    state, outputs = traced_at_most_once(lambda: tracker.track_sequence(params, CFG, frames), sequence._track_sequence)
    return state, jax.device_get(outputs)


def test_scan_equals_loop_and_step_traced_once(params, frames, scan_run):
    state_s, out_s = scan_run                     # one trace of step for the whole sequence
    state_l, out_l = traced_at_most_once(lambda: tracker.track_loop(params, CFG, frames),
                                          sequence.jit_step)   # once for T frames
    assert out_s["valid"].any(), "tiny run produced no tracks; the test would be vacuous"
    assert _max_diff(out_s, out_l) < 1e-5
    np.testing.assert_array_equal(out_s["ids"], out_l["ids"])
    live = np.asarray(state_s.live)
    np.testing.assert_array_equal(live, np.asarray(state_l.live))
    fields = ["feat", "ref", "box", "score", "ids", "motion", "misses", "queue_feat"]
    assert _max_diff({f: np.asarray(getattr(state_s, f))[live] for f in fields},
                     {f: np.asarray(getattr(state_l, f))[live] for f in fields}) < 1e-5
    # a second call with the same shapes does not retrace
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sequence, "step", chex.assert_max_traces(sequence.step, n=0))
        tracker.track_sequence(params, CFG, frames)


def test_vmap_equals_loop_over_scenes(params, frames, scan_run):
    other = random_frames(CFG, T, seed=2)
    stacked = jax.tree_util.tree_map(lambda a, b: np.stack([a, b]), frames, other)
    _, out_v = tracker.track_scenes(params, CFG, stacked)
    out_v = jax.device_get(out_v)
    _, out_l2 = tracker.track_loop(params, CFG, other)
    assert _max_diff({k: v[0] for k, v in out_v.items()}, scan_run[1]) < 1e-5
    assert _max_diff({k: v[1] for k, v in out_v.items()}, out_l2) < 1e-5


def _state_after(params, frames, n):
    """The state after n frames, with every third slot then killed (dead slots with real content)."""
    state = tracker.init_state(CFG)
    for t in range(n):
        state, _ = tracker.jit_step(params, CFG, state, jax.tree_util.tree_map(lambda x: x[t], frames),
                                    jax.random.PRNGKey(0))
    return state.replace(live=state.live & (jnp.arange(K) % 3 != 0))


def _garbage(state, seed, nan=True):
    rng = np.random.default_rng(seed)
    dead = ~np.asarray(state.live)

    def g(x):
        x = np.asarray(x).copy()
        m = dead.reshape(dead.shape + (1,) * (x.ndim - 1))
        m = np.broadcast_to(m, x.shape)
        if x.dtype == bool:
            junk = rng.random(x.shape) > 0.5
        elif np.issubdtype(x.dtype, np.integer):
            junk = rng.integers(-5, 1000, x.shape).astype(x.dtype)
        else:
            junk = (rng.normal(size=x.shape) * 1e3).astype(x.dtype)
            if nan:
                junk[..., :1] = np.nan
        return jnp.asarray(np.where(m, junk, x))

    fields = ["feat", "ref", "box", "logits", "score", "label", "ids", "misses", "extended",
              "motion", "queue_feat", "queue_mask"]
    return state.replace(**{f: g(getattr(state, f)) for f in fields})


def test_garbage_in_dead_slots_changes_no_live_output(params, frames):
    state = _state_after(params, frames, 5)
    live = np.asarray(state.live)
    assert live.any() and (~live).any(), "need both live and dead slots"
    dirty = _garbage(state, 0)
    frame = jax.tree_util.tree_map(lambda x: x[5], frames)
    # frame_forward: every output row of a valid query is unchanged
    fwd = jitted_forward(CFG)
    a, _ = fwd(params, state, frame)
    b, _ = fwd(params, dirty, frame)
    valid = np.asarray(a.valid)
    for name in ["refined_logits", "refined_boxes", "motion", "features", "decoded_features", "queue_feat"]:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert_close(name, x[valid], y[valid])
        assert np.isfinite(y[valid]).all(), name
    assert_close("cls_logits", np.asarray(a.cls_logits)[:, valid], np.asarray(b.cls_logits)[:, valid])
    # a whole step: same outputs, same live tracks
    sa, oa = tracker.jit_step(params, CFG, state, frame, jax.random.PRNGKey(0))
    sb, ob = tracker.jit_step(params, CFG, dirty, frame, jax.random.PRNGKey(0))
    assert _max_diff(jax.device_get(oa), jax.device_get(ob)) < 1e-5
    lv = np.asarray(sa.live)
    np.testing.assert_array_equal(lv, np.asarray(sb.live))
    for f in ["feat", "ref", "box", "score", "ids", "motion"]:
        assert_close(f, np.asarray(getattr(sa, f))[lv], np.asarray(getattr(sb, f))[lv])


def test_slot_permutation_equivariance(params, frames):
    """Cross-object attention (and the decoder's self-attention) see live slots as a set:
    permuting the K slots permutes the slot outputs and leaves the fresh queries unchanged."""
    state = _state_after(params, frames, 5)
    assert int(np.asarray(state.live).sum()) >= 2
    perm = np.random.default_rng(0).permutation(K)
    permuted = jax.tree_util.tree_map(
        lambda x: x[perm] if (x.ndim >= 1 and x.shape[0] == K) else x, state)
    frame = jax.tree_util.tree_map(lambda x: x[5], frames)
    fwd = jitted_forward(CFG)
    a, _ = fwd(params, state, frame)
    b, _ = fwd(params, permuted, frame)
    live = np.asarray(state.live)
    for name in ["refined_logits", "refined_boxes", "motion", "features"]:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert_close(name, x[:M], y[:M])
        xs, ys = x[M:], y[M:]
        assert_close(name, xs[perm][live[perm]], ys[live[perm]])


def _rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def test_soak_2000_frames_finite_unique_ids_flat_memory(params):
    chunk, n_chunks = T, 2000 // T
    state = tracker.init_state(CFG)
    frames = random_frames(CFG, chunk, seed=1, ego_speed=2.0)
    looks = [frames["images"], random_frames(CFG, chunk, seed=2)["images"]]
    assert 2000 // T * T == 2000
    rss = []
    births = 0
    for c in range(n_chunks):
        # new random images per chunk; the same shapes -> no recompile
        # alternate two looks: on seed 1 objects are born, on seed 2 they fade and die
        frames["images"] = looks[c % 2]
        state, out = tracker.track_sequence(params, CFG, frames, state=state)
        out = jax.device_get(out)
        for name in ["boxes", "scores", "forecast"]:
            assert np.isfinite(out[name]).all()
        for t in range(chunk):
            ids = out["ids"][t][out["valid"][t]]
            assert len(ids) == len(set(ids.tolist()))
        live_ids = np.asarray(state.ids)[np.asarray(state.live)]
        assert len(live_ids) == len(set(live_ids.tolist())) and (live_ids >= 0).all()
        assert jax.tree_util.tree_reduce(
            lambda a, x: a and bool(np.isfinite(np.asarray(x, np.float64)).all()), state, True)
        if c % 25 == 0:
            rss.append(_rss_mb())
    assert int(state.frame_index) == chunk * n_chunks
    assert int(state.next_id) > K, "soak should churn through more tracks than slots"
    assert rss[-1] - rss[2] < 50.0, rss
