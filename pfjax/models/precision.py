"""Mixed precision and rematerialisation (docs/METHOD.md §10; pfjax options, not in the released code).

* ``train.precision`` "bfloat16": parameters and optimiser state stay float32; the backbone, neck, position
  embeddings, attention and FFNs compute in bfloat16 (flax modules' ``dtype``; ``param_dtype`` stays float32,
  so the gradients reach the float32 master copy through the casts). LayerNorm / GroupNorm statistics and the
  attention softmax run in float32; the cls / box / motion heads, box decoding, losses, matching and the tracker
  state are float32 (every floating model output is cast back). Tracking takes the same field.
* ``model.remat``: ``jax.checkpoint`` (policy ``model.remat_policy``, a name of ``jax.checkpoint_policies``)
  around each backbone block ("backbone"), each decoder layer ("decoder"), the past / future reasoning blocks
  ("reasoning"), and the body of the training clip's scan over frames ("frames": the scan keeps only the
  per-frame carry, the tracker state, and recomputes a frame's forward in its backward).

Both default off; off, no module sees a dtype or a checkpoint, so the default program is the one before them.
"""
from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from pfjax.configs.base import REMAT_PARTS, REMAT_POLICIES  # noqa: F401 (re-exported)


def compute_dtype(cfg):
    """The compute dtype modules get for ``cfg`` (a Config): None (float32, flax's inference) or bfloat16."""
    return jnp.bfloat16 if cfg.train.precision == "bfloat16" else None


def policy(name: str):
    """A named ``jax.checkpoint_policies`` policy (one that takes no arguments)."""
    return getattr(jax.checkpoint_policies, name)


def remat(cls, on: bool, policy_name: str, static_argnums: tuple):
    """``cls`` or ``nn.remat(cls)`` with the named policy; ``static_argnums`` count ``self`` as 0 (the Python
    ``train`` flag). The parameters keep their names (the instance's ``name`` is given by the caller)."""
    if not on:
        return cls
    return nn.remat(cls, policy=policy(policy_name), static_argnums=static_argnums)


def checkpoint_fn(fn, on: bool, policy_name: str):
    """``fn`` or ``jax.checkpoint(fn)`` with the named policy (the clip's scan body)."""
    return jax.checkpoint(fn, policy=policy(policy_name)) if on else fn


def to_float32(tree):
    """Every floating leaf of ``tree`` as float32 (None leaves kept)."""
    return jax.tree.map(lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree)
