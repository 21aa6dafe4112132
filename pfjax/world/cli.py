"""Write the synthetic nuScenes-format world (v1.0-trainval tables, camera JPEGs, maps, splits).

Val scenes take names from the official nuScenes `val` list and train scenes from the
`train` list, so the devkit's `val` split selects the generated val scenes.

    pfjax world --out worlds/w --scenes 4 --val-scenes 2          # 6 scenes x 40 keyframes
    pfjax world --out worlds/tiny --scenes 2 --val-scenes 1 --samples 10 --resolution 200x112
"""
from __future__ import annotations

import argparse
import json


def _resolution(text: str):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must look like 640x360, got {text!r}")
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError("resolution must be at least 16x16")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pfjax.world.generate import DEFAULT_RESOLUTION
    parser.add_argument("--out", required=True, help="dataset root to write (DATAROOT)")
    parser.add_argument("--scenes", type=int, default=4, help="train scenes (default 4)")
    parser.add_argument("--val-scenes", type=int, default=2, help="val scenes (default 2)")
    parser.add_argument("--samples", type=int, default=40, help="keyframes per scene, 2 Hz (default 40)")
    parser.add_argument("--seed", type=int, default=0,
                        help="world seed: the same seed and options write the same world (default 0)")
    parser.add_argument("--resolution", type=_resolution, default=DEFAULT_RESOLUTION,
                        help="written image size WxH (default %dx%d)" % DEFAULT_RESOLUTION)
    parser.add_argument("--difficulty", choices=("easy", "default", "hard"), default="default",
                        help="object density, occluder density, annotation range and haze")
    parser.add_argument("--workers", type=int, default=1, help="parallel scene processes (same output)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    import shutil
    import sys
    from pathlib import Path

    from pfjax.interrupt import on_interrupt
    from pfjax.outputs import check_output_dir
    from pfjax.world.generate import generate

    check_output_dir(args.out)  # before any work
    out = Path(args.out)
    fresh = not out.exists() or not any(out.iterdir())
    def remove():   # a half-written world is no dataset: remove it (when the folder was ours)
        if fresh and out.is_dir():
            shutil.rmtree(out, ignore_errors=True)
    try:
        with on_interrupt(remove):
            summary = generate(args.out, scenes=args.scenes, val_scenes=args.val_scenes, samples=args.samples,
                               seed=args.seed, resolution=args.resolution, difficulty=args.difficulty,
                               progress=not (args.quiet or args.json), workers=args.workers)
    except ValueError as e:
        print(f"pfjax world: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=1))
    elif not args.quiet:
        for k in ("scenes", "train", "val", "samples", "instances", "annotations", "zero_point_annotations",
                  "seconds_per_scene", "cpu_seconds_per_scene", "megabytes_per_scene"):
            print(f"  {k}: {summary[k]}")
    return 0
