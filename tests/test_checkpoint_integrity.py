"""What a failing disk or a damaged checkpoint does: a full disk during a save ends the run with one line
(the step, the directory, the OS's words, the free space), the partial save removed and the earlier
checkpoints intact; a truncated, bit-flipped or missing file is caught by the step's checksums and called
corrupt (never a config mismatch), and training resumes from the newest intact step, the corrupt one moved
aside. A small tmpfs is the full disk where this process may mount one (root); elsewhere those tests skip
and the ENOSPC path still runs through an orbax save patched to fail as a full disk does."""
import errno
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from pfjax import integrity as I
from pfjax.errors import DatasetError
from pfjax.train.checkpoint import Checkpoints
from pfjax.train.step import TrainState

TX = optax.adam(1e-3)


def toy_state(step: int, n: int = 256 * 1024) -> TrainState:
    """A TrainState of ~1 MiB on disk (random params, which no compression shrinks; Adam's zero moments take
    almost nothing), its values set by ``step``."""
    params = {"w": jax.random.normal(jax.random.key(step), (n,)), "b": {"x": jnp.full((3,), float(step))}}
    return TrainState(step=jnp.asarray(step, jnp.int32), params=params, opt_state=TX.init(params),
                      rng=jax.random.key_data(jax.random.key(step)))


def abstract(state):
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), state)


def saved_run(directory, steps=(1, 2, 3), **kw):
    ck = Checkpoints(directory / "checkpoints", keep=10, **kw)
    for s in steps:
        ck.save(toy_state(s), {"config_name": "toy"}, wait=True)
    ck.close()
    return directory / "checkpoints"


def data_file(step_dir: Path) -> Path:
    """The largest array file of the step's params (a truncation there loses real data)."""
    return max((p for p in (step_dir / "params").rglob("*") if p.is_file() and "/d/" in str(p)),
               key=lambda p: p.stat().st_size)


def can_mount_tmpfs(where: Path) -> bool:
    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)],
                          capture_output=True).returncode == 0 and \
        subprocess.run(["umount", str(where)], capture_output=True).returncode == 0


@pytest.fixture
def small_disk(tmp_path):
    """-> mount(size): a tmpfs of that size at tmp_path/disk, unmounted after the test."""
    where = tmp_path / "disk"
    if not can_mount_tmpfs(where):
        pytest.skip("cannot mount a tmpfs here (not root, or no mount permission)")
    mounted = []

    def mount(size: str, remount=False):
        opts = f"remount,size={size}" if remount else f"size={size}"
        subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], check=True)
        mounted.append(1)
        return where
    yield mount
    if mounted:
        subprocess.run(["umount", str(where)], capture_output=True)


# ---------------------------------------------------------------- checksums


def test_checksums_name_truncated_flipped_and_missing_files(tmp_path):
    step = tmp_path / "7"
    (step / "params" / "d").mkdir(parents=True)
    (step / "params" / "d" / "a").write_bytes(bytes(range(256)) * 4)
    (step / "meta").write_text("{}")
    record = I.write_checksums(step)
    assert set(record) == {"params/d/a", "meta"} and I.has_checksums(step)
    assert I.corruption(step) is None
    f = step / "params" / "d" / "a"
    good = f.read_bytes()
    f.write_bytes(good[:100])
    assert I.corruption(step) == "params/d/a: 100 bytes, 1024 when saved"
    flipped = bytearray(good)
    flipped[500] ^= 0x10   # one bit, same size
    f.write_bytes(bytes(flipped))
    assert I.corruption(step) == "params/d/a: checksum differs from the one saved"
    f.unlink()
    assert I.corruption(step) == "params/d/a: missing"
    (step / I.CHECKSUMS).write_text("{not json")
    assert I.corruption(step) == f"{I.CHECKSUMS} unreadable"
    assert I.corruption(tmp_path / "no_record") is None   # a step saved before checksums: read as it is


def test_every_saved_step_records_its_checksums_and_restores_bit_for_bit(tmp_path):
    ck_dir = saved_run(tmp_path)
    for s in (1, 2, 3):
        assert I.has_checksums(ck_dir / str(s)) and I.corruption(ck_dir / str(s)) is None
    ck = Checkpoints(ck_dir)
    state, step = ck.restore(abstract(toy_state(0)), warn=pytest.fail)
    ck.close()
    assert step == 3
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(toy_state(3))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ---------------------------------------------------------------- restoring


