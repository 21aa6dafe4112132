"""Track, evaluate and draw a small synthetic world with the shipped PF-Track model.

    pfjax demo                            # everything under ./pfjax-demo
    pfjax demo --out demo --scenes 2 --samples 40

Stages, each timed:
  world  write val scene(s) of the synthetic nuScenes-format world from seed 9001 (training
         worlds use seeds 1-3), at the easy tier the shipped model was trained on, to OUT/world;
  load   the shipped model ($PFJAX_MODEL_DIR when set, else pfjax/assets/model; --checkpoint
         names another) and the scenes at the model's cameras and image size;
  track  every scene from an empty tracker state, one jitted lax.scan (compile included);
  eval   OUT/results.json (nuScenes tracking submission) scored by pfjax's devkit-equivalent
         evaluator: AMOTA, AMOTP, RECALL, MOTA, IDS overall and per class (metrics in
         OUT/metrics_summary.json), plus forecast ADE/FDE against a constant-velocity baseline;
  draw   OUT/viz/SCENE.mp4 (the six cameras with 3-D boxes coloured by track id, a bird's-eye
         view with GT, trajectories and 4 s forecasts) and OUT/viz/SCENE.png (summary with
         per-class AMOTA bars).

Under a minute on a 2-core CPU (measured 23 s with an empty compile cache and 18 s with a warm one; 60 /
49 s on a slower day of the same box: BENCHMARKS.md "The demo"). An OUT written by an earlier demo is replaced (only the demo's
own files); a non-empty OUT holding anything else is refused. Without a shipped model it says
so in one line and exits 2.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

DEMO_SEED = 9001  # not used by any training world (those use seeds 1-3)
VERSION = "v1.0-trainval"
MARKER = "pfjax-demo.json"  # written first: marks OUT as the demo's, so a rerun may clear it
OWNED = ("world", "viz", "results.json", "metrics_summary.json", MARKER)
SHOWN = ("amota", "amotp", "recall", "motar", "mota", "gt", "tp", "fp", "fn", "ids")


def _resolution(text: str):
    import argparse

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 640x360, got {text!r}") from None
    return w, h


def add_arguments(p):
    p.add_argument("--out", type=Path, default=Path("pfjax-demo"), help="output folder (default: ./pfjax-demo)")
    p.add_argument("--scenes", type=int, default=1, help="val scenes to generate and track (default 1)")
    p.add_argument("--samples", type=int, default=20, help="keyframes per scene, 2 Hz (default 20)")
    p.add_argument("--seed", type=int, default=DEMO_SEED, help=f"world seed (default {DEMO_SEED}, unseen in training)")
    p.add_argument("--resolution", type=_resolution, default=(640, 360),
                   help="camera image size WxH of the world (default 640x360, as in training)")
    p.add_argument("--difficulty", choices=("easy", "default", "hard"), default="easy",
                   help="world tier (default easy: the tier the shipped model was trained on)")
    p.add_argument("--tile-width", type=int, default=480, help="width of each camera tile in the video (default 480)")
    p.add_argument("--checkpoint", default=None, help="another model: shipped-format folder or training workdir")
    p.add_argument("--config", default=None, help="config override (default: the model's; ':field=value' edits it)")
    p.add_argument("--rerun", type=Path, default=None, metavar="OUT.rrd",
                   help='also write a Rerun recording of the tracked scenes (pip install -e ".[rerun]")')
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def prepare_out(out: Path):
    """Make OUT the demo's: clear what an earlier demo wrote there, refuse a folder holding other things."""
    from pfjax.errors import DatasetError

    if out.exists() and not out.is_dir():
        raise DatasetError("--out is a file, not a folder", file=str(out))
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise DatasetError(f"output folder is not empty and was not written by pfjax demo (no {MARKER}); "
                           "pick another --out or empty it", file=str(out))
    for name in OWNED:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text(json.dumps(dict(status="running", started=time.strftime("%Y-%m-%d %H:%M:%S"))) + "\n")


