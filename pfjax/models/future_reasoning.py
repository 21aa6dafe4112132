"""Future reasoning (paper §3.3, docs/METHOD.md §4.1): motion prediction.

``fut_len`` zero-initialised motion tokens per query attend to that query's detached
history (self-attention among themselves, cross-attention to the queue); the time
embedding spans ``hist_len + fut_len`` steps; an MLP gives per-step (dx, dy) displacements
in metres in the current LiDAR frame. ``motion_dim`` < C runs the head in a narrower
space (projected in and out) to save compute on CPU.

``layout`` "released" (``model.reasoning_layers``) is the released code's head: no input projection, a final
LayerNorm after the decoder layers, the shared time embedding of past reasoning, and the MLP
(Linear-LN-ReLU) x 2 + Linear(3), of which the first two outputs (dx, dy) are the motion.
"""
from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from pfjax.models.decoder import DecoderLayer
from pfjax.models.petr import TimeEmbedding


class MotionHead(nn.Module):
    embed_dim: int
    num_heads: int
    ffn_dim: int
    dropout: float
    num_layers: int
    fut_len: int
    layout: str = "pfjax"
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    dtype: Any = None                  # compute dtype of the decoder layers (pfjax.models.precision); the MLP: float32

    @nn.compact
    def __call__(self, queue, queue_mask, train, t_pe=None, past_pe=0.0):
        """queue [Q, H, C_in] (detached), queue_mask [Q, H] -> motion [Q, fut_len, 2]. ``t_pe`` [H+F, C]:
        the shared time embedding ("released"); None: this head's own. ``past_pe`` [Q, H, C_in]: the entries'
        past-position embedding (``model.past_positions``; not detached), added to the queue."""
        q, h, _ = queue.shape
        released = self.layout == "released"
        queue = jax.lax.stop_gradient(queue) + past_pe
        mem = queue if released else nn.Dense(self.embed_dim, dtype=self.dtype, name="in_proj")(queue)
        if t_pe is None:
            t_pe = TimeEmbedding(self.embed_dim, name="time_pe")(
                jnp.linspace(0.0, 1.0, h + self.fut_len))           # [H+F, C]
        x = jnp.zeros((q, self.fut_len, self.embed_dim), mem.dtype)
        pos = jnp.broadcast_to(t_pe[h:], x.shape)
        mem_pos = jnp.broadcast_to(t_pe[:h], mem.shape)
        self_mask = jnp.ones((q, self.fut_len, self.fut_len), bool)
        cross_mask = jnp.broadcast_to(queue_mask[:, None, :], (q, self.fut_len, h))
        for i in range(self.num_layers):
            x = DecoderLayer(self.embed_dim, self.num_heads, self.ffn_dim, self.dropout, eps=self.eps,
                             dtype=self.dtype, name=f"layer{i}")(x, pos, mem, mem_pos, self_mask, cross_mask, train)
        if released:
            x = nn.LayerNorm(epsilon=self.eps, name="final_norm")(x)
            for i in range(2):
                x = nn.relu(nn.LayerNorm(epsilon=self.eps, name=f"ln{i}")(nn.Dense(self.embed_dim, name=f"fc{i}")(x)))
            return nn.Dense(3, name="out")(x)[..., :2]
        y = nn.relu(nn.Dense(self.embed_dim, name="mlp0")(x))
        return nn.Dense(2, name="mlp1")(y)
