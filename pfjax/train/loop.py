"""The training loop behind ``pfjax train`` (big_vision-style: one linear function, banner
stages). See pfjax/train/cli.py for the command and the multi-device / multi-host launch."""
from __future__ import annotations

import json
import math
import resource
import signal
import sys
import time
from pathlib import Path

import jax
import numpy as np

from pfjax.errors import DatasetError


def loader_config(cfg):
    from pfjax.classes import CAMERAS
    from pfjax.data import LoaderConfig

    w, h = cfg.model.image_size
    s = max(cfg.train.resize_range)
    return LoaderConfig(final_size=(int(round(w * s)), int(round(h * s))), cameras=tuple(CAMERAS[:cfg.model.num_cameras]),
                        gt_capacity=cfg.train.gt_capacity, future_len=cfg.model.fut_len)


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


def train(cfg, *, workdir, dataroot=None, version=None, steps=None, init=None, scenes=None,
          progress=True, config_name=None, log=print) -> int:
    """Train ``cfg`` in ``workdir`` until global step ``steps`` (default cfg.train.total_steps).
    Resumes from the latest checkpoint in ``workdir``. -> exit code (0 ok, 1 non-finite loss)."""
    from pfjax.train import checkpoint, optim, step as S

    t = cfg.train
    workdir = Path(workdir)
    lead = jax.process_index() == 0
    total = int(steps if steps is not None else t.total_steps)

    # ---------------------------------------------------------------- data
    if scenes is None:
        from pfjax.data import load_scenes
        if dataroot is None or not Path(dataroot).is_dir():
            raise DatasetError("dataroot does not exist", file=str(dataroot))
        scenes = load_scenes(dataroot, version, t.split, loader_config(cfg), progress=progress and lead)
    sampler = make_sampler(cfg, scenes)
    if len(sampler) == 0:
        raise DatasetError("no training clip holds any GT box", file=str(dataroot))

    # ---------------------------------------------------------------- state
    workdir.mkdir(parents=True, exist_ok=True)
    record = _config_record(cfg, dict(config_name=config_name or cfg.name, dataroot=str(dataroot),
                                      version=version, steps=total, init=str(init) if init else None))
    if lead:
        (workdir / "config.json").write_text(json.dumps(record, indent=2) + "\n")
    S._model()  # import the model outside any trace (its modules hold jnp constants)
    tx = optim.make_optimizer(t, t.total_steps)
    mesh = S.make_mesh()
    rng = jax.random.key(cfg.seed)
    abstract = jax.eval_shape(lambda r: S.init_train_state(cfg, r, tx), rng)
    ckpts = checkpoint.Checkpoints(workdir / "checkpoints", keep=t.keep_checkpoints)
    meta = dict(config_name=config_name or cfg.name)
    start = ckpts.latest_step()
    if start is not None:
        state = ckpts.restore(abstract)
        log(f"pfjax train: resuming from step {start}")
    else:
        if init:
            fresh = lambda: jax.jit(lambda r: S.init_train_state(cfg, r, tx).params)(rng)  # noqa: E731
            params = checkpoint.load_params(init, abstract.params, fill=fresh, log=log)
            state = jax.jit(lambda r, p: S.init_train_state(cfg, r, tx, params=p))(rng, params)
        else:
            state = jax.jit(lambda r: S.init_train_state(cfg, r, tx))(rng)
        start = 0
    state = S.put_replicated(jax.device_get(state), mesh)
    step_fn = S.make_train_step(cfg, tx, mesh=mesh)

    # Metrics of steps after the checkpoint (from a killed run) are rewritten.
    metrics_path = workdir / "metrics.jsonl"
    if lead and metrics_path.exists():
        keep = [ln for ln in metrics_path.read_text().splitlines() if ln.strip() and json.loads(ln)["step"] <= start]
        metrics_path.write_text("".join(ln + "\n" for ln in keep))

    # ---------------------------------------------------------------- loop
    stop = {"sigint": False}
    old_handler = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, lambda *_: stop.__setitem__("sigint", True))
    bar = None
    if progress and lead:
        from tqdm import tqdm
        bar = tqdm(total=total, initial=start, desc=f"train {cfg.name}", unit="step", dynamic_ncols=True)
    code, step = 0, start
    try:
        with open(metrics_path, "a") if lead else open("/dev/null", "w") as mf:
            tick = time.perf_counter()
            while step < total:
                batch = S.put_batch(sampler.batch(step, batch_size=t.batch_size, seed=cfg.seed), mesh)
                state, metrics = step_fn(state, batch)
                m = {k: float(v) for k, v in jax.device_get(metrics).items()}
                step += 1
                now = time.perf_counter()
                dt, tick = now - tick, now
                if not math.isfinite(m["loss"]):
                    term = _first_bad_term(m)
                    log(f"pfjax train: non-finite loss at step {step}: {term} = {m[term]} "
                        f"(loss = {m['loss']}); stopped, last good checkpoint: step {ckpts.latest_step()}")
                    code = 1
                    break
                if step % t.log_every == 0 or step == total:
                    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
                    mf.write(json.dumps(dict(step=step, **m, s_per_step=dt, clips_per_s=t.batch_size / dt,
                                             peak_rss_mb=rss)) + "\n")
                    mf.flush()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{m['loss']:.3f}", clips_s=f"{t.batch_size / dt:.2f}")
                if stop["sigint"]:
                    break
                if step % t.checkpoint_every == 0:
                    ckpts.save(state, meta)
                    tick = time.perf_counter()
        if code == 0:
            ckpts.save(state, meta)
            if stop["sigint"]:
                log(f"pfjax train: interrupted; saved step {step} to {ckpts.directory}")
    finally:
        if bar is not None:
            bar.close()
        signal.signal(signal.SIGINT, old_handler)
        ckpts.close()
    return code
