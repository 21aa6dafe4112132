"""Generate a small synthetic nuScenes-format world and summarise it.

Until a trained model ships, this is what `pfjax demo` does: it writes a small world (seeds not
used for training), validates it with the loader's checks, and prints its summary. Once the
tracker and a trained model exist, the demo also tracks, evaluates and draws the result.
"""
from __future__ import annotations

import json
from pathlib import Path

DEMO_SEED = 9001  # not used by any training world


def add_arguments(p):
    p.add_argument("--out", type=Path, default=Path("pfjax-demo"), help="output folder (default: ./pfjax-demo)")
    p.add_argument("--scenes", type=int, default=1, help="train scenes in the demo world (default 1)")
    p.add_argument("--val-scenes", type=int, default=1, help="val scenes in the demo world (default 1)")
    p.add_argument("--samples", type=int, default=20, help="keyframes per scene (default 20)")


def run(args) -> int:
    from pfjax.world import generate

    dataroot = args.out / "world"
    summary = generate(dataroot, scenes=args.scenes, val_scenes=args.val_scenes, samples=args.samples, seed=DEMO_SEED)
    print(json.dumps(summary, indent=2, default=str))
    print(f"\nWorld written to {dataroot} (nuScenes v1.0-trainval format).")
    print("No trained pfjax model ships yet: tracking, evaluation and drawing join the demo once one does.")
    return 0
