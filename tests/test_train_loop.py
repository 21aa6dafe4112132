"""`pfjax train` end to end, in subprocesses sharing one persistent compilation cache (the
tiny_f3 step is compiled once per test run): learning, SIGINT then an exact resume, SIGKILL during
a checkpoint save (the worst moment: the steps since the last complete checkpoint are lost and
recomputed, so it also covers a kill mid-training), a 4-device sharded step == the 1-device step,
CLI errors. Every subprocess costs ~60 s on a 2-vCPU box (tracing the step, not compiling it), so
each test here checks as much as one run can show."""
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
    e = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1",   # (the run's compilation cache: conftest.py)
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
    p = _train(env, root, w)
    (w.parent / f"{w.name}.stderr").write_text(p.stderr)   # (beside the workdir, not in it)
    return w


def test_reference_run_writes_config_metrics_checkpoints(reference):
    cfg = json.loads((reference / "config.json").read_text())
    assert cfg["config"]["train"]["clip_len"] == 3 and cfg["steps"] == N
    lines = [json.loads(ln) for ln in (reference / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in lines] == list(range(1, N + 1))
    assert all(np.isfinite(m["loss"]) and "refined_cls" in m and "motion" in m for m in lines)
    assert _params(reference)[0] == N
    # It says what it does (loading, compiling), then ends with one line: the checkpoint, the last metrics.
    err = (reference.parent / f"{reference.name}.stderr").read_text().splitlines()
    said = [ln for ln in err if ln.startswith("pfjax train: ") and ": warning:" not in ln]
    assert [ln.split(":")[1].split()[0] for ln in said[:4]] == ["loading", "2", "initialising", "compiling"], said
    assert said[4].startswith("pfjax train: compiled in "), said
    end = said[-1]
    assert end.startswith(f"pfjax train: finished; saved step {N} to {reference / 'checkpoints' / str(N)}; last step: "), said
    fields = dict(kv.split("=") for kv in end.split("last step: ")[1].split())
    assert float(fields["loss"]) == pytest.approx(lines[-1]["loss"], rel=1e-3)
    assert float(fields["grad_norm"]) == pytest.approx(lines[-1]["grad_norm"], rel=1e-3)
    assert sum(ln.startswith("pfjax train: finished") for ln in err) == 1


@pytest.mark.slow
def test_sigkill_during_checkpoint_save_resumes_from_last_complete(env, tiny_world, reference, tmp_path):
    root, _ = tiny_world
    p = _train(env, root, tmp_path, check=False, env2=dict(env, PFJAX_TEST_SIGKILL_IN_SAVE="6"))
    assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
    ck = tmp_path / "checkpoints"
    done = sorted(int(d.name) for d in ck.iterdir() if d.name.isdigit())
    assert done == [2, 4], done           # 6 never completed
    q = _train(env, root, tmp_path)
    assert f"resuming from step {done[-1]}" in q.stderr
    _assert_params_close(_params(tmp_path)[1], _params(reference)[1])


@pytest.mark.slow
def test_sigint_saves_exits_cleanly_and_resumes_exactly(env, tiny_world, reference, tmp_path):
    root, _ = tiny_world
    cmd = [sys.executable, "-m", "pfjax", "train", "--config", CONFIG, "--dataroot", str(root),
           "--workdir", str(tmp_path), "--steps", str(N), "--no-progress"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    metrics = tmp_path / "metrics.jsonl"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 3:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-2000:]
    assert "interrupted; saved step" in err and "Traceback" not in err
    saved = int(err.split("interrupted; saved step ")[1].split()[0])
    assert _params(tmp_path)[0] == saved
    q = _train(env, root, tmp_path)
    assert f"resuming from step {saved}" in q.stderr
    _assert_params_close(_params(tmp_path)[1], _params(reference)[1])   # resumed == uninterrupted
    steps = [json.loads(ln)["step"] for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, N + 1))