def attach_forecasts(sub: dict, scenes, outputs) -> dict:
    """A copy of the submission whose boxes carry ``"forecast": [[x, y], ...]`` in global
    coordinates (the tracker's forecast of the same id, converted from that frame's LiDAR frame)."""
    import numpy as np

    from pfjax.geometry import decode_boxes, transform_points

    results = {}
    for scene, out in zip(scenes, outputs, strict=True):
        for t, token in enumerate(scene.sample_tokens):
            ids, valid, scores = out["ids"][t], out["valid"][t].astype(bool), np.asarray(out["scores"][t], float)
            z = decode_boxes(np.asarray(out["boxes"][t], dtype=np.float64))["center"][:, 2]
            boxes = []
            for box in sub["results"][token]:
                box = dict(box)
                cand = np.flatnonzero(valid & (ids == int(box["tracking_id"])))
                if len(cand):
                    k = cand[np.argmax(scores[cand])]  # the box tracking_submission kept for this id
                    fc = np.asarray(out["forecast"][t, k], dtype=np.float64)
                    pts = np.concatenate([fc, np.full((len(fc), 1), z[k])], axis=1)
                    box["forecast"] = transform_points(np.asarray(scene.l2g[t], np.float64), pts)[:, :2].tolist()
                boxes.append(box)
            results[token] = boxes
    return dict(sub, results=results)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x.item() if hasattr(x, "item") else x


def overall_line(summary: dict) -> str:
    """The one line of overall metrics the demo prints (4 decimals; IDS an integer)."""
    return (f"AMOTA {summary['amota']:.4f}  AMOTP {summary['amotp']:.4f}  RECALL {summary['recall']:.4f}  "
            f"MOTA {summary['mota']:.4f}  IDS {summary['ids']:.0f}")


def run(args) -> int:
    from pfjax.outputs import check_output_dir

    check_output_dir(args.out)  # before any work: a file, or a folder this user cannot write, stops here
    if args.rerun:   # the extra and the file, before any work
        from pfjax.outputs import check_output_file
        from pfjax.viz.rerun import import_rerun
        import_rerun()
        check_output_file(args.rerun, option="--rerun")
    from pfjax.models.export import is_model_dir
    from pfjax.models.load import ENV, model_dir

    if args.scenes < 1 or args.samples < 2:
        from pfjax.errors import DatasetError
        raise DatasetError("need --scenes >= 1 and --samples >= 2", field="scenes/samples",
                           value=(args.scenes, args.samples))
    if args.checkpoint is None and not is_model_dir(model_dir()):
        where = f"${ENV}={model_dir()}" if __import__("os").environ.get(ENV) else str(model_dir())
        print(f"pfjax demo: no trained model is shipped with this install (no config.json + params.msgpack in "
              f"{where}); point ${ENV} at a folder written by experiments/ship_model.py, or pass --checkpoint",
              file=sys.stderr)
        return 2

    progress = not args.no_progress
    out = Path(args.out)
    times = {}
    t_all = time.perf_counter()
    prepare_out(out)
    from pfjax.interrupt import on_interrupt

    def record_interrupt():   # the record says so (it said "running"); the command line exits 130
        (out / MARKER).write_text(json.dumps(dict(status="interrupted", interrupted=time.strftime("%Y-%m-%d %H:%M:%S"))) + "\n")
    with on_interrupt(record_interrupt):
        return _run(args, out, times, t_all, progress)


