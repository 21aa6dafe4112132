"""model.prev_frame_keys (docs/METHOD.md §9.8): the previous frame's camera tokens in the decoder's memory, carried
in the tracker state across frames (scan == loop), its cameras moved with the ego, trained through f3 clips."""
import jax
import jax.numpy as jnp
import numpy as np

from pfjax import models, tracker
from pftrack_helpers import random_frames, scan_equals_loop, tiny_cfg

CFG = tiny_cfg(prev_frame_keys=True)


def frame_at(frames, t):
    return jax.tree_util.tree_map(lambda x: x[t], frames)


def test_state_has_room_for_one_frame_of_tokens_and_off_has_none():
    m = CFG.model
    state = tracker.init_state(CFG)
    params = models.init(jax.random.PRNGKey(0), CFG)
    out, _ = models.frame_forward(params, CFG, state, frame_at(random_frames(CFG, 1), 0), train=False)
    assert out.keys.shape == state.prev_keys.shape == (m.num_keys, m.embed_dim)
    assert state.prev_lidar2img.shape == (m.num_cameras, 4, 4) and not np.asarray(state.prev_lidar2img).any()
    off = tracker.init_state(tiny_cfg())
    assert off.prev_keys is None and off.prev_lidar2img is None
    assert "prev_frame_embedding" in params and "prev_frame_embedding" not in models.init(jax.random.PRNGKey(0), tiny_cfg())


def test_previous_tokens_enter_the_memory_and_a_first_frame_sees_its_own():
    params = models.init(jax.random.PRNGKey(0), CFG)
    params = dict(params, prev_frame_embedding=jnp.ones_like(params["prev_frame_embedding"]))
    frames = random_frames(CFG, 2, seed=3)
    f0, f1 = frame_at(frames, 0), frame_at(frames, 1)
    state = tracker.init_state(CFG)
    fwd = jax.jit(lambda s, f: models.frame_forward(params, CFG, s, f, train=False)[0])
    first = fwd(state, f1)
    own = fwd(state.replace(prev_keys=first.keys, prev_lidar2img=f1["lidar2img"]), f1)
    np.testing.assert_allclose(np.asarray(first.refined_boxes), np.asarray(own.refined_boxes), atol=1e-5)
    other = fwd(state.replace(prev_keys=fwd(state, f0).keys, prev_lidar2img=f0["lidar2img"]), f1)
    assert float(jnp.abs(other.refined_boxes - first.refined_boxes).max()) > 1e-4


def test_propagation_moves_the_previous_cameras_with_the_ego():
    """A point p of frame t-1's LiDAR frame projects through the kept cameras before propagation as the same
    point, expressed in frame t's LiDAR frame (prev2cur p), does after it."""
    rng = np.random.default_rng(0)
    frames = random_frames(CFG, 3, seed=2)
    prev2cur = np.asarray(frames["prev2cur"][1], np.float32)
    l2i = np.asarray(frames["lidar2img"][0], np.float32)
    state = tracker.init_state(CFG).replace(prev_lidar2img=jnp.asarray(l2i))
    moved = tracker.propagate(CFG, state, frame_at(frames, 1))
    p = np.concatenate([rng.uniform(-20, 20, (5, 3)), np.ones((5, 1))], 1).astype(np.float32)
    want = np.einsum("nij,pj->npi", l2i, p)
    got = np.einsum("nij,pj->npi", np.asarray(moved.prev_lidar2img), p @ prev2cur.T)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-3)


def test_scan_equals_loop_with_the_carried_tokens():
    params = models.init(jax.random.PRNGKey(1), CFG)
    frames = random_frames(CFG, 4, seed=1)
    s_scan = scan_equals_loop(params, CFG, frames, "prev_keys")
    last = frame_at(frames, 3)
    np.testing.assert_allclose(np.asarray(s_scan.prev_lidar2img), np.asarray(last["lidar2img"]), atol=1e-6)


def test_f3_clip_trains_the_marking_embedding():
    import train_synthetic as syn
    from pfjax.configs import get_config
    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler

    cfg = get_config("tiny_f3:prev_frame_keys=True")
    clip = jax.tree.map(lambda x: x[0], make_sampler(cfg, [syn.scene(0)]).batch(0, batch_size=1, seed=0))
    params = jax.jit(lambda r: models.init(r, cfg))(jax.random.PRNGKey(0))
    grad = jax.jit(jax.grad(lambda p: S.clip_loss(p, cfg, clip, jax.random.key(0))[0]))(params)
    g = np.asarray(grad["prev_frame_embedding"])
    assert np.isfinite(g).all() and np.abs(g).max() > 0


def test_first_frame_with_a_zero_marker_equals_the_model_without_the_option():
    """Its own tokens twice under one position embedding: softmax attention over duplicated keys is unchanged, so a
    model initialised from a run without the option starts where that run ended."""
    off_cfg = tiny_cfg()
    params = models.init(jax.random.PRNGKey(2), off_cfg)
    on_params = dict(params, prev_frame_embedding=jnp.zeros((CFG.model.embed_dim,)))
    frame = frame_at(random_frames(CFG, 1, seed=4), 0)
    off, _ = models.frame_forward(params, off_cfg, tracker.init_state(off_cfg), frame, train=False)
    on, _ = models.frame_forward(on_params, CFG, tracker.init_state(CFG), frame, train=False)
    np.testing.assert_allclose(np.asarray(on.refined_boxes), np.asarray(off.refined_boxes), atol=1e-4)
    np.testing.assert_allclose(np.asarray(on.refined_logits), np.asarray(off.refined_logits), atol=1e-4)
