"""The training loop behind ``pfjax train`` (big_vision-style: one linear function, banner
stages). See pfjax/train/cli.py for the command and the multi-device / multi-host launch."""
from __future__ import annotations

import json
import math
import os
import resource
import signal
import time
from pathlib import Path

import jax
import numpy as np

from pfjax.errors import DatasetError
from pfjax.train.events import EXTRA as EVENTS_EXTRA, ScalarEvents


def make_sampler(cfg, scenes):
    from pfjax.train.clips import ClipSampler

    return ClipSampler(scenes, clip_len=cfg.train.clip_len, image_size=tuple(cfg.model.image_size),
                       num_gt=cfg.train.gt_capacity, fut_len=cfg.model.fut_len,
                       resize_range=tuple(cfg.train.resize_range), gridmask_prob=cfg.train.gridmask_prob,
                       valid_flag=cfg.train.valid_flag)


def _config_record(cfg, args: dict) -> dict:
    import dataclasses
    return dict(config=json.loads(json.dumps(dataclasses.asdict(cfg), default=list)), **args)


def _first_bad_term(metrics: dict):
    from pfjax.train.step import LOSS_TERMS
    for k in LOSS_TERMS:
        if not math.isfinite(float(metrics[k])):
            return k
    return "loss"


def _any_process(flag: bool) -> bool:
    """True in every process when ``flag`` is True in any (one small collective per call under
    multi-process), so every process stops after the same step, e.g. on a Ctrl-C that reached
    only some of them."""
    if jax.process_count() == 1:
        return bool(flag)
    from jax.experimental import multihost_utils
    return bool(np.any(multihost_utils.process_allgather(np.asarray(flag, np.int32))))


def _barrier(name: str, timeout_s: int = 3600):
    """Multi-process: wait until every process gets here (the JAX distributed client's barrier,
    through orbax; a dead process ends the wait through JAX's heartbeat check, not the timeout)."""
    if jax.process_count() > 1:
        import orbax.checkpoint as ocp
        ocp.multihost.get_barrier_sync_fn()(key=name, timeout_ms=timeout_s * 1000)


def _interruptible(fn):
    """``fn()`` in a worker thread while the main thread waits in Python, so a Ctrl-C is handled at once: a
    long XLA compile holds the main thread in C++, which defers Python's signal handling until it returns
    (~50 s for the CPU configs). The KeyboardInterrupt then reaches ``pfjax``'s command line, which exits 130
    without waiting for the abandoned work (``pfjax.cli.entry``)."""
    import concurrent.futures

    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="pfjax-compile")
    future = pool.submit(fn)
    pool.shutdown(wait=False)
    while True:
        try:
            return future.result(timeout=0.1)
        except concurrent.futures.TimeoutError:
            continue


def _metrics_line(m: dict) -> str:
    """The last step's metrics in one line: the loss, its non-zero terms, grad_norm, speed."""
    from pfjax.train.step import LOSS_TERMS
    if not m:
        return "no step run"
    terms = " ".join(f"{k}={m[k]:.4g}" for k in LOSS_TERMS if m.get(k))
    return (f"loss={m['loss']:.4g} {terms} grad_norm={m['grad_norm']:.4g} centre_err={m['centre_err']:.3g}m "
            f"s_per_step={m['s_per_step']:.3g}").replace("  ", " ")


