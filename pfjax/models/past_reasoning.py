"""Past reasoning (paper §3.2, docs/METHOD.md §3): query refinement (cross-frame attention over
each query's own query queue with a time embedding, then cross-object attention over all
valid queries with the 3-D query embedding) and track refinement (new cls/reg MLPs); beyond the released code
(``model.past_positions`` / ``history_smoothing`` / ``velocity_from_past``, docs/METHOD.md §9.10) the queue's past
centres embedded into cross-frame attention, the refined centre smoothed over them and the velocity drawn from them.

``layout`` is ``model.reasoning_layers``: "pfjax" (cross-frame = cross-attn + FFN, cross-object =
self-attn + FFN) or "released" (the released code's PETR decoder layers, self-attn -> cross-attn -> FFN,
and a final LayerNorm; cross-object cross-attends to its own input, the cross-frame outputs).
"""
from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from pfjax.models.decoder import FFN, Attention, DecoderLayer
from pfjax.models.heads import ClsHead, RegHead, decode_box
from pfjax.models.petr import TimeEmbedding


class CrossFrameAttention(nn.Module):
    """Query = current feature, keys/values = its own history (current last).

    feat [Q, C], queue [Q, H, C], queue_mask [Q, H] -> [Q, C]. Padded history is masked.
    """
    embed_dim: int
    num_heads: int
    ffn_dim: int
    dropout: float
    num_layers: int
    layout: str = "pfjax"
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    dtype: Any = None                  # compute dtype (pfjax.models.precision)

    @nn.compact
    def __call__(self, feat, queue, queue_mask, train, t_pe=None):
        """``t_pe`` [H, C]: the shared time embedding ("released"); None: this module's own."""
        h = queue.shape[1]
        if t_pe is None:
            t_pe = TimeEmbedding(self.embed_dim, name="time_pe")(jnp.linspace(0.0, 1.0, h))  # [H, C]
        released = self.layout == "released"
        x = feat[:, None, :]                                   # [Q, 1, C]
        pos = jnp.broadcast_to(t_pe[-1], x.shape)
        mask = queue_mask[:, None, :]                          # [Q, 1, H]
        self_mask = jnp.ones((x.shape[0], 1, 1), bool) if released else None
        for i in range(self.num_layers):
            x = DecoderLayer(self.embed_dim, self.num_heads, self.ffn_dim, self.dropout,
                             self_attn=released, eps=self.eps, dtype=self.dtype, name=f"layer{i}")(
                x, pos, queue, jnp.broadcast_to(t_pe, queue.shape), self_mask, mask, train)
        if released:
            x = nn.LayerNorm(epsilon=self.eps, dtype=self.dtype, name="final_norm")(x)
        return x[:, 0]


class CrossObjectAttention(nn.Module):
    """Self-attention over all valid queries, PE = 3-D query embedding: [Q, C] -> [Q, C].

    Invalid (dead / empty) slots are masked as keys, so the result over valid queries is
    equivariant to any permutation of the slots."""
    embed_dim: int
    num_heads: int
    ffn_dim: int
    dropout: float
    num_layers: int
    layout: str = "pfjax"
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    dtype: Any = None                  # compute dtype (pfjax.models.precision)

    @nn.compact
    def __call__(self, feat, pos, valid, train):
        mask = jnp.broadcast_to(valid[None, :], (feat.shape[0], feat.shape[0]))
        x = feat
        if self.layout == "released":   # memory = the input features (and their PE), fixed over the layers
            for i in range(self.num_layers):
                x = DecoderLayer(self.embed_dim, self.num_heads, self.ffn_dim, self.dropout, eps=self.eps,
                                 dtype=self.dtype, name=f"layer{i}")(x, pos, feat, pos, mask, mask, train)
            return nn.LayerNorm(epsilon=self.eps, dtype=self.dtype, name="final_norm")(x)
        for i in range(self.num_layers):
            qk = x + pos
            x = Attention(self.embed_dim, self.num_heads, self.dropout, self.eps, self.dtype, name=f"attn{i}")(
                x, qk, qk, x, mask, train)
            x = FFN(self.embed_dim, self.ffn_dim, self.dropout, self.eps, self.dtype, name=f"ffn{i}")(x, train)
        return x


class TrackRefinement(nn.Module):
    """Refined logits [Q, 10] and boxes [Q, 10]: centre = sigmoid(reg + logit(decoded ref))."""
    embed_dim: int
    num_classes: int
    pc_range: tuple
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    zero_init: bool = False            # model.zero_box_init

    @nn.compact
    def __call__(self, feat, decoded_ref):
        logits = ClsHead(self.embed_dim, self.num_classes, self.eps, name="cls")(feat)
        reg = RegHead(self.embed_dim, layer_norm=True, eps=self.eps, zero_init=self.zero_init, name="reg")(feat)
        return logits, decode_box(reg, decoded_ref, self.pc_range)


class PastPositionEmbedding(nn.Module):
    """``model.past_positions``: each queue entry's displacement from the query's decoded centre and its age ->
    an embedding added to the entry (keys and values of cross-frame attention, the motion head's memory).

    disp [Q, H, 3] metres, age [Q, H] seconds -> [Q, H, C]; zero-initialised (the model starts as without it)."""
    embed_dim: int

    @nn.compact
    def __call__(self, disp, age):
        x = jnp.concatenate([disp / 4.0, jnp.linalg.norm(disp[..., :2], axis=-1, keepdims=True) / 4.0,
                             age[..., None]], -1)                                    # [Q, H, 5], ~unit scale
        x = nn.relu(nn.Dense(self.embed_dim, name="fc1")(x))
        return nn.Dense(self.embed_dim, kernel_init=nn.initializers.zeros, name="fc2")(x)