@pytest.mark.parametrize("damage", ["truncated", "bit_flipped", "file_missing"])
def test_corrupt_newest_is_skipped_with_a_warning_and_moved_aside(tmp_path, damage):
    ck_dir = saved_run(tmp_path)
    f = data_file(ck_dir / "3")
    if damage == "truncated":
        f.write_bytes(f.read_bytes()[:10])
    elif damage == "bit_flipped":
        b = bytearray(f.read_bytes())
        b[len(b) // 2] ^= 1
        f.write_bytes(bytes(b))
    else:
        f.unlink()
    said = []
    ck = Checkpoints(ck_dir)
    state, step = ck.restore(abstract(toy_state(0)), warn=said.append)
    assert step == 2 and ck.latest_step() == 2
    ck.close()
    np.testing.assert_array_equal(np.asarray(state.params["w"]), np.asarray(toy_state(2).params["w"]))
    assert len(said) == 1 and said[0].startswith("warning: checkpoint 3 is corrupt (params/") and \
        "resuming from step 2" in said[0], said
    assert str(f.relative_to(ck_dir / "3")) in said[0]
    assert sorted(p.name for p in ck_dir.iterdir()) == ["1", "2"]
    assert (tmp_path / I.CORRUPT_DIR / "3").is_dir()   # moved, not deleted


def test_a_corrupt_older_checkpoint_is_detected_too(tmp_path):
    ck_dir = saved_run(tmp_path)
    f = data_file(ck_dir / "1")
    f.write_bytes(f.read_bytes()[:-1])
    said = []
    ck = Checkpoints(ck_dir)
    _, step = ck.restore(abstract(toy_state(0)), warn=said.append)
    ck.close()
    assert step == 3
    assert len(said) == 1 and "checkpoint 1 is corrupt" in said[0] and "resuming" not in said[0]


def test_no_intact_checkpoint_is_an_error_that_moves_nothing(tmp_path):
    ck_dir = saved_run(tmp_path, steps=(1, 2))
    for s in (1, 2):
        f = data_file(ck_dir / str(s))
        f.write_bytes(b"")
    ck = Checkpoints(ck_dir)
    with pytest.raises(I.CheckpointError, match="no intact checkpoint: checkpoint 2 is corrupt .*checkpoint 1 is corrupt"):
        ck.restore(abstract(toy_state(0)))
    ck.close()
    assert sorted(p.name for p in ck_dir.iterdir()) == ["1", "2"]


@pytest.mark.parametrize("where, reason", [("/d/", "params metadata unreadable"),
                                           ("ocdbt.process_0/d/", "arrays unreadable: ")])
def test_unreadable_step_without_checksums_is_corrupt_not_a_config_mismatch(tmp_path, where, reason):
    """A step saved before checksums existed: a damage the reader meets (in the tree's metadata or in the
    arrays) is still called corrupt."""
    ck_dir = saved_run(tmp_path, steps=(1, 2))
    (ck_dir / "2" / I.CHECKSUMS).unlink()
    for p in (ck_dir / "2" / "params").rglob("*"):
        if p.is_file() and where in str(p):
            p.write_bytes(b"\0" * 8)
    said = []
    ck = Checkpoints(ck_dir)
    _, step = ck.restore(abstract(toy_state(0)), warn=said.append)
    ck.close()
    assert step == 1 and len(said) == 1 and f"checkpoint 2 is corrupt ({reason}" in said[0], said


def test_another_config_is_a_mismatch_not_corruption(tmp_path):
    ck_dir = saved_run(tmp_path, steps=(1,))
    ck = Checkpoints(ck_dir)
    with pytest.raises(DatasetError, match=r"does not match this config's model/optimiser \(params: parameter "
                                           r"\['w'\] has shape \(262144,\), model needs \(8,\)\)") as e:
        ck.restore(abstract(toy_state(0, n=8)))
    ck.close()
    assert not isinstance(e.value, I.CheckpointError)
    assert (ck_dir / "1").is_dir()


def test_tracking_from_a_workdir_skips_a_corrupt_newest_step(tmp_path):
    from pfjax.models.load import params_dir

    ck_dir = saved_run(tmp_path)
    assert params_dir(tmp_path) == ck_dir / "3" / "params"
    data_file(ck_dir / "3").write_bytes(b"x")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert params_dir(tmp_path) == ck_dir / "2" / "params"
    assert len(w) == 1 and "checkpoints/3 is corrupt" in str(w[0].message)
    with pytest.raises(I.CheckpointError, match="checkpoint corrupt"):
        params_dir(ck_dir / "3")


# ---------------------------------------------------------------- saving


def test_full_disk_during_a_save_one_error_partial_removed_earlier_intact(small_disk):
    disk = small_disk("2600k")   # two toy checkpoints (~1 MiB each) fit, the third does not
    ck = Checkpoints(disk / "run" / "checkpoints", keep=10)
    ck.save(toy_state(1), {}, wait=True)
    ck.save(toy_state(2), {}, wait=True)
    before = {s: json.loads((disk / "run" / "checkpoints" / str(s) / I.CHECKSUMS).read_text()) for s in (1, 2)}
    t0 = time.perf_counter()
    with pytest.raises(I.CheckpointError) as e:
        ck.save(toy_state(3), {})   # asynchronous: the error comes from the background write
        for _ in range(200):
            ck.poll()
            time.sleep(0.01)
    assert time.perf_counter() - t0 < 5
    ck.close()
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"saving checkpoint 3 to {disk / 'run' / 'checkpoints'} failed: "
                                              "no space left on device; its partial files were removed (")
    assert "checkpoints 1, 2 are intact (a rerun resumes from step 2)" in msg and "KiB free now" in msg
    assert sorted(p.name for p in (disk / "run" / "checkpoints").iterdir()) == ["1", "2"]   # no temporary
    for s in (1, 2):
        assert I.corruption(disk / "run" / "checkpoints" / str(s)) is None
        assert json.loads((disk / "run" / "checkpoints" / str(s) / I.CHECKSUMS).read_text()) == before[s]
    ck = Checkpoints(disk / "run" / "checkpoints")
    state, step = ck.restore(abstract(toy_state(0)), warn=pytest.fail)
    ck.close()
    assert step == 2
    np.testing.assert_array_equal(np.asarray(state.params["w"]), np.asarray(toy_state(2).params["w"]))


