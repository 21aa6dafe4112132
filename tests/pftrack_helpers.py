"""Shared helpers of tests/test_model*.py and tests/test_tracker*.py (tiny config, synthetic frames)."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from pfjax import bench, geometry, models, tracker
from pfjax.configs import get_config


@functools.lru_cache(maxsize=None)
def tiny_cfg(**kw):
    cfg = get_config("tiny")
    if kw:
        from pfjax.configs import override
        cfg = override(cfg, **kw)
    return cfg


camera_rig = bench.camera_rig  # one synthetic rig for benchmarks and tests


def scan_equals_loop(params, cfg, frames, field: str):
    """``tracker.track_sequence`` (one lax.scan) and ``track_loop`` (frame by frame) agree on the outputs' boxes and
    scores and on the final state's ``field``; -> the scanned final state."""
    from pfjax import tracker

    s_scan, o_scan = tracker.track_sequence(params, cfg, frames)
    s_loop, o_loop = tracker.track_loop(params, cfg, frames)
    np.testing.assert_allclose(np.asarray(getattr(s_scan, field)), np.asarray(getattr(s_loop, field)), atol=1e-4)
    for k in ("boxes", "scores"):
        np.testing.assert_allclose(np.asarray(o_scan[k]), np.asarray(o_loop[k]), atol=1e-4, err_msg=k)
    return s_scan


def random_frames(cfg, T, seed=0, ego_speed=1.0):
    """Synthetic scene: noisy copies of one random image per camera, a fixed camera rig, the
    ego moving ~ego_speed m/frame with small turns."""
    rng = np.random.default_rng(seed)
    m = cfg.model
    w, h = m.image_size
    # consecutive frames look alike (a base image + noise), as in a real scene; the base
    # depends on the seed only (drawn first)
    base = rng.integers(0, 256, (1, m.num_cameras, h, w, 3)).astype(np.int16)
    prev2cur = np.tile(np.eye(4, dtype=np.float32), (T, 1, 1))
    for t in range(1, T):
        yaw = rng.normal(0, 0.05)
        q = geometry.yaw_to_quaternion(yaw)
        # ego moved forward: points move backward in the new frame
        prev2cur[t] = geometry.invert_transform(
            geometry.make_transform(np.array([ego_speed, 0.0, 0.0]), q)).astype(np.float32)
    noise = rng.integers(-12, 13, (T, m.num_cameras, h, w, 3)).astype(np.int16)
    return dict(
        images=np.clip(base + noise, 0, 255).astype(np.uint8),
        lidar2img=np.broadcast_to(camera_rig(cfg), (T,) + camera_rig(cfg).shape).copy(),
        prev2cur=prev2cur,
        timestamp=(np.arange(T) * 0.5).astype(np.float32),
    )


@functools.lru_cache(maxsize=None)
def _base_params(cfg):
    return models.init(jax.random.PRNGKey(0), cfg)


def lively_params(cfg, fraction=0.3):
    """Random params whose refined 'car' score exceeds the record threshold for about
    ``fraction`` of the fresh queries on random frames, so tracks are born and die."""
    return _lively(cfg, fraction)


@functools.lru_cache(maxsize=None)
def _lively(cfg, fraction, gain=8.0):
    """Scale the refined cls head's last layer (scores vary across queries and frames), make
    'car' the argmax class, and set its bias so ~``fraction`` of fresh queries are confident."""
    params = _base_params(cfg)

    def with_head(kernel, bias):
        new = dict(params)
        new["track_refinement"] = dict(params["track_refinement"])
        new["track_refinement"]["cls"] = dict(params["track_refinement"]["cls"])
        new["track_refinement"]["cls"]["out"] = dict(kernel=kernel, bias=bias)
        return new

    head = params["track_refinement"]["cls"]["out"]
    kernel = head["kernel"] * gain
    bias = head["bias"].at[1:].add(-20.0)
    probe = with_head(kernel, bias)
    # calibrated on the first frames of the sequence the tests run (T=8, seed 1), pooled
    frames = random_frames(cfg, 8, seed=1)
    car = np.concatenate([np.asarray(jitted_forward(cfg)(probe, tracker.init_state(cfg),
                                                         jax.tree_util.tree_map(lambda x: x[t], frames))[0]
                                     .refined_logits[: cfg.model.num_queries, 0]) for t in range(4)])
    thr = np.log(cfg.tracker.record_threshold / (1 - cfg.tracker.record_threshold))
    return with_head(kernel, bias.at[0].add(thr - np.quantile(car, 1 - fraction)))


@functools.lru_cache(maxsize=None)
def jitted_forward(cfg):
    return jax.jit(lambda p, s, f: models.frame_forward(p, cfg, s, f, train=False))


@functools.lru_cache(maxsize=None)
def _output_shapes(cfg):
    pshape = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
    return jax.eval_shape(
        lambda p: models.frame_forward(p, cfg, tracker.init_state(cfg), models.dummy_frame(cfg),
                                       train=False), pshape)[0]


def zero_outputs(cfg):
    """A FrameOutputs of zeros with the tiny shapes (for scripting the life cycle)."""
    shapes = _output_shapes(cfg)
    return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


def logit(p):
    return float(np.log(p / (1 - p)))
