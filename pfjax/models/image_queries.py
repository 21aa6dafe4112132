"""Image queries: fresh detection queries lifted from the camera tokens (pfjax option
``model.image_queries``, not in PF-Track; the 2-D-to-3-D query initialisation of MV2D and Far3D).

PF-Track's fresh queries are learned reference points with zero content: a query's features
become its own only through the cross-attention weights, and with a backbone trained from scratch
those stay nearly query-independent for thousands of steps (every query gets the same score;
BENCHMARKS.md "First results"). An image query instead starts *on* an object and *from* its
image evidence: the P camera tokens with the highest auxiliary 2-D class score (``model.aux_2d``)
are back-projected at the 2-D head's predicted depth,

    ref_p     = normalize(img2lidar[n_p] @ (u_p d_p, v_p d_p, d_p, 1))     (stop_gradient)
    content_p = memory[token_p]

and appended to the M learned queries (M + P fresh queries). The decoder, the heads, matching
and the tracker treat them like any other fresh query.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from pfjax.models.heads import normalize_centre


def lift_image_queries(image_logits, memory, lidar2img, num: int, stride: int, depth_range, pc_range):
    """image_logits [N, h, w, K + 1] (class logits, log depth), memory [N*h*w, C], lidar2img
    [N, 4, 4] -> (content [P, C], ref [P, 3] normalised to pc_range, clipped to [0, 1])."""
    n, h, w, k1 = image_logits.shape
    flat = jax.lax.stop_gradient(image_logits.reshape(n * h * w, k1))
    _, idx = jax.lax.top_k(flat[:, :-1].max(-1), num)                    # [P] token index
    cam, row, col = idx // (h * w), (idx % (h * w)) // w, idx % w
    u = (col.astype(jnp.float32) + 0.5) * stride
    v = (row.astype(jnp.float32) + 0.5) * stride
    d = jnp.clip(jnp.exp(flat[idx, -1]), *depth_range)
    pix = jnp.stack([u * d, v * d, d, jnp.ones_like(d)], -1)               # [P, 4]
    pts = jnp.einsum("pij,pj->pi", jnp.linalg.inv(lidar2img.astype(jnp.float32))[cam], pix)[:, :3]
    ref = jnp.clip(normalize_centre(pts, pc_range), 0.0, 1.0)
    return memory[idx], jax.lax.stop_gradient(ref)
