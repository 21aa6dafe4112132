"""The tracker as (init_fn, step_fn) and three ways to run a scene (docs/METHOD.md §4-5):

* ``track_sequence``: ``jit`` of one ``lax.scan`` over the scene's frames;
* ``track_scenes``: ``vmap`` of that scan over S scenes of equal length (stacked frames);
* ``track_loop``: the per-frame Python loop (host dispatch every frame, as the original
  PyTorch code runs), for comparison and tests.

``frames`` is ``SceneData.frames()``: images uint8 [T, N, H, W, 3], lidar2img [T, N, 4, 4],
prev2cur [T, 4, 4], timestamp [T]. A new scene always starts from ``init_state(cfg)``.
"""
from __future__ import annotations

import functools

import jax

from pfjax.models.pftrack import frame_forward
from pfjax.tracker.life_cycle import emit, life_cycle
from pfjax.tracker.propagation import propagate, remember_frame
from pfjax.tracker.state import TrackerState, init_state

def step(params, cfg, state: TrackerState, frame, rng=None):
    """One frame: propagate -> decode -> past/future reasoning -> life cycle -> outputs.

    ``state`` is in the previous frame's coordinates; the returned state in this frame's.
    Returns ``(state, outputs)``, outputs as ``emit`` (fixed shape [K_out, ...]).
    """
    rng = jax.random.PRNGKey(0) if rng is None else rng
    state = propagate(cfg, state, frame)
    out, _ = frame_forward(params, cfg, state, frame, train=False,
                           rng=jax.random.fold_in(rng, state.frame_index))
    state, _ = life_cycle(cfg, state, out)
    state = remember_frame(state, out, frame)
    outputs = emit(cfg, state)
    return state.replace(frame_index=state.frame_index + 1), outputs


def _scan(params, cfg, frames, rng, state):
    state = init_state(cfg) if state is None else state

    def body(s, frame):
        return step(params, cfg, s, frame, rng)

    return jax.lax.scan(body, state, frames)


@functools.partial(jax.jit, static_argnums=1)
def _track_sequence(params, cfg, frames, rng, state):
    return _scan(params, cfg, frames, rng, state)


def track_sequence(params, cfg, frames, rng=None, state=None):
    """One scene, jitted ``lax.scan`` -> (final state, outputs stacked [T, K_out, ...]).

    Pass ``state`` to continue a scene in chunks (flat memory over any length)."""
    rng = jax.random.PRNGKey(0) if rng is None else rng
    return _track_sequence(params, cfg, frames, rng, state)


@functools.partial(jax.jit, static_argnums=1)
def _track_scenes(params, cfg, frames, rng):
    return jax.vmap(lambda f: _scan(params, cfg, f, rng, None))(frames)


def track_scenes(params, cfg, frames, rng=None):
    """S scenes of equal length: frames [S, T, ...] -> (states [S], outputs [S, T, K_out, ...])."""
    rng = jax.random.PRNGKey(0) if rng is None else rng
    return _track_scenes(params, cfg, frames, rng)


@functools.partial(jax.jit, static_argnums=1)
def jit_step(params, cfg, state, frame, rng=None):
    """``step`` jitted: what ``track_loop`` dispatches each frame."""
    return step(params, cfg, state, frame, rng)


def track_loop(params, cfg, frames, rng=None, state=None):
    """Per-frame Python loop over the jitted ``step`` (host dispatch each frame) ->
    (final state, outputs stacked [T, K_out, ...] as NumPy)."""
    import numpy as np

    rng = jax.random.PRNGKey(0) if rng is None else rng
    state = init_state(cfg) if state is None else state
    T = int(jax.tree_util.tree_leaves(frames)[0].shape[0])
    per_frame = []
    for t in range(T):
        frame = jax.tree_util.tree_map(lambda x: x[t], frames)
        state, out = jit_step(params, cfg, state, frame, rng)
        per_frame.append(jax.device_get(out))
    outputs = {k: np.stack([o[k] for o in per_frame]) for k in per_frame[0]}
    return state, outputs
