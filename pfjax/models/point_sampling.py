"""Point sampling: every query starts from the image features under its own reference point
(pfjax option ``model.point_sampling``, not in PF-Track; the feature sampling of DETR3D).

PETR's decoder reads the cameras only through global cross-attention, whose weights depend on
the query solely through a learned position embedding; trained from scratch on a CPU budget those
weights stay nearly query-independent, every query gets the same features and the same score
(docs/RESEARCH_LOG.md). Point sampling gives each query its own evidence before the
decoder: its reference point is projected into every camera, the token map is sampled there
(bilinear), and

    x_q += Dense( mean_{n visible} MLP([ f_n(u_nq, v_nq), log d_nq, aux_n(u_nq, v_nq) - (0, log d_nq) ]) )

where d_nq is the point's depth in camera n and aux_n the auxiliary 2-D head's class logits and
log depth (``model.aux_2d``; left out without it), so "an object is drawn here *at my depth*" is one
comparison away. With ``model.point_sampling_layers`` the same module (shared weights) samples
again after every decoder layer but the last, under that layer's box centres (DETR3D's iterative
refinement; the reference point of a small object's query is often a token away from it). The
global cross-attention of the decoder is unchanged. Measured: docs/RESEARCH_LOG.md "2026-12-13: point sampling".
"""
from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from pfjax.geometry import project_points


def bilinear(fmap, uv, stride: int):
    """fmap [N, h, w, C], uv [N, Q, 2] pixel coordinates -> ([N, Q, C] features, [N, Q] inside)."""
    n, h, w, _ = fmap.shape
    x = uv[..., 0] / stride - 0.5                                         # token-centre coordinates
    y = uv[..., 1] / stride - 0.5
    inside = (x > -1.0) & (x < w) & (y > -1.0) & (y < h)
    x0, y0 = jnp.floor(x), jnp.floor(y)
    out = 0.0
    cam = jnp.arange(n)[:, None]
    for dx in (0, 1):
        for dy in (0, 1):
            xi, yi = x0 + dx, y0 + dy
            wgt = (1.0 - jnp.abs(x - xi)) * (1.0 - jnp.abs(y - yi))
            ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            f = fmap[cam, jnp.clip(yi, 0, h - 1).astype(jnp.int32), jnp.clip(xi, 0, w - 1).astype(jnp.int32)]
            out = out + f * jnp.where(ok, wgt, 0.0)[..., None]
    return out, inside


class PointSampling(nn.Module):
    """(fmap [N, h, w, C], image_logits [N, h, w, K + 1] or None, lidar2img [N, 4, 4], ref_xyz [Q, 3]
    in metres) -> [Q, C] to add to the query content (zeros where no camera sees the point)."""
    embed_dim: int
    stride: int
    depth_min: float = 0.5
    aux_stride: int = 0                # stride of image_logits' grid (0: the fmap's)

    @nn.compact
    def __call__(self, fmap, image_logits, lidar2img, ref_xyz):
        ref_xyz = jax.lax.stop_gradient(ref_xyz)
        uv, d = project_points(lidar2img.astype(jnp.float32), ref_xyz, xp=jnp)    # [N, Q, 2], [N, Q]
        feat, inside = bilinear(fmap, uv, self.stride)                              # [N, Q, C]
        visible = inside & (d > self.depth_min)
        logd = jnp.log(jnp.maximum(d, self.depth_min))[..., None]                   # [N, Q, 1]
        parts = [feat, logd]
        if image_logits is not None:
            aux, _ = bilinear(jax.lax.stop_gradient(image_logits), uv, self.aux_stride or self.stride)
            parts.append(aux.at[..., -1:].add(-logd))                               # logits, depth gap
        h = nn.relu(nn.Dense(self.embed_dim, name="fc1")(jnp.concatenate(parts, -1)))
        h = nn.Dense(self.embed_dim, name="fc2")(h)                                 # [N, Q, C]
        vis = visible.astype(h.dtype)[..., None]
        pooled = (h * vis).sum(0) / jnp.maximum(vis.sum(0), 1.0)                    # [Q, C]
        return nn.Dense(self.embed_dim, name="out")(nn.LayerNorm(name="norm")(pooled)) * (vis.sum(0) > 0)
