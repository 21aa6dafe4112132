"""PF-Track from nothing, one resumable command: easy-tier training world -> stage f1 (detector) ->
stage f3 (tracker) -> detection and tracking metrics on an unseen easy world -> a shipped-model
folder. Every stage is the ``pfjax`` command line (``python -m pfjax``, so the package needs no
install: run it from the repository root).

    python experiments/train_pftrack.py runs/gpu --profile gpu --export runs/gpu/export   # one GPU, ~9 min
    python experiments/train_pftrack.py runs/cpu --profile cpu                            # this 2-core CPU box, 150 min
    python experiments/train_pftrack.py runs/tiny --profile tiny                          # CPU check of the path, minutes

Profiles: ``gpu`` (configs gpu_f1 / gpu_f3, B=16 / 8) and ``cpu`` (configs speedrun_f1 / speedrun_f3, B=2: the
speedrun recipe for the 2-core CPU box, BENCHMARKS.md "Time to track") fit a wall-clock budget (``--budget-s``:
gpu 540 s, cpu 150 min): the worlds are made first; then f1 runs ``--calibrate`` steps, whose median step
time sets the f1 schedule's length (total_steps) so that f1 ends at its share of what is left
(``--f1-share``), and f1 resumes to that step; f3 fills the rest but ``--eval-reserve-s``: on the cpu
profile calibrated the same way, on the gpu profile its step and compile time estimated from f1's
(``f3_over_f1``: B=8 x 3 frames against 16 x 1, plus the tracker's own work), which saves a compile. A
stage that overruns its deadline gets SIGINT, which makes ``pfjax train`` finish the step, save and exit 0,
so the next stage always starts. The cpu profile also keeps 6 evenly spaced checkpoints per stage and
scores them on one more unseen scene (``world_curve``) at the end: EXPORT/learning_curve.png draws f1
mAP and f3 AMOTA against the wall-clock minute each checkpoint was written. ``tiny`` runs every stage of
the path in a few steps (one curve point per stage). ``--f1-steps`` / ``--f3-steps`` fix a stage's length.
Rerunning the same command resumes: finished worlds and stages are skipped, an interrupted
training continues from its last checkpoint.

RUNDIR gets ``world_train/``, ``world_val/``, ``f1/``, ``f3/`` (training workdirs), ``results/``,
``stages.log`` and the image cache; EXPORT (default RUNDIR/export) gets the few files worth bringing
back: ``model/`` (params.msgpack + config.json: ``pfjax track --checkpoint EXPORT/model``, or
``PFJAX_MODEL_DIR``), ``summary.json`` (device, stage times, steps, s/step, mAP / NDS, AMOTA ...),
``f1_metrics.jsonl`` / ``f3_metrics.jsonl`` and the end of ``stages.log``. Results: BENCHMARKS.md "Training from nothing".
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

ROOT = Path(__file__).resolve().parent.parent   # the stages run this checkout's pfjax
sys.path.insert(0, str(ROOT))
V = "v1.0-trainval"
# profile -> configs (f1, f3), training world, calibration steps (0: none), step bounds, budget (s; inf: none)
PROFILES = {
    "gpu": dict(configs=("gpu_f1", "gpu_f3"), train_scenes=48, samples="40", resolution="640x360", calibrate=20,
                min_steps=100, max_steps=20000, budget_s=540.0, f3_over_f1=2.5),
    "cpu": dict(configs=("speedrun_f1", "speedrun_f3"), train_scenes=48, samples="40", resolution="640x360", calibrate=15,
                min_steps=50, max_steps=10 ** 6, budget_s=150 * 60.0, f3_calibrate=True, eval_reserve_s=720.0, curve=6,
                f1_share=0.7, step_margin=1.3),
    "tiny": dict(configs=("tiny_f1", "tiny_f3"), train_scenes=2, samples="6", resolution="160x90", calibrate=0,
                 min_steps=3, max_steps=3, budget_s=float("inf"), curve=1),
}


def pfjax(*args, deadline=None, log=None):
    """Run ``python -m pfjax ARGS``; past ``deadline`` (time.time()) send SIGINT, then wait up to
    120 s for the save. -> (exit code, stdout)."""
    cmd = [sys.executable, "-m", "pfjax", *map(str, args)]
    print("+ " + " ".join(cmd), flush=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        finite = deadline is not None and deadline != float("inf")
        out, _ = proc.communicate(timeout=max(deadline - time.time(), 1.0) if finite else None)
    except subprocess.TimeoutExpired:
        print(f"  deadline reached: SIGINT to {args[0]}", flush=True)
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    return proc.returncode, out


def score(checkpoint, world: Path, task: str, out: Path, log=None):
    """``pfjax track --task TASK`` of ``checkpoint`` on ``world`` (split val) into ``out``, then ``pfjax eval``
    -> (exit code, the metrics dict or None)."""
    where = ["--dataroot", world, "--version", V, "--split", "val"]
    code, _ = pfjax("track", "--checkpoint", checkpoint, *where, "--task", task, "--out", out, "--no-progress", log=log)
    code, text = pfjax("eval", *where, "--results", out, "--task", task, "--json", log=log) if code == 0 else (code, "")
    return code, (json.loads(text) if code == 0 else None)


def metrics(workdir: Path) -> list:
    path = workdir / "metrics.jsonl"
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()] if path.exists() else []


def step_time(workdir: Path) -> float:
    """Median s/step of the logged steps after the first (the first holds the compile)."""
    s = sorted(r["s_per_step"] for r in metrics(workdir)[1:])
    if not s:
        raise SystemExit(f"train_pftrack: no step times in {workdir / 'metrics.jsonl'}")
    return s[len(s) // 2]


def train_stage(name, workdir, config, world, *, deadline, calibrate, min_steps, max_steps, init=None, log=None,
                estimate=None, checkpoints=0, margin=1.0):
    """Size the schedule to the deadline, train to it. The step time comes from ``calibrate`` steps
    in a first process (one compile more), or from ``estimate`` = (s/step, s of load + compile); with
    neither, ``max_steps`` (None: the config's total_steps) are trained. ``margin``: the step time assumed is
    that many times the calibration's (in the 95-min CPU run of 2026-12-18 the steps after the calibration ran 1.3x slower, so the
    schedule overran its deadline and stopped before its cosine ended). ``checkpoints`` > 0: that many
    evenly spaced checkpoints are kept (the learning curve's points). -> dict of what happened."""
    t0 = time.time()
    extra = ["--init", init] if init else []
    common = ["--dataroot", world, "--version", V, "--workdir", workdir, "--no-progress", *extra]
    if (workdir / "done").exists():
        return json.loads((workdir / "done").read_text())
    sep = "," if ":" in config else ":"   # (config may already carry overrides)
    steps = max_steps   # (None: the config's own total_steps)
    if calibrate:   # (0: no calibration, max_steps at once)
        pfjax("train", "--config", f"{config}{sep}total_steps={max_steps},log_every=1", "--steps", calibrate, *common,
              deadline=deadline, log=log)
        left = deadline - time.time() - 60.0   # a fresh process: load + compile again (measured in the log)
        steps = int(min(max(calibrate + left / (margin * step_time(workdir)), min_steps), max_steps))
    elif estimate is not None:
        left = deadline - time.time() - estimate[1]
        steps = int(min(max(left / estimate[0], min_steps), max_steps))
    if steps is None:
        from pfjax.configs import get_config
        steps = get_config(config).train.total_steps
    config = f"{config}{sep}total_steps={steps}"
    if checkpoints:
        config += f",checkpoint_every={max(1, steps // checkpoints)},keep_checkpoints={checkpoints + 2}"
    code, _ = pfjax("train", "--config", config, "--steps", steps, *common, deadline=deadline, log=log)
    rec = metrics(workdir)
    info = dict(stage=name, config=config, planned_steps=steps, steps=rec[-1]["step"],
                s_per_step=round(step_time(workdir), 4), first_step_s=round(rec[0]["s_per_step"], 1),
                seconds=round(time.time() - t0, 1), exit_code=code, last_loss=rec[-1]["loss"])
    (workdir / "done").write_text(json.dumps(info))
    return info


def learning_curve(run: Path, first_start: float, png: Path, log=None) -> dict:
    """Score every kept checkpoint of f1 (detection mAP / NDS) and f3 (tracking AMOTA) on RUNDIR/world_curve,
    each at the wall-clock minute its checkpoint was written (its folder's mtime, from the run's first start);
    draw both against minutes into ``png``. Points are cached in RUNDIR/results/curve/. -> {stage: [points]}."""
    out_dir = run / "results" / "curve"
    out_dir.mkdir(parents=True, exist_ok=True)
    curve = {}
    for stage, task, keys in (("f1", "detection", ("mean_ap", "nd_score")), ("f3", "tracking", ("amota", "recall"))):
        ckpt = run / stage / "checkpoints"
        steps = sorted(int(d.name) for d in ckpt.iterdir() if d.name.isdigit()) if ckpt.is_dir() else []
        curve[stage] = []
        for step in steps:
            cached = out_dir / f"{stage}_{step}.json"
            if not cached.exists():
                code, m = score(ckpt / str(step), run / "world_curve", task, out_dir / f"{stage}_{step}_results.json", log)
                if code:
                    continue
                cached.write_text(json.dumps(dict(step=step, minutes=round(((ckpt / str(step)).stat().st_mtime - first_start) / 60, 2),
                                                  **{k: m[k] for k in keys})) + "\n")
            curve[stage].append(json.loads(cached.read_text()))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for stage, key, label in (("f1", "mean_ap", "f1 detection mAP"), ("f3", "amota", "f3 tracking AMOTA")):
        pts = curve.get(stage, [])
        ax.plot([p["minutes"] for p in pts], [p[key] for p in pts], "o-", label=label)
    ax.set_xlabel("wall-clock minutes since the run started")
    ax.set_ylabel("score on the unseen curve world")
    ax.set_title(f"{run.name}: learning curve")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return curve


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rundir", type=Path, help="run folder (worlds, training workdirs, results)")
    p.add_argument("--export", type=Path, default=None, help="folder for model/, summary.json, metrics (default RUNDIR/export)")
    p.add_argument("--profile", choices=sorted(PROFILES), default="gpu", help="gpu (default), cpu or tiny (see above)")
    p.add_argument("--budget-s", type=float, default=None, help="wall-clock budget of the whole run (gpu: 540 s; cpu: 9000 s; tiny: none)")
    p.add_argument("--f1-share", type=float, default=None, help="f1's share of the training time (gpu 0.62, cpu 0.7)")
    p.add_argument("--eval-reserve-s", type=float, default=None,
                   help="time kept for the metrics, the learning curve and the export (cpu 720 s, else 120)")
    p.add_argument("--train-scenes", type=int, default=None, help="easy-tier training scenes (gpu / cpu: 48, tiny: 2)")
    p.add_argument("--val-seed", type=int, default=9101, help="seed of the unseen evaluation world (default 9101)")
    p.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 16), help="world rendering processes")
    p.add_argument("--f1-steps", type=int, default=0, help="f1 schedule length; 0 (default): sized to the budget from a measured step time")
    p.add_argument("--f3-steps", type=int, default=0, help="f3 schedule length; 0 (default): likewise")
    args = p.parse_args(argv)
    start = time.time()
    run, export = args.rundir, args.export or args.rundir / "export"
    run.mkdir(parents=True, exist_ok=True)
    export.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("PFJAX_CACHE_DIR", str(run / "cache"))
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    log = open(run / "stages.log", "a")
    prof = dict(PROFILES[args.profile])
    budget = args.budget_s if args.budget_s is not None else prof["budget_s"]
    f1_share = args.f1_share if args.f1_share is not None else prof.get("f1_share", 0.62)
    reserve = args.eval_reserve_s if args.eval_reserve_s is not None else prof.get("eval_reserve_s", 120.0)
    points = prof.get("curve", 0)   # checkpoints per stage scored for the learning curve (0: none)
    margin = prof.get("step_margin", 1.0)
    if not (run / "started.json").exists():   # the learning curve's clock: the first start of this run
        (run / "started.json").write_text(json.dumps(dict(time=start)) + "\n")
    first_start = json.loads((run / "started.json").read_text())["time"]
    n_train = args.train_scenes or prof["train_scenes"]
    cal, lo, hi = prof["calibrate"], prof["min_steps"], prof["max_steps"]
    cfg1, cfg3 = prof["configs"]
    summary = dict(profile=args.profile, budget_s=budget, stages={})
    # (asked in a child: JAX in this process would hold the GPU's memory while the stages run)
    summary["device"] = subprocess.run([sys.executable, "-c", "import jax; d = jax.devices()[0]; "
                                        "print(f'{d.platform}: {d.device_kind} x{jax.device_count()}, jax {jax.__version__}')"],
                                       capture_output=True, text=True, check=True).stdout.strip()
    print(f"train_pftrack: profile {args.profile}, {summary['device']}, budget {budget} s", flush=True)

    # ------------------------------------------------------------ worlds
    t = time.time()
    worlds = [("world_train", n_train, 0, 1), ("world_val", 0, 3, args.val_seed)]
    if points:   # the learning curve's points are scored on one more unseen scene (cheaper than world_val)
        worlds.append(("world_curve", 0, 1, args.val_seed + 1))
    for name, scenes, val, seed in worlds:
        if not (run / name / "pfjax_world.json").exists():
            code, _ = pfjax("world", "--out", run / name, "--scenes", scenes, "--val-scenes", val, "--seed", seed,
                            "--samples", prof["samples"], "--resolution", prof["resolution"],
                            "--difficulty", "easy", "--workers", args.workers, "--quiet", log=log)
            if code:
                raise SystemExit(f"train_pftrack: pfjax world failed (exit {code}); see {run / 'stages.log'}")
    summary["stages"]["worlds"] = dict(seconds=round(time.time() - t, 1), train_scenes=n_train)

    # ------------------------------------------------------------ f1, f3
    train_left = budget - (time.time() - start) - reserve
    f1_deadline = time.time() + f1_share * train_left
    summary["stages"]["f1"] = train_stage("f1", run / "f1", cfg1, run / "world_train", deadline=f1_deadline,
                                          calibrate=0 if args.f1_steps else cal, min_steps=lo,
                                          max_steps=args.f1_steps or hi, log=log, checkpoints=points, margin=margin)
    f3_deadline = start + budget - reserve
    f1 = summary["stages"]["f1"]
    estimate = None
    if cal and not args.f3_steps and not prof.get("f3_calibrate"):   # f3's step time and compile from f1's
        r = prof["f3_over_f1"]
        estimate = (r * f1["s_per_step"], 15.0 + r * f1["first_step_s"])
    f3_cal = cal if prof.get("f3_calibrate") and not args.f3_steps else 0
    summary["stages"]["f3"] = train_stage("f3", run / "f3", cfg3, run / "world_train", deadline=f3_deadline,
                                          calibrate=f3_cal, estimate=estimate, min_steps=lo,
                                          max_steps=args.f3_steps or hi, init=run / "f1", log=log, checkpoints=points,
                                          margin=margin)

    # ------------------------------------------------------------ metrics on the unseen world
    t = time.time()
    res = run / "results"
    res.mkdir(exist_ok=True)
    for stage, task, key in (("f1", "detection", ("mean_ap", "nd_score", "label_aps", "tp_errors")),
                             ("f3", "tracking", ("amota", "amotp", "recall", "ids", "label_metrics"))):
        code, m = score(run / stage, run / "world_val", task, res / f"{stage}_{task}.json", log)
        if code == 0:
            summary[f"{stage}_{task}"] = {k: m[k] for k in key if k in m}
        else:
            summary[f"{stage}_{task}"] = dict(error=f"exit {code}; see {run / 'stages.log'}")
    summary["stages"]["eval"] = dict(seconds=round(time.time() - t, 1))
    if points:
        t = time.time()
        summary["curve"] = learning_curve(run, first_start, export / "learning_curve.png", log=log)
        summary["stages"]["curve"] = dict(seconds=round(time.time() - t, 1))

    # ------------------------------------------------------------ export
    code = subprocess.call([sys.executable, str(Path(__file__).parent / "ship_model.py"), "--checkpoint", str(run / "f3"),
                            "--config", summary["stages"]["f3"]["config"], "--out", str(export / "model"),
                            "--note", f"experiments/train_pftrack.py --profile {args.profile} on {summary['device']}"],
                           stdout=log, stderr=log)
    summary["exported"] = code == 0
    for stage in ("f1", "f3"):
        (export / f"{stage}_metrics.jsonl").write_text((run / stage / "metrics.jsonl").read_text())
    log.flush()
    (export / "stages.log").write_text((run / "stages.log").read_text()[-200_000:])
    summary["seconds"] = round(time.time() - start, 1)
    (export / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1), flush=True)
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
