"""Train PF-Track (the paper's two-stage recipe): stage f1 (single-frame detector, all queries fresh), then
stage f3 (3-frame clips, the tracker), initialised from f1.

    pfjax train --config f1 --dataroot D --version v1.0-trainval --workdir runs/f1
    pfjax train --config f3 --dataroot D --version v1.0-trainval --workdir runs/f3 --init runs/f1

The shipped model's recipe has its own stages: ``--config shipped_f1``, then ``--config shipped_f3 --init``
the f1 run.

WORKDIR gets config.json, metrics.jsonl (one JSON object per step: step, loss, each loss
term, grad_norm, lr, s_per_step, clips_per_s, ...), the same scalars as TensorBoard events in
tensorboard/ (with ``pip install -e ".[tensorboard]"``; ``tensorboard --logdir WORKDIR/tensorboard``)
and checkpoints/<step> (orbax: params, optimiser state, step, rng; every ``train.checkpoint_every``
steps, written in the background while training goes on (~0.1 s of the loop each for tiny_f1;
BENCHMARKS.md "Checkpoint saves"), and at exit; the last ``train.keep_checkpoints`` kept). Rerunning the same command resumes from the last complete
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
optimiser state are replicated, each device computes its own clips (``shard_map``) and the
gradients are averaged over the mesh. Launch:

  * one host, several GPUs: just run the command (all local devices are used);
  * CPU test of the sharding: XLA_FLAGS=--xla_force_host_platform_device_count=4 pfjax train ...
  * several processes (hosts, or one process per GPU) through JAX's multi-process runtime
    (``jax.distributed.initialize``; on CPU its collectives go through gloo): the same
    command in every process plus ``--coordinator HOST:PORT --num-processes N --process-id I``
    (HOST: process 0's host; or the variables JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES,
    JAX_PROCESS_ID). Under SLURM (``srun``, SLURM_NTASKS > 1, one task per GPU) none is
    needed: JAX reads SLURM's variables (JAX_COORDINATOR_PORT picks the port);
    ``PFJAX_DISTRIBUTED=1`` asks for JAX's detection under other launchers (Open MPI, TPU).
    The global batch of a step is the same whatever the process count: each process builds
    only the clips of its own devices' rows (scene images are memory maps of the image
    cache, so a process reads only its clips' images). Orbax writes every checkpoint once
    for all processes (WORKDIR must be one shared directory), a run resumes with any
    process count that divides the batch, process 0 alone writes config.json, metrics and
    messages, a Ctrl-C stops every process after the same step. A process that dies stops
    the others within about ``--peer-timeout`` seconds (JAX's heartbeat check; they exit
    non-zero with JAX's "Terminating process because the JAX distributed service detected
    fatal errors ..." or pfjax's one-line error); rerun the same commands to resume from the
    last complete checkpoint.
"""
from __future__ import annotations

import os
import sys


def add_arguments(parser):
    from pfjax.data.splits import add_dataset_arguments

    parser.add_argument("--config", required=True, help="config name, e.g. f1, f3, tiny_f3 (optionally NAME:field=value,...)")
    add_dataset_arguments(parser, split=None)   # (the split is the config's train.split)
    parser.add_argument("--workdir", required=True, help="run directory: config.json, metrics.jsonl, checkpoints/")
    parser.add_argument("--steps", type=int, default=None, help="stop at this global step (default: config's total_steps)")
    parser.add_argument("--init", default=None, help="initialise params from this checkpoint (a workdir, its checkpoints/ or a step dir) or a shipped model dir (params.msgpack + config.json, e.g. pfjax/assets/model)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = parser.add_argument_group("several processes or hosts (jax.distributed; README: Training on several GPUs and hosts)")
    g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="process 0's address and a free port, the same in every process (env JAX_COORDINATOR_ADDRESS)")
    g.add_argument("--num-processes", type=int, default=None, metavar="N", help="number of processes (env JAX_NUM_PROCESSES)")
    g.add_argument("--process-id", type=int, default=None, metavar="I", help="this process, 0..N-1 (env JAX_PROCESS_ID)")
    g.add_argument("--peer-timeout", type=int, default=None, metavar="S",
                   help=f"seconds without a heartbeat after which a process counts as dead and the others stop "
                        f"(env PFJAX_PEER_TIMEOUT; default {PEER_TIMEOUT})")


PEER_TIMEOUT = 30
# what JAX's SLURM detection (jax._src.clusters.slurm_cluster) reads: set inside an srun job step
SLURM_VARS = ("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID", "SLURM_LOCALID")


def _env_int(name):
    v = os.environ.get(name)
    if v in (None, ""):
        return None
    try:
        return int(v)
    except ValueError:
        raise ValueError(f"{name} must be an integer, got {v!r}") from None


