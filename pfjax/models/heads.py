"""Classification and box-regression heads (docs/METHOD.md §2.5, §3.4 track refinement).

Box code (docs/METHOD.md §1.3): (cx, cy, log w, log l, cz, log h, sin yaw, cos yaw, vx, vy); the
centre channels (0, 1, 4) are offsets in logit space around the reference point, decoded
as ``sigmoid(reg + logit(ref))`` and de-normalised by ``pc_range`` to metres.
"""
from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from pfjax.models.petr import inverse_sigmoid

CENTRE = np.array([0, 1, 4])  # box-code channels of (x, y, z)


class ClsHead(nn.Module):
    """(Linear-LN-ReLU) x 2 + Linear(num_classes), bias prior 0.01."""
    embed_dim: int
    num_classes: int
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)

    @nn.compact
    def __call__(self, x):
        for i in range(2):
            x = nn.relu(nn.LayerNorm(epsilon=self.eps, name=f"ln{i}")(nn.Dense(self.embed_dim, name=f"fc{i}")(x)))
        bias = -math.log((1 - 0.01) / 0.01)
        return nn.Dense(self.num_classes, bias_init=nn.initializers.constant(bias), name="out")(x)


class RegHead(nn.Module):
    """(Linear-ReLU) x 2 + Linear(10); ``layer_norm=True`` gives the track-refinement MLP."""
    embed_dim: int
    code_size: int = 10
    layer_norm: bool = False
    eps: float = 1e-6                  # LayerNorm epsilon (model.layer_norm_eps)
    zero_init: bool = False            # model.zero_box_init: the last Linear starts at zero (boxes on their refs)

    @nn.compact
    def __call__(self, x):
        for i in range(2):
            x = nn.Dense(self.embed_dim, name=f"fc{i}")(x)
            if self.layer_norm:
                x = nn.LayerNorm(epsilon=self.eps, name=f"ln{i}")(x)
            x = nn.relu(x)
        init = dict(kernel_init=nn.initializers.zeros) if self.zero_init else {}
        return nn.Dense(self.code_size, name="out", **init)(x)


def normalize_centre(xyz, pc_range):
    lo = jnp.asarray(pc_range[:3], jnp.float32)
    hi = jnp.asarray(pc_range[3:], jnp.float32)
    return (xyz - lo) / (hi - lo)


def denormalize_centre(p, pc_range):
    lo = jnp.asarray(pc_range[:3], jnp.float32)
    hi = jnp.asarray(pc_range[3:], jnp.float32)
    return p * (hi - lo) + lo


def xy_span(pc_range):
    """[2] metres spanned by ``pc_range`` in x and y (a normalised unit of the reference point)."""
    return jnp.asarray([pc_range[3] - pc_range[0], pc_range[4] - pc_range[1]], jnp.float32)


def decode_box(reg, ref, pc_range):
    """reg [..., 10] raw, ref [..., 3] normalised -> box code [..., 10] (centre in metres)."""
    centre = jax.nn.sigmoid(reg[..., CENTRE] + inverse_sigmoid(ref))
    centre = denormalize_centre(centre, pc_range)
    return reg.at[..., CENTRE].set(centre)


def box_ref(box, pc_range):
    """box code [..., 10] -> normalised centre [..., 3] (the reference point it implies)."""
    return normalize_centre(box[..., CENTRE], pc_range)


class Aux2DHead(nn.Module):
    """Per-token Linear(C -> num_classes + 1): class logits (bias prior 0.01) and log depth
    (bias log 20 m). The auxiliary 2-D head of ``model.aux_2d`` (pfjax.train.aux2d)."""
    num_classes: int

    @nn.compact
    def __call__(self, x):
        prior = -math.log((1 - 0.01) / 0.01)

        def bias(key, shape, dtype=jnp.float32):
            return jnp.concatenate([jnp.full((self.num_classes,), prior), jnp.full((1,), math.log(20.0))]).astype(dtype)
        return nn.Dense(self.num_classes + 1, bias_init=bias, name="out")(x)
