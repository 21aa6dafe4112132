"""Run the PF-Track tracker over every scene of a split and write a nuScenes tracking submission.

    pfjax track --dataroot D --version v1.0-trainval --split val --out results.json
    pfjax track --checkpoint WORKDIR --config f3 --dataroot D --version V --split val --out r.json
    pfjax track --config :max_age=3 --dataroot D ...          # the shipped model, one field changed
    pfjax track --config tiny --init random --dataroot D --version V --split val --out r.json
    pfjax track --task detection --checkpoint runs/f1 --dataroot D --out det.json   # the detector alone

Without --checkpoint it uses the shipped model: $PFJAX_MODEL_DIR when set, else the package's
pfjax/assets/model/ (config.json naming its config + params.msgpack); when none is shipped it
says so and exits 2. The output, the dataroot and the split are checked before the model is
loaded: a bad one stops at once with one line and exit 2. --checkpoint takes a shipped-format
folder or an orbax training workdir (its checkpoints/ or one step directory: the latest step
is used). --config replaces the
config the model records ("f3:max_age=3" style overrides work; ":max_age=3" overrides the
recorded one); a model whose parameter shapes do not fit the config stops with one line and
exit 2. Each scene starts from an empty tracker state (ids restart per scene; the devkit
evaluates scene by scene). The result holds exactly the split's sample tokens, boxes in global
coordinates (pfjax.eval.export.tracking_submission). ``--task detection`` writes a detection
submission instead: every frame decoded from an empty tracker state (the stage-f1 detector,
pfjax.tracker.detect), its top 300 boxes over the 10 classes; ``pfjax eval`` gives mAP / NDS.
"""
from __future__ import annotations

import json
import sys
import time


def add_arguments(p):
    from pfjax.data.splits import add_dataset_arguments

    add_dataset_arguments(p)
    p.add_argument("--out", required=True, help="results JSON to write")
    p.add_argument("--checkpoint", default=None,
                   help="shipped-format model folder or training workdir / checkpoint (default: the shipped model)")
    p.add_argument("--config", default=None,
                   help="config name (default: the one the model records; ':field=value' overrides it)")
    p.add_argument("--init", choices=["random"], default=None, help="random parameters (no checkpoint)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of --init random's parameters (default 0)")
    p.add_argument("--mode", choices=["scan", "loop"], default="scan", help="jitted lax.scan or per-frame loop")
    p.add_argument("--task", choices=["tracking", "detection"], default="tracking",
                   help="tracking (the tracker; default) or detection (the f1 detector alone, every frame fresh)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    from pfjax.data import load_scenes
    from pfjax.data.loader import split_scene_names
    from pfjax.data.tables import Tables
    from pfjax.outputs import check_output_file, write_text_atomic
    from pfjax.data import loader_config
    from pfjax.models.load import load_model
    from pfjax.tracker.run import detect_scene, overflow_warning, run_scene

    # Everything the user named is checked before any work: the output, then the data, then the model.
    out_path = check_output_file(args.out)
    tables = Tables(args.dataroot, args.version)
    split_scene_names(tables, args.split)
    model = load_model(args.checkpoint, args.config, init=args.init, seed=args.seed)  # NoModelError -> exit 2
    cfg, params = model.cfg, model.params
    print(f"pfjax track: {model.source}", file=sys.stderr)
    scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg), progress=not args.no_progress,
                         tables=tables)
    from tqdm import tqdm

    outputs, overflow, t0 = [], 0, time.time()
    frames_total = sum(scene.num_frames for scene in scenes)
    with tqdm(total=frames_total, desc=f"{'track' if args.task == 'tracking' else 'detect'} {args.split}",
              unit="frame", disable=args.no_progress) as bar:
        for scene in scenes:
            bar.set_postfix_str(scene.name, refresh=False)
            if args.task == "detection":
                out = detect_scene(params, cfg, scene.frames(), on_frames=bar.update)
            else:
                out, over = run_scene(params, cfg, scene.frames(), args.mode, on_frames=bar.update)
                overflow += int(over)
            outputs.append(out)
    from pfjax.eval.export import detection_submission, tracking_submission

    sub = (tracking_submission if args.task == "tracking" else detection_submission)(scenes, outputs)
    write_text_atomic(out_path, json.dumps(sub))
    dt = time.time() - t0
    if overflow:
        print(f"pfjax track: warning: {overflow_warning(overflow, cfg.tracker.num_slots)}", file=sys.stderr)
    n_boxes = sum(len(v) for v in sub["results"].values())
    print(f"pfjax track: {len(scenes)} scenes, {frames_total} frames, {n_boxes} boxes in {dt:.1f} s "
          f"({frames_total / max(dt, 1e-9):.1f} frames/s incl. compile) -> {out_path}", file=sys.stderr)
    return 0
