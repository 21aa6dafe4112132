"""PETR 3-D position embedding of the camera tokens, and sine embeddings (docs/METHOD.md §2.2-2.3).

For each stride-16 pixel (u, v) and ``D`` LID depth bins ``d_i = 1 + (61.2-1)/(D(D+1)) i(i+1)``
the frustum point (u d, v d, d, 1) is mapped by inverse(lidar2img) into LiDAR space,
normalised by ``position_range``, inverse-sigmoid, and an MLP (3D -> 4C -> C) gives the
embedding added to the keys. With ``model.multiview_pe`` (the released code's
``with_multiview=True``) a second term is added: PETR's ``SinePositionalEncoding3D`` of each
token's (camera, row, column), normalised to (0, 1], 128 features per axis (C/2 here), through
``adapt_pos3d`` (1x1 MLP 3C/2 -> 4C -> C).
"""
from __future__ import annotations

import math
from typing import Any

import flax.linen as nn
import jax.numpy as jnp


def inverse_sigmoid(x, eps=1e-5):
    x = jnp.clip(x, 0.0, 1.0)
    return jnp.log(jnp.maximum(x, eps) / jnp.maximum(1.0 - x, eps))


def lid_depths(num_bins, start=1.0, stop=61.2):
    """[D] linear-increasing depth bins of PETR."""
    i = jnp.arange(num_bins, dtype=jnp.float32)
    return start + (stop - start) / (num_bins * (num_bins + 1)) * i * (i + 1)


def frustum_points(lidar2img, h, w, stride, depths, offset=0.5):
    """lidar2img [N, 4, 4], feature grid (h, w) -> LiDAR points [N, h, w, D, 3]; pixel u = (column + offset)
    * stride (``model.pe_pixel_offset``: 0.5 = pixel centres, 0.0 = the released code's)."""
    u = (jnp.arange(w, dtype=jnp.float32) + offset) * stride
    v = (jnp.arange(h, dtype=jnp.float32) + offset) * stride
    d = depths
    uu, vv, dd = jnp.meshgrid(u, v, d, indexing="xy")            # [h, w, D]
    pix = jnp.stack([uu * dd, vv * dd, dd, jnp.ones_like(dd)], -1)  # [h, w, D, 4]
    img2lidar = jnp.linalg.inv(lidar2img)                          # [N, 4, 4]
    pts = jnp.einsum("nij,hwdj->nhwdi", img2lidar, pix)
    return pts[..., :3]


def sine_embed(x, num_feats, temperature=10000.0):
    """x [..., A] in [0, 1] -> [..., A * num_feats] sine/cos features (DETR style)."""
    scale = 2 * math.pi
    dim_t = jnp.arange(num_feats, dtype=jnp.float32)
    dim_t = temperature ** (2 * (dim_t // 2) / num_feats)
    p = x[..., None] * scale / dim_t                               # [..., A, F]
    p = jnp.stack([jnp.sin(p[..., 0::2]), jnp.cos(p[..., 1::2])], -1).reshape(p.shape)
    return p.reshape(x.shape[:-1] + (x.shape[-1] * num_feats,))


class PositionEmbedding3D(nn.Module):
    """Camera-token 3-D position embedding; returns [N, h, w, C]."""
    embed_dim: int
    depth_bins: int
    depth_start: float
    depth_max: float
    position_range: tuple
    stride: int
    pixel_offset: float = 0.5
    dtype: Any = None                  # the MLP's compute dtype (the frustum points: float32)

    @nn.compact
    def __call__(self, lidar2img, h, w):
        depths = lid_depths(self.depth_bins, self.depth_start, self.depth_max)
        pts = frustum_points(lidar2img, h, w, self.stride, depths, self.pixel_offset)
        lo = jnp.array(self.position_range[:3], jnp.float32)
        hi = jnp.array(self.position_range[3:], jnp.float32)
        pts = inverse_sigmoid((pts - lo) / (hi - lo))
        n = pts.shape[0]
        x = pts.reshape(n, h, w, self.depth_bins * 3)
        x = nn.relu(nn.Dense(4 * self.embed_dim, dtype=self.dtype, name="fc1")(x))
        return nn.Dense(self.embed_dim, dtype=self.dtype, name="fc2")(x)


def multiview_coords(n, h, w):
    """[n, h, w, 3] (camera, row, column) of every token, each (index + 1) / count: PETR's
    SinePositionalEncoding3D(normalize=True) input for unpadded images."""
    c = [(jnp.arange(k, dtype=jnp.float32) + 1.0) / k for k in (n, h, w)]
    return jnp.stack(jnp.meshgrid(*c, indexing="ij"), -1)


class MultiviewEmbedding(nn.Module):
    """adapt_pos3d(sine3d(camera, row, column)) -> [n, h, w, C] (``model.multiview_pe``)."""
    embed_dim: int
    dtype: Any = None

    @nn.compact
    def __call__(self, n, h, w):
        x = sine_embed(multiview_coords(n, h, w), self.embed_dim // 2)
        x = nn.relu(nn.Dense(4 * self.embed_dim, dtype=self.dtype, name="fc1")(x))
        return nn.Dense(self.embed_dim, dtype=self.dtype, name="fc2")(x)


class QueryPositionEmbedding(nn.Module):
    """Query PE = MLP(sine3d(ref)), ref [..., 3] normalised -> [..., C] (shared by all queries)."""
    embed_dim: int

    @nn.compact
    def __call__(self, ref):
        x = sine_embed(ref, self.embed_dim // 2)
        x = nn.relu(nn.Dense(self.embed_dim, name="fc1")(x))
        return nn.Dense(self.embed_dim, name="fc2")(x)


class TimeEmbedding(nn.Module):
    """Time PE = MLP(sine1d(t)), t [..., T] in [0, 1] -> [..., T, C]."""
    embed_dim: int

    @nn.compact
    def __call__(self, t):
        x = sine_embed(t[..., None], self.embed_dim)
        x = nn.relu(nn.Dense(self.embed_dim, name="fc1")(x))
        return nn.Dense(self.embed_dim, name="fc2")(x)
