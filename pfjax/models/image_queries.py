"""Image queries: fresh detection queries lifted from the camera tokens (pfjax option
``model.image_queries``, not in PF-Track; the 2-D-to-3-D query initialisation of MV2D and Far3D).

PF-Track's fresh queries are learned reference points with zero content: a query's features
become its own only through the cross-attention weights, and with a backbone trained from scratch
those stay nearly query-independent for thousands of steps (every query gets the same score;
BENCHMARKS.md "First results"). An image query instead starts *on* an object and *from* its
image evidence: the P camera tokens with the highest auxiliary 2-D class score (``model.aux_2d``;
with ``model.image_query_peaks`` only the local maxima of that score map) are back-projected at
the 2-D head's predicted depth,

    ref_p     = normalize(img2lidar[n_p] @ (u_p d_p, v_p d_p, d_p, 1))     (stop_gradient)
    content_p = memory[token_p]

and appended to the M learned queries (M + P fresh queries). The decoder, the heads, matching
and the tracker treat them like any other fresh query.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.models.heads import normalize_centre


def local_peaks(score):
    """score [N, h, w] -> the same with every token that is not the maximum of its 3x3
    neighbourhood (within its camera) set to -inf (CenterNet-style peak extraction)."""
    pooled = jax.lax.reduce_window(score, -jnp.inf, jax.lax.max, (1, 3, 3), (1, 1, 1), "SAME")
    return jnp.where(score >= pooled, score, -jnp.inf)


def lift_image_queries(image_logits, memory, lidar2img, num: int, stride: int, depth_range, pc_range,
                       peaks: bool = False):
    """image_logits [N, h, w, K + 1] (class logits, log depth), memory [N*h*w, C], lidar2img
    [N, 4, 4] -> (content [P, C], ref [P, 3] normalised to pc_range, clipped to [0, 1]). With
    ``peaks`` only local maxima of the score map compete (one query per blob, not P tokens of the
    nearest objects); when there are fewer than P peaks the rest are arbitrary tokens."""
    n, h, w, k1 = image_logits.shape
    logits = jax.lax.stop_gradient(image_logits)
    score = logits[..., :-1].max(-1)                                      # [N, h, w]
    if peaks:
        score = local_peaks(score)
    flat = logits.reshape(n * h * w, k1)
    _, idx = jax.lax.top_k(score.reshape(-1), num)                        # [P] token index
    cam, row, col = idx // (h * w), (idx % (h * w)) // w, idx % w
    u = (col.astype(jnp.float32) + 0.5) * stride
    v = (row.astype(jnp.float32) + 0.5) * stride
    d = jnp.clip(jnp.exp(flat[idx, -1]), *depth_range)
    pix = jnp.stack([u * d, v * d, d, jnp.ones_like(d)], -1)               # [P, 4]
    pts = jnp.einsum("pij,pj->pi", jnp.linalg.inv(lidar2img.astype(jnp.float32))[cam], pix)[:, :3]
    ref = jnp.clip(normalize_centre(pts, pc_range), 0.0, 1.0)
    return memory[idx], jax.lax.stop_gradient(ref)
