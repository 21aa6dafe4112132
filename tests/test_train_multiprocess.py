"""`pfjax train` over several processes through JAX's own multi-process runtime
(``jax.distributed``; on CPU its collectives go through gloo), on localhost: 2 processes x 2 CPU
devices == 1 process x 4 devices == 1 process x 1 device on the same global batches; a process
killed mid-run stops its peer (non-zero exit, well within 60 s); the pair resumes from the last
complete checkpoint, and so does a single process from the pair's checkpoint.

One test, every run as a subprocess, two phases of concurrent runs (the cost is tracing and
compiling the step, once per run):

  phase 1: the pair, process 1 SIGKILLed while it saves step 6 (checkpoints 2, 4 complete)
           | 1 process x 4 devices, steps 0..8
  phase 2: the pair again (SLURM's variables this time), resuming from step 4 to 8
           | 1 process x 1 device, resuming a copy of the pair's step-4 checkpoint, to 8

Numerics: comparing parameters across device counts at 1e-6 needs a step that does not turn
float rounding into different results. Two things in tiny_f3 do: AdamW's first steps move
every parameter by ~lr * g / |g|, so a gradient component that is rounding noise moves by
+-lr (4 steps: ~5e-3 apart between 1 and 4 devices), and optax's float32 Hungarian picks
different assignments for costs that differ in the last bits (the step-1 loss of the same
clips differs by ~2e-3 between the 1- and 4-device programs). So the config keeps tiny_f3's
model and data and sets: the greedy matcher (an argmin; the same assignments at rounding
noise), and AdamW in its linear regime -- gradients clipped to a global norm of 1e-12, far
below Adam's eps (1e-8), so an update is lr / eps * g (momentum SGD) and rounding noise stays
rounding noise; lr 100 makes that a step of ~1e-2 (checked: the parameters move far more
than the tolerance), weight decay 0.
"""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent
CONFIG = ("tiny_f3:matcher='greedy',grad_clip=1e-12,lr=100.0,weight_decay=0.0,"
          "checkpoint_every=2,keep_checkpoints=10")
N = 8
KILL_AT = 6           # process 1 is SIGKILLed while it saves this step
PEER_TIMEOUT = 15     # --peer-timeout of the pair (JAX's heartbeat timeout)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    e = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1", PYTHONPATH=str(TESTS))   # (cache: conftest.py)
    for k in list(e):
        if k.startswith(("SLURM_", "JAX_COORDINATOR", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID", "PFJAX_TEST_",
                         "PFJAX_DISTRIBUTED", "PFJAX_PEER_TIMEOUT")):
            del e[k]
    e["XLA_FLAGS"] = "--xla_backend_optimization_level=0"   # (no device count from outside: JAX_NUM_CPU_DEVICES sets it)
    return e


def _cmd(root, workdir, *extra):
    return [sys.executable, "-m", "pfjax", "train", "--config", CONFIG, "--dataroot", str(root),
            "--workdir", str(workdir), "--steps", str(N), "--no-progress", *extra]


def _start(cmd, env, log: Path, **more):
    f = open(log, "w")
    p = subprocess.Popen(cmd, env=dict(env, **more), stdout=f, stderr=subprocess.STDOUT, text=True)
    p.log, p.logfile = log, f
    return p


