"""`pfjax train` end to end, in subprocesses sharing one persistent compilation cache (the
tiny_f3 step is compiled once per session): learning, exact resume, SIGKILL (also during a
checkpoint save), a 4-device sharded step == the 1-device step, CLI errors."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent
# One program for every run below: same config string (the bookkeeping fields do not change it).
CONFIG = "tiny_f3:checkpoint_every=2,keep_checkpoints=10"
N = 8


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = tmp_path_factory.mktemp("jax_cache")
    e = dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(cache),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5", PYTHONUNBUFFERED="1",
             PYTHONPATH=str(TESTS))
    e.pop("PFJAX_TEST_SIGKILL_IN_SAVE", None)
    return e


def _train(env, root, workdir, *extra, steps=N, config=CONFIG, check=True, **kw):
    cmd = [sys.executable, "-m", "pfjax", "train", "--config", config, "--dataroot", str(root),
           "--workdir", str(workdir), "--steps", str(steps), "--no-progress", *extra]
    p = subprocess.run(cmd, env=kw.pop("env2", env), capture_output=True, text=True, timeout=600, **kw)
    if check:
        assert p.returncode == 0, p.stderr[-3000:]
    return p


def _params(workdir, step=None):
    import orbax.checkpoint as ocp
    ck = Path(workdir) / "checkpoints"
    step = step if step is not None else max(int(p.name) for p in ck.iterdir() if p.name.isdigit())
    import jax
    ckptr = ocp.StandardCheckpointer()
    meta = ckptr.metadata(ck / str(step) / "params")
    meta = getattr(getattr(meta, "item_metadata", meta), "tree", meta)
    # restore as host NumPy whatever device topology wrote it
    target = jax.tree.map(lambda m: np.zeros(m.shape, m.dtype), meta)
    tree = ckptr.restore(ck / str(step) / "params", target)
    return step, [np.asarray(x) for x in jax.tree.leaves(tree)]


def _assert_params_close(a, b, rtol=1e-5, atol=1e-6):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=rtol, atol=atol)


@pytest.fixture(scope="module")
def reference(env, tiny_world, tmp_path_factory):
    """An uninterrupted run of N steps (checkpoints every 2 steps)."""
    root, _ = tiny_world
    w = tmp_path_factory.mktemp("ref")
    _train(env, root, w)
    return w


def test_reference_run_writes_config_metrics_checkpoints(reference):
    cfg = json.loads((reference / "config.json").read_text())
    assert cfg["config"]["train"]["clip_len"] == 3 and cfg["steps"] == N
    lines = [json.loads(ln) for ln in (reference / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in lines] == list(range(1, N + 1))
    assert all(np.isfinite(m["loss"]) and "refined_cls" in m and "motion" in m for m in lines)
    assert _params(reference)[0] == N


def test_resume_equals_uninterrupted(env, tiny_world, reference, tmp_path):
    root, _ = tiny_world
    _train(env, root, tmp_path, steps=N // 2)
    assert _params(tmp_path)[0] == N // 2
    p = _train(env, root, tmp_path)
    assert f"resuming from step {N // 2}" in p.stderr
    _assert_params_close(_params(tmp_path)[1], _params(reference)[1])
    steps = [json.loads(ln)["step"] for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, N + 1))


def test_sigkill_during_checkpoint_save_resumes_from_last_complete(env, tiny_world, reference, tmp_path):
    root, _ = tiny_world
    p = _train(env, root, tmp_path, check=False, env2=dict(env, PFJAX_TEST_SIGKILL_IN_SAVE="6"))
    assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
    ck = tmp_path / "checkpoints"
    assert sorted(int(d.name) for d in ck.iterdir() if d.name.isdigit()) == [2, 4]   # 6 never completed
    q = _train(env, root, tmp_path)
    assert "resuming from step 4" in q.stderr
    _assert_params_close(_params(tmp_path)[1], _params(reference)[1])


def test_sigkill_mid_training_resumes(env, tiny_world, reference, tmp_path):
    root, _ = tiny_world
    cmd = [sys.executable, "-m", "pfjax", "train", "--config", CONFIG, "--dataroot", str(root),
           "--workdir", str(tmp_path), "--steps", str(N), "--no-progress"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = tmp_path / "metrics.jsonl"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 5:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    _train(env, root, tmp_path)
    _assert_params_close(_params(tmp_path)[1], _params(reference)[1])


def test_four_device_step_equals_one_device(env, tiny_world, reference, tmp_path):
    """The same global batches (B=4): 2 steps sharded over 4 host devices == the reference's
    first 2 steps on 1 device."""
    root, _ = tiny_world
    env4 = dict(env, XLA_FLAGS=(env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip())
    code = ("import jax,sys; assert jax.device_count()==4, jax.devices(); from pfjax.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    args = ["train", "--config", CONFIG, "--dataroot", str(root), "--steps", "2", "--no-progress",
            "--workdir", str(tmp_path)]
    p = subprocess.run([sys.executable, "-c", code] + args, env=env4, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    _assert_params_close(_params(tmp_path)[1], _params(reference, step=2)[1], rtol=1e-4, atol=1e-5)


def test_learning_tiny_model_overfits_synthetic_clips(env, tmp_path):
    """Loss falls clearly and every matched (refined) box ends within 1 m of its GT."""
    script = f"""
import json, sys
import train_synthetic as syn
from pfjax.configs import get_config
from pfjax.train.loop import train
cfg = get_config("{CONFIG}")
cfg = cfg.replace(train=cfg.train.replace(checkpoint_every=10**6))
sys.exit(train(cfg, workdir=sys.argv[1], scenes=[syn.scene(0)], steps=cfg.train.total_steps, progress=False))
"""
    p = subprocess.run([sys.executable, "-c", script, str(tmp_path)], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    ms = [json.loads(ln) for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    first = np.mean([m["loss"] for m in ms[:5]])
    last = np.mean([m["loss"] for m in ms[-5:]])
    assert last < 0.3 * first, (first, last)
    assert max(m["centre_err_max"] for m in ms[-3:]) < 1.0, [m["centre_err_max"] for m in ms[-5:]]
    assert ms[-1]["num_pos"] > 0


@pytest.mark.parametrize("case", ["config", "dataroot", "init"])
def test_cli_errors_exit_2_with_one_line(env, tiny_world, tmp_path, case):
    root, _ = tiny_world
    if case == "config":
        p = _train(env, root, tmp_path / "w", config="no_such_config", check=False)
    elif case == "dataroot":
        p = _train(env, tmp_path / "missing", tmp_path / "w", check=False)
    else:
        bad = tmp_path / "bad" / "checkpoints" / "3"
        bad.mkdir(parents=True)
        p = _train(env, root, tmp_path / "w", "--init", str(tmp_path / "bad"), check=False)
    assert p.returncode == 2, p.stderr[-2000:]
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and "Warning" not in ln and "warn" not in ln]
    assert len(lines) == 1 and lines[0].startswith("pfjax train: error:"), p.stderr[-2000:]
