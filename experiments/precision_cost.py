"""The cost of issue 48's options on this box, in one run (run it alone: it times):

    pfjax world --out w_easy --scenes 0 --val-scenes 2 --samples 20 --seed 4249 --difficulty easy
    python experiments/precision_cost.py --world w_easy [--steps 6] [--json]

1. A ``shipped_f1`` training step (its batch of 2 clips, drawn from the world's val scenes) with
   ``model.remat`` off and on (every part, pfjax.models.precision): seconds per step (the median of ``--steps``
   after the compile) and XLA's temporaries of each compiled step (remat trades compute for memory).
2. The shipped model tracking the world's val split in float32 and in bfloat16 (``train.precision``):
   frames/s of the compiled scan (compile excluded: each scene once to compile, then the split timed 3 times,
   the median kept) and AMOTA
   (``pfjax eval``'s metric).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

from pfjax.configs.base import REMAT_PARTS

VERSION = "v1.0-trainval"


def step_times(world, steps: int) -> dict:
    from pfjax.configs import get_config
    from pfjax.data import load_scenes, loader_config
    from pfjax.train import optim, step as S
    from pfjax.train.loop import make_sampler

    out = {}
    # (remat changes no loading field: the scenes are loaded once, for both variants)
    scenes = load_scenes(world, VERSION, "val", loader_config(get_config("shipped_f1"), training=True), progress=False)
    for label, name in (("remat off", "shipped_f1"), ("remat on", f"shipped_f1:remat={REMAT_PARTS}")):
        cfg = get_config(name)
        sampler = make_sampler(cfg, scenes)
        tx = optim.make_optimizer(cfg.train, cfg.train.total_steps)
        state = S.init_train_state(cfg, jax.random.key(0), tx)
        batch = sampler.batch(0, batch_size=cfg.train.batch_size, seed=0)
        t0 = time.perf_counter()
        step = S.make_train_step(cfg, tx, donate=False).lower(state, batch).compile()
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(steps):
            t0 = time.perf_counter()
            jax.block_until_ready(step(state, batch))
            times.append(time.perf_counter() - t0)
        out[label] = dict(s_per_step=sorted(times)[len(times) // 2], compile_s=compile_s,
                          temp_gib=step.memory_analysis().temp_size_in_bytes / 2 ** 30)
    return out


def tracking(world) -> dict:
    from pfjax.configs import apply_overrides
    from pfjax.data import load_scenes, loader_config
    from pfjax.models.load import load_model
    from pfjax.tracker.run import run_scene

    out = {}
    for label, over in (("fp32", ""), ("bf16", "precision=bfloat16")):
        model = load_model()
        cfg = apply_overrides(model.cfg, over)
        scenes = load_scenes(world, VERSION, "val", loader_config(cfg), progress=False)
        for sc in scenes:   # compile every shape the scenes need, untimed
            run_scene(model.params, cfg, sc.frames())
        rates = []
        for _ in range(3):
            t0, n = time.perf_counter(), 0
            for sc in scenes:
                jax.block_until_ready(run_scene(model.params, cfg, sc.frames()))
                n += len(sc.sample_tokens)
            rates.append(n / (time.perf_counter() - t0))
        fps = sorted(rates)[1]
        with tempfile.TemporaryDirectory() as tmp:
            res = Path(tmp) / "trk.json"
            track = [sys.executable, "-m", "pfjax", "track", "--dataroot", str(world), "--version", VERSION,
                     "--split", "val", "--out", str(res), "--no-progress"] + (["--config", ":" + over] if over else [])
            subprocess.run(track, check=True, capture_output=True)
            ev = subprocess.run([sys.executable, "-m", "pfjax", "eval", "--dataroot", str(world), "--version", VERSION,
                                 "--split", "val", "--results", str(res), "--json"], check=True, capture_output=True,
                                text=True)
        out[label] = dict(frames_per_s=fps, amota=json.loads(ev.stdout)["amota"])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world", required=True, help="an easy world (see above); its val split is used")
    p.add_argument("--steps", type=int, default=6, help="timed training steps per variant (the median kept)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    res = dict(train_step=step_times(a.world, a.steps), tracking=tracking(a.world), backend=jax.default_backend())
    print(json.dumps(res, indent=None if a.json else 2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
