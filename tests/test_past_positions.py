"""model.past_positions / history_smoothing / velocity_from_past (docs/METHOD.md §9.10): the query queue's past
centres carried in the tracker state (moved by the ego motion, not by the forecast; aged by the frames' time), embedded
into cross-frame attention and the motion head (zero-initialised: the model starts as without it), the refined centre
smoothed over them (starts as the mean of the carried history; learns to follow a walker) and the refined velocity
moved towards their least-squares slope (starts as the refined one; learns the walkers' from their steps)."""
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from pfjax import models, tracker
from pfjax.models.past_reasoning import HistorySmoothing, PastVelocity, past_slope
from pftrack_helpers import random_frames, scan_equals_loop, tiny_cfg

CFG = tiny_cfg(past_positions=True, history_smoothing=True, velocity_from_past=True)


def frame_at(frames, t):
    return jax.tree_util.tree_map(lambda x: x[t], frames)


def test_state_keeps_centres_and_ages_only_with_the_option():
    m = CFG.model
    state = tracker.init_state(CFG)
    assert state.queue_xyz.shape == (CFG.tracker.num_slots, m.hist_len, 3)
    assert state.queue_age.shape == (CFG.tracker.num_slots, m.hist_len)
    off = tracker.init_state(tiny_cfg())
    assert off.queue_xyz is None and off.queue_age is None
    params = models.init(jax.random.PRNGKey(0), CFG)
    parts = {"past_position_embedding", "history_smoothing", "past_velocity"}
    assert parts <= set(params) and not parts & set(models.init(jax.random.PRNGKey(0), tiny_cfg()))


def test_ego_motion_moves_the_past_centres_the_forecast_does_not_and_they_age():
    """Against a float64 reference: prev2cur applied to every entry; a forecast step leaves them; real entries age
    by the frames' time difference, padding stays at 0."""
    rng = np.random.default_rng(0)
    K, H = CFG.tracker.num_slots, CFG.model.hist_len
    frames = random_frames(CFG, 2, seed=5)
    xyz = rng.uniform(-30, 30, (K, H, 3)).astype(np.float32)
    mask = rng.random((K, H)) < 0.6
    age = np.where(mask, rng.uniform(0, 2, (K, H)), 0).astype(np.float32)
    state = tracker.init_state(CFG).replace(
        queue_xyz=jnp.asarray(xyz), queue_age=jnp.asarray(age), queue_mask=jnp.asarray(mask),
        motion=jnp.asarray(rng.normal(0, 2, (K, CFG.model.fut_len, 2)), jnp.float32), timestamp=jnp.float32(0.5))
    frame = dict(frame_at(frames, 1), timestamp=np.float32(1.25))
    moved = tracker.propagate(CFG, state, frame)
    m = np.asarray(frame["prev2cur"], np.float64)
    want = np.einsum("ij,khj->khi", m[:3, :3], xyz.astype(np.float64)) + m[:3, 3]
    np.testing.assert_allclose(np.asarray(moved.queue_xyz), want, atol=1e-4)
    np.testing.assert_allclose(np.asarray(moved.queue_age), np.where(mask, age + 0.75, 0.0), atol=1e-6)


def _fit(loss, params, steps=300):
    """``steps`` Adam steps (lr 1e-2) on ``loss(params)`` -> the params."""
    tx = optax.adam(1e-2)
    opt = tx.init(params)

    @jax.jit
    def step(prm, o):
        updates, o = tx.update(jax.grad(loss)(prm), o, prm)
        return optax.apply_updates(prm, updates), o

    for _ in range(steps):
        params, opt = step(params, opt)
    return params


def _smoothing_inputs(seed, q=6, p=3):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-20, 20, (q, 3)).astype(np.float32)
    velocity = rng.normal(0, 2, (q, 2)).astype(np.float32)
    past = rng.uniform(-20, 20, (q, p, 3)).astype(np.float32)
    age = rng.uniform(0.5, 2.0, (q, p)).astype(np.float32)
    mask = rng.random((q, p)) < 0.6
    mask[0] = False                                   # a fresh query: no history
    feat = rng.normal(0, 1, (q, 16)).astype(np.float32)
    return centre, velocity, feat, past, age, mask


