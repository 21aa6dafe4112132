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


# (models/tracker) XLA:CPU compiles ~3x faster at backend optimisation level 0; test shapes are
# tiny, so compile time dominates the suite. Set PFJAX_TEST_FULL_OPT=1 to keep XLA's default.
if not os.environ.get("PFJAX_TEST_FULL_OPT") and "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()
