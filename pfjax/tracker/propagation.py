"""Query propagation from frame t-1 to frame t (paper Alg. A/B, docs/METHOD.md §4.2).

In this order, for every slot (dead slots are moved too; nobody reads them):
 1. forecast step: box centre xy += motion[0] (metres), reference point xy += motion[0] / 102.4
    **in normalised [0, 1] space**; the stored forecast shifts by one step (last step repeated);
 2. ego motion by ``frame['prev2cur']`` (frame t-1 LiDAR -> frame t LiDAR): reference point and
    box centre; with ``tracker.ego_rotate`` also yaw, velocity and the stored forecast;
 3. positional embeddings are recomputed by the next ``frame_forward`` from ``ref``; with
    ``model.prev_frame_keys`` the kept cameras of frame t-1 are re-expressed from frame t's LiDAR frame; with
    ``model.past_positions`` the queue entries' centres move by the ego motion (not by the forecast: they are
    where the object was) and age by the time between the frames.
Training calls the same function; ``motion`` is stored detached, so gradients flow through
``ref`` (and ``feat``) only.
"""
from __future__ import annotations

import jax.numpy as jnp

from pfjax import geometry
from pfjax.models.heads import CENTRE, denormalize_centre, normalize_centre, xy_span


def forecast_step(cfg, state):
    """Step 1: move every slot one step along its stored forecast, then shift the forecast."""
    span = xy_span(cfg.model.pc_range)                                # [2] m
    d = state.motion[:, 0]                                            # [K, 2] metres
    box = state.box.at[:, 0:2].add(d)
    ref = state.ref.at[:, 0:2].add(d / span)
    motion = jnp.concatenate([state.motion[:, 1:], state.motion[:, -1:]], 1)
    return state.replace(box=box, ref=ref, motion=motion)


def ego_motion(cfg, state, prev2cur):
    """Step 2: express every slot's geometry in the new LiDAR frame (prev2cur [4, 4])."""
    pc = cfg.model.pc_range
    m = prev2cur.astype(jnp.float32)
    ref_m = geometry.transform_points(m, denormalize_centre(state.ref, pc), xp=jnp)
    centre = geometry.transform_points(m, state.box[:, CENTRE], xp=jnp)
    box = state.box.at[:, CENTRE].set(centre)
    motion = state.motion
    if cfg.tracker.ego_rotate:
        r2 = m[:2, :2]
        # rotate the (cos, sin) pair by the ego yaw change (keeps its norm)
        ct, st = r2[0, 0], r2[1, 0]
        norm = jnp.maximum(jnp.hypot(ct, st), 1e-9)
        ct, st = ct / norm, st / norm
        s, c = box[:, 6], box[:, 7]
        box = box.at[:, 6].set(s * ct + c * st).at[:, 7].set(c * ct - s * st)
        box = box.at[:, 8:10].set(box[:, 8:10] @ r2.T)
        motion = motion @ r2.T
    state = state.replace(ref=normalize_centre(ref_m, pc), box=box, motion=motion)
    if state.prev_lidar2img is not None:   # previous cameras: frame t LiDAR -> frame t-1 LiDAR -> image
        state = state.replace(prev_lidar2img=state.prev_lidar2img @ geometry.invert_transform(m, xp=jnp))
    if state.queue_xyz is not None:        # [K, H, 3] past centres
        state = state.replace(queue_xyz=geometry.transform_points(m, state.queue_xyz, xp=jnp))
    return state


def remember_frame(state, outputs, frame):
    """``model.prev_frame_keys``: keep this frame's camera tokens and cameras for the next frame's memory."""
    if state.prev_keys is None:
        return state
    return state.replace(prev_keys=outputs.keys.astype(state.prev_keys.dtype),
                         prev_lidar2img=frame["lidar2img"].astype(jnp.float32))


def propagate(cfg, state, next_frame):
    """Propagate ``state`` (frame t-1 coordinates) into the frame ``next_frame`` (frame t)."""
    state = forecast_step(cfg, state)
    state = ego_motion(cfg, state, next_frame["prev2cur"])
    timestamp = jnp.asarray(next_frame["timestamp"], jnp.float32)
    if state.queue_age is not None:
        state = state.replace(queue_age=jnp.where(state.queue_mask, state.queue_age + (timestamp - state.timestamp), 0.0))
    return state.replace(timestamp=timestamp)