def _run(args, out: Path, times: dict, t_all: float, progress: bool) -> int:
    world = out / "world"

    # ---------------------------------------------------------------- world
    t0 = time.perf_counter()
    from pfjax.world import generate
    info = generate(world, scenes=0, val_scenes=args.scenes, samples=args.samples, seed=args.seed,
                    resolution=args.resolution, difficulty=args.difficulty, progress=progress)
    times["world"] = time.perf_counter() - t0

    # ---------------------------------------------------------------- load
    t0 = time.perf_counter()
    from pfjax.data import load_scenes, loader_config
    from pfjax.models.load import load_model
    from pfjax.tracker.run import run_scene
    model = load_model(args.checkpoint, args.config)
    cfg, params = model.cfg, model.params
    scenes = load_scenes(world, VERSION, "val", loader_config(cfg, cache=False), progress=progress)
    times["load"] = time.perf_counter() - t0
    print(f"pfjax demo: {model.source}")
    if model.info.get("note"):
        print(f"pfjax demo: model note: {model.info['note']}")

    # ---------------------------------------------------------------- track
    t0 = time.perf_counter()
    from tqdm import tqdm
    outputs, overflow = [], 0
    with tqdm(total=sum(s.num_frames for s in scenes), desc="track", unit="frame", disable=not progress) as bar:
        for scene in scenes:
            o, over = run_scene(params, cfg, scene.frames(), on_frames=bar.update)
            outputs.append(o)
            overflow += int(over)
    times["track"] = time.perf_counter() - t0
    frames = sum(s.num_frames for s in scenes)

    # ---------------------------------------------------------------- eval
    t0 = time.perf_counter()
    from pfjax.eval import report
    from pfjax.eval.export import tracking_submission
    from pfjax.eval.forecasting import forecasting_metrics
    from pfjax.eval.tracking import evaluate_tracking
    sub = tracking_submission(scenes, outputs)
    results_path = out / "results.json"
    from pfjax.outputs import write_text_atomic   # (whole or absent: an interrupt leaves no partial file)
    write_text_atomic(results_path, json.dumps(sub))
    summary = evaluate_tracking(world, VERSION, "val", results_path)
    public = _jsonable({k: v for k, v in summary.items() if not k.startswith("_")})
    write_text_atomic(out / "metrics_summary.json", json.dumps(public, indent=2))
    horizon = min(8, cfg.model.fut_len)
    fc = forecasting_metrics(scenes, outputs, horizon=horizon)
    times["eval"] = time.perf_counter() - t0

    # ---------------------------------------------------------------- draw
    t0 = time.perf_counter()
    from pfjax.viz.cli import load_scene_by_name
    from pfjax.viz.render import render_scene
    viz_results = attach_forecasts(sub, scenes, outputs)
    drawn = []
    for scene in scenes:
        shown = load_scene_by_name(world, VERSION, scene.name, "val", args.tile_width)
        drawn.append(render_scene(shown, viz_results, out / "viz", metrics=summary, tile_width=args.tile_width,
                                  progress=progress, title=f"pfjax demo: {scene.name}, {cfg.name} model"))
    times["draw"] = time.perf_counter() - t0
    if args.rerun:
        t0 = time.perf_counter()
        from pfjax.viz.rerun import write_recording
        shown = [load_scene_by_name(world, VERSION, sc.name, "val", 10 ** 5, lidar_points=400_000) for sc in scenes]
        write_recording(args.rerun, shown, viz_results, lidar=[sc.lidar_points for sc in shown])
        times["rerun"] = time.perf_counter() - t0
    total = time.perf_counter() - t_all

    # ---------------------------------------------------------------- report
    n_boxes = sum(len(v) for v in sub["results"].values())
    print()
    print(f"tracked {len(scenes)} scene(s), {frames} frames, {n_boxes} boxes ({cfg.name} model, "
          f"{frames / times['track']:.1f} frames/s incl. compile)")
    if overflow:
        from pfjax.tracker.run import overflow_warning
        print(f"warning: {overflow_warning(overflow, cfg.tracker.num_slots)}")
    print()
    print(report.tracking_table(dict(summary, label_metrics={m: summary["label_metrics"][m] for m in SHOWN}),
                                footer=False))
    print(overall_line(summary))
    if fc["num_pairs"]:
        print(f"forecast {horizon * cfg.model.frame_dt:.0f} s: ADE {fc['ade']:.2f} m  FDE {fc['fde']:.2f} m  "
              f"(constant velocity: ADE {fc['cv_ade']:.2f} m  FDE {fc['cv_fde']:.2f} m) over {fc['num_pairs']} "
              "true-positive tracks")
    else:
        print("forecast: no true-positive track with a full future to score")
    print()
    print("wrote")
    rows = [("world", f"{world} ({info['scenes']} {args.difficulty} val scene(s) x {args.samples} keyframes, "
                      f"seed {args.seed})"),
            ("results", str(results_path)), ("metrics", str(out / "metrics_summary.json"))]
    for mp4, png in drawn:
        rows += [("video", str(mp4)), ("summary", str(png))]
    if args.rerun:
        rows.append(("rerun", str(args.rerun)))
    for k, v in rows:
        print(f"  {k:<8} {v}")
    print()
    print("stage times: " + "  ".join(f"{k} {v:.1f} s" + (" (incl. compile)" if k == "track" else "")
                                      for k, v in times.items()) + f"  | total {total:.1f} s")
    (out / MARKER).write_text(json.dumps(_jsonable(dict(
        status="done", model=model.source, config=cfg.name, model_info=model.info, seed=args.seed,
        scenes=[s.name for s in scenes], samples=args.samples, seconds=dict(times, total=total),
        metrics={m: summary[m] for m in ("amota", "amotp", "recall", "mota", "ids")},
        forecasting=fc, files=[v for _, v in rows])), indent=1, default=str) + "\n")
    return 0