def distributed_options(args):
    """-> None (one process) or the keyword arguments of ``jax.distributed.initialize``, from
    the flags, else JAX_COORDINATOR_ADDRESS / JAX_NUM_PROCESSES / JAX_PROCESS_ID, else SLURM's
    variables (SLURM_NTASKS > 1: JAX detects the rest) or PFJAX_DISTRIBUTED=1 (JAX detects all).
    Raises ValueError (a one-line message) on an incomplete or inconsistent set."""
    coordinator = args.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS") or None
    n = args.num_processes if args.num_processes is not None else _env_int("JAX_NUM_PROCESSES")
    pid = args.process_id if args.process_id is not None else _env_int("JAX_PROCESS_ID")
    timeout = args.peer_timeout if args.peer_timeout is not None else _env_int("PFJAX_PEER_TIMEOUT")
    timeout = PEER_TIMEOUT if timeout is None else timeout
    if timeout < 1:
        raise ValueError(f"--peer-timeout must be >= 1 s, got {timeout}")
    slurm = all(v in os.environ for v in SLURM_VARS) and (_env_int("SLURM_NTASKS") or 1) > 1
    detect = slurm or os.environ.get("PFJAX_DISTRIBUTED", "") not in ("", "0")
    if n is None and pid is None and args.coordinator is None and not detect:
        return None                                    # (JAX_COORDINATOR_ADDRESS alone: not a request)
    if n is not None and n < 1:
        raise ValueError(f"--num-processes must be >= 1, got {n}")
    if n == 1 and not detect:
        return None
    if not detect and None in (coordinator, n, pid):
        missing = [f for f, v in (("--coordinator HOST:PORT", coordinator), ("--num-processes N", n),
                                  ("--process-id I", pid)) if v is None]
        raise ValueError(f"multi-process training needs {', '.join(missing)} as well (or JAX_COORDINATOR_ADDRESS, "
                         "JAX_NUM_PROCESSES, JAX_PROCESS_ID, or a SLURM job step)")
    if n is not None and pid is not None and not 0 <= pid < n:
        raise ValueError(f"--process-id must be in 0..{n - 1}, got {pid}")
    if coordinator is not None and (":" not in coordinator or not coordinator.rsplit(":", 1)[1].isdigit()):
        raise ValueError(f"--coordinator must be HOST:PORT, got {coordinator!r}")
    return dict(coordinator_address=coordinator, num_processes=n, process_id=pid,
                heartbeat_timeout_seconds=timeout, shutdown_timeout_seconds=timeout)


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
    if args.steps is not None and args.steps < 1:
        return fail(f"--steps must be >= 1 (the global step to stop at), got {args.steps}")
    if not Path(args.dataroot).is_dir():
        return fail(f"dataroot does not exist: {args.dataroot}")
    from pfjax.outputs import check_output_dir
    try:   # before the data loads: an unwritable workdir would stop only at the first checkpoint
        check_output_dir(args.workdir, "--workdir", "workdir")
    except DatasetError as e:
        return fail(str(e))
    if args.init is not None and not Path(args.init).exists():
        return fail(f"--init checkpoint does not exist: {args.init}")
    try:
        dist = distributed_options(args)
    except ValueError as e:
        return fail(str(e))
    import jax
    if dist is not None:
        if (dist["process_id"] if dist["process_id"] is not None else _env_int("SLURM_PROCID") or 0) == 0:
            print(f"pfjax train: joining {dist['num_processes'] or 'the'} processes through jax.distributed "
                  f"(coordinator {dist['coordinator_address'] or 'from the environment'})", file=sys.stderr, flush=True)
        try:
            jax.distributed.initialize(**dist)
        except Exception as e:  # noqa: BLE001 - JAX raises several types (timeout, bad address)
            return fail(f"jax.distributed.initialize failed ({type(e).__name__}: {str(e).splitlines()[0][:300]})")
        if jax.process_index() == 0:
            print(f"pfjax train: {jax.process_count()} processes, {jax.device_count()} devices; if one dies, "
                  f"the others stop within ~{dist['heartbeat_timeout_seconds']} s", file=sys.stderr)
    if cfg.train.batch_size % jax.device_count():
        return fail(f"batch_size {cfg.train.batch_size} is not divisible by the {jax.device_count()} devices")
    from pfjax.train.loop import train
    try:
        return train(cfg, workdir=args.workdir, dataroot=args.dataroot, version=args.version, steps=args.steps,
                     init=args.init, progress=not args.no_progress, config_name=args.config,
                     log=lambda s: print(s, file=sys.stderr))
    except DatasetError as e:
        return fail(str(e))
    except jax.errors.JaxRuntimeError as e:
        if jax.process_count() == 1:
            raise
        # A collective (gloo / NCCL) failed: a peer process is gone. Exit now, without the
        # shutdown barrier that would wait for the dead peer.
        first = str(e).strip().splitlines()[0][:300]
        print(f"pfjax train: error: process {jax.process_index()} of {jax.process_count()}: a collective "
              f"failed, another process stopped ({first}); rerun every process to resume from the last "
              f"complete checkpoint", file=sys.stderr, flush=True)
        os._exit(1)
