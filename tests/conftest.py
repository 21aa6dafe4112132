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


# The files with the longest tests (minutes of training in subprocesses), started first so that under
# ``--dist loadfile`` none of them is left to run alone at the end.
LONGEST_FIRST = ("test_train_multiprocess.py", "test_train_loop.py", "test_centre_head.py", "test_train_pftrack.py",
                 "test_precision_remat.py", "test_eval_agreement.py", "test_interrupt.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # (stable: the rest keep their order)


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject.toml's addopts): a worker per core, at most 4 (each holds a JAX runtime of 1-3 GB).
    The workers share this run's compilation cache (its folder is set above, before they start)."""
    return max(1, min(4, os.cpu_count() or 1))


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
