"""Helpers every pfjax jit shares: compile options, a cheap PRNG key, "are we inside a trace?"."""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp


def compiler_options():
    """XLA compile options for pfjax's own jits: ``PFJAX_XLA_OPT_LEVEL=0`` (set by the test
    suite) compiles ~2x faster and runs ~2x slower; unset = XLA's default."""
    level = os.environ.get("PFJAX_XLA_OPT_LEVEL")
    return None if level in (None, "") else {"xla_backend_optimization_level": int(level)}


def is_traced(*trees) -> bool:
    """True when any leaf is a tracer (we are inside jit / vmap / eval_shape), where a nested jit may not
    set compile options: callers then run their body directly."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def fast_key(rng):
    """A threefry key -> an 'rbg' key made from its bits (deterministic). Threefry sampling
    takes XLA:CPU seconds to compile per call site; rbg a fraction of that. Used for the
    parameter initialisers and dropout."""
    if jnp.issubdtype(rng.dtype, jax.dtypes.prng_key):
        rng = jax.random.key_data(rng)
    d = jnp.ravel(rng).astype(jnp.uint32)
    d = jnp.concatenate([d, d])[:4] if d.shape[0] < 4 else d[:4]
    return jax.random.wrap_key_data(d, impl="rbg")