def train(cfg, *, workdir, dataroot=None, version=None, steps=None, init=None, scenes=None,
          progress=True, config_name=None, log=print) -> int:
    """Train ``cfg`` in ``workdir`` until global step ``steps`` (default cfg.train.total_steps).
    Resumes from the latest checkpoint in ``workdir``. -> exit code (0 ok, 1 non-finite loss).

    Under multi-process (``jax.distributed`` initialised first, e.g. by ``pfjax train
    --num-processes``) every process calls this with the same arguments: each builds only its
    own rows of every global batch, orbax writes each checkpoint once for all, and process 0
    alone writes config.json, metrics.jsonl and the progress messages."""
    from pfjax.models.load import load_params
    from pfjax.train import checkpoint, optim, step as S

    t = cfg.train
    workdir = Path(workdir)
    lead = jax.process_index() == 0
    total = int(steps if steps is not None else t.total_steps)
    bar = None

    def say(msg):  # progress messages: process 0 only, above the progress bar
        if not lead:
            return
        if bar is None:
            log(msg)
        else:
            with bar.external_write_mode():
                log(msg)

    # ---------------------------------------------------------------- data
    t0 = time.perf_counter()
    if scenes is None:
        from pfjax.data import load_scenes, loader_config
        if dataroot is None or not Path(dataroot).is_dir():
            raise DatasetError("dataroot does not exist", file=str(dataroot))
        say(f"pfjax train: loading split {t.split} of {dataroot} ({version})")
        scenes = load_scenes(dataroot, version, t.split, loader_config(cfg, training=True), progress=progress and lead)
    sampler = make_sampler(cfg, scenes)
    if len(sampler) == 0:
        raise DatasetError("no training clip holds any GT box", file=str(dataroot))
    mesh = S.make_mesh()
    if t.batch_size % mesh.size:
        raise ValueError(f"batch_size {t.batch_size} is not divisible by the {mesh.size} devices")
    rows = S.local_rows(mesh, t.batch_size)
    where = f"{mesh.size} device{'s' * (mesh.size > 1)}"
    if jax.process_count() > 1:
        where += (f" of {jax.process_count()} processes ({jax.local_device_count()} each; each builds "
                  f"its {rows[1] - rows[0]} clips of every batch)")
    say(f"pfjax train: {len(scenes)} scenes, {len(sampler)} training clips ({time.perf_counter() - t0:.1f} s); "
        f"batch of {t.batch_size} clips over {where}")

    # ---------------------------------------------------------------- state
    # Every process has loaded its data before the first collective (orbax's, next): gloo gives
    # a new group of processes only a short rendezvous (~30 s), shorter than loading can differ.
    _barrier("pfjax_train_loaded")
    workdir.mkdir(parents=True, exist_ok=True)
    record = _config_record(cfg, dict(config_name=config_name or cfg.name, dataroot=str(dataroot),
                                      version=version, steps=total, init=str(init) if init else None))
    if lead:
        (workdir / "config.json").write_text(json.dumps(record, indent=2) + "\n")
    tx = optim.make_optimizer(t, t.total_steps)
    rep, _ = S.shardings(mesh)
    rng = jax.random.key(cfg.seed)
    # (restored straight onto the mesh, whatever process count / devices wrote the checkpoint)
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=rep),
                            jax.eval_shape(lambda r: S.init_train_state(cfg, r, tx), rng))
    ckpts = checkpoint.Checkpoints(workdir / "checkpoints", keep=t.keep_checkpoints)
    meta = dict(config_name=config_name or cfg.name)
    state, start = ckpts.restore(abstract, warn=lambda msg: say(f"pfjax train: {msg}"))
    if start is not None:
        say(f"pfjax train: resuming from step {start}")
    else:
        say("pfjax train: initialising the model" + (f" from {init}" if init else ""))
        if init:
            fresh = lambda: jax.jit(lambda r: S.init_train_state(cfg, r, tx).params)(rng)  # noqa: E731
            try:
                params = load_params(init, abstract.params, fill=fresh, log=lambda m: say(f"pfjax train: --init {m}"))
            except DatasetError as e:
                raise DatasetError(f"--init: {e}") from None
            state = _interruptible(lambda: jax.jit(lambda r, p: S.init_train_state(cfg, r, tx, params=p))(rng, params))
        else:
            state = _interruptible(lambda: jax.jit(lambda r: S.init_train_state(cfg, r, tx))(rng))
        start = 0
    state = S.put_replicated(jax.device_get(state), mesh)
    step_fn = S.make_train_step(cfg, tx, mesh=mesh)

    # Metrics of steps after the checkpoint (from a killed run) are rewritten.
    metrics_path = workdir / "metrics.jsonl"
    if lead and metrics_path.exists():
        keep = [ln for ln in metrics_path.read_text().splitlines() if ln.strip() and json.loads(ln)["step"] <= start]
        metrics_path.write_text("".join(ln + "\n" for ln in keep))

    # ---------------------------------------------------------------- loop
    code, step, m, interrupted = 0, start, {}, False

    def next_batch(s):
        return S.put_batch(sampler.batch(s, batch_size=t.batch_size, seed=cfg.seed, rows=rows), mesh,
                           batch_size=t.batch_size)

    batch = None
    if step < total:
        say(f"pfjax train: compiling the training step ({cfg.name}: {t.clip_len}-frame clips, batch "
            f"{t.batch_size})")
        tc = time.perf_counter()
        batch = next_batch(step)
        step_fn = _interruptible(lambda: step_fn.lower(state, batch).compile())
        # Every process has compiled before any runs the step (its first collectives: see above).
        _barrier("pfjax_train_compiled")
        say(f"pfjax train: compiled in {time.perf_counter() - tc:.1f} s; training from step {step} to {total}")
        if progress and lead:
            from tqdm import tqdm
            bar = tqdm(total=total, initial=step, desc=f"train {cfg.name}", unit="step", dynamic_ncols=True)
    # Until here a Ctrl-C is a KeyboardInterrupt (nothing new to save: exit 130 at once, even mid-compile);
    # from here on it stops the loop after the step in flight, which is saved.
    stop = {"sigint": False}
    old_handler = signal.getsignal(signal.SIGINT)

    def on_sigint(*_):   # acknowledged at once
        if not stop["sigint"]:
            say("pfjax train: Ctrl-C: stopping after the current step (it will be saved)")
        stop["sigint"] = True
    signal.signal(signal.SIGINT, on_sigint)
    events = ScalarEvents(workdir, enabled=lead)   # TensorBoard scalars beside metrics.jsonl (optional extra)
    if lead and step < total:
        say(f"pfjax train: TensorBoard events in {events.folder}" if events.active else
            f"pfjax train: no TensorBoard events (tensorboardX not installed: {EVENTS_EXTRA}); metrics.jsonl only")
    lr_at = optim.schedule(lr=t.lr, warmup_steps=t.warmup_steps, total_steps=t.total_steps)
    try:
        with open(metrics_path, "a") if lead else open(os.devnull, "w") as mf:
            tick = time.perf_counter()
            while step < total:
                batch = next_batch(step) if batch is None else batch
                state, metrics = step_fn(state, batch)
                batch = None
                m = {k: float(v) for k, v in jax.device_get(metrics).items()}
                step += 1
                now = time.perf_counter()
                dt, tick = now - tick, now
                if not math.isfinite(m["loss"]):
                    term = _first_bad_term(m)
                    say(f"pfjax train: non-finite loss at step {step}: {term} = {m[term]} "
                        f"(loss = {m['loss']}); stopped, last good checkpoint: step {ckpts.latest_step()}")
                    code = 1
                    break
                m.update(s_per_step=dt, clips_per_s=t.batch_size / dt)
                if step % t.log_every == 0 or step == total:
                    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
                    line = dict(step=step, **m, lr=float(lr_at(step - 1)), peak_rss_mb=rss)
                    mf.write(json.dumps(line) + "\n")
                    mf.flush()
                    events.write(step, line)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{m['loss']:.3f}", clips_s=f"{t.batch_size / dt:.2f}")
                if _any_process(stop["sigint"]):
                    interrupted = True
                    break
                if step % t.checkpoint_every == 0:
                    ckpts.save(state, meta)
                    tick = time.perf_counter()
                else:
                    ckpts.poll()   # (a background save that failed stops the run now)
        if code == 0:
            saved = ckpts.save(state, meta, wait=True)
            what = "interrupted; saved" if interrupted else "finished; saved"
            if bar is not None:
                bar.close()
                bar = None
            say(f"pfjax train: {what} step {saved} to {ckpts.directory / str(saved)}; last step: {_metrics_line(m)}")
    finally:
        if bar is not None:
            bar.close()
        signal.signal(signal.SIGINT, old_handler)
        events.close()
        ckpts.close()
    return code