def test_smoothing_starts_at_the_mean_of_the_history_carried_by_the_velocity():
    centre, velocity, feat, past, age, mask = _smoothing_inputs(1)
    module = HistorySmoothing()
    params = module.init(jax.random.PRNGKey(0), centre, velocity, feat, past, age, mask)
    got, w = module.apply(params, centre, velocity, feat, past, age, mask)
    carried = past.astype(np.float64).copy()
    carried[..., :2] += velocity[:, None].astype(np.float64) * age[..., None]
    for q in range(centre.shape[0]):
        points = np.concatenate([carried[q][mask[q]], centre[q][None].astype(np.float64)])
        np.testing.assert_allclose(np.asarray(got[q]), points.mean(0), atol=1e-4)
    np.testing.assert_allclose(np.asarray(got[0]), centre[0], atol=1e-6)          # no history: its own centre
    # learned weights: a convex combination of the real entries only
    params = jax.tree.map(lambda x: x + 0.3 * jax.random.normal(jax.random.PRNGKey(1), x.shape), params)
    _, w = module.apply(params, centre, velocity, feat, past, age, mask)
    w = np.asarray(w)
    np.testing.assert_allclose(w.sum(-1), 1.0, atol=1e-6)
    assert (w[:, :-1][~mask] == 0).all() and (w > 0).sum() > mask.sum()


