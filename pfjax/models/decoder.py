"""PETR transformer decoder (docs/METHOD.md §2.4) and the post-norm attention layers reused by
past and future reasoning.

Masks are boolean ``[..., q, k]`` (True = may attend). Every query keeps at least one
valid key (the fresh detection queries are always valid), so no softmax row is empty.
``dtype``: the compute dtype (None: float32; bfloat16 with ``train.precision``: the softmax and the
LayerNorm statistics stay float32); ``remat``: ``jax.checkpoint`` around each decoder layer
(pfjax.models.precision).
"""
from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax.numpy as jnp

from pfjax.models.precision import remat as remat_cls


class Attention(nn.Module):
    """Multi-head attention + dropout + residual + LayerNorm (post-norm)."""
    embed_dim: int
    num_heads: int
    dropout: float
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    dtype: Any = None

    @nn.compact
    def __call__(self, x, q, k, v, mask, train):
        # mask [..., q_len, k_len] -> [..., 1, q_len, k_len] (heads broadcast)
        y = nn.MultiHeadDotProductAttention(
            num_heads=self.num_heads, qkv_features=self.embed_dim, out_features=self.embed_dim,
            dropout_rate=self.dropout, deterministic=not train, dtype=self.dtype, force_fp32_for_softmax=True,
            name="attn",
        )(q, k, v, mask=None if mask is None else mask[..., None, :, :])
        y = nn.Dropout(self.dropout, deterministic=not train)(y)
        return nn.LayerNorm(epsilon=self.eps, dtype=self.dtype, name="norm")(x + y)


class FFN(nn.Module):
    embed_dim: int
    ffn_dim: int
    dropout: float
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    dtype: Any = None

    @nn.compact
    def __call__(self, x, train):
        y = nn.relu(nn.Dense(self.ffn_dim, dtype=self.dtype, name="fc1")(x))
        y = nn.Dropout(self.dropout, deterministic=not train)(y)
        y = nn.Dense(self.embed_dim, dtype=self.dtype, name="fc2")(y)
        y = nn.Dropout(self.dropout, deterministic=not train)(y)
        return nn.LayerNorm(epsilon=self.eps, dtype=self.dtype, name="norm")(x + y)


class DecoderLayer(nn.Module):
    """Self-attention (optional) -> cross-attention -> FFN, each post-norm.

    x [..., Q, C] with positional embedding ``pos``; memory [..., S, C] with ``mem_pos``
    added to the keys only; ``self_mask`` [..., Q, Q], ``cross_mask`` [..., Q, S].
    """
    embed_dim: int
    num_heads: int
    ffn_dim: int
    dropout: float
    self_attn: bool = True
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    dtype: Any = None

    @nn.compact
    def __call__(self, x, pos, memory, mem_pos, self_mask, cross_mask, train):
        dt = self.dtype
        if self.self_attn:
            qk = x + pos
            x = Attention(self.embed_dim, self.num_heads, self.dropout, self.eps, dt, name="self_attn")(
                x, qk, qk, x, self_mask, train)
        x = Attention(self.embed_dim, self.num_heads, self.dropout, self.eps, dt, name="cross_attn")(
            x, x + pos, memory + mem_pos, memory, cross_mask, train)
        return FFN(self.embed_dim, self.ffn_dim, self.dropout, self.eps, dt, name="ffn")(x, train)



class PETRDecoder(nn.Module):
    """L decoder layers over all camera tokens; returns every layer's output after the
    shared final LayerNorm: [L, Q, C]. ``between(i, out_i) -> (add [Q, C] or None, pos [Q, C] or None)``,
    when given, runs after layer i < L - 1: ``add`` is added to the queries (pfjax's point sampling at each
    layer's boxes) and ``pos`` replaces the query position embedding (pfjax's reference refinement); PETR
    has neither. ``self_mask`` [Q, Q] (default: every valid query sees every valid query)."""
    embed_dim: int
    num_heads: int
    ffn_dim: int
    dropout: float
    num_layers: int
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    dtype: Any = None
    remat: bool = False
    policy: str = "nothing_saveable"

    @nn.compact
    def __call__(self, x, query_pos, memory, mem_pos, query_valid, train, between=None, self_mask=None):
        if self_mask is None:
            self_mask = jnp.broadcast_to(query_valid[None, :], (x.shape[0], x.shape[0]))
        final_norm = nn.LayerNorm(epsilon=self.eps, dtype=self.dtype, name="final_norm")
        layer = remat_cls(DecoderLayer, self.remat, self.policy, (7,))   # (argument 7, train: static)
        outs = []
        for i in range(self.num_layers):
            x = layer(self.embed_dim, self.num_heads, self.ffn_dim, self.dropout, eps=self.eps, dtype=self.dtype,
                      name=f"layer{i}")(x, query_pos, memory, mem_pos, self_mask, None, train)
            outs.append(final_norm(x))
            if between is not None and i < self.num_layers - 1:
                add, pos = between(i, outs[-1])
                x = x if add is None else x + add
                query_pos = query_pos if pos is None else pos
        return jnp.stack(outs)
