"""What each difficulty tier of the synthetic world asks of a tracker (pfjax.world.stats), one table:
worlds of one seed, one per tier, made in a temporary folder.

    python experiments/world_tiers.py --scenes 3 --seed 101 [--tiers easy default hard]

Result (2026-12-18, the 2-vCPU AMD EPYC box beside other jobs; 3 val scenes x 40 keyframes at
640x360, seed 101):

| tier | scored boxes / keyframe (min) | tracking boxes | moving vehicles | walking peds | crossing peds | occlusion episodes / 100 kf | classes missing | scenes with ego stop / turn |
|---|---|---|---|---|---|---|---|---|
| easy | 37.1 (21) | 23.8 | 50.7% | 61.3% | 5 | 13.3 | none | 2 / 2 |
| default | 39.5 (21) | 28.9 | 42.5% | 51.8% | 8 | 29.2 | none | 2 / 2 |
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def row(tier: str, st: dict) -> str:
    return (f"| {tier} | {st['boxes_per_keyframe']:.1f} ({st['min_boxes_per_keyframe']}) | "
            f"{st['tracking_boxes_per_keyframe']:.1f} | {100 * st['moving_vehicle_fraction']:.1f}% | "
            f"{100 * st['walking_pedestrian_fraction']:.1f}% | {st['crossing_pedestrians']} | "
            f"{st['occlusion_episodes_per_100_keyframes']:.1f} | {', '.join(st['missing_tracking_classes']) or 'none'} | "
            f"{st['scenes_with_ego_stop']} / {st['scenes_with_ego_turn']} |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=int, default=3, help="val scenes per tier (default 3)")
    p.add_argument("--samples", type=int, default=40, help="keyframes per scene (default 40)")
    p.add_argument("--seed", type=int, default=101)
    p.add_argument("--tiers", nargs="+", default=["easy", "default"], choices=["easy", "default", "hard"])
    p.add_argument("--resolution", default="640x360", help="WxH (default 640x360)")
    args = p.parse_args(argv)
    from pfjax.world import generate
    from pfjax.world.stats import world_stats

    res = tuple(int(v) for v in args.resolution.split("x"))
    print("| tier | scored boxes / keyframe (min) | tracking boxes | moving vehicles | walking peds | crossing peds "
          "| occlusion episodes / 100 kf | classes missing | scenes with ego stop / turn |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for tier in args.tiers:
            root = Path(tmp) / tier
            generate(root, scenes=0, val_scenes=args.scenes, samples=args.samples, seed=args.seed, resolution=res,
                     difficulty=tier, progress=False)
            print(row(tier, world_stats(root, "v1.0-trainval", "val")), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