def _finish(p, timeout):
    try:
        rc = p.wait(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.logfile.close()
    return rc, p.log.read_text()


def _pair_flags(port, i):
    return ("--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i),
            "--peer-timeout", str(PEER_TIMEOUT))


def _params(workdir, step):
    import jax
    import orbax.checkpoint as ocp
    d = Path(workdir).absolute() / "checkpoints" / str(step) / "params"
    ckptr = ocp.StandardCheckpointer()
    meta = ckptr.metadata(d)
    meta = getattr(getattr(meta, "item_metadata", meta), "tree", meta)
    tree = ckptr.restore(d, jax.tree.map(lambda m: np.zeros(m.shape, m.dtype), meta))
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def _max_diff(a, b):
    assert len(a) == len(b)
    return max(float(np.max(np.abs(x - y))) for x, y in zip(a, b))


def _steps(workdir):
    ck = Path(workdir) / "checkpoints"
    return sorted(int(d.name) for d in ck.iterdir() if d.name.isdigit())


def _metric_steps(workdir):
    return [json.loads(ln)["step"] for ln in (Path(workdir) / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_two_processes_equal_one_survive_a_dead_peer_and_resume(env, tiny_world, tmp_path):
    root, _ = tiny_world
    t_start = time.time()
    pair, four, one = tmp_path / "pair", tmp_path / "four", tmp_path / "one"

    # ------------------------------------------------------------ phase 1
    port = _free_port()
    p0 = _start(_cmd(root, pair, *_pair_flags(port, 0)), env, tmp_path / "p0.log", JAX_NUM_CPU_DEVICES="2")
    # process 1 through the environment-variable form
    p1 = _start(_cmd(root, pair), env, tmp_path / "p1.log", JAX_NUM_CPU_DEVICES="2",
                JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2", JAX_PROCESS_ID="1",
                PFJAX_PEER_TIMEOUT=str(PEER_TIMEOUT), PFJAX_TEST_SIGKILL_IN_SAVE=str(KILL_AT))
    r4 = _start(_cmd(root, four), env, tmp_path / "four.log", JAX_NUM_CPU_DEVICES="4")
    rc1, log1 = _finish(p1, 600)
    t_dead = time.time()
    assert rc1 == -signal.SIGKILL, log1[-3000:]
    rc0, log0 = _finish(p0, 120)
    waited = time.time() - t_dead
    assert rc0 != 0, log0[-3000:]
    assert waited < 60, (waited, log0[-3000:])
    died = [ln for ln in log0.splitlines() if "Terminating process because the JAX distributed service" in ln
            or ln.startswith("pfjax train: error:")]
    assert died, log0[-3000:]
    assert _steps(pair) == [2, 4], log0[-3000:]                  # step 6 never completed
    assert "compiling the training step" in log0 and "finished; saved" not in log0
    assert "pfjax train:" not in log1.replace("pfjax train: warning:", "")   # messages: process 0 only
    rc4, log4 = _finish(r4, 600)
    assert rc4 == 0, log4[-3000:]
    t_phase1 = time.time() - t_start

    # ------------------------------------------------------------ phase 2
    shutil.copytree(pair, one)
    port = _free_port()
    slurm = dict(SLURM_JOB_ID="4242", SLURM_STEP_NODELIST="127.0.0.1", SLURM_NTASKS="2",
                 JAX_COORDINATOR_PORT=str(port), PFJAX_PEER_TIMEOUT=str(PEER_TIMEOUT), JAX_NUM_CPU_DEVICES="2")
    q = [_start(_cmd(root, pair), env, tmp_path / f"q{i}.log", SLURM_PROCID=str(i), SLURM_LOCALID=str(i), **slurm)
         for i in range(2)]
    r1 = _start(_cmd(root, one), env, tmp_path / "one.log", JAX_NUM_CPU_DEVICES="1")
    (rq0, logq0), (rq1, logq1) = _finish(q[0], 600), _finish(q[1], 600)
    rc_one, log_one = _finish(r1, 600)
    assert rq0 == 0 and rq1 == 0, (logq0[-3000:], logq1[-3000:])
    assert rc_one == 0, log_one[-3000:]
    assert "2 processes, 4 devices" in logq0 and "resuming from step 4" in logq0
    assert "resuming from step 4" in log_one
    end = [ln for ln in logq0.splitlines() if ln.startswith("pfjax train: finished; saved step")]
    assert len(end) == 1 and f"step {N} to " in end[0] and str(pair / "checkpoints" / str(N)) in end[0], logq0[-2000:]
    assert "finished; saved" not in logq1 and "resuming" not in logq1          # process 0 alone logs
    assert _metric_steps(pair) == list(range(1, N + 1))      # written by process 0 only, 5..8 once
    assert _steps(pair) == [2, 4, 6, 8] and _steps(one) == [2, 4, 6, 8]

    # ------------------------------------------------------------ parameters
    moved = _max_diff(_params(four, N), _params(four, 2))
    assert moved > 1e-3, moved                                # the comparisons below are not vacuous
    d4 = _max_diff(_params(pair, 4), _params(four, 4))        # 2 x 2 == 1 x 4 from the same init
    d8 = _max_diff(_params(pair, N), _params(four, N))        # ... and after the pair's resume
    d1 = _max_diff(_params(one, N), _params(four, N))         # 1 x 1, resumed from the pair's step 4
    d1p = _max_diff(_params(one, N), _params(pair, N))
    print(f"\nmoved {moved:.3g}; max |diff|: pair-four step 4 {d4:.3g}, step {N} {d8:.3g}; one-four {d1:.3g}; "
          f"one-pair {d1p:.3g}; peer death -> exit {waited:.1f} s; phase 1 {t_phase1:.0f} s, "
          f"total {time.time() - t_start:.0f} s")
    assert max(d4, d8, d1, d1p) <= 1e-6, (d4, d8, d1, d1p)