SHARDED = """
import jax, numpy as np, optax
import train_synthetic as syn
from pfjax.configs import get_config
from pfjax.train import loop, step as S
assert jax.device_count() == 4, jax.devices()

def check(name):
    cfg = get_config(name)
    sampler = loop.make_sampler(cfg, [syn.scene(0), syn.scene(1)])
    batch = sampler.batch(0, batch_size=4, seed=0)
    tx = optax.sgd(1.0)                      # params_after - params_before = -gradient
    state0 = jax.device_get(jax.jit(lambda r: S.init_train_state(cfg, r, tx))(jax.random.key(0)))
    out = {}
    for n in (1, 4):
        mesh = S.make_mesh(jax.devices()[:n])
        fn = S.make_train_step(cfg, tx, mesh=mesh)
        state, m = fn(S.put_replicated(state0, mesh), S.put_batch(batch, mesh))
        if n == 4:
            assert len(state.params["det_ref"].sharding.device_set) == 4
        out[n] = (jax.device_get(state.params), jax.device_get(m))
    (p1, m1), (p4, m4) = out[1], out[4]
    np.testing.assert_allclose(m4["loss"], m1["loss"], rtol=1e-5)
    np.testing.assert_allclose(m4["grad_norm"], m1["grad_norm"], rtol=1e-4)
    for a, b in zip(jax.tree.leaves(p4), jax.tree.leaves(p1)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * max(1.0, float(m1["grad_norm"])))
    print("OK", name, float(m1["loss"]), float(m4["loss"]))

check("tiny_f1:matcher='hungarian_host'")     # scipy through pure_callback, on sharded inputs (optax's jitted
                                              # Hungarian and the greedy matcher: tests/test_train_multiprocess.py)
"""


