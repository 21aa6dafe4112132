"""MOTR-style query-to-GT assignment over a clip (PFTRACK.md §6), plain JAX.

Per frame, with Q = [M fresh detection queries ; K track slots]:

* a live track slot keeps its GT instance (``gt_id``) while that instance is in the frame;
  if it is absent the slot is background for this frame and is then dropped (never
  re-matched);
* fresh queries are Hungarian-matched (focal + L1 cost) against the GT that no track holds,
  separately for every decoder layer;
* the last decoder layer's match decides which fresh queries become tracks; the refined
  outputs are supervised with that same assignment; only matched queries propagate
  (training has no false-positive or extended tracks).

``TrainTracks`` is the training-mode track state: the fields ``frame_forward`` reads
(``feat, ref, queue_feat, queue_mask, live``) plus the GT instance each slot holds.
"""
from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import struct

from pfjax.train import matching


@struct.dataclass
class TrainTracks:
    feat: jax.Array          # [K, C] track query feature (carries gradient to the next frame)
    ref: jax.Array           # [K, 3] reference point, normalised to pc_range (carries gradient)
    queue_feat: jax.Array    # [K, H, C] query queue (detached)
    queue_mask: jax.Array    # [K, H] bool
    live: jax.Array          # [K] bool
    gt_id: jax.Array         # [K] int32 GT instance held, NO_ID if none
    overflow: jax.Array      # [] bool, a matched query found no free slot (checked on host)

    NO_ID: ClassVar[int] = -1

    @classmethod
    def empty(cls, num_slots: int, embed_dim: int, hist_len: int) -> "TrainTracks":
        k, c, h = num_slots, embed_dim, hist_len
        return cls(feat=jnp.zeros((k, c)), ref=jnp.full((k, 3), 0.5), queue_feat=jnp.zeros((k, h, c)),
                   queue_mask=jnp.zeros((k, h), bool), live=jnp.zeros((k,), bool),
                   gt_id=jnp.full((k,), cls.NO_ID, jnp.int32), overflow=jnp.zeros((), bool))


def track_targets(tracks: TrainTracks, gt_ids, gt_mask):
    """-> (slot_gt_index [K] (-1: instance absent / dead slot), held [G] bool)."""
    eq = (tracks.gt_id[:, None] == gt_ids[None, :]) & gt_mask[None, :] & tracks.live[:, None]
    eq = eq & (tracks.gt_id[:, None] >= 0)
    slot_idx = jnp.where(eq.any(1), jnp.argmax(eq, 1), -1).astype(jnp.int32)
    return slot_idx, eq.any(0)


def assign(outputs, tracks: TrainTracks, targets, *, num_queries: int, strategy: str = "hungarian",
           cls_weight: float = matching.CLS_COST_WEIGHT, l1_weight: float = matching.L1_COST_WEIGHT):
    """One frame -> (layer_index [L, Q], refined_index [Q]) GT indices per query (-1: background).

    outputs: FrameOutputs (cls_logits [L, Q, C], boxes [L, Q, 10], valid [Q]); targets: one
    frame's gt_boxes [G, 10], gt_labels [G], gt_ids [G], gt_mask [G].
    """
    m = num_queries
    slot_idx, held = track_targets(tracks, targets["gt_ids"], targets["gt_mask"])
    free = targets["gt_mask"] & ~held
    fresh = matching.match_layers(
        logits=outputs.cls_logits[:, :m], boxes=outputs.boxes[:, :m], gt_boxes=targets["gt_boxes"],
        gt_labels=targets["gt_labels"], gt_mask=free, query_mask=outputs.valid[:m], strategy=strategy,
        cls_weight=cls_weight, l1_weight=l1_weight)                         # [L, M]
    num_layers = fresh.shape[0]
    layer_index = jnp.concatenate([fresh, jnp.broadcast_to(slot_idx, (num_layers,) + slot_idx.shape)], 1)
    return jax.lax.stop_gradient(layer_index), jax.lax.stop_gradient(layer_index[-1])


def next_tracks(outputs, tracks: TrainTracks, refined_index, gt_ids, *, num_queries: int):
    """Tracks after this frame (before propagation): kept slots whose instance is present,
    plus the fresh queries the last layer matched, written into free slots in query order.
    -> (TrainTracks, motion [K, F, 2] of each slot's query)."""
    m, k = num_queries, tracks.live.shape[0]
    keep = refined_index[m:] >= 0                                            # [K]
    new = refined_index[:m] >= 0                                             # [M]
    free_order = jnp.argsort(keep, stable=True)                              # free slots first
    rank = jnp.cumsum(new) - 1
    num_free = k - keep.sum()
    ok = new & (rank < num_free)
    slot = jnp.where(ok, free_order[jnp.clip(rank, 0, k - 1)], k)            # k: dropped
    src = jnp.where(keep, m + jnp.arange(k), -1)
    src = src.at[slot].set(jnp.arange(m), mode="drop")                       # [K] query feeding each slot
    live = src >= 0
    s = jnp.clip(src, 0, m + k - 1)
    gt_index = refined_index[s]
    pick = lambda x, fill: jnp.where(live.reshape((-1,) + (1,) * (x.ndim - 1)), x[s], fill)
    tracks = TrainTracks(
        feat=pick(outputs.features, 0.0), ref=pick(outputs.refined_ref, 0.5),
        queue_feat=pick(outputs.queue_feat, 0.0), queue_mask=pick(outputs.queue_mask, False),
        live=live, gt_id=jnp.where(live, gt_ids[jnp.clip(gt_index, 0)], TrainTracks.NO_ID).astype(jnp.int32),
        overflow=tracks.overflow | (new & ~ok).any())
    return tracks, pick(outputs.motion, 0.0)


def propagate(tracks: TrainTracks, motion, prev2cur, pc_range) -> TrainTracks:
    """Move reference points to the next frame (PFTRACK.md §4): ``ref.xy += motion[0] / 102.4``
    in [0, 1] space (motion detached), then the ego motion ``prev2cur`` [4, 4]."""
    lo = jnp.asarray(pc_range[:3], jnp.float32)
    hi = jnp.asarray(pc_range[3:], jnp.float32)
    step = jax.lax.stop_gradient(motion[:, 0]) / (hi[:2] - lo[:2])          # [K, 2]
    ref = tracks.ref.at[:, :2].add(step)
    p = ref * (hi - lo) + lo
    p = p @ prev2cur[:3, :3].T + prev2cur[:3, 3]
    ref = jnp.clip((p - lo) / (hi - lo), 0.0, 1.0)
    return tracks.replace(ref=jnp.where(tracks.live[:, None], ref, 0.5))