class HistorySmoothing(nn.Module):
    """``model.history_smoothing``: the refined centre as a weighted mean of this frame's centre and the queue's
    past centres, each carried forward to now by the refined velocity (a parked object's settles on the mean of
    its history, a moving one's follows its steps).

    centre [Q, 3] this frame's refined centre, velocity [Q, 2] m/s, feat [Q, C] the refined query; past_xyz
    [Q, P, 3] metres, past_age [Q, P] s, past_mask [Q, P] -> (centre [Q, 3], weights [Q, P + 1], this frame's last).
    A weight's logit comes from the entry's residual (carried centre - this frame's), its age and the query; the
    last layer is zero-initialised, so the weights start equal over the real entries."""
    hidden: int = 32

    @nn.compact
    def __call__(self, centre, velocity, feat, past_xyz, past_age, past_mask):
        carried = jnp.asarray(past_xyz).at[..., :2].add(velocity[:, None] * past_age[..., None])   # [Q, P, 3]
        resid = carried - centre[:, None]
        x = jnp.concatenate([resid / 2.0, jnp.linalg.norm(resid[..., :2], axis=-1, keepdims=True) / 2.0,
                             past_age[..., None]], -1)                                   # [Q, P, 5]
        h = nn.Dense(self.hidden, name="entry")(x) + nn.Dense(self.hidden, name="query")(feat)[:, None]
        logit = nn.Dense(1, kernel_init=nn.initializers.zeros, name="out")(nn.relu(h))[..., 0]   # [Q, P]
        logit = jnp.concatenate([logit, jnp.zeros_like(logit[:, :1])], 1)                  # [Q, P + 1]
        mask = jnp.concatenate([past_mask, jnp.ones_like(past_mask[:, :1])], 1)
        w = jax.nn.softmax(jnp.where(mask, logit, -jnp.inf), axis=-1)
        points = jnp.concatenate([carried, centre[:, None]], 1)                          # [Q, P + 1, 3]
        return jnp.einsum("qp,qpd->qd", w, points), w


def past_slope(centre, past_xyz, past_age, past_mask):
    """The least-squares velocity through a track's centres: this frame's (age 0) and the queue's past ones.

    centre [Q, 3], past_xyz [Q, P, 3] (this frame's LiDAR coordinates), past_age [Q, P] s, past_mask [Q, P] ->
    (velocity [Q, 2] m/s (0 with no past centre), rms [Q] m of the line's residuals, points [Q])."""
    t = jnp.concatenate([-past_age, jnp.zeros_like(past_age[:, :1])], 1)                      # [Q, P + 1]
    p = jnp.concatenate([past_xyz[..., :2], centre[:, None, :2]], 1)                           # [Q, P + 1, 2]
    m = jnp.concatenate([past_mask, jnp.ones_like(past_mask[:, :1])], 1).astype(p.dtype)
    n = m.sum(1)
    t_mean = (m * t).sum(1) / n
    p_mean = (m[..., None] * p).sum(1) / n[:, None]
    dt, dp = (t - t_mean[:, None]) * m, (p - p_mean[:, None]) * m[..., None]
    stt = (dt * dt).sum(1)
    velocity = (dt[..., None] * dp).sum(1) / jnp.maximum(stt, 1e-6)[:, None] * (n > 1)[:, None]
    resid = dp - dt[..., None] * velocity[:, None]
    return velocity, jnp.sqrt((m * (resid ** 2).sum(-1)).sum(1) / n), n


class PastVelocity(nn.Module):
    """``model.velocity_from_past``: the refined velocity moved towards the least-squares slope of the track's own
    centres (``past_slope``) by a learned gain: v = v_refined + g (v_past - v_refined), g from the two velocities,
    the line's residual, the number of centres and the refined query. g's layer is zero-initialised (the model
    starts as without it) and the slope is read detached: the gain learns when a track's steps are its motion (a
    walker) and when they are its boxes' noise (a parked car).

    centre [Q, 3], velocity [Q, 2], feat [Q, C], past_xyz [Q, P, 3], past_age [Q, P], past_mask [Q, P] ->
    (velocity [Q, 2], gain [Q])."""
    hidden: int = 32

    @nn.compact
    def __call__(self, centre, velocity, feat, past_xyz, past_age, past_mask):
        slope, rms, n = jax.lax.stop_gradient(past_slope(centre, jnp.asarray(past_xyz), past_age, past_mask))
        x = jnp.concatenate([slope - velocity, jnp.linalg.norm(slope, axis=-1, keepdims=True),
                             jnp.linalg.norm(velocity, axis=-1, keepdims=True), rms[:, None], n[:, None] / 3.0], -1)
        h = nn.Dense(self.hidden, name="track")(x) + nn.Dense(self.hidden, name="query")(feat)
        gain = nn.Dense(1, kernel_init=nn.initializers.zeros, name="out")(nn.relu(h))[:, 0] * (n > 1)   # [Q]
        return velocity + gain[:, None] * (slope - velocity), gain
