"""Position-embedding alignment: a self-supervised auxiliary loss (pfjax option, not in the paper).

PETR finds objects because a query's position embedding ``query_pe(ref)`` matches the keys'
3-D position embedding of the camera tokens whose rays pass near ``ref``; with a backbone trained
from scratch on little data that match can fail to appear (``experiments/attention_locality.py``).
This loss asks for it directly, from geometry alone (no labels): the first decoder layer's
cross-attention computed from the position terms only,

    logits[h, q, s] = (query_pe(ref_q) Wq_h + bq_h) . (mem_pos_s Wk_h + bk_h) / sqrt(d),

should put its softmax mass on the tokens whose frustum (the token's ray at the model's depth
bins) passes within ``radius`` m (bird's eye view) of the query's reference point:

    loss = mean over heads and queries (with such a token) of -log sum_{s on-ray} softmax(logits)[s].

The on-ray mask is geometry (under stop_gradient); the gradient reaches the query and key position
embeddings and layer 0's query/key projections. ``train.pe_align_weight`` (default 0 = off).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

RADIUS = 2.0


def on_ray_mask(frustum, ref_xy, radius: float = RADIUS):
    """frustum [S, D, 3] LiDAR points of every token, ref_xy [Q, 2] metres -> [Q, S] bool."""
    d2 = jnp.sum((frustum[None, :, :, :2] - ref_xy[:, None, None, :]) ** 2, -1)   # [Q, S, D]
    return jnp.min(d2, -1) <= radius ** 2


def alignment_loss(logits, on):
    """logits [H, Q, S], on [Q, S] bool -> mean over heads and the queries with an on-ray token of
    -log(softmax mass on the on-ray tokens)."""
    has = on.any(-1)                                                              # [Q]
    on_lse = jax.nn.logsumexp(jnp.where(on[None], logits, -jnp.inf), axis=-1)    # [H, Q]
    nll = jax.nn.logsumexp(logits, axis=-1) - jnp.where(has[None], on_lse, 0.0)
    return jnp.sum(jnp.where(has[None], nll, 0.0)) / jnp.maximum(has.sum() * logits.shape[0], 1)


def pe_alignment_loss(params, cfg, lidar2img, radius: float = RADIUS):
    """params of PFTrack(cfg.model), lidar2img [N, 4, 4] (one frame) -> scalar loss."""
    from pfjax.models.heads import denormalize_centre
    from pfjax.models.pftrack import PFTrack
    from pfjax.models.petr import frustum_points, lid_depths

    m = cfg.model
    w_img, h_img = m.image_size
    h, w = h_img // m.stride, w_img // m.stride
    l2i = lidar2img.astype(jnp.float32)

    def terms(mod):
        pos = mod.position_embedding(l2i, h, w)
        if m.multiview_pe:
            pos = pos + mod.multiview_embedding(l2i.shape[0], h, w)
        ref = jax.lax.stop_gradient(mod.det_ref)          # trains the embeddings, does not move queries
        return mod.query_pe(ref), pos.reshape(-1, m.embed_dim), ref

    qpe, kpe, ref = PFTrack(m).apply({"params": params}, method=terms)            # [M, C], [S, C], [M, 3]
    attn = params["decoder"]["layer0"]["cross_attn"]["attn"]
    q = jnp.einsum("mc,chd->hmd", qpe, attn["query"]["kernel"]) + attn["query"]["bias"][:, None]
    k = jnp.einsum("sc,chd->hsd", kpe, attn["key"]["kernel"]) + attn["key"]["bias"][:, None]
    logits = jnp.einsum("hmd,hsd->hms", q, k) / jnp.sqrt(q.shape[-1]).astype(q.dtype)
    ref_xy = jax.lax.stop_gradient(denormalize_centre(jnp.clip(ref, 0.0, 1.0), m.pc_range)[:, :2])
    frustum = frustum_points(l2i, h, w, m.stride, lid_depths(m.depth_bins, m.depth_start, m.depth_max), m.pe_pixel_offset)
    on = on_ray_mask(jax.lax.stop_gradient(frustum).reshape(-1, m.depth_bins, 3), ref_xy, radius)
    return alignment_loss(logits, on)
