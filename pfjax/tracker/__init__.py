"""The PF-Track tracker: plain JAX functions over a fixed-capacity ``TrackerState``.

Public API (stable; training and the CLI build on it)::

    from pfjax.configs import get_config
    from pfjax import models, tracker

    cfg = get_config("tiny")                       # frozen, hashable Config
    params = models.init(rng, cfg)                 # Flax params pytree
    state = tracker.init_state(cfg)                # TrackerState, K empty slots

    # one frame of the model (shared with training)
    out, aux = models.frame_forward(params, cfg, state, frame, train=False, rng=rng)
    # out: models.FrameOutputs, Q = M + K queries [M fresh ; K slots]

    # inference life cycle pieces (training replaces life_cycle with its assignment)
    state = tracker.propagate(cfg, state, next_frame)            # forecast step + ego motion
    state = tracker.write_tracks(state, out, source, new_track=..., extend=...)
    state, aux = tracker.life_cycle(cfg, state, out)              # commit/extend/death/birth
    outputs = tracker.emit(cfg, state)                            # fixed-shape dict [150, ...]

    # whole scenes
    state, outputs = tracker.step(params, cfg, state, frame, rng)        # one frame
    state, outputs = tracker.track_sequence(params, cfg, frames)         # jit(lax.scan), [T, 150, ...]
    states, outputs = tracker.track_scenes(params, cfg, frames_S)        # vmap over scenes, [S, T, ...]
    state, outputs = tracker.track_loop(params, cfg, frames)             # per-frame Python loop
    detections = tracker.detect_sequence(params, cfg, frames)            # f1 detector alone, [T, 300, ...]

``frame`` is one time slice of ``SceneData.frames()``: images uint8 [N, H, W, 3],
lidar2img [N, 4, 4] f32, prev2cur [4, 4] f32 (frame t-1 LiDAR -> frame t LiDAR), timestamp [] f32.
``outputs``: boxes [150, 10] box code, scores [150], labels [150] int32, ids [150] int32 (-1),
forecast [150, fut_len, 2] future xy centres in metres (this frame's LiDAR), valid [150] bool.

Training recipe per frame t of a clip: ``state = propagate(cfg, state, frame_t)`` (skip at the
clip's first frame or pass identity prev2cur), ``out, aux = frame_forward(..., train=True,
rng=fold_in(rng, t))``, match, then ``state = write_tracks(state, out, source, new_track=...)``
with ``source[k] = M + k`` for a kept track, ``m < M`` for a newly matched fresh query, -1 else.
Gradients flow through ``state.feat`` and ``state.ref``; motion and queue are detached.

Life-cycle decisions pfjax adds (config switches in ``cfg.tracker``): ``drop_outside`` kills a
track propagated out of ``pc_range`` (its slot would otherwise leak); ``ego_rotate`` rotates
yaw, velocity and the stored forecast with the ego motion; without ``extension`` a low-score
track takes its noisy outputs and still dies after ``max_age`` misses. ``state.overflow`` is
sticky: check it on the host after a scene.
"""
from pfjax.tracker.detect import detect_frame, detect_sequence
from pfjax.tracker.life_cycle import allocate_births, emit, life_cycle, write_tracks
from pfjax.tracker.propagation import ego_motion, forecast_step, propagate
from pfjax.tracker.sequence import jit_step, step, track_loop, track_scenes, track_sequence
from pfjax.tracker.state import TrackerState, empty, init_state

__all__ = [
    "TrackerState", "empty", "init_state", "propagate", "forecast_step", "ego_motion",
    "write_tracks", "life_cycle", "allocate_births", "emit", "step", "jit_step",
    "track_sequence", "track_scenes", "track_loop", "detect_frame", "detect_sequence",
]
