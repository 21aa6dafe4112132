"""Shared runner of the experiment scripts (one script per paper table, experiments/*.py).

* ``evaluate_model(checkpoint, config, dataroot, version, split)``: load a trained model,
  track every scene of a split (``pfjax.tracker.track_sequence``), export
  (``pfjax.eval.export.tracking_submission``) and evaluate (``pfjax.eval.tracking``) -> the
  devkit's metrics summary. Scenes and tables are loaded once per process, so sweeps over
  tracker settings only pay the tracking (plus one compile per distinct config).
* ``variant_main``: the command line of the trained-variant scripts (ablation.py,
  prediction_length.py, attention.py): train stage-f3 variants from the f1 checkpoint with
  ``pfjax train`` (resumable, skipped when done), then evaluate each under its eval settings.
* ``markdown_table`` / ``save_results``: experiments/results/NAME.{json,md}.

Inference-time model switches (e.g. ``prediction=False`` on a model trained with the motion
head) work: the parameters are read with the checkpoint's own (training) config and pruned
to the modules the evaluation config uses.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
METRIC_COLUMNS = [("AMOTA", "amota"), ("AMOTP", "amotp"), ("RECALL", "recall"), ("MOTA", "mota"),
                  ("IDS", "ids")]
COUNTS = {"ids", "num_boxes", "paper_ids", "step", "pairs", "num_pairs", "extended_frames"}   # printed as integers
_SCENES, _TABLES, _PARAMS = {}, {}, {}


# ------------------------------------------------------------------ model + config
def recorded_config(path):
    """The config a training run recorded (``path``: the workdir, its checkpoints/ or one step
    directory): the full Config from WORKDIR/config.json, else its name, else None."""
    from pfjax.models.load import recorded_config as recorded
    return recorded(Path(path).resolve())


def recorded_name(path) -> str | None:
    """The config name (with overrides) a training run was started with: config.json ``config_name``
    (a shipped model's config.json: its ``config`` string)."""
    path = Path(path).resolve()
    for d in [path, *path.parents][:4]:
        f = d / "config.json"
        if f.is_file():
            rec = json.loads(f.read_text())
            cfg = rec.get("config", {})
            return rec.get("config_name") or (cfg if isinstance(cfg, str) else cfg.get("name"))
    return None


def checkpoint_steps(path) -> list[int]:
    path = Path(path)
    root = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    if (root / "params").is_dir() and root.name.isdigit():
        return [int(root.name)]
    return sorted(int(p.name) for p in root.glob("*") if p.name.isdigit() and (p / "params").is_dir())


def make_config(config=None, overrides=None, default=None):
    """A Config from a Config, a name ("f3:max_age=3,extension=False"), overrides of ``default``
    (":record_threshold=0.3", as ``pfjax track --config``) or None (= ``default``, a Config or a
    name), with ``overrides`` (dict) on top (pfjax.models.load.resolve_config)."""
    from pfjax.configs import override
    from pfjax.models.load import resolve_config

    cfg = resolve_config(config, default)
    return override(cfg, **overrides) if overrides else cfg


def resolve_checkpoint(path) -> Path:
    """A workdir / checkpoints dir -> its latest step directory (a step dir stays itself)."""
    steps = checkpoint_steps(path)
    path = Path(path)
    if not steps or (path / "params").is_dir():
        return path
    return (path / "checkpoints" if (path / "checkpoints").is_dir() else path) / str(steps[-1])


def load_model(checkpoint, cfg):
    """-> (params for ``cfg``, step), by pfjax.models.load.load_model (arrays ``cfg`` does not run are left
    out); loaded once per process, step directory and config (a run still training may save newer ones)."""
    from pfjax.models.load import load_model as load

    path = resolve_checkpoint(checkpoint).resolve()
    key = (str(path), cfg)
    if key not in _PARAMS:
        _PARAMS[key] = load(path, cfg).params
    return _PARAMS[key], int(path.name) if path.name.isdigit() else None


# ------------------------------------------------------------------ data
def load_split(dataroot, version, split, cfg, progress=True):
    """Scenes of a split at the model's image size, loaded once per process."""
    from pfjax.data import load_scenes, loader_config

    m = cfg.model
    key = (str(Path(dataroot).resolve()), version, split, tuple(m.image_size), m.num_cameras)
    if key not in _SCENES:
        _SCENES[key] = load_scenes(dataroot, version, split, loader_config(cfg), progress=progress)
    return _SCENES[key]


def _tables(dataroot, version):
    from pfjax.eval.gt import Tables

    key = (str(Path(dataroot).resolve()), version)
    if key not in _TABLES:
        _TABLES[key] = Tables(dataroot, version)
    return _TABLES[key]


def add_model_frame_args(p, *, frames: int):
    """--checkpoint/--config (the model), --dataroot/--version/--split/--frames (the frames)."""
    p.add_argument("--checkpoint", required=True, help="training workdir, checkpoint or shipped-model folder")
    p.add_argument("--config", default=None, help="config (default: the one the checkpoint records)")
    p.add_argument("--dataroot", default="worlds/val_s2")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--frames", type=int, default=frames, help=f"frames used, spread over the split's scenes (default {frames})")


def frame_positions(scenes, n: int):
    """n (scene, keyframe index) pairs spread over the scenes: [(SceneData, t), ...]."""
    return [(scenes[i % len(scenes)], (i // len(scenes) * 7 + 5) % scenes[i % len(scenes)].num_frames) for i in range(n)]


# ------------------------------------------------------------------ evaluation
def evaluate_model(checkpoint, config=None, dataroot=None, version="v1.0-trainval", split="val",
                   out_json=None, progress=True, overrides=None, return_outputs=False) -> dict:
    """Track every scene of ``split`` with a trained model and evaluate it.

    checkpoint  training workdir / checkpoints dir / step dir, or a params pytree.
    config      Config or name with overrides ("f3:max_age=3,extension=False"); None: the
                checkpoint's recorded config. ``overrides`` (dict) go on top.
    -> the devkit's metrics summary (amota, amotp, recall, mota, ids, ..., label_metrics) plus
    ``config`` (its name and the effective tracker/model switches), ``step``, ``num_boxes``,
    ``frames``, ``seconds``; with ``return_outputs`` also ``_scenes`` and ``_outputs`` (the
    tracker outputs per scene, e.g. for ``pfjax.eval.forecasting``).
    """
    from pfjax.eval.export import tracking_submission
    from pfjax.tracker.run import run_scene
    from pfjax.eval.tracking import evaluate_tracking

    is_path = isinstance(checkpoint, (str, os.PathLike))
    cfg = make_config(config, overrides, default=recorded_config(checkpoint) if is_path else None)
    params, step = load_model(checkpoint, cfg) if is_path else (checkpoint, None)
    scenes = load_split(dataroot, version, split, cfg, progress=progress)
    t0 = time.time()
    outputs = []
    for i, scene in enumerate(scenes):
        outputs.append(run_scene(params, cfg, scene.frames())[0])   # (padded chunks: one compiled scan)
        if progress:
            print(f"  tracked {i + 1}/{len(scenes)} scenes ({time.time() - t0:.0f} s)", file=sys.stderr)
    sub = tracking_submission(scenes, outputs)
    if out_json:
        Path(out_json).parent.mkdir(parents=True, exist_ok=True)
        Path(out_json).write_text(json.dumps(sub))
    summary = evaluate_tracking(dataroot, version, split, sub, tables=_tables(dataroot, version))
    summary.pop("_metric_data", None)
    summary.update(config=dict(name=cfg.name, tracker=cfg.tracker.to_dict(), model={
        k: getattr(cfg.model, k) for k in ("query_refinement", "cross_frame", "cross_object",
                                           "track_refinement", "prediction", "fut_len")}),
        step=step, num_boxes=sum(len(v) for v in sub["results"].values()),
        frames=sum(s.num_frames for s in scenes), seconds=time.time() - t0)
    if return_outputs:
        summary.update(_scenes=scenes, _outputs=outputs)
    return summary


def settings_text(overrides: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in overrides.items()) or "-"


def metric_values(summary) -> dict:
    """The table's metric columns of a summary."""
    return {k: summary.get(k) for _, k in METRIC_COLUMNS}


# ------------------------------------------------------------------ tables
def _fmt(v, key=""):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return f"{v:.0f}" if key in COUNTS else f"{v:.3f}"
    return str(v)


def markdown_table(rows, columns) -> str:
    """rows: list of dicts; columns: list of (header, key) or keys."""
    cols = [c if isinstance(c, tuple) else (c, c) for c in columns]
    lines = ["| " + " | ".join(h for h, _ in cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(k), k) for _, k in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def machine() -> str:
    """CPU model, core count and date, for the tables' captions."""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} vCPUs, {time.strftime('%Y-%m-%d')}"


def save_results(name, rows, md, meta=None, out_dir=None) -> Path:
    """Write experiments/results/NAME.json (rows + meta) and NAME.md (``md``); prints ``md``."""
    out = Path(out_dir) if out_dir else RESULTS
    out.mkdir(parents=True, exist_ok=True)
    clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    (out / f"{name}.json").write_text(json.dumps(dict(meta=meta or {}, rows=clean), indent=2, default=str) + "\n")
    (out / f"{name}.md").write_text(md)
    print(md)
    return out / f"{name}.md"


# ------------------------------------------------------------------ inference-time sweeps
def default_checkpoint():
    """runs/f3_q500 once it has a checkpoint, else runs/f1_q500 (the cpu_default runs; relative to the
    working directory)."""
    return next((c for c in ("runs/f3_q500", "runs/f1_q500") if checkpoint_steps(c)), "runs/f3_q500")


def inference_parser(doc) -> argparse.ArgumentParser:
    """Arguments shared by the inference-time scripts (one trained model, many tracker settings)."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=None, help="training workdir / step dir (default: runs/f3_q500 "
                   "when it has a checkpoint, else runs/f1_q500)")
    p.add_argument("--config", default=None,
                   help="config name + overrides, or \":field=value,...\" on the run's recorded config "
                   "(default: the recorded config)")
    p.add_argument("--dataroot", default="worlds/val_s2")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--out-name", default=None, help="results/OUT_NAME.{json,md} (default: the script's name)")
    p.add_argument("--out-dir", default=None, help="results folder (default experiments/results)")
    return p


def run_settings(args, settings, keep=None):
    """Evaluate ``args.checkpoint`` under each (label, overrides) -> rows (label, eval, metrics,
    step, plus ``keep(summary) -> dict`` extras)."""
    args.checkpoint = str(resolve_checkpoint(args.checkpoint or default_checkpoint()))   # one step for all rows
    rows = []
    for label, ov in settings:
        print(f"evaluating {label!r} ({ov or 'as trained'}) ...", file=sys.stderr)
        s = evaluate_model(args.checkpoint, args.config, args.dataroot, args.version, args.split,
                           overrides=ov, progress=False, return_outputs=keep is not None)
        rows.append(dict(row=label, eval=settings_text(ov), **metric_values(s),
                         num_boxes=s["num_boxes"], step=s["step"], seconds=round(s["seconds"], 1),
                         **(keep(s) if keep else {})))
        print(f"  -> AMOTA {s['amota']:.3f} IDS {s['ids']:.0f} ({s['seconds']:.0f} s)", file=sys.stderr)
    return rows


def header(title, args, rows) -> str:
    step = rows[0]["step"] if rows else None
    return (f"# {title}\n\nModel: {args.checkpoint} (config {args.config or recorded_name(args.checkpoint)}, "
            f"checkpoint step {step}); evaluated on {args.dataroot} split {args.split}. Machine: {machine()}.\n\n")


# ------------------------------------------------------------------ trained variants
def config_string(base, overrides: dict) -> str:
    """"f3" or "f3:a=1" plus {b: 2} -> "f3:b=2" / "f3:a=1,b=2"."""
    sep = "," if ":" in base else ":"
    return base + (sep + ",".join(f"{k}={v}" for k, v in overrides.items()) if overrides else "")


def train_variant(name, overrides, *, base, steps, f1, runs_dir, dataroot, version) -> Path:
    """Train RUNS/NAME (stage f3 + overrides, ``total_steps=steps``) from f1 unless it already has
    checkpoint ``steps``; rerunning resumes from its latest checkpoint. Log: RUNS/NAME.log."""
    runs_dir = Path(runs_dir)
    workdir = runs_dir / name
    if steps in checkpoint_steps(workdir):
        print(f"[{name}] checkpoint {steps} exists: not training", file=sys.stderr)
        return workdir
    cfg_name = config_string(base, dict(total_steps=steps, **overrides))
    rec = recorded_name(workdir) if workdir.exists() else None
    if rec and rec != cfg_name:
        print(f"[{name}] warning: existing run was {rec!r}; resuming it as {cfg_name!r}", file=sys.stderr)
    cmd = ["pfjax", "train", "--config", cfg_name, "--dataroot", str(dataroot), "--version", version,
           "--workdir", str(workdir), "--init", str(f1), "--no-progress"]
    print(f"[{name}] {' '.join(cmd)}  (log: {runs_dir / name}.log)", file=sys.stderr)
    t0 = time.time()
    runs_dir.mkdir(parents=True, exist_ok=True)
    with open(runs_dir / f"{name}.log", "a") as log:
        log.write(f"\n$ {' '.join(cmd)}\n")
        log.flush()
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        raise SystemExit(f"[{name}] pfjax train failed (exit {rc}); see {runs_dir / name}.log")
    print(f"[{name}] trained to step {steps} in {time.time() - t0:.0f} s", file=sys.stderr)
    return workdir


def over_seeds(rows, keys=("amota", "amotp", "recall", "mota", "ids")) -> list:
    """Rows of one table over training seeds (each with ``row`` and ``seed``) -> one row per ``row`` label:
    the mean of each metric in ``keys`` over the seeds, ``KEY_range`` its spread (max - min: a difference
    between two labels smaller than both spreads is within the seeds' noise), ``seeds`` how many."""
    out = {}
    for r in rows:
        out.setdefault(r["row"], []).append(r)
    merged = []
    for label, group in out.items():
        m = {k: v for k, v in group[0].items() if k not in keys and k != "seed"}
        for k in keys:
            vals = [g[k] for g in group if g.get(k) is not None and not (isinstance(g[k], float) and math.isnan(g[k]))]
            m[k] = sum(vals) / len(vals) if vals else None
            m[f"{k}_range"] = max(vals) - min(vals) if vals else None
        merged.append(dict(m, seeds=len(group)))
    return merged


def variant_main(name, doc, variants, paper=None):
    """CLI of a trained-variant script. ``variants``: {run name: (train overrides, {row label:
    eval overrides})}; ``paper``: {row label: {column key: paper value}}. Trains the selected
    variants (see ``train_variant``), evaluates every row, writes results/NAME.{json,md}."""
    from pfjax.configs import get_config, parse_overrides

    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--f1", default="runs/shipped_f1", help="stage-f1 checkpoint every variant starts from (a shipped_f1 run)")
    p.add_argument("--runs-dir", default="runs/variants")
    p.add_argument("--base", default="shipped_f3", help="stage config the variants override (default: the shipped "
                   "model's tracker stage, so every variant trains to its budget; tiny_f3 for smoke tests)")
    p.add_argument("--steps", type=int, default=None,
                   help="training steps per variant (default: the base's total_steps)")
    p.add_argument("--seeds", default="0", help="training seeds, comma-separated (e.g. 0,1): each variant is trained "
                   "once per seed (seed 0 in RUNS/NAME, seed s in RUNS/NAME_sS); the table gives each seed's row, "
                   "then each row's mean over the seeds with its spread")
    p.add_argument("--variants", default=None, help=f"comma-separated subset of {','.join(variants)}")
    p.add_argument("--eval-only", action="store_true", help="evaluate existing runs, train nothing")
    p.add_argument("--eval-overrides", default="", help="tracker overrides added to every row's evaluation "
                   "(diagnostics of weak models, e.g. record_threshold=0.3); named in the table's caption")
    p.add_argument("--dataroot", default="worlds/train_s1", help="training world")
    p.add_argument("--eval-dataroot", default="worlds/val_s2")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--out-name", default=name, help="results/OUT_NAME.{json,md}")
    p.add_argument("--out-dir", default=None, help="results folder (default experiments/results)")
    a = p.parse_args()
    steps = a.steps or get_config(a.base).train.total_steps
    a.f1 = str(resolve_checkpoint(a.f1))   # one f1 step for every variant, even while f1 still trains
    chosen = a.variants.split(",") if a.variants else list(variants)
    unknown = set(chosen) - set(variants)
    if unknown:
        p.error(f"unknown variants {sorted(unknown)}; known: {', '.join(variants)}")
    seeds = [int(x) for x in a.seeds.split(",")]
    runs = [(v, seed, v if seed == 0 else f"{v}_s{seed}") for v in chosen for seed in seeds]
    if not a.eval_only:
        for v, seed, run in runs:
            train_variant(run, dict(variants[v][0], **({"seed": seed} if seed else {})), base=a.base, steps=steps,
                          f1=a.f1, runs_dir=a.runs_dir, dataroot=a.dataroot, version=a.version)
    rows = []
    for v, seed, run in runs:
        workdir = Path(a.runs_dir) / run
        if not checkpoint_steps(workdir):
            print(f"[{run}] no checkpoint in {workdir}: skipped", file=sys.stderr)
            continue
        for label, ev in variants[v][1].items():
            print(f"[{run}] evaluating {label!r} {ev or ''}", file=sys.stderr)
            s = evaluate_model(workdir, None, a.eval_dataroot, a.version, a.split, progress=False,
                               overrides={**parse_overrides(a.eval_overrides or ""), **ev})
            rows.append(dict(row=label, variant=run, seed=seed, step=s["step"], train=settings_text(variants[v][0]),
                             eval=settings_text(ev), **metric_values(s), num_boxes=s["num_boxes"],
                             **{f"paper_{k}": x for k, x in (paper or {}).get(label, {}).items()}))
    cols = [("row", "row"), ("run", "variant"), ("trained with", "train"), ("inference", "eval"), *METRIC_COLUMNS,
            ("boxes", "num_boxes"), ("step", "step")]
    cols += [(f"paper {h}", f"paper_{k}") for h, k in METRIC_COLUMNS if any(f"paper_{k}" in r for r in rows)]
    md = (f"# {name}\n\nTrained: stage {a.base} from {a.f1}, {steps} steps each, seeds {a.seeds} (runs in "
          f"{a.runs_dir}); evaluated on {a.eval_dataroot} split {a.split}"
          + (f" with {a.eval_overrides} added to every row" if a.eval_overrides else "")
          + f". Machine: {machine()}.\n\n" + markdown_table(rows, cols))
    if len(seeds) > 1:
        mean_cols = [("row", "row"), ("seeds", "seeds"), ("inference", "eval")]
        for h, k in METRIC_COLUMNS:
            mean_cols += [(h, k), (f"{h} range", f"{k}_range")]
        md += ("\nMean over the seeds (range: max - min; a difference between two rows smaller than both "
               "ranges is within the seeds' noise):\n\n" + markdown_table(over_seeds(rows), mean_cols))
    save_results(a.out_name, rows, md, meta=dict(vars(a), steps=steps, machine=machine()), out_dir=a.out_dir)
    return 0