@pytest.mark.slow
def test_four_device_step_equals_one_device(env, tmp_path):
    """One training step on the same global batch (B=4): sharded over 4 host devices (batch
    axis on the mesh, gradients averaged by jit) == on 1 device. SGD(lr=1), so the parameter
    change is the gradient itself (Adam's first step, g/|g|, would amplify float noise)."""
    env4 = dict(env, XLA_FLAGS=(env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip())
    p = subprocess.run([sys.executable, "-c", SHARDED], env=env4, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and p.stdout.count("OK") == 1, p.stderr[-3000:]


@pytest.fixture(scope="module")
def learned(env, tmp_path_factory):
    """One subprocess for two tests: the tiny model trained to cfg.train.total_steps on one
    synthetic scene (final checkpoint only), then that run resumed for 2 more steps on clips
    whose camera matrices are NaN, so the loss turns NaN at the first resumed step."""
    workdir = tmp_path_factory.mktemp("learn")
    script = f"""
import json, sys
import numpy as np
import train_synthetic as syn
from pfjax.configs import get_config
from pfjax.train.loop import train
cfg = get_config("{CONFIG}")
cfg = cfg.replace(train=cfg.train.replace(checkpoint_every=10**6))
total = cfg.train.total_steps
learn = train(cfg, workdir=sys.argv[1], scenes=[syn.scene(0)], steps=total, progress=False)
bad = syn.scene(0)
bad.lidar2img[:] = np.nan          # (NaN GT alone is neutralised by the matcher)
nan = train(cfg, workdir=sys.argv[1], scenes=[bad], steps=total + 2, progress=False)
print("EXIT", json.dumps(dict(learn=learn, nan=nan, total=total)))
"""
    p = subprocess.run([sys.executable, "-c", script, str(workdir)], env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    codes = json.loads(p.stdout.split("EXIT ")[1])
    return workdir, codes, p.stdout + p.stderr


@pytest.mark.slow
def test_learning_tiny_model_overfits_synthetic_clips(learned):
    """Loss falls clearly and every matched (refined) box ends within 1 m of its GT."""
    workdir, codes, _ = learned
    assert codes["learn"] == 0
    ms = [json.loads(ln) for ln in (workdir / "metrics.jsonl").read_text().splitlines()]
    ms = [m for m in ms if m["step"] <= codes["total"]]
    first = np.mean([m["loss"] for m in ms[:5]])
    last = np.mean([m["loss"] for m in ms[-5:]])
    assert last < 0.3 * first, (first, last)
    # every matched refined box of a whole batch within 1 m of its GT (at some of the last 10
    # steps: batches differ step to step), and 0.5 m on average over the last 10 steps
    assert min(m["centre_err_max"] for m in ms[-10:]) < 1.0, [m["centre_err_max"] for m in ms[-10:]]
    assert np.mean([m["centre_err"] for m in ms[-10:]]) < 0.5
    assert ms[-1]["num_pos"] > 0


@pytest.mark.slow
def test_non_finite_loss_stops_naming_step_and_term_keeping_last_good_checkpoint(learned):
    workdir, codes, out = learned
    total = codes["total"]
    assert codes["nan"] == 1
    msg = [ln for ln in out.splitlines() if "non-finite loss" in ln]
    assert len(msg) == 1, out[-3000:]
    assert f"at step {total + 1}:" in msg[0] and f"last good checkpoint: step {total}" in msg[0], msg
    from pfjax.train.step import LOSS_TERMS
    term = msg[0].split(f"at step {total + 1}: ")[1].split(" = ")[0]
    assert term in LOSS_TERMS or term == "loss", term
    ck = workdir / "checkpoints"
    assert sorted(int(d.name) for d in ck.iterdir() if d.name.isdigit()) == [total]
    steps = [json.loads(ln)["step"] for ln in (workdir / "metrics.jsonl").read_text().splitlines()]
    assert steps[-1] == total


@pytest.mark.parametrize("case", ["config", "dataroot", "init_empty", "init_other_model"])
def test_cli_errors_exit_2_with_one_line(env, tiny_world, reference, tmp_path, case):
    root, _ = tiny_world
    if case == "config":
        p = _train(env, root, tmp_path / "w", config="no_such_config", check=False)
    elif case == "dataroot":
        p = _train(env, tmp_path / "missing", tmp_path / "w", check=False)
    elif case == "init_empty":
        (tmp_path / "bad" / "checkpoints" / "3").mkdir(parents=True)
        p = _train(env, root, tmp_path / "w", "--init", str(tmp_path / "bad"), check=False)
    else:  # a real checkpoint of another model size
        p = _train(env, root, tmp_path / "w", "--init", str(reference), config="tiny_f3:num_queries=8", check=False)
        assert "det_ref" in p.stderr
    assert p.returncode == 2, p.stderr[-2000:]
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("pfjax train: error:")]
    assert len(errors) == 1, p.stderr[-2000:]
    assert "Traceback" not in p.stderr



@pytest.mark.slow
def test_tensorboard_events_hold_the_loss_of_every_logged_step(learned):
    """pfjax train writes its scalars as TensorBoard events beside metrics.jsonl (tensorboardX, the optional
    extra); TensorBoard's own reader finds the loss of every logged step, and the learning rate."""
    pytest.importorskip("tensorboardX")
    reader = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    workdir, codes, _ = learned
    acc = reader.EventAccumulator(str(workdir / "tensorboard"), size_guidance={reader.SCALARS: 0})
    acc.Reload()
    events = {e.step: e.value for e in acc.Scalars("loss")}
    lines = [json.loads(ln) for ln in (workdir / "metrics.jsonl").read_text().splitlines()]
    assert len(lines) == codes["total"] and set(events) == {m["step"] for m in lines}
    for m in lines:
        assert events[m["step"]] == pytest.approx(m["loss"], rel=1e-6)
    assert {"lr", "grad_norm", "s_per_step", "refined_cls"} <= set(acc.Tags()["scalars"])
