"""TrackerState: the fixed-capacity tracker state, one pytree (docs/METHOD.md §3-5).

K track slots of static capacity; a slot is a track iff ``live``. Empty or dead slots keep
whatever they held (never read: ``frame_forward`` zeroes them and every attention masks
them). Geometry is in the LiDAR frame of the last processed frame. The ego motion between
frames comes with each frame as ``prev2cur = inv(l2g_t) @ l2g_{t-1}`` (made by the loader in
float64), so the state needs no previous ``l2g``.
"""
from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class TrackerState:
    NO_TRACK: ClassVar[int] = -1

    feat: jax.Array         # [K, C] track query feature (refined feature of its last confident frame)
    ref: jax.Array          # [K, 3] reference point, normalised by pc_range
    box: jax.Array          # [K, 10] box code (committed, or extended along the forecast)
    logits: jax.Array       # [K, 10] refined class logits of the current frame
    score: jax.Array        # [K] refined score of the current frame
    label: jax.Array        # [K] int32 detection class of the track
    ids: jax.Array          # [K] int32 track id, NO_TRACK when empty
    live: jax.Array         # [K] bool
    misses: jax.Array       # [K] int32 consecutive low-score frames (track extension counter)
    extended: jax.Array     # [K] bool, extended (not committed) in the current frame
    motion: jax.Array       # [K, F, 2] stored forecast: per-step (dx, dy) metres from the current frame
    queue_feat: jax.Array   # [K, H, C] query queue (current last), detached
    queue_mask: jax.Array   # [K, H] bool, real history entries
    next_id: jax.Array      # [] int32, next id to give (ids never reused within a scene)
    overflow: jax.Array     # [] bool, sticky: some birth found no free slot
    frame_index: jax.Array  # [] int32, frames processed (rng = fold_in(rng, frame_index))
    timestamp: jax.Array    # [] float32, seconds, of the last processed frame
    # model.prev_frame_keys (else None): the last processed frame's camera tokens and its cameras, the latter in the
    # current LiDAR frame after propagation (all zeros: no frame yet)
    prev_keys: jax.Array = None        # [N h w, C]
    prev_lidar2img: jax.Array = None   # [N, 4, 4]
    # model.past_positions (else None): each queue entry's refined centre, metres in the current LiDAR frame, and its
    # age in seconds (0: this frame's)
    queue_xyz: jax.Array = None        # [K, H, 3]
    queue_age: jax.Array = None        # [K, H]

    @property
    def num_slots(self) -> int:
        return self.live.shape[-1]


def empty(num_slots: int, embed_dim: int, hist_len: int, fut_len: int, dtype=jnp.float32,
          num_keys: int = 0, num_cameras: int = 0, past_positions: bool = False) -> TrackerState:
    """The one allocator: an empty state (no live track, ids -1, next id 0; num_keys > 0: room for a frame's
    camera tokens, ``model.prev_frame_keys``; past_positions: the queue entries' centres and ages)."""
    K, C, H, F = num_slots, embed_dim, hist_len, fut_len
    memory = {}
    if num_keys:
        memory = dict(prev_keys=jnp.zeros((num_keys, C), dtype), prev_lidar2img=jnp.zeros((num_cameras, 4, 4), jnp.float32))
    if past_positions:
        memory.update(queue_xyz=jnp.zeros((K, H, 3), jnp.float32), queue_age=jnp.zeros((K, H), jnp.float32))
    return TrackerState(
        feat=jnp.zeros((K, C), dtype), ref=jnp.full((K, 3), 0.5, dtype),
        box=jnp.zeros((K, 10), dtype), logits=jnp.full((K, 10), -10.0, dtype),
        score=jnp.zeros((K,), dtype), label=jnp.full((K,), -1, jnp.int32),
        ids=jnp.full((K,), TrackerState.NO_TRACK, jnp.int32), live=jnp.zeros((K,), bool),
        misses=jnp.zeros((K,), jnp.int32), extended=jnp.zeros((K,), bool),
        motion=jnp.zeros((K, F, 2), dtype), queue_feat=jnp.zeros((K, H, C), dtype),
        queue_mask=jnp.zeros((K, H), bool), next_id=jnp.zeros((), jnp.int32),
        overflow=jnp.zeros((), bool), frame_index=jnp.zeros((), jnp.int32),
        timestamp=jnp.zeros((), jnp.float32), **memory,
    )


def init_state(cfg) -> TrackerState:
    """Empty state for a ``Config`` (a new scene: state and ids reset)."""
    m = cfg.model
    return empty(cfg.tracker.num_slots, m.embed_dim, m.hist_len, m.fut_len,
                 num_keys=m.num_keys if m.prev_frame_keys else 0, num_cameras=m.num_cameras,
                 past_positions=m.past_positions)