def test_a_failed_orbax_save_is_one_error_without_a_mountable_disk(tmp_path, monkeypatch):
    """The same path where no tmpfs can be mounted: orbax's save raising as its writer does on ENOSPC."""
    ck = Checkpoints(tmp_path / "checkpoints", keep=10, asynchronous=False)
    ck.save(toy_state(1), {})

    def full(*a, **kw):
        (tmp_path / "checkpoints" / "2.orbax-checkpoint-tmp").mkdir()
        raise ValueError("RESOURCE_EXHAUSTED: Error writing \"w/0\": Failed to write 4096 bytes to file 8: "
                         "No space left on device [os_error_code='28']")
    monkeypatch.setattr(ck.manager, "save", full)
    with pytest.raises(I.CheckpointError, match=r"saving checkpoint 2 .* failed: no space left on device; .*"
                                                r"checkpoints 1 are intact"):
        ck.save(toy_state(2), {})
    ck.close()
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["1"]
    assert I.cause(OSError(errno.EACCES, "x")) == "permission denied"


def test_a_late_unawaited_write_error_goes_to_the_log_not_the_terminal(tmp_path):
    """A failed save's write futures are garbage-collected after the checkpoints are closed (CI saw their
    'Future exception was never retrieved' tracebacks on stderr): asyncio's record reaches the run's log, no
    handler of the root logger; its other records still do."""
    import asyncio
    import gc
    import logging
    seen = []
    root = logging.getLogger()
    catch = logging.Handler()
    catch.emit = seen.append
    root.addHandler(catch)
    try:
        I.QuietOrbaxLog(tmp_path / I.LOG_FILE).install().remove()
        loop = asyncio.new_event_loop()
        fut = loop.create_future()
        fut.set_exception(ValueError("RESOURCE_EXHAUSTED: No space left on device [os_error_code='28']"))
        del fut
        gc.collect()
        loop.close()
        logging.getLogger("asyncio").error("something else")
    finally:
        root.removeHandler(catch)
    assert [r.getMessage() for r in seen] == ["something else"]
    text = (tmp_path / I.LOG_FILE).read_text()
    assert "Future exception was never retrieved" in text and "RESOURCE_EXHAUSTED" in text


# ---------------------------------------------------------------- the command line

CONFIG = "tiny_f1:checkpoint_every=10,keep_checkpoints=10"


def _train(root, workdir, steps):
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")
    env.pop("PFJAX_TEST_SIGKILL_IN_SAVE", None)
    cmd = [sys.executable, "-m", "pfjax", "train", "--config", CONFIG, "--dataroot", str(root), "--workdir",
           str(workdir), "--steps", str(steps), "--no-progress"]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_cli_full_disk_then_corrupt_newest_then_resume(tiny_world, small_disk):
    """`pfjax train` on a 3 MiB disk: two checkpoints fit, the third's save fails mid-run (asynchronous, so
    the run must notice between steps); exit 2, one line, no traceback; with space, and a truncated file in
    step 20, the rerun resumes from step 10 with a warning that names it."""
    root, _ = tiny_world
    disk = small_disk("3m")
    work = disk / "run"
    p = _train(root, work, 50)
    assert p.returncode == 2, p.stderr[-3000:]
    assert "Traceback" not in p.stderr and "Event loop" not in p.stderr, p.stderr[-3000:]
    errors = [ln for ln in p.stderr.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and errors[0].startswith("pfjax train: error: saving checkpoint 30 to "
                                                     f"{work / 'checkpoints'} failed: no space left on device"), errors
    rows = [json.loads(ln) for ln in (work / "metrics.jsonl").read_text().splitlines()]
    after = [r["s_per_step"] for r in rows if r["step"] > 30]
    assert rows[-1]["step"] >= 30 and sum(after) < 5, after   # stopped within 5 s of the failed background save
    assert sorted(p.name for p in (work / "checkpoints").iterdir()) == ["10", "20"]
    assert all(I.corruption(work / "checkpoints" / s) is None and I.has_checksums(work / "checkpoints" / s)
               for s in ("10", "20"))
    small_disk("64m", remount=True)   # (that step 20 then restores bit for bit: the in-process full-disk test)
    f = data_file(work / "checkpoints" / "20")
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    p = _train(root, work, 10)   # (resumed at step 10: nothing to train, no compile)
    out = p.stdout + p.stderr
    assert p.returncode == 0 and "Traceback" not in out, out[-3000:]
    assert "pfjax train: warning: checkpoint 20 is corrupt (params/" in out and "resuming from step 10" in out, out
    assert (work / I.CORRUPT_DIR / "20").is_dir()
