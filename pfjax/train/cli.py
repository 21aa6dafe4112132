"""Train PF-Track (PFTRACK.md §6): stage f1 (single-frame detector, all queries fresh), then
stage f3 (3-frame clips, the tracker), initialised from f1.

    pfjax train --config f1 --dataroot D --version v1.0-trainval --workdir runs/f1
    pfjax train --config f3 --dataroot D --version v1.0-trainval --workdir runs/f3 --init runs/f1

Optional first stage (pfjax, not PF-Track's schedule): ``--config f0`` trains only the image
branch (backbone + neck + auxiliary 2-D head) on the auxiliary 2-D loss, ~35x the clips/s of
f1 on a CPU, as a stand-in for the FCOS3D-pretrained backbone the released code starts from;
then ``pfjax train --config f1 ... --init runs/f0``.

WORKDIR gets config.json, metrics.jsonl (one JSON object per step: step, loss, each loss
term, grad_norm, s_per_step, clips_per_s, ...) and checkpoints/<step> (orbax: params,
optimiser state, step, rng; every ``train.checkpoint_every`` steps and at exit, the last
``train.keep_checkpoints`` kept). Rerunning the same command resumes from the last complete
checkpoint and continues exactly as an uninterrupted run (the batch of step s is a function
of (seed, s) only). ``--steps N`` stops at global step N (the lr schedule follows
``train.total_steps`` of the config, so ``--steps 50`` then ``--steps 100`` equals
``--steps 100``). Config overrides: ``--config "f3:batch_size=4,lr=1e-4"``.

Stops: a NaN/inf loss ends the run (exit 1) naming the step and the loss term, without
saving, so the last good checkpoint stays; Ctrl-C (SIGINT) finishes the current step, saves
and exits 0. A bad config name, a missing dataroot or an incompatible --init checkpoint:
one-line error, exit 2.

Data parallel: the global batch (``train.batch_size`` clips, divisible by the device count)
is sharded over a 1-D jax.sharding.Mesh of all devices (axis "data"); parameters and
optimiser state are replicated and jit averages the gradients. Launch:

  * one host, several GPUs: just run the command (all local devices are used);
  * CPU test of the sharding: XLA_FLAGS=--xla_force_host_platform_device_count=4 pfjax train ...
  * several hosts: run the same command on every host with
    ``PFJAX_DISTRIBUTED=1`` and JAX's usual variables (JAX_COORDINATOR_ADDRESS=host0:1234,
    JAX_NUM_PROCESSES=P, JAX_PROCESS_ID=i; or none on Cloud TPU / SLURM, where JAX finds them);
    ``jax.distributed.initialize()`` is then called first; every host builds the same global
    batch and contributes its addressable shards; process 0 writes config.json and metrics,
    orbax coordinates the checkpoint (WORKDIR must be a shared filesystem).
"""
from __future__ import annotations

import os
import sys


def add_arguments(parser):
    parser.add_argument("--config", required=True, help="config name, e.g. f1, f3, tiny_f3 (optionally NAME:field=value,...)")
    parser.add_argument("--dataroot", required=True, help="nuScenes-format dataset root")
    parser.add_argument("--version", default="v1.0-trainval", help="table version directory (default v1.0-trainval)")
    parser.add_argument("--workdir", required=True, help="run directory: config.json, metrics.jsonl, checkpoints/")
    parser.add_argument("--steps", type=int, default=None, help="stop at this global step (default: config's total_steps)")
    parser.add_argument("--init", default=None, help="initialise params from this checkpoint (a workdir, its checkpoints/ or a step dir) or a shipped model dir (params.msgpack + config.json, e.g. pfjax/assets/model)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from pathlib import Path

    from pfjax.errors import DatasetError

    def fail(msg):
        print(f"pfjax train: error: {msg}", file=sys.stderr)
        return 2

    from pfjax.configs import get_config
    try:
        cfg = get_config(args.config)
    except (KeyError, ValueError, TypeError) as e:
        return fail(str(e).strip("'\""))
    if not Path(args.dataroot).is_dir():
        return fail(f"dataroot does not exist: {args.dataroot}")
    if args.init is not None and not Path(args.init).exists():
        return fail(f"--init checkpoint does not exist: {args.init}")
    if os.environ.get("PFJAX_DISTRIBUTED"):
        import jax
        jax.distributed.initialize()
    import jax
    if cfg.train.batch_size % jax.device_count():
        return fail(f"batch_size {cfg.train.batch_size} is not divisible by the {jax.device_count()} devices")
    from pfjax.train.loop import train
    try:
        return train(cfg, workdir=args.workdir, dataroot=args.dataroot, version=args.version, steps=args.steps,
                     init=args.init, progress=not args.no_progress, config_name=args.config,
                     log=lambda s: print(s, file=sys.stderr))
    except DatasetError as e:
        return fail(str(e))
