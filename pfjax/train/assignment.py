"""MOTR-style query-to-GT assignment over a clip (docs/METHOD.md §6.2), plain JAX.

Per frame, with Q = [M fresh detection queries ; K track slots]:

* a live track slot keeps its GT instance (``slot_gt``) while that instance is in the
  frame; if it is absent the slot is background for this frame and is then dropped (never
  re-matched);
* fresh queries are Hungarian-matched (focal + L1 cost) against the GT that no track holds,
  separately for every decoder layer (pfjax option ``train.fresh_on_tracked``: against every GT; a
  fresh query on a held GT is then a positive that is not born, ``untracked``);
* the last decoder layer's match decides which fresh queries become tracks; the refined
  outputs are supervised with that same assignment; only matched queries propagate
  (training has no false-positive or extended tracks);
* pfjax option ``train.fp_tracks = n`` (not in the released code; MOTR's false-positive track
  insertion): the n highest-scoring unmatched fresh queries are born too, holding no instance,
  so the next frame supervises them as background and drops them; 0 = off.

The track state is the tracker's own ``TrackerState``, written with
``pfjax.tracker.write_tracks`` and moved with ``pfjax.tracker.propagate`` (so training and
inference propagate identically); training adds ``slot_gt [K]``, the GT instance id each
slot holds (``NO_GT = -1``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.train import matching

NO_GT = -1
ON_HELD = -2   # ``untracked``: a fresh query matched to a GT a track holds (not born, not a false-positive track)


def track_targets(live, slot_gt, gt_ids, gt_mask):
    """live [K], slot_gt [K], gt_ids [G], gt_mask [G] -> (slot_index [K] GT column held by
    each slot or -1 (absent instance / dead slot), held [G] bool)."""
    eq = (slot_gt[:, None] == gt_ids[None, :]) & gt_mask[None, :] & live[:, None] & (slot_gt[:, None] >= 0)
    slot_index = jnp.where(eq.any(1), jnp.argmax(eq, 1), -1).astype(jnp.int32)
    return slot_index, eq.any(0)


def assign(outputs, live, slot_gt, targets, *, num_queries: int, strategy: str = "hungarian",
           cls_weight: float = matching.CLS_COST_WEIGHT, l1_weight: float = matching.L1_COST_WEIGHT,
           fresh_on_tracked: bool = False):
    """One frame -> (layer_index [L, Q], refined_index [Q]): GT column per query, -1 background.
    ``fresh_on_tracked``: the fresh queries are matched against every GT, also those a track holds.

    outputs: FrameOutputs (cls_logits [L, Q, C], boxes [L, Q, 10], valid [Q]); targets: one
    frame's gt_boxes [G, 10], gt_labels [G], gt_ids [G], gt_mask [G].
    """
    m = num_queries
    slot_index, held = track_targets(live, slot_gt, targets["gt_ids"], targets["gt_mask"])
    free = targets["gt_mask"] if fresh_on_tracked else targets["gt_mask"] & ~held
    fresh = matching.match_layers(
        logits=outputs.cls_logits[:, :m], boxes=outputs.boxes[:, :m], gt_boxes=targets["gt_boxes"],
        gt_labels=targets["gt_labels"], gt_mask=free, query_mask=outputs.valid[:m], strategy=strategy,
        cls_weight=cls_weight, l1_weight=l1_weight)                          # [L, M]
    num_layers = fresh.shape[0]
    layer_index = jnp.concatenate([fresh, jnp.broadcast_to(slot_index, (num_layers,) + slot_index.shape)], 1)
    return jax.lax.stop_gradient(layer_index), jax.lax.stop_gradient(layer_index[-1])


def untracked(refined_index, live, slot_gt, targets, *, num_queries: int):
    """refined_index [Q] with the fresh queries matched to a GT a track holds set to ON_HELD, for the births only:
    ``train.fresh_on_tracked`` trains them as positives but starts no second track on a held GT, nor a
    false-positive one."""
    _, held = track_targets(live, slot_gt, targets["gt_ids"], targets["gt_mask"])
    fresh = jnp.arange(refined_index.shape[0]) < num_queries
    on_held = fresh & (refined_index >= 0) & held[jnp.clip(refined_index, 0)]
    return jnp.where(on_held, ON_HELD, refined_index)


def track_sources(refined_index, scores, *, num_queries: int, fp_tracks: int = 0):
    """Which query each slot takes after this frame: kept slots (instance present) their own
    query ``M + k``; fresh queries matched by the last layer are born into free slots (highest
    score first, ``pfjax.tracker.allocate_births``), then (``fp_tracks``) the highest-scoring
    unmatched fresh queries while slots remain; others -1.
    -> (source [K] int32, new_track [K] bool, overflow [] bool: a matched query found no slot)."""
    from pfjax.tracker import allocate_births

    m = num_queries
    k = refined_index.shape[0] - m
    keep = refined_index[m:] >= 0
    matched = refined_index[:m] >= 0
    s = jax.lax.stop_gradient(scores[:m])
    candidate, priority = matched, s
    if fp_tracks > 0:
        background = refined_index[:m] == -1                        # not ON_HELD (a positive on a tracked GT)
        _, top = jax.lax.top_k(jnp.where(background, s, -jnp.inf), fp_tracks)
        candidate = matched | (jnp.zeros((m,), bool).at[top].set(True) & background)
        priority = jnp.where(matched, s + 2.0, s)                     # scores are in [0, 1]: matched first
    births, _ = allocate_births(candidate, priority, ~keep)
    source = jnp.where(keep, m + jnp.arange(k, dtype=jnp.int32), births)
    overflow = jnp.sum(matched) > jnp.sum(~keep)
    return source, births >= 0, overflow


def slot_instances(source, refined_index, gt_ids):
    """GT instance id each slot holds after this frame (NO_GT: empty or a false-positive
    track): source [K], refined_index [Q] -> [K]."""
    col = jnp.where(source >= 0, refined_index[jnp.clip(source, 0)], -1)
    return jnp.where(col >= 0, gt_ids[jnp.clip(col, 0)], NO_GT).astype(jnp.int32)


def next_state(cfg, state, outputs, refined_index, gt_ids):
    """-> (TrackerState with the matched queries written, slot_gt [K]); ``overflow`` sticky."""
    from pfjax.tracker import write_tracks

    source, new_track, overflow = track_sources(refined_index, outputs.scores, num_queries=cfg.model.num_queries,
                                                fp_tracks=cfg.train.fp_tracks)
    state = write_tracks(state, outputs, source, new_track=new_track)
    state = state.replace(overflow=state.overflow | overflow, frame_index=state.frame_index + 1)
    return state, slot_instances(source, refined_index, gt_ids)
