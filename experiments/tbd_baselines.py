"""Tracking-by-detection baselines on the f1 detector's detections (paper: AB3DMOT 0.329 AMOTA /
2677 IDS, CenterPoint 0.383 / 3082, SimpleTrack 0.402 / 2053 on PETR detections, PF-Track-S 0.408 / 166).

1. ``pfjax.tracker.detect_sequence`` (the stage-f1 detector alone: empty tracker state, top 300
   fresh queries, all 10 classes) over the tuning split (default: worlds/train_s1 split val,
   4 scenes of the training world training never saw) and the eval split (worlds/val_s2 val,
   10 scenes of another world seed) -> detection results JSONs in --workdir;
2. detection metrics (mAP, NDS, per-class AP) of the eval-split detections;
3. for each baseline of ``pfjax.baselines`` (kalman = AB3DMOT-style, greedy = CenterPoint-style,
   simpletrack = SimpleTrack-style): the score threshold with the best AMOTA on the tuning split
   (ties: the lowest), then that threshold on the eval split -> AMOTA, AMOTP, RECALL, MOTA, IDS;
4. ``--pftrack RESULTS.json`` adds a row for a PF-Track tracking results file of the eval split.
Writes experiments/results/tbd_baselines.{json,md}. IDS counts are over 10 short scenes here, not
nuScenes val's 150: compare them between rows, not with the paper's column.

    nice -n 19 python experiments/tbd_baselines.py --checkpoint runs/f1_q500 [--pftrack pftrack_val_s2.json]

Result (2026-12-17, 2-vCPU AMD EPYC box beside training runs, wall 2889 s: detection 669 s for 560
frames, baselines 2171 s of which SimpleTrack's GIoU association ~1800 s), f1_sh step 1200 (BENCHMARKS.md
"Tracking by detection"):

    nice -n 15 python experiments/tbd_baselines.py --checkpoint runs/f1_sh/checkpoints/1200 --config "f1:multiview_pe=False,point_sampling=True,point_sampling_layers=True" --workdir runs/tbd_sh --pftrack R.json

detections mAP 0.1018, NDS 0.1410; R.json = f3_sh step 450 tracked with record_threshold 0.3.

| tracker | paper analogue | threshold (tuned) | AMOTA | AMOTP | RECALL | MOTA | IDS | paper AMOTA | paper IDS |
|---|---|---|---|---|---|---|---|---|---|
| kalman | AB3DMOT | 0.20 | 0.000 | 1.919 | 15.5% | 0.000 | 1721 | 0.329 | 2677 |
| greedy | CenterPoint | 0.40 | 0.002 | 1.984 | 3.5% | 0.004 | 177 | 0.383 | 3082 |
| simpletrack | SimpleTrack | 0.40 | 0.001 | 1.955 | 4.2% | 0.003 | 166 | 0.402 | 2053 |
| pftrack | PF-Track-S | - | 0.000 | 1.967 | 5.6% | 0.000 | 271 | 0.408 | 166 |

The first non-zero AMOTA on the unseen val world (greedy 0.0023, SimpleTrack 0.0007), far below
the paper because the detector is (mAP 0.10).

Earlier result (2026-12-13, 2-vCPU x86_64 CPU box shared with other jobs, wall 632 s: detection 156 s for
560 frames, baselines 403 s; the first f1 recipe, step 1389 of 1800, training interrupted there):

    nice -n 19 python experiments/tbd_baselines.py --checkpoint runs/f1_q150 --config "f1:aux_2d=False,num_queries=150,multiview_pe=False"

detections mAP 0.0047, NDS 0.032 (AP car 0.025, pedestrian 0.022, others 0); max score ~0.36, so
every threshold >= 0.4 keeps nothing, and AMOTA is 0 at every threshold (MOTAR < 0: FP >> TP), so
tuning falls back to the lowest threshold.

| tracker | paper analogue | threshold (tuned) | AMOTA | AMOTP | RECALL | MOTA | IDS | paper AMOTA | paper IDS |
|---|---|---|---|---|---|---|---|---|---|
| kalman | AB3DMOT | 0.00 | 0.000 | 1.981 | 8.8% | 0.000 | 1285 | 0.329 | 2677 |
| greedy | CenterPoint | 0.00 | 0.000 | 1.968 | 10.5% | 0.000 | 1222 | 0.383 | 3082 |
| simpletrack | SimpleTrack | 0.00 | 0.000 | 1.974 | 8.7% | 0.000 | 915 | 0.402 | 2053 |

Ceiling (GT boxes with >= 1 LiDAR/radar point as detections, score 0.9, threshold 0.5, val_s2 val):
GT ids 1.000; greedy 0.946, kalman 0.924, simpletrack 0.937 (max_age 2-3 loses ids across the
world's occlusion gaps, whose GT boxes the devkit interpolates back in: 810 boxes, 677 of them
pedestrians). Feeding every annotation instead (zero-point boxes too, as tests/test_baselines.py
does) caps even GT ids at 0.916: the devkit drops zero-point GT, so those boxes are false positives.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
TRACKERS = ("kalman", "greedy", "simpletrack")
# docs/METHOD.md §8: tracking-by-detection on the same PETR detections (AMOTA, IDS); PF-Track-S row.
PAPER = {"kalman": ("AB3DMOT", 0.329, 2677), "greedy": ("CenterPoint", 0.383, 3082),
         "simpletrack": ("SimpleTrack", 0.402, 2053), "pftrack": ("PF-Track-S", 0.408, 166)}
METRICS = ("amota", "amotp", "recall", "mota", "ids")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--checkpoint", default="runs/f1_q500", help="f1 training workdir, its checkpoints/ or a step dir")
    p.add_argument("--config", default=None, help="model config (default: the workdir's config.json, else f1)")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--tune-dataroot", default="worlds/train_s1")
    p.add_argument("--tune-split", default="val")
    p.add_argument("--eval-dataroot", default="worlds/val_s2")
    p.add_argument("--eval-split", default="val")
    p.add_argument("--trackers", default=",".join(TRACKERS), help="comma-separated subset of " + ",".join(TRACKERS))
    p.add_argument("--thresholds", default="0.0,0.1,0.2,0.3,0.4,0.5,0.6", help="score-threshold grid to tune")
    p.add_argument("--k-det", type=int, default=300, help="detections per frame (top by score)")
    p.add_argument("--pftrack", default=None, help="PF-Track tracking results JSON on the eval split (extra row)")
    p.add_argument("--workdir", default="runs/tbd_baselines", help="detection / tracking results JSONs go here")
    p.add_argument("--out-dir", default=str(RESULTS), help="tbd_baselines.{json,md} go here")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def resolve_checkpoint(path: Path, config: str | None):
    """-> (step dir, step, config name): the latest step of a workdir, the step dir given, or a shipped-model
    folder (config.json + params.msgpack, e.g. experiments/models/centre_f1; step None, its recorded config)."""
    from pfjax.models.export import is_model_dir

    path = path.resolve()
    if is_model_dir(path):
        return path, None, config or json.loads((path / "config.json").read_text())["config"]
    root = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    if (root / "params").is_dir():
        step_dir = root
    else:
        steps = sorted(int(p.name) for p in root.iterdir() if p.name.isdigit() and (p / "params").is_dir())
        if not steps:
            sys.exit(f"tbd_baselines: no checkpoint step under {root}")
        step_dir = root / str(steps[-1])
    if config is None:
        for d in [step_dir, *step_dir.parents][:4]:
            if (d / "config.json").is_file():
                rec = json.loads((d / "config.json").read_text())
                config = rec.get("config_name") or (rec.get("config") or {}).get("name")
                break
    return step_dir, int(step_dir.name) if step_dir.name.isdigit() else None, config or "f1"


def detect_split(params, cfg, dataroot, version, split, k_det, progress, bucket=8):
    """Every scene of a split through the f1 detector -> (nuScenes detection results dict, frames)."""
    from tqdm import tqdm

    from pfjax.data import load_scenes, loader_config
    from pfjax.eval.export import detection_submission
    from pfjax.tracker.run import detect_scene

    scenes = load_scenes(dataroot, version, split, loader_config(cfg), progress=progress)
    outputs = [detect_scene(params, cfg, scene.frames(), bucket=bucket, k_det=k_det)   # (padded chunks: one compile)
               for scene in tqdm(scenes, desc=f"detect {Path(dataroot).name}/{split}", unit="scene", disable=not progress)]
    return detection_submission(scenes, outputs), sum(s.num_frames for s in scenes)


def pick(summary):
    return {m: float(summary[m]) for m in METRICS}


def fmt(v, key):
    if v is None:
        return "-"
    if key == "ids":
        return f"{v:.0f}"
    if key == "recall":
        return f"{100 * v:.1f}%"
    return f"{v:.3f}"


def markdown(res) -> str:
    m, d = res["meta"], res["detection"]
    out = [f"Checkpoint {m['checkpoint']} (step {m['step']}, config {m['config']}); tuned on "
           f"{m['tune']}, evaluated on {m['eval']}; {m['machine']}, {m['date']}, wall {m['wall_s']:.0f} s.", "",
           f"Detections (eval split): mAP {d['mean_ap']:.4f}, NDS {d['nd_score']:.4f}; per-class AP: "
           + ", ".join(f"{c} {v:.3f}" for c, v in d["class_ap"].items()), "",
           "| tracker | paper analogue | threshold (tuned) | AMOTA | AMOTP | RECALL | MOTA | IDS "
           "| paper AMOTA | paper IDS |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        name, pa, pi = PAPER[r["tracker"]]
        th = "-" if r.get("threshold") is None else f"{r['threshold']:.2f}"
        out.append(f"| {r['tracker']} | {name} | {th} | " + " | ".join(fmt(r[k], k) for k in METRICS)
                   + f" | {pa:.3f} | {pi} |")
    out += ["", "Tuning (AMOTA / IDS per score threshold, tuning split):", "",
            "| tracker | " + " | ".join(f"{t:.2f}" for t in m["thresholds"]) + " |",
            "|---|" + "---|" * len(m["thresholds"])]
    for name, table in res["tuning"].items():
        out.append(f"| {name} | " + " | ".join(f"{e['amota']:.3f} / {e['ids']:.0f}" for e in table) + " |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    args = parse_args(argv)
    t_start = time.time()
    import numpy as np
    from tqdm import tqdm

    from pfjax.baselines import run_baseline
    from pfjax.baselines.common import write_results
    from pfjax.classes import TRACKING_CLASSES
    from pfjax.configs import get_config
    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.gt import Tables
    from pfjax.eval.tracking import evaluate_tracking
    from pfjax.models.load import load_model

    trackers = [t for t in args.trackers.split(",") if t]
    grid = [float(x) for x in args.thresholds.split(",")]
    step_dir, step, config = resolve_checkpoint(Path(args.checkpoint), args.config)
    cfg = get_config(config)
    params = load_model(step_dir, cfg).params
    print(f"tbd_baselines: {step_dir} (step {step}, config {cfg.name})", file=sys.stderr)
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    splits = {"tune": (args.tune_dataroot, args.tune_split), "eval": (args.eval_dataroot, args.eval_split)}
    dets, tables, timing = {}, {}, {}
    for key, (root, split) in splits.items():
        t0 = time.time()
        dets[key], n = detect_split(params, cfg, root, args.version, split, args.k_det, not args.no_progress)
        timing[f"detect_{key}_s"] = time.time() - t0
        timing[f"detect_{key}_frames"] = n
        write_results(dets[key], work / f"detections_{key}.json")
        tables[key] = Tables(root, args.version)
    ds = evaluate_detection(args.eval_dataroot, args.version, args.eval_split, dets["eval"], tables=tables["eval"])
    detection = {"mean_ap": ds["mean_ap"], "nd_score": ds["nd_score"], "class_ap": ds["mean_dist_aps"],
                 "tp_errors": {k: (None if v != v else v) for k, v in ds["tp_errors"].items()}}
    print(f"detection: mAP {ds['mean_ap']:.4f} NDS {ds['nd_score']:.4f}", file=sys.stderr)

    rows, tuning = [], {}
    t0 = time.time()
    bar = tqdm(total=len(trackers) * (len(grid) + 1), desc="baselines", disable=args.no_progress)
    scores = np.array([b["detection_score"] for v in dets["tune"]["results"].values() for b in v
                       if b["detection_name"] in TRACKING_CLASSES])
    for name in trackers:
        tuning[name], best, seen = [], None, {}
        for th in grid:   # pfjax.baselines.tune.tune_threshold's search, with the per-threshold table kept
            # thresholds that keep the same detections (simpletrack: also its low threshold's) give the same run
            key = (int(np.sum(scores >= th)), int(np.sum(scores >= min(0.1, th))) if name == "simpletrack" else 0)
            if key not in seen:
                res = run_baseline(name, args.tune_dataroot, args.version, args.tune_split, dets["tune"], th,
                                   tables=tables["tune"])
                seen[key] = pick(evaluate_tracking(args.tune_dataroot, args.version, args.tune_split, res,
                                                   tables=tables["tune"]))
            s = seen[key]
            tuning[name].append(dict(threshold=th, **s))
            if best is None or s["amota"] > best[1]:
                best = (th, s["amota"])
            bar.update()
        res = run_baseline(name, args.eval_dataroot, args.version, args.eval_split, dets["eval"], best[0],
                           tables=tables["eval"])
        write_results(res, work / f"tracking_{name}.json")
        s = evaluate_tracking(args.eval_dataroot, args.version, args.eval_split, res, tables=tables["eval"])
        rows.append(dict(tracker=name, threshold=best[0], tune_amota=best[1], **pick(s)))
        bar.update()
        tqdm.write(f"{name}: threshold {best[0]} -> " + ", ".join(f"{k} {v:.4f}" for k, v in pick(s).items()))
    bar.close()
    timing["baselines_s"] = time.time() - t0
    if args.pftrack:
        s = evaluate_tracking(args.eval_dataroot, args.version, args.eval_split, args.pftrack, tables=tables["eval"])
        rows.append(dict(tracker="pftrack", threshold=None, results=str(args.pftrack), **pick(s)))

    meta = dict(checkpoint=str(step_dir), step=step, config=cfg.name, k_det=args.k_det,
                tune=f"{args.tune_dataroot} {args.tune_split}", eval=f"{args.eval_dataroot} {args.eval_split}",
                thresholds=grid, workdir=str(work), wall_s=time.time() - t_start, timing=timing,
                machine=f"{platform.node()}: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
                date=time.strftime("%Y-%m-%d %H:%M"), command=" ".join([Path(sys.argv[0]).name] + sys.argv[1:]),
                paper={k: dict(name=v[0], amota=v[1], ids=v[2]) for k, v in PAPER.items()})
    result = dict(meta=meta, detection=detection, rows=rows, tuning=tuning)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = markdown(result)
    (out / "tbd_baselines.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "tbd_baselines.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
