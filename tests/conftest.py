"""Shared test fixtures. Tests run on CPU at tiny shapes."""
import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Test shapes are tiny, so compile time dominates; XLA's backend optimisation level 0 compiles ~2x
# faster. Set for this process and the commands the tests start (before JAX is imported); real runs
# keep XLA's default. XLA_FLAGS= (empty) in the environment turns it off.
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")
# One persistent compilation cache for this run and every command the tests start, so a program
# compiled once (the tiny configs' steps, scans, inits) is read back by the next process instead.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="pfjax-test-jax-cache-")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
    atexit.register(shutil.rmtree, os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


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
