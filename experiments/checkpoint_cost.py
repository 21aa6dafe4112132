"""What checkpoint saves cost the training loop: ``tiny_f1`` for N steps on a world, saving every
``--every`` steps, each variant in a fresh process, one after another:

    none         only the final save
    sync_tree    synchronous saves of the optimiser state as a tree (pfjax before issue 35)
    async_tree   asynchronous saves, optimiser state as a tree
    async_no_sum asynchronous saves of the packed optimiser state, no checksum record (pfjax before issue 49)
    async        the same with each step's checksum record (the default, pfjax.train.checkpoint)

    python experiments/checkpoint_cost.py --dataroot worlds/tiny --steps 400 --every 10

``--checksums CONFIG [CONFIG ...]`` instead times the checksum record alone on one saved checkpoint of each
config's freshly initialised training state (pfjax.integrity: writing it after a save, checking it before a
restore; the median of 5 each, beside the checkpoint's size and the save's own time):

    python experiments/checkpoint_cost.py --checksums tiny_f1 shipped_f1

Reported per variant: the whole run's wall time (the figure to compare: the variants differ only in their
saves) and the steps' own time (metrics.jsonl's ``s_per_step`` summed over steps 2-N; the loop restarts that
clock after a save, so it excludes synchronous saves but shows a background save slowing the steps).
Results: BENCHMARKS.md "Checkpoint saves".
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCRIPT = """
import sys
from pfjax.configs import get_config
from pfjax.train import checkpoint, loop
mode, every, steps, dataroot, workdir = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
if mode == "sync_tree":   # each save written before the next step runs
    base = checkpoint.Checkpoints.__init__
    checkpoint.Checkpoints.__init__ = lambda self, d, keep=3, asynchronous=True: base(self, d, keep=keep, asynchronous=False)
if mode == "async_no_sum":   # no checksum record
    checkpoint.I.write_checksums = lambda step_dir: {}
if mode.endswith("_tree"):   # the optimiser state leaf by leaf
    items = checkpoint._state_items
    checkpoint._state_items = lambda state, packed=True: items(state, False)
cfg = get_config(f"tiny_f1:checkpoint_every={every if mode != 'none' else 10 ** 9}")
sys.exit(loop.train(cfg, workdir=workdir, dataroot=dataroot, version="v1.0-trainval", steps=steps, progress=False))
"""


def checksum_cost(config: str, repeats: int = 5) -> dict:
    import jax

    from pfjax import integrity
    from pfjax.configs import get_config
    from pfjax.train import optim, step as S
    from pfjax.train.checkpoint import Checkpoints

    cfg = get_config(config)
    tx = optim.make_optimizer(cfg.train, cfg.train.total_steps)
    state = jax.jit(lambda r: S.init_train_state(cfg, r, tx))(jax.random.key(0))
    with tempfile.TemporaryDirectory() as tmp:
        ck = Checkpoints(Path(tmp) / "checkpoints")
        t0 = time.perf_counter()
        ck.save(state, {}, wait=True)
        save_s = time.perf_counter() - t0
        ck.close()
        step_dir = Path(tmp) / "checkpoints" / "0"
        size = sum(f.stat().st_size for f in step_dir.rglob("*") if f.is_file())

        def median_s(fn):
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t0)
            return sorted(times)[len(times) // 2]
        write_s = median_s(lambda: integrity.write_checksums(step_dir))
        verify_s = median_s(lambda: integrity.corruption(step_dir))
    return dict(config=config, mb=size / 2**20, save_s=save_s, write_s=write_s, verify_s=verify_s)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checksums", nargs="+", metavar="CONFIG", help="time the checksum record of these configs")
    p.add_argument("--dataroot", help="a world with a train split")
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--every", type=int, default=10, help="steps between saves (default 10, tiny_f1's)")
    args = p.parse_args(argv)
    if args.checksums:
        rows = [checksum_cost(c) for c in args.checksums]
        print("| config | checkpoint | save (checksums included) | checksums written | checksums checked |\n"
              "|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['config']} | {r['mb']:.1f} MiB | {r['save_s']:.2f} s | {r['write_s']:.3f} s | "
                  f"{r['verify_s']:.3f} s |")
        return
    if not args.dataroot:
        p.error("--dataroot is required (or --checksums)")
    rows = []
    for mode in ("none", "sync_tree", "async_tree", "async_no_sum", "async"):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", SCRIPT, mode, str(args.every), str(args.steps), str(args.dataroot), tmp],
                           check=True, capture_output=True)
            wall = time.perf_counter() - t0
            lines = [json.loads(ln) for ln in (Path(tmp) / "metrics.jsonl").read_text().splitlines()]
            loop_s = sum(m["s_per_step"] for m in lines[1:])   # (saves excluded: see the docstring)
            saves = len(list((Path(tmp) / "checkpoints").iterdir()))
        rows.append((mode, loop_s, wall))
        print(f"{mode:>5}: run {wall:.1f} s, steps {loop_s:.1f} s over steps 2-{args.steps} ({saves} kept)", flush=True)
    print("| saves | steps s (2-N) | run s |\n|---|---|---|")
    for mode, loop_s, wall in rows:
        print(f"| {mode} | {loop_s:.1f} | {wall:.1f} |")


if __name__ == "__main__":
    main()
