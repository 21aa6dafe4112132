"""What pfjax's jitted functions share: a PRNG key that is cheap to compile.

(Compile options are not set per jit: the test suite sets ``XLA_FLAGS=--xla_backend_optimization_level=0``
for its process, which compiles ~2x faster at test shapes; real runs keep XLA's default.)
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def fast_key(rng):
    """A threefry key -> an 'rbg' key made from its bits (deterministic). Threefry sampling
    takes XLA:CPU seconds to compile per call site; rbg a fraction of that. Used for the
    parameter initialisers and dropout."""
    if jnp.issubdtype(rng.dtype, jax.dtypes.prng_key):
        rng = jax.random.key_data(rng)
    d = jnp.ravel(rng).astype(jnp.uint32)
    d = jnp.concatenate([d, d])[:4] if d.shape[0] < 4 else d[:4]
    return jax.random.wrap_key_data(d, impl="rbg")
