"""Shared test fixtures. Tests run on CPU at tiny shapes."""
import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory):
    """A small synthetic world: 2 train + 2 val scenes x 10 keyframes at 200x112 (~10 s on CPU).

    Returns (dataroot: Path, version: str). Its scenes carry occlusion episodes, objects
    entering and leaving range, and all 7 tracking classes across the set.
    """
    from pfjax.world import generate

    root = tmp_path_factory.mktemp("tiny_world")
    generate(root, scenes=2, val_scenes=2, samples=10, seed=0, resolution=(200, 112), progress=False)
    return root, "v1.0-trainval"


# (models/tracker) pfjax's own jits (models.init, tracker step/scan/vmap) compile ~2x faster at
# XLA backend optimisation level 0 and test shapes are tiny, so compile time dominates those
# tests. Scoped to pfjax.models/pfjax.tracker jits (per-jit compiler_options), not XLA_FLAGS,
# so other packages' jits keep XLA's default. PFJAX_XLA_OPT_LEVEL= (empty) disables it.
os.environ.setdefault("PFJAX_XLA_OPT_LEVEL", "0")
