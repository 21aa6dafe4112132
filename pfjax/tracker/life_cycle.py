"""Life cycle at inference (docs/METHOD.md §4-5, paper Alg. B), factored so training can reuse
``write_tracks`` with its own (MOTR) assignment.

* ``write_tracks``: slot k takes the outputs of query ``source[k]`` (commit / birth), or keeps
  its content (``extend[k]``: track extension), or becomes empty. Whole-tree ``where``.
* ``life_cycle``: the inference policy: commit confident tracks, extend low-score ones along
  their forecast for < ``max_age`` frames, kill at ``max_age``, on a non-tracking class and
  (``drop_outside``) when propagated out of ``pc_range``,
  birth confident fresh queries into free slots (highest score first; ``overflow`` flag).
* ``emit``: the fixed-shape per-frame output (INTERFACES.md "Tracker outputs").
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.tracker.nms import circle_nms
from pfjax.tracker.state import TrackerState


def write_tracks(state: TrackerState, outputs, source, *, new_track=None, extend=None) -> TrackerState:
    """Write this frame's outputs into the track slots.

    state     TrackerState (K slots) after propagation into this frame.
    outputs   FrameOutputs of this frame (Q = M + K queries).
    source    [K] int32: the query whose refined outputs slot k takes (``M + k`` = the slot's
              own track query, ``< M`` = a fresh query), or -1: no new content.
    new_track [K] bool: slot k starts a new track (fresh id from ``next_id``, slot order).
    extend    [K] bool: slot k stays live with its own (propagated) content, misses + 1;
              only its current logits/score are updated from its own query.
    Slots with ``source < 0`` and not ``extend`` become empty. Features and reference points
    keep their gradients; motion and the query queue are written detached.
    """
    K = state.live.shape[0]
    M = outputs.refined_logits.shape[0] - K
    new_track = jnp.zeros((K,), bool) if new_track is None else new_track
    extend = jnp.zeros((K,), bool) if extend is None else extend
    commit = source >= 0
    src = jnp.clip(source, 0)
    own = M + jnp.arange(K)
    sg = jax.lax.stop_gradient

    def take(x):
        return x[src]

    def pick(mask, new, old):
        m = mask.reshape(mask.shape + (1,) * (new.ndim - 1))
        return jnp.where(m, new, old)

    scores = outputs.scores
    labels = outputs.labels
    new_ids = state.next_id + jnp.cumsum(new_track.astype(jnp.int32)) - 1
    ids = jnp.where(new_track & commit, new_ids, state.ids)
    live = commit | extend
    ids = jnp.where(live, ids, TrackerState.NO_TRACK)
    if state.queue_xyz is not None:   # model.past_positions
        state = state.replace(queue_xyz=pick(commit, sg(take(outputs.queue_xyz)), state.queue_xyz),
                              queue_age=pick(commit, take(outputs.queue_age), state.queue_age))
    return state.replace(
        feat=pick(commit, take(outputs.features), state.feat),
        ref=pick(commit, take(outputs.refined_ref), state.ref),
        box=pick(commit, take(outputs.refined_boxes), state.box),
        logits=pick(commit, take(outputs.refined_logits), pick(extend, outputs.refined_logits[own], state.logits)),
        score=jnp.where(commit, take(scores), jnp.where(extend, scores[own], state.score)),
        label=jnp.where(commit, take(labels), state.label),
        ids=ids,
        live=live,
        misses=jnp.where(commit, 0, jnp.where(extend, state.misses + 1, 0)),
        extended=extend & ~commit,
        motion=pick(commit, sg(take(outputs.motion)), state.motion),
        queue_feat=pick(commit, sg(take(outputs.queue_feat)), state.queue_feat),
        queue_mask=pick(commit, take(outputs.queue_mask), state.queue_mask),
        next_id=state.next_id + jnp.sum(new_track & commit).astype(jnp.int32),
    )


def allocate_births(candidate, score, free):
    """Fresh queries -> free slots, highest score first.

    candidate [M] bool, score [M], free [K] bool -> (source [K] int32 (-1 = no birth),
    overflow [] bool: more candidates than free slots).
    """
    M, K = candidate.shape[0], free.shape[0]
    key = jnp.where(candidate, score, -jnp.inf)
    order = jnp.argsort(-key)                                   # candidates by score, desc
    rank = jnp.zeros((M,), jnp.int32).at[order].set(jnp.arange(M, dtype=jnp.int32))
    free_slots = jnp.argsort(~free, stable=True)                # free slots first, in order
    n_free = jnp.sum(free)
    n_cand = jnp.sum(candidate)
    accepted = candidate & (rank < n_free)
    target = jnp.where(accepted, free_slots[jnp.clip(rank, 0, K - 1)], K)   # K = dropped
    source = jnp.full((K,), -1, jnp.int32).at[target].set(jnp.arange(M, dtype=jnp.int32), mode="drop")
    return source, n_cand > n_free


def unduplicated_births(candidate, score, centre, label, track_live, track_centre, track_label, radius: tuple):
    """``tracker.birth_nms``: candidate [M] bool, score [M], centre [M, 2] xy m, label [M]; the tracks that live on
    this frame: track_live [K], track_centre [K, 2], track_label [K]; radius: one per class (m) -> candidate [M]
    without the births that lie closer than their class's radius to a live track of their class or to a
    better-scoring birth of their class (circle NMS, pfjax.tracker.nms)."""
    r = jnp.asarray(radius, jnp.float32)[jnp.clip(label, 0, len(radius) - 1)]                     # [M]
    d = jnp.linalg.norm(centre[:, None] - track_centre[None], axis=-1)                             # [M, K]
    on_track = jnp.any(track_live[None] & (track_label[None] == label[:, None]) & (d < r[:, None]), axis=1)
    order = jnp.argsort(-jnp.where(candidate, score, -jnp.inf))                                    # best first
    keep = circle_nms(centre[order], label[order], (candidate & ~on_track)[order], tuple(radius))
    return jnp.zeros_like(candidate).at[order].set(keep)


def life_cycle(cfg, state: TrackerState, outputs):
    """Inference life cycle of one frame -> (state, aux). ``state`` is the propagated state the
    outputs were computed from."""
    t = cfg.tracker
    K = state.live.shape[0]
    M = outputs.refined_logits.shape[0] - K
    scores, labels = outputs.scores, outputs.labels
    tracking = jnp.isin(labels, jnp.asarray(t.tracking_labels, jnp.int32))
    if not t.class_filter:
        tracking = jnp.ones_like(tracking)
    s_trk, tracking_trk = scores[M:], tracking[M:]
    confident = state.live & (s_trk >= t.record_threshold)
    low = state.live & ~confident
    misses = state.misses + 1
    dies = low & (misses >= t.max_age)
    if t.drop_outside:  # propagated out of pc_range in x or y: gone, whatever its score
        outside = jnp.any((state.ref[:, :2] < 0.0) | (state.ref[:, :2] > 1.0), axis=-1) & state.live
        confident, low, dies = confident & ~outside, low & ~outside, dies & ~outside
    else:
        outside = jnp.zeros_like(dies)
    keep_low = low & ~dies
    extend = keep_low if t.extension else jnp.zeros_like(keep_low)
    # no extension: take the noisy outputs (a non-tracking argmax class removes the track, §5)
    commit_low = jnp.zeros_like(keep_low) if t.extension else keep_low & tracking_trk
    committed = (confident & tracking_trk) | commit_low
    source = jnp.where(committed, M + jnp.arange(K), -1)
    birth = t.record_threshold if t.birth_threshold is None else t.birth_threshold
    candidate = (scores[:M] > birth) & tracking[:M] & outputs.valid[:M]   # birth: score > 0.4 (§5.1)
    # Births into slots that are free after this frame's commits/extensions.
    free = ~(committed | extend)
    if t.birth_nms:
        box = jnp.where(committed[:, None], outputs.refined_boxes[M:], state.box)
        label = jnp.where(committed, labels[M:], state.label)
        candidate = unduplicated_births(candidate, scores[:M], outputs.refined_boxes[:M, :2], labels[:M],
                                        ~free, box[:, :2], label, t.nms_radius)
    birth_src, overflow = allocate_births(candidate, scores[:M], free)
    source = jnp.where(birth_src >= 0, birth_src, source)
    new_state = write_tracks(state, outputs, source, new_track=birth_src >= 0, extend=extend)
    # Without extension the low-score tracks still count misses.
    new_state = new_state.replace(
        misses=jnp.where(commit_low, misses, new_state.misses),
        overflow=state.overflow | overflow)
    removed = (confident | (keep_low & ~extend)) & ~tracking_trk   # non-tracking class
    aux = dict(births=jnp.sum(birth_src >= 0), deaths=jnp.sum(dies | outside | removed),
               extended=jnp.sum(extend), overflow=overflow)
    return new_state, aux


def emit(cfg, state: TrackerState):
    """Fixed-shape outputs of the current frame: top ``max_outputs`` live tracks by score."""
    t = cfg.tracker
    K, K_out = state.live.shape[0], t.max_outputs
    ok = state.live & (state.score >= t.output_threshold)
    if not t.emit_extended:
        ok = ok & ~state.extended
    if t.class_filter:
        ok = ok & jnp.isin(state.label, jnp.asarray(t.tracking_labels, jnp.int32))
    ok = ok & (jnp.abs(state.box[:, 0]) <= t.output_range) & (jnp.abs(state.box[:, 1]) <= t.output_range)
    key = jnp.where(ok, state.score, -jnp.inf)
    n = min(K, K_out)
    _, idx = jax.lax.top_k(key, n)
    valid = ok[idx]
    forecast = state.box[idx, None, 0:2] + jnp.cumsum(state.motion[idx], axis=1)
    out = dict(
        boxes=state.box[idx], scores=state.score[idx], labels=state.label[idx],
        ids=state.ids[idx], forecast=forecast, valid=valid)
    out = {k: jnp.where(valid.reshape((-1,) + (1,) * (v.ndim - 1)), v, _fill(v)) for k, v in out.items()}
    out["valid"] = valid
    if n < K_out:
        pad = K_out - n
        out = {k: jnp.concatenate([v, jnp.broadcast_to(_fill(v), (pad,) + v.shape[1:])], 0)
               for k, v in out.items()}
    return out


def _fill(v):
    if v.dtype == jnp.bool_:
        return jnp.zeros((), bool)
    if jnp.issubdtype(v.dtype, jnp.integer):
        return jnp.full((), -1, v.dtype)
    return jnp.zeros((), v.dtype)
