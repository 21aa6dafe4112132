"""Track re-localisation on the centre head's proposals (pfjax option ``model.relocalise_radius``; not in
PF-Track, docs/METHOD.md §9.5).

PF-Track moves a track query to the next frame along its forecast and lets the decoder refine the box
around that propagated reference point; when the decoder does not move it (the 2026-12-17 drift
measurements), the track stays where it was born. Here each live track's reference point is snapped,
before the decoder, to the best of this frame's lifted proposals within ``radius`` metres (xy) of it, and
the proposal it takes is withdrawn from the fresh queries, so a track and a fresh query do not start on
the same object. Each proposal belongs to the nearest live track within the radius; a track takes the
highest-scoring proposal it owns. Pure function, fixed shapes: scan and vmap unchanged.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def relocalise(track_xyz, track_valid, prop_xyz, prop_score, radius: float):
    """track_xyz [K, 3] metres, track_valid [K] bool, prop_xyz [P, 3] metres, prop_score [P]
    -> (new track_xyz [K, 3] (a track with no proposal near keeps its own, and its gradient), taken [P]
    bool: the proposals tracks moved onto)."""
    K = track_xyz.shape[0]
    d = jnp.linalg.norm(track_xyz[:, None, :2] - prop_xyz[None, :, :2], axis=-1)    # [K, P]
    near = (d <= radius) & track_valid[:, None]
    owner = jnp.argmin(jnp.where(near, d, jnp.inf), axis=0)                          # [P] nearest live track
    own = near.any(0)[None, :] & (owner[None, :] == jnp.arange(K)[:, None])         # [K, P]
    best = jnp.argmax(jnp.where(own, prop_score[None, :], -jnp.inf), axis=1)        # [K]
    moves = own.any(1)
    new_xyz = jnp.where(moves[:, None], jax.lax.stop_gradient(prop_xyz[best]), track_xyz)
    taken = jnp.zeros(prop_xyz.shape[0], bool).at[best].max(moves)
    return new_xyz, taken
