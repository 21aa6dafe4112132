"""Where a training step's time goes: the jitted step of one config under alternative settings,
timed in one process on the same batch (compile separately, then the median of --reps steps).

    python experiments/train_step_time.py --dataroot worlds/train_s1 \\
        --config "f1:multiview_pe=False,point_sampling=True,point_sampling_layers=True" \\
        --variants "matcher='hungarian',conv3x3='xla'" "matcher='hungarian'" "" [--profile]

Each variant is a list of config overrides applied to --config ("" = the config as it is). The
batch is the sampler's first batch of the split (B = the config's batch size); the state is a
fresh initialisation (its values do not change the work done). Without --dataroot a one-scene
world is generated in a temporary directory. ``--profile`` also prints, per variant, the XLA ops
taking the most time over 2 steps (``jax.profiler.trace``, per step). Result (2026-12-14, this
project's 2-vCPU box alone, fresh weights): 4.01 s/step (optax Hungarian + nn.Conv) -> 1.59
(Conv3x3) -> 1.64 (Conv3x3 + scipy matcher, the default; within noise of 1.59); BENCHMARKS.md
"Training step time".
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def time_step(cfg, scenes, reps: int) -> dict:
    import jax
    import jax.numpy as jnp
    from pfjax.train import loop, optim, step as S

    sampler = loop.make_sampler(cfg, scenes)
    batch = jax.tree.map(jnp.asarray, sampler.batch(0, batch_size=cfg.train.batch_size, seed=0))
    tx = optim.make_optimizer(cfg.train, cfg.train.total_steps)
    state = jax.jit(lambda r: S.init_train_state(cfg, r, tx))(jax.random.key(0))
    step = S.make_train_step(cfg, tx, donate=False)
    t = time.perf_counter()
    jax.block_until_ready(step(state, batch))
    compile_s = time.perf_counter() - t
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(step(state, batch))
        times.append(time.perf_counter() - t)
    return dict(compile_s=compile_s, s_per_step=float(np.median(times)), reps=reps, run=lambda: step(state, batch))


def top_ops(run, n: int = 12) -> list:
    """[(ms per step, op name)] of the XLA ops that took longest over 2 calls of ``run``."""
    import collections
    import glob
    import gzip
    import json

    import jax

    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(2):
                jax.block_until_ready(run())
        events = json.load(gzip.open(sorted(glob.glob(d + "/**/*.trace.json.gz", recursive=True))[-1]))["traceEvents"]
    total = collections.Counter()
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(("ThunkExecutor", "$", "Pjit", "Common")):
            total[e["name"]] += e["dur"] / 2e3
    return [(ms, name) for name, ms in total.most_common(n)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="f1", help="training config (name[:overrides]); default f1")
    p.add_argument("--variants", nargs="+", default=["matcher='hungarian',conv3x3='xla'", ""],
                   help="override lists to compare ('' = --config unchanged)")
    p.add_argument("--dataroot", default=None, help="world to batch from (default: a generated one-scene world)")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="train")
    p.add_argument("--reps", type=int, default=5, help="timed steps per variant (median reported)")
    p.add_argument("--profile", action="store_true", help="also list each variant's slowest XLA ops")
    args = p.parse_args(argv)

    from common import machine
    from pfjax.configs import apply_overrides, get_config
    from pfjax.data import load_scenes, loader_config

    base = get_config(args.config)
    with tempfile.TemporaryDirectory() as tmp:
        dataroot = args.dataroot
        if dataroot is None:
            from pfjax.world import generate
            dataroot = str(Path(tmp) / "world")
            generate(dataroot, scenes=1, val_scenes=0, samples=4, seed=0)
        scenes = load_scenes(dataroot, args.version, args.split, loader_config(base, training=True), progress=False)[:2]
        print(f"# {args.config}, B={base.train.batch_size}, {machine()}")
        print("| variant | compile + 1st step (s) | median s/step |\n|---|---|---|")
        for v in args.variants:
            r = time_step(apply_overrides(base, v), scenes, args.reps)
            print(f"| {v or '(as configured)'} | {r['compile_s']:.0f} | {r['s_per_step']:.3f} |", flush=True)
            if args.profile:
                for ms, name in top_ops(r["run"]):
                    print(f"    {ms:8.1f} ms/step  {name}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
