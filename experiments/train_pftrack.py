"""PF-Track from nothing, one resumable command: easy-tier training world -> stage f1 (detector) ->
stage f3 (tracker) -> detection and tracking metrics on an unseen easy world -> a shipped-model
folder. Every stage is the ``pfjax`` command line (``python -m pfjax``, so the package needs no
install: run it from the repository root).

    python experiments/train_pftrack.py runs/gpu --profile gpu --export runs/gpu/export   # one GPU, ~9 min
    python experiments/train_pftrack.py runs/cpu --profile cpu                            # this 2-core CPU box, hours
    python experiments/train_pftrack.py runs/tiny --profile tiny                          # CPU check of the path, minutes

Profiles: ``gpu`` (configs gpu_f1 / gpu_f3, B=16 / 8) fits a wall-clock budget (``--budget-s``,
default 540): the worlds are made first; then f1 runs ``--calibrate`` steps, whose median step
time sets the f1 schedule's length (total_steps) so that f1 ends at its share of what is left
(``--f1-share``), and f1 resumes to that step; f3 fills the rest but ``--eval-reserve-s``, its
step and compile time estimated from f1's (``f3_over_f1``: B=8 x 3 frames against 16 x 1, plus the
tracker's own work), which saves a compile. A stage that overruns its deadline gets SIGINT, which
makes ``pfjax train`` finish the step, save and exit 0, so the next stage always starts. ``cpu``
(the shipped model's recipe, configs shipped_f1 / shipped_f3, B=2) trains the configs' step counts
with no deadline. ``tiny`` runs
every stage of the path in a few steps. ``--f1-steps`` / ``--f3-steps`` fix a stage's length.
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
    "cpu": dict(configs=("shipped_f1", "shipped_f3"), train_scenes=48, samples="40", resolution="640x360", calibrate=0,
                min_steps=0, max_steps=None, budget_s=float("inf")),
    "tiny": dict(configs=("tiny_f1", "tiny_f3"), train_scenes=2, samples="6", resolution="160x90", calibrate=0,
                 min_steps=3, max_steps=3, budget_s=float("inf")),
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
                estimate=None):
    """Size the schedule to the deadline, train to it. The step time comes from ``calibrate`` steps
    in a first process (one compile more), or from ``estimate`` = (s/step, s of load + compile); with
    neither, ``max_steps`` (None: the config's total_steps) are trained. -> dict of what happened."""
    t0 = time.time()
    extra = ["--init", init] if init else []
    common = ["--dataroot", world, "--version", V, "--workdir", workdir, "--no-progress", *extra]
    if (workdir / "done").exists():
        return json.loads((workdir / "done").read_text())
    steps = max_steps   # (None: the config's own total_steps)
    if calibrate:   # (0: no calibration, max_steps at once)
        pfjax("train", "--config", f"{config}:total_steps={max_steps},log_every=1", "--steps", calibrate, *common,
              deadline=deadline, log=log)
        left = deadline - time.time() - 60.0   # a fresh process: load + compile again (measured in the log)
        steps = int(min(max(calibrate + left / step_time(workdir), min_steps), max_steps))
    elif estimate is not None:
        left = deadline - time.time() - estimate[1]
        steps = int(min(max(left / estimate[0], min_steps), max_steps))
    if steps is None:
        from pfjax.configs import get_config
        steps = get_config(config).train.total_steps
    config = f"{config}:total_steps={steps}"
    code, _ = pfjax("train", "--config", config, "--steps", steps, *common, deadline=deadline, log=log)
    rec = metrics(workdir)
    info = dict(stage=name, config=config, planned_steps=steps, steps=rec[-1]["step"],
                s_per_step=round(step_time(workdir), 4), first_step_s=round(rec[0]["s_per_step"], 1),
                seconds=round(time.time() - t0, 1), exit_code=code, last_loss=rec[-1]["loss"])
    (workdir / "done").write_text(json.dumps(info))
    return info


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rundir", type=Path, help="run folder (worlds, training workdirs, results)")
    p.add_argument("--export", type=Path, default=None, help="folder for model/, summary.json, metrics (default RUNDIR/export)")
    p.add_argument("--profile", choices=sorted(PROFILES), default="gpu", help="gpu (default), cpu or tiny (see above)")
    p.add_argument("--budget-s", type=float, default=None, help="wall-clock budget of the whole run (gpu: 540 s; cpu / tiny: none)")
    p.add_argument("--f1-share", type=float, default=0.62, help="f1's share of the training time (default 0.62)")
    p.add_argument("--eval-reserve-s", type=float, default=120.0, help="time kept for the metrics and the export (default 120)")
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
    for name, scenes, val, seed in (("world_train", n_train, 0, 1), ("world_val", 0, 3, args.val_seed)):
        if not (run / name / "pfjax_world.json").exists():
            code, _ = pfjax("world", "--out", run / name, "--scenes", scenes, "--val-scenes", val, "--seed", seed,
                            "--samples", prof["samples"], "--resolution", prof["resolution"],
                            "--difficulty", "easy", "--workers", args.workers, "--quiet", log=log)
            if code:
                raise SystemExit(f"train_pftrack: pfjax world failed (exit {code}); see {run / 'stages.log'}")
    summary["stages"]["worlds"] = dict(seconds=round(time.time() - t, 1), train_scenes=n_train)

    # ------------------------------------------------------------ f1, f3
    train_left = budget - (time.time() - start) - args.eval_reserve_s
    f1_deadline = time.time() + args.f1_share * train_left
    summary["stages"]["f1"] = train_stage("f1", run / "f1", cfg1, run / "world_train", deadline=f1_deadline,
                                          calibrate=0 if args.f1_steps else cal, min_steps=lo,
                                          max_steps=args.f1_steps or hi, log=log)
    f3_deadline = start + budget - args.eval_reserve_s
    f1 = summary["stages"]["f1"]
    estimate = None
    if cal and not args.f3_steps:   # f3's step time and compile from f1's (one compile fewer than calibrating)
        r = prof["f3_over_f1"]
        estimate = (r * f1["s_per_step"], 15.0 + r * f1["first_step_s"])
    summary["stages"]["f3"] = train_stage("f3", run / "f3", cfg3, run / "world_train", deadline=f3_deadline,
                                          calibrate=0, estimate=estimate, min_steps=lo,
                                          max_steps=args.f3_steps or hi, init=run / "f1", log=log)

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
