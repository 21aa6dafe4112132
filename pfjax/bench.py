"""Measure tracker throughput, compile time, memory and FLOPs (BENCHMARKS.md "Tracker throughput").

    pfjax bench [--quick] [--json] [--config cpu_default] [--paper]
    pfjax bench --memory [--json] [--config NAME]     # the training step's memory per device (pfjax.train.memory)

For the config (default cpu_default, 6 cameras) on synthetic frames with random weights:
frames/s of the jitted ``lax.scan`` and of the per-frame Python loop (same run), compile
time of the scan (separately), ``vmap`` over 1/2/4 scenes, peak RSS at T=40 and T=400
(each in a fresh subprocess, frames streamed in chunks of 40 through the same compiled
scan, the tracker state carried), FLOPs per frame from XLA's cost analysis of one compiled
step, and this machine's measured fp32 matmul GFLOP/s. ``--paper`` adds paper_s/paper_f
parameter counts and FLOPs/frame (cost analysis of the lowered step, no execution).

``--json`` prints one object: scan_fps, loop_fps, vmap_fps_per_scene ({scenes: frames/s of
each scene, i.e. total scene-frames/s divided by scenes}), vmap_total_fps ({scenes: total
scene-frames/s}), peak_rss_mb ({T: MB}), flops_per_frame, matmul_gflops, compile_s, ...
``--quick`` (36 s on a 2-core CPU, compile included: BENCHMARKS.md), smaller: T=4 scans, one
timed run each (after one warm-up run for vmap), matmul 1024^2, vmap over 2 scenes against the scan
(vmap over 1 scene is the scan's work: not compiled again), and one compiled scan serves
three measurements: first thing in the process (nothing else has run yet, as in the full
run's fresh subprocesses) it streams 16 frames in chunks of 4, the state carried, giving the
peak RSS at T=4 and T=16 and the scan's timing (best chunk after the first). FLOPs/frame
come from the loop's compiled step (no second compile).
Progress (not with --json): one line per measurement on stderr, ``[done/total elapsed]``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time


def add_arguments(p):
    p.add_argument("--quick", action="store_true", help="small, fast run (same measurements)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--config", default="cpu_default",
                   help="config to measure, NAME or NAME:field=value (default cpu_default)")
    p.add_argument("--paper", action="store_true", help="also paper_s/paper_f params and FLOPs/frame")
    p.add_argument("--memory", action="store_true",
                   help="instead: the compiled training step's memory per device for one clip, fp32 / bf16 x remat "
                        "off / on (XLA's analysis, nothing runs); --config names one config, default the paper's "
                        "stages and the shipped model's")
    p.add_argument("--reps", type=int, default=None,
                   help="timed repetitions per measurement, the best kept (default 3; 1 with --quick)")
    p.add_argument("--rss-child", type=int, default=None, help=argparse_suppress())


def argparse_suppress():
    import argparse
    return argparse.SUPPRESS


def camera_rig(cfg):
    """[N, 4, 4] float32 lidar2img of cfg's N cameras spread in yaw around the ego, looking
    outward from 1.6 m, focal = half the image width (synthetic frames for benchmarks/tests)."""
    import numpy as np

    m = cfg.model
    w, h = m.image_size
    out = []
    for i in range(m.num_cameras):
        yaw = 2 * np.pi * i / m.num_cameras
        # camera axes: x right, y down, z forward (= LiDAR direction yaw); rows = lidar -> cam
        r = np.stack([[np.sin(yaw), -np.cos(yaw), 0.0], [0.0, 0.0, -1.0], [np.cos(yaw), np.sin(yaw), 0.0]])
        e = np.eye(4)
        e[:3, :3] = r
        e[:3, 3] = -r @ np.array([0.0, 0.0, 1.6])
        k = np.eye(4)
        k[0, 0] = k[1, 1] = w / 2
        k[0, 2], k[1, 2] = w / 2, h / 2
        out.append(k @ e)
    return np.asarray(out, np.float32)


def synthetic_frames(cfg, T, seed=0):
    import numpy as np

    from pfjax import geometry

    rng = np.random.default_rng(seed)
    m = cfg.model
    w, h = m.image_size
    cams = camera_rig(cfg)
    step = geometry.invert_transform(geometry.make_transform(np.array([2.0, 0.0, 0.0]),
                                                             geometry.yaw_to_quaternion(0.02)))
    prev2cur = np.repeat(step[None], T, 0).astype(np.float32)
    prev2cur[0] = np.eye(4)
    return dict(images=rng.integers(0, 256, (T, m.num_cameras, h, w, 3), dtype=np.uint8),
                lidar2img=np.repeat(cams[None], T, 0),
                prev2cur=prev2cur, timestamp=(np.arange(T) * 0.5).astype(np.float32),
                ground=np.tile(np.array([0.0, 0.0, 1.0, -1.8], np.float32), (T, 1)))   # ground 1.8 m below the LiDAR


def _best(fn, reps):
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def matmul_gflops(n=2048, reps=5):
    import jax
    import jax.numpy as jnp

    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    b = jax.random.normal(jax.random.PRNGKey(1), (n, n), jnp.float32)
    f = jax.jit(lambda a, b: a @ b)
    f(a, b).block_until_ready()
    t = _best(lambda: f(a, b).block_until_ready(), reps)
    return 2 * n ** 3 / t / 1e9


def step_flops(cfg, params=None, compile=True):
    """XLA cost-analysis FLOPs of one tracker step (compiled, or only lowered)."""
    import jax

    from pfjax import models, tracker

    if params is None:
        params = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
    state = jax.eval_shape(lambda: tracker.init_state(cfg))
    frame = jax.eval_shape(lambda: models.dummy_frame(cfg))
    lowered = jax.jit(lambda p, s, f: tracker.step(p, cfg, s, f)).lower(params, state, frame)
    ca = lowered.compile().cost_analysis() if compile else lowered.cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0]
    return float(ca.get("flops", float("nan"))) if ca else float("nan")


def param_count(cfg):
    import jax
    import numpy as np

    from pfjax import models

    shapes = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
    return int(sum(np.prod(x.shape) for x in jax.tree_util.tree_leaves(shapes)))


def peak_rss_mb() -> float:
    """This process's peak resident memory (MB): VmHWM of /proc/self/status where there is one.
    Not ``ru_maxrss`` there: a process that ``subprocess`` starts (vfork + exec) inherits its
    parent's peak in it, whatever it uses itself (BENCHMARKS.md, tracker section)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _peak_rss_child(cfg_name, T, chunk):
    """Run in a fresh process: T frames streamed in chunks through one compiled scan."""
    import jax

    from pfjax import models, tracker
    from pfjax.configs import get_config

    cfg = get_config(cfg_name)
    params = models.init(jax.random.PRNGKey(0), cfg)
    state = tracker.init_state(cfg)
    n = 0
    while n < T:
        frames = synthetic_frames(cfg, chunk, seed=n)
        state, out = tracker.track_sequence(params, cfg, frames, state=state)
        jax.block_until_ready(out)
        del frames, out
        n += chunk
    assert int(state.frame_index) == n
    return peak_rss_mb()


