"""CenterPoint's circle NMS, fixed shape: the f1 detector's output (``tracker.nms_radius``,
pfjax.tracker.detect) and the tracker's births (``tracker.birth_nms``, pfjax.tracker.life_cycle)."""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


@functools.partial(jax.jit, static_argnums=3)
def circle_nms(centres, labels, valid, radius: tuple):
    """CenterPoint's circle NMS, fixed shape. centres [K, 2] xy, labels [K], valid [K], sorted best first;
    radius: a tuple, one per class (metres) -> valid [K] where a box is dropped when a kept box before it, of
    its class, lies closer than its class's radius. Jitted (one compile per K and radii), so callers outside
    the detector's jit do not retrace it per frame."""
    k = centres.shape[0]
    r = jnp.asarray(radius, jnp.float32)[jnp.clip(labels, 0, len(radius) - 1)]
    close = (labels[:, None] == labels[None]) & (jnp.linalg.norm(centres[:, None] - centres[None], axis=-1) < r[None])
    close &= jnp.arange(k)[:, None] < jnp.arange(k)[None]                          # [j, i]: j before i, near i

    def keep_next(i, keep):
        return keep.at[i].set(keep[i] & ~jnp.any(keep & close[:, i]))
    return jax.lax.fori_loop(0, k, keep_next, valid)