def test_smoothing_learns_to_follow_a_walker_whose_velocity_reads_zero():
    """Half the objects stand, half walk at 1.5 m/s, all read at 0 m/s (one frame cannot tell them apart), each
    frame's centre measured with 0.5 m of noise. The mean of the history (the start) lags the walkers; its own
    frame alone is noisy for the standing ones; the weights learned from the residuals beat both."""
    rng = np.random.default_rng(0)
    n, p = 512, 3
    walking = rng.random(n) < 0.5
    heading = rng.uniform(0, 2 * np.pi, n)
    v = np.where(walking, 1.5, 0.0)[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    age = np.tile(np.array([1.5, 1.0, 0.5], np.float32), (n, 1))
    true_now = np.zeros((n, 3))
    true_past = np.zeros((n, p, 3))
    true_past[..., :2] = -v[:, None] * age[..., None]
    noise = lambda *s: rng.normal(0, 0.5, s) * np.array([1, 1, 0])   # noqa: E731
    inputs = (jnp.asarray(true_now + noise(n, 3), jnp.float32), jnp.zeros((n, 2)), jnp.zeros((n, 16)),
              jnp.asarray(true_past + noise(n, p, 3), jnp.float32), jnp.asarray(age), jnp.ones((n, p), bool))
    module = HistorySmoothing()
    params = module.init(jax.random.PRNGKey(0), *inputs)

    def loss(prm):
        centre, _ = module.apply(prm, *inputs)
        return jnp.abs(centre[:, :2]).sum(-1).mean()   # L1 to the true centre (0)

    start, own = float(loss(params)), float(jnp.abs(inputs[0][:, :2]).sum(-1).mean())
    params = _fit(loss, params)
    learned = float(loss(params))
    assert learned < 0.85 * min(start, own), (start, own, learned)


def test_past_slope_is_the_least_squares_line_through_the_track():
    """Against np.polyfit (float64) over each track's real centres; no past centre: 0 m/s."""
    centre, _, _, past, age, mask = _smoothing_inputs(2, q=8, p=4)
    v, rms, n = past_slope(jnp.asarray(centre), jnp.asarray(past), jnp.asarray(age), jnp.asarray(mask))
    for q in range(8):
        t = np.concatenate([-age[q][mask[q]], [0.0]]).astype(np.float64)
        xy = np.concatenate([past[q][mask[q], :2], centre[q][None, :2]]).astype(np.float64)
        assert n[q] == len(t)
        if len(t) < 2:
            np.testing.assert_array_equal(np.asarray(v[q]), 0.0)
            continue
        fit = np.polyfit(t, xy, 1)                                 # [2 (slope, intercept), 2 (x, y)]
        np.testing.assert_allclose(np.asarray(v[q]), fit[0], rtol=1e-4, atol=1e-3)
        want = np.sqrt(np.mean(np.sum((xy - (np.outer(t, fit[0]) + fit[1])) ** 2, -1)))
        np.testing.assert_allclose(float(rms[q]), want, rtol=1e-3, atol=1e-3)


def test_past_velocity_starts_at_the_refined_one_and_learns_the_walkers_from_their_steps():
    """Half the objects walk at 1.5 m/s, all read 0 m/s, centres measured with 0.3 m of noise over 1.5 s: the gain
    starts at 0 (the refined velocity), then learns to take the slope where it shows motion, not where it is noise."""
    rng = np.random.default_rng(1)
    n, p = 512, 3
    walking = rng.random(n) < 0.5
    heading = rng.uniform(0, 2 * np.pi, n)
    v_true = np.where(walking, 1.5, 0.0)[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    age = np.tile(np.array([1.5, 1.0, 0.5], np.float32), (n, 1))
    past = np.zeros((n, p, 3))
    past[..., :2] = -v_true[:, None] * age[..., None] + rng.normal(0, 0.3, (n, p, 2))
    centre = np.zeros((n, 3))
    centre[:, :2] = rng.normal(0, 0.3, (n, 2))
    inputs = (jnp.asarray(centre, jnp.float32), jnp.zeros((n, 2)), jnp.zeros((n, 16)), jnp.asarray(past, jnp.float32),
              jnp.asarray(age), jnp.ones((n, p), bool))
    module = PastVelocity()
    params = module.init(jax.random.PRNGKey(0), *inputs)
    v0, gain = module.apply(params, *inputs)
    assert float(jnp.abs(v0).max()) == 0.0 and float(jnp.abs(gain).max()) == 0.0

    def loss(prm):
        return jnp.abs(module.apply(prm, *inputs)[0] - v_true).sum(-1).mean()

    start = float(loss(params))
    params = _fit(loss, params)
    v, _ = module.apply(params, *inputs)
    speed = np.linalg.norm(np.asarray(v), axis=-1)
    assert float(loss(params)) < 0.6 * start, (start, float(loss(params)))
    assert np.median(speed[walking]) > 1.0 and np.median(speed[~walking]) < 0.4


def test_the_embedding_starts_at_zero_so_the_model_starts_as_without_it():
    """From the same parameters, a state with history: past_positions alone changes no output (its last layer is
    zero); history_smoothing moves only the refined centres of the tracks that have a history; velocity_from_past
    (its gain zero) no velocity."""
    off_cfg, pe_cfg = tiny_cfg(), tiny_cfg(past_positions=True)
    params = models.init(jax.random.PRNGKey(2), CFG)
    frames = random_frames(CFG, 2, seed=4)
    K, H = CFG.tracker.num_slots, CFG.model.hist_len
    rng = np.random.default_rng(3)
    live = np.arange(K) < 5
    mask = np.zeros((K, H), bool)
    mask[:5, 1:] = True
    state = tracker.init_state(CFG).replace(
        live=jnp.asarray(live), queue_mask=jnp.asarray(mask),
        feat=jnp.asarray(rng.normal(0, 1, (K, CFG.model.embed_dim)), jnp.float32),
        queue_feat=jnp.asarray(rng.normal(0, 1, (K, H, CFG.model.embed_dim)), jnp.float32),
        queue_xyz=jnp.asarray(rng.uniform(-20, 20, (K, H, 3)), jnp.float32),
        queue_age=jnp.asarray(np.where(mask, 0.5, 0.0), jnp.float32))
    frame = frame_at(frames, 1)
    fwd = lambda cfg, s: models.frame_forward(params, cfg, s, frame, train=False)[0]   # noqa: E731
    off = fwd(off_cfg, state.replace(queue_xyz=None, queue_age=None))
    pe = fwd(pe_cfg, state)
    on = fwd(CFG, state)
    for k in ("refined_boxes", "refined_logits", "motion"):
        np.testing.assert_allclose(np.asarray(getattr(pe, k)), np.asarray(getattr(off, k)), atol=1e-5, err_msg=k)
    M = CFG.model.num_queries
    moved = np.abs(np.asarray(on.refined_boxes - off.refined_boxes)[:, [0, 1, 4]]).max(-1) > 1e-3
    assert moved[M:M + 5].all() and not moved[:M].any() and not moved[M + 5:].any()
    np.testing.assert_allclose(np.asarray(on.queue_xyz[:, -1]), np.asarray(off.refined_boxes[:, [0, 1, 4]]), atol=1e-5)
    np.testing.assert_allclose(np.asarray(on.refined_boxes[:, 8:10]), np.asarray(off.refined_boxes[:, 8:10]), atol=1e-5)


def test_scan_equals_loop_and_a_clip_trains_both_parts():
    import train_synthetic as syn
    from pfjax.configs import get_config
    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler

    params = models.init(jax.random.PRNGKey(1), CFG)
    scan_equals_loop(params, CFG, random_frames(CFG, 4, seed=1), "queue_xyz")

    cfg = get_config("tiny_f3:past_positions=True,history_smoothing=True,velocity_from_past=True")
    clip = jax.tree.map(lambda x: x[0], make_sampler(cfg, [syn.scene(0)]).batch(0, batch_size=1, seed=0))
    params = jax.jit(lambda r: models.init(r, cfg))(jax.random.PRNGKey(0))
    grad = jax.jit(jax.grad(lambda p: S.clip_loss(p, cfg, clip, jax.random.key(0))[0]))(params)
    for part in ("past_position_embedding", "history_smoothing", "past_velocity"):
        g = np.concatenate([np.ravel(x) for x in jax.tree.leaves(grad[part])])
        assert np.isfinite(g).all() and np.abs(g).max() > 0, part


def test_history_smoothing_and_velocity_need_past_positions():
    for name in ("history_smoothing", "velocity_from_past"):
        with pytest.raises(ValueError, match=f"{name}=True: needs past_positions=True"):
            tiny_cfg(**{name: True})
