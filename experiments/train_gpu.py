"""PF-Track from nothing on one GPU within a wall-clock budget: easy-tier training world -> stage f1
(detector) -> stage f3 (tracker) -> detection and tracking metrics on an unseen easy world -> a
shipped-model folder. Every stage is the ``pfjax`` command line (``python -m pfjax``, so the
package needs no install: run it from the repository root).

    python experiments/train_gpu.py runs/gpu --export runs/gpu/export           # GPU, ~9 min
    python experiments/train_gpu.py runs/gpu_tiny --tiny                         # CPU check

RUNDIR gets ``world_train/``, ``world_val/``, ``f1/``, ``f3/`` (training workdirs), ``results/``
and the image cache; EXPORT (default RUNDIR/export) gets the few files worth bringing back:
``model/`` (params.msgpack + config.json: ``pfjax track --checkpoint EXPORT/model``, or
``PFJAX_MODEL_DIR``), ``summary.json`` (device, stage times, steps, s/step, mAP / NDS, AMOTA ...)
and ``f1_metrics.jsonl`` / ``f3_metrics.jsonl``.

Budget (``--budget-s``, default 540): the worlds are made first; then f1 runs ``--calibrate``
steps, its median step time sets the f1 schedule's length (total_steps) so that f1 ends at its
share of what is left (``--f1-share``), and f1 resumes to that step; f3 likewise, leaving
``--eval-reserve-s`` for the metrics. A stage that overruns its deadline gets SIGINT, which makes
``pfjax train`` finish the step, save and exit 0, so the next stage always starts. Rerunning the
same command skips finished stages. What to expect of the numbers: BENCHMARKS.md "GPU training".
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

V = "v1.0-trainval"


def pfjax(*args, deadline=None, log=None):
    """Run ``python -m pfjax ARGS``; past ``deadline`` (time.time()) send SIGINT, then wait up to
    120 s for the save. -> (exit code, stdout)."""
    cmd = [sys.executable, "-m", "pfjax", *map(str, args)]
    print("+ " + " ".join(cmd), flush=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        out, _ = proc.communicate(timeout=None if deadline is None else max(deadline - time.time(), 1.0))
    except subprocess.TimeoutExpired:
        print(f"  deadline reached: SIGINT to {args[0]}", flush=True)
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    return proc.returncode, out


def metrics(workdir: Path) -> list:
    path = workdir / "metrics.jsonl"
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()] if path.exists() else []


def step_time(workdir: Path) -> float:
    """Median s/step of the logged steps after the first (the first holds the compile)."""
    s = sorted(r["s_per_step"] for r in metrics(workdir)[1:])
    if not s:
        raise SystemExit(f"train_gpu: no step times in {workdir / 'metrics.jsonl'}")
    return s[len(s) // 2]


def train_stage(name, workdir, config, world, *, deadline, calibrate, min_steps, max_steps, init=None, log=None):
    """Calibrate, size the schedule to the deadline, train to it. -> dict of what happened."""
    t0 = time.time()
    extra = ["--init", init] if init else []
    common = ["--dataroot", world, "--version", V, "--workdir", workdir, "--no-progress", *extra]
    done = metrics(workdir)
    if done and (workdir / "done").exists():
        return json.loads((workdir / "done").read_text())
    steps = max_steps
    if calibrate:   # (0: no calibration, max_steps at once)
        pfjax("train", "--config", f"{config}:total_steps={max_steps},log_every=1", "--steps", calibrate, *common,
              deadline=deadline, log=log)
        left = deadline - time.time() - 60.0   # a fresh process: load + compile again (measured in the log)
        steps = int(min(max(calibrate + left / step_time(workdir), min_steps), max_steps))
    code, _ = pfjax("train", "--config", f"{config}:total_steps={steps}", "--steps", steps, *common,
                    deadline=deadline, log=log)
    rec = metrics(workdir)
    info = dict(stage=name, config=f"{config}:total_steps={steps}", planned_steps=steps, steps=rec[-1]["step"],
                s_per_step=round(step_time(workdir), 4), seconds=round(time.time() - t0, 1), exit_code=code,
                last_loss=rec[-1]["loss"])
    (workdir / "done").write_text(json.dumps(info))
    return info


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rundir", type=Path, help="run folder (worlds, training workdirs, results)")
    p.add_argument("--export", type=Path, default=None, help="folder for model/, summary.json, metrics (default RUNDIR/export)")
    p.add_argument("--budget-s", type=float, default=540.0, help="wall-clock budget of the whole run (default 540)")
    p.add_argument("--f1-share", type=float, default=0.62, help="f1's share of the training time (default 0.62)")
    p.add_argument("--eval-reserve-s", type=float, default=75.0, help="time kept for the metrics and the export")
    p.add_argument("--train-scenes", type=int, default=48, help="easy-tier training scenes (default 48)")
    p.add_argument("--val-seed", type=int, default=9101, help="seed of the unseen evaluation world (default 9101)")
    p.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 16), help="world rendering processes")
    p.add_argument("--tiny", action="store_true", help="CPU check of the whole path: tiny configs, 2+1 scenes, a few steps")
    args = p.parse_args(argv)
    start = time.time()
    run, export = args.rundir, args.export or args.rundir / "export"
    run.mkdir(parents=True, exist_ok=True)
    export.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("PFJAX_CACHE_DIR", str(run / "cache"))
    log = open(run / "stages.log", "a")
    if args.tiny:
        world = dict(samples="6", resolution="160x90")
        cfg1, cfg3, cal, lo, hi, n_train = "tiny_f1", "tiny_f3", 0, 3, 3, 2
    else:
        world = dict(samples="40", resolution="640x360")
        cfg1, cfg3, cal, lo, hi, n_train = "gpu_f1", "gpu_f3", 20, 100, 20000, args.train_scenes
    summary = dict(budget_s=args.budget_s, tiny=args.tiny, stages={})
    import jax
    dev = jax.devices()[0]
    summary["device"] = f"{dev.platform}: {getattr(dev, 'device_kind', '')}"
    print(f"train_gpu: {summary['device']}, budget {args.budget_s:.0f} s", flush=True)

    # ------------------------------------------------------------ worlds
    t = time.time()
    for name, scenes, val, seed in (("world_train", n_train, 0, 1), ("world_val", 0, 3, args.val_seed)):
        if not (run / name / "pfjax_world.json").exists():
            code, _ = pfjax("world", "--out", run / name, "--scenes", scenes, "--val-scenes", val, "--seed", seed,
                            "--samples", world["samples"], "--resolution", world["resolution"],
                            "--difficulty", "easy", "--workers", args.workers, "--quiet", log=log)
            if code:
                raise SystemExit(f"train_gpu: pfjax world failed (exit {code}); see {run / 'stages.log'}")
    summary["stages"]["worlds"] = dict(seconds=round(time.time() - t, 1), train_scenes=n_train)

    # ------------------------------------------------------------ f1, f3
    train_left = args.budget_s - (time.time() - start) - args.eval_reserve_s
    f1_deadline = time.time() + args.f1_share * train_left
    summary["stages"]["f1"] = train_stage("f1", run / "f1", cfg1, run / "world_train", deadline=f1_deadline,
                                          calibrate=cal, min_steps=lo, max_steps=hi, log=log)
    f3_deadline = start + args.budget_s - args.eval_reserve_s
    summary["stages"]["f3"] = train_stage("f3", run / "f3", cfg3, run / "world_train", deadline=f3_deadline,
                                          calibrate=cal, min_steps=lo, max_steps=hi, init=run / "f1", log=log)

    # ------------------------------------------------------------ metrics on the unseen world
    t = time.time()
    res = run / "results"
    res.mkdir(exist_ok=True)
    val = ["--dataroot", run / "world_val", "--version", V, "--split", "val"]
    for stage, task, key in (("f1", "detection", ("mean_ap", "nd_score", "label_aps", "tp_errors")),
                             ("f3", "tracking", ("amota", "amotp", "recall", "ids", "label_metrics"))):
        out = res / f"{stage}_{task}.json"
        code, _ = pfjax("track", "--checkpoint", run / stage, *val, "--task", task, "--out", out, "--no-progress", log=log)
        code, text = pfjax("eval", *val, "--results", out, "--task", task, "--json", log=log) if code == 0 else (code, "")
        if code == 0:
            m = json.loads(text)
            summary[f"{stage}_{task}"] = {k: m[k] for k in key if k in m}
        else:
            summary[f"{stage}_{task}"] = dict(error=f"exit {code}; see {run / 'stages.log'}")
    summary["stages"]["eval"] = dict(seconds=round(time.time() - t, 1))

    # ------------------------------------------------------------ export
    code = subprocess.call([sys.executable, str(Path(__file__).parent / "ship_model.py"), "--checkpoint", str(run / "f3"),
                            "--config", summary["stages"]["f3"]["config"], "--out", str(export / "model"),
                            "--note", f"experiments/train_gpu.py on {summary['device']}"], stdout=log, stderr=log)
    summary["exported"] = code == 0
    for stage in ("f1", "f3"):
        (export / f"{stage}_metrics.jsonl").write_text((run / stage / "metrics.jsonl").read_text())
    summary["seconds"] = round(time.time() - start, 1)
    (export / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1), flush=True)
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