def peak_rss(cfg_name, T, chunk):
    cmd = [sys.executable, "-m", "pfjax.bench", "--config", cfg_name, "--rss-child", str(T), "--reps", str(chunk)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ), check=True)
    return float(out.stdout.strip().splitlines()[-1])


def run(args) -> int:
    if args.rss_child is not None:
        print(_peak_rss_child(args.config, args.rss_child, args.reps or 40))
        return 0
    if args.memory:
        return _memory(args)

    import platform

    import jax
    import numpy as np

    from pfjax import models, tracker
    from pfjax.configs import get_config

    cfg = get_config(args.config)
    quick = args.quick
    T = 4 if quick else 40
    reps = args.reps or (1 if quick else 3)
    scenes_list = (2,) if quick else (1, 2, 4)  # --quick: the scan above is the 1-scene reference
    rss_T = (T, 4 * T) if quick else (40, 400)
    # One line per measurement, each with its count and the time since the start (progress).
    n_lines = 4 + len(scenes_list) + len(rss_T) + (2 if args.paper else 0)
    start, done = time.perf_counter(), [0]

    def log(msg):
        if not args.json:
            done[0] += 1
            print(f"[{done[0]}/{n_lines} {time.perf_counter() - start:5.1f} s] {msg}", file=sys.stderr, flush=True)

    if not args.json:
        print(f"pfjax bench{' --quick' if quick else ''}: {cfg.name}, T={T}, {n_lines} measurements, "
              f"a line as each is done", file=sys.stderr, flush=True)
    res = dict(config=cfg.name, T=T, cameras=cfg.model.num_cameras, image_size=list(cfg.model.image_size),
               machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpus",
               jax=jax.__version__, backend=jax.default_backend())
    rng = jax.random.PRNGKey(0)

    if not quick:
        res["matmul_gflops"] = matmul_gflops(2048)
        log(f"matmul fp32: {res['matmul_gflops']:.1f} GFLOP/s")
    params = models.init(jax.random.PRNGKey(0), cfg)
    res["params"] = int(sum(np.prod(x.shape) for x in jax.tree_util.tree_leaves(params)))
    frames = synthetic_frames(cfg, T)

    # Scan: compile separately, then time the compiled executable.
    if quick:
        # The scan that streams a scene (state passed in), compiled once; it gives the peak RSS
        # at rss_T frames (chunks of T, state carried), measured now, before anything else has
        # run in this process (what the full run's fresh subprocesses see), and the scan's
        # timing: the best of the streamed chunks after the first. No process, no compile twice.
        res["peak_rss_mb"] = {}
        state0 = tracker.init_state(cfg)
        t0 = time.perf_counter()
        compiled = tracker.sequence._track_sequence.lower(params, cfg, frames, rng, state0).compile()
        res["compile_s"] = time.perf_counter() - t0
        state, n, chunk_s = state0, 0, []
        for TT in rss_T:
            while n < TT:
                chunk = jax.device_put(synthetic_frames(cfg, T, seed=n))
                t0 = time.perf_counter()
                state, out = compiled(params, chunk, rng, state)
                jax.block_until_ready(out)
                chunk_s.append(time.perf_counter() - t0)
                del chunk, out
                n += T
            res["peak_rss_mb"][TT] = peak_rss_mb()
            log(f"peak RSS T={TT}: {res['peak_rss_mb'][TT]:.0f} MB (frames streamed in chunks of {T})")
        assert int(state.frame_index) == n
        t_scan = min(chunk_s[1:])
    else:
        t0 = time.perf_counter()
        compiled = tracker.sequence._track_sequence.lower(params, cfg, frames, rng, None).compile()
        res["compile_s"] = time.perf_counter() - t0
        dev_frames = jax.device_put(frames)
        jax.block_until_ready(compiled(params, dev_frames, rng, None))
        t_scan = _best(lambda: jax.block_until_ready(compiled(params, dev_frames, rng, None)), reps)
    ca = compiled.cost_analysis()
    ca = ca[0] if isinstance(ca, (list, tuple)) else ca
    res["scan_fps"] = T / t_scan
    log(f"scan: compile {res['compile_s']:.1f} s, {res['scan_fps']:.2f} frames/s")
    if quick:
        res["matmul_gflops"] = matmul_gflops(1024)
        log(f"matmul fp32: {res['matmul_gflops']:.1f} GFLOP/s")

    # Per-frame loop (jit_step compiled by a warm-up frame first).
    t0 = time.perf_counter()
    tracker.track_loop(params, cfg, {k: v[:1] for k, v in frames.items()})
    res["loop_compile_s"] = time.perf_counter() - t0
    t_loop = _best(lambda: tracker.track_loop(params, cfg, frames), reps)
    res["loop_fps"] = T / t_loop
    res["scan_over_loop"] = res["scan_fps"] / res["loop_fps"]
    log(f"loop: {res['loop_fps']:.2f} frames/s (scan/loop {res['scan_over_loop']:.2f}x)")

    # vmap over S scenes.
    res["vmap_total_fps"], res["vmap_fps_per_scene"], res["vmap_compile_s"] = {}, {}, {}
    for S in scenes_list:
        fs = {k: np.stack([v] * S) for k, v in synthetic_frames(cfg, T, seed=1).items()}
        fs["images"] = np.stack([synthetic_frames(cfg, T, seed=10 + s)["images"] for s in range(S)])
        t0 = time.perf_counter()
        comp = tracker.sequence._track_scenes.lower(params, cfg, fs, rng).compile()
        res["vmap_compile_s"][S] = time.perf_counter() - t0
        dfs = jax.device_put(fs)
        jax.block_until_ready(comp(params, dfs, rng))   # warm-up run (the scan's timing is a warm one too)
        t = _best(lambda: jax.block_until_ready(comp(params, dfs, rng)), reps)
        res["vmap_total_fps"][S] = S * T / t
        res["vmap_fps_per_scene"][S] = T / t
        vs_scan = f" ({S * T / t / res['scan_fps']:.2f}x the 1-scene scan)" if quick else ""
        log(f"vmap {S}: {S * T / t:.2f} scene-frames/s total, {T / t:.2f} frames/s per scene{vs_scan}")

    # FLOPs per frame (one compiled step) vs the scan's total.
    if quick:  # the loop's jit_step: lower().compile() finds the executable it compiled
        frame0 = {k: v[0] for k, v in frames.items()}
        cs = tracker.jit_step.lower(params, cfg, tracker.init_state(cfg), frame0, rng).compile().cost_analysis()
        cs = cs[0] if isinstance(cs, (list, tuple)) else cs
        res["flops_per_frame"] = float(cs.get("flops", float("nan"))) if cs else float("nan")
    else:
        res["flops_per_frame"] = step_flops(cfg, params)
    res["scan_flops_cost_analysis"] = float(ca.get("flops", float("nan"))) if ca else float("nan")
    res["achieved_gflops_scan"] = res["flops_per_frame"] * res["scan_fps"] / 1e9
    res["fraction_of_matmul"] = res["achieved_gflops_scan"] / res["matmul_gflops"]
    log(f"FLOPs/frame {res['flops_per_frame'] / 1e9:.2f} G -> {res['achieved_gflops_scan']:.1f} GFLOP/s "
        f"({100 * res['fraction_of_matmul']:.0f}% of matmul)")

    if not quick:  # peak RSS in fresh processes (--quick measured it above)
        res["peak_rss_mb"] = {}
        for TT in rss_T:
            res["peak_rss_mb"][TT] = peak_rss(cfg.name, TT, rss_T[0])
            log(f"peak RSS T={TT}: {res['peak_rss_mb'][TT]:.0f} MB")

    if args.paper:
        res["paper"] = {}
        for name in ("paper_s", "paper_f"):
            pc = get_config(name)
            res["paper"][name] = dict(params=param_count(pc), flops_per_frame=step_flops(pc, compile=False))
            log(f"{name}: {res['paper'][name]['params'] / 1e6:.1f} M params, "
                f"{res['paper'][name]['flops_per_frame'] / 1e9:.1f} GFLOP/frame")

    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k}: {v}")
    return 0


def _memory(args) -> int:
    import jax

    from pfjax.train import memory

    configs = memory.MEMORY_CONFIGS if args.config == "cpu_default" else ((args.config, args.config),)
    if not args.json:
        print(f"pfjax bench --memory: {len(configs) * len(memory.MEMORY_VARIANTS)} compiled steps, one clip per "
              f"device, XLA {jax.default_backend()} analysis; a row as each is compiled", file=sys.stderr, flush=True)
        print(memory.TABLE_HEADER, flush=True)
    rows = memory.report(configs, log=(lambda _: None) if args.json else (lambda r: print(r, flush=True)))
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="pfjax bench", description=__doc__)
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
