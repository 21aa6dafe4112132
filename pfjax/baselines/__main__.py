"""Run a tracking-by-detection baseline on a nuScenes detection results file.

    python -m pfjax.baselines --tracker kalman --dataroot D --version v1.0-trainval \\
        --split val --detections det.json --out trk.json --tune-split train

Trackers: kalman (AB3DMOT-style 3-D Kalman filter, Hungarian on 3-D IoU), greedy
(CenterPoint-style greedy centre-distance association with detection velocities), simpletrack
(SimpleTrack-style two-stage association on BEV GIoU with the Kalman motion model).
--score-threshold X drops detections below X (simpletrack: X is the high threshold; detections
in [--low-threshold, X) only extend tracks). --tune-split S2 picks X by best AMOTA on S2
(the detections file must then cover S2's samples too). Writes nuScenes tracking results
(global coordinates) and, unless --no-eval, prints AMOTA / IDS on --split.
"""
from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    from pfjax.baselines import TRACKERS
    p = argparse.ArgumentParser(prog="python -m pfjax.baselines", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tracker", required=True, choices=TRACKERS)
    p.add_argument("--dataroot", required=True, help="dataset root (holds VERSION/)")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", required=True, help="split to track (and evaluate)")
    p.add_argument("--detections", required=True, help="nuScenes detection results JSON")
    p.add_argument("--out", required=True, help="tracking results JSON to write")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--score-threshold", type=float, default=None, help="detection score threshold (default 0.0)")
    g.add_argument("--tune-split", default=None, help="tune the score threshold on this split (best AMOTA)")
    p.add_argument("--thresholds", default=None, help="comma-separated grid for --tune-split")
    p.add_argument("--low-threshold", type=float, default=0.1, help="simpletrack: lowest score that extends tracks")
    p.add_argument("--no-eval", action="store_true", help="do not evaluate --split after tracking")
    args = p.parse_args(argv)

    from pfjax.baselines import run_baseline
    from pfjax.baselines.common import write_results
    from pfjax.baselines.tune import DEFAULT_THRESHOLDS, tune_threshold
    from pfjax.errors import DatasetError
    from pfjax.eval.gt import Tables
    kw = {"low_threshold": args.low_threshold} if args.tracker == "simpletrack" else {}
    try:
        tables = Tables(args.dataroot, args.version)
        th = 0.0 if args.score_threshold is None else args.score_threshold
        if args.tune_split:
            grid = [float(x) for x in args.thresholds.split(",")] if args.thresholds else DEFAULT_THRESHOLDS
            th, table = tune_threshold(args.tracker, args.dataroot, args.version, args.tune_split, args.detections,
                                       grid, tables=tables, **kw)
            for t, amota, ids in table:
                print(f"tune {args.tune_split}: threshold {t:.3f} amota {amota:.4f} ids {ids:.0f}")
            print(f"chosen threshold {th}")
        res = run_baseline(args.tracker, args.dataroot, args.version, args.split, args.detections, th, tables=tables,
                           **kw)
        write_results(res, args.out)
        if not args.no_eval:
            from pfjax.eval.tracking import evaluate_tracking
            s = evaluate_tracking(args.dataroot, args.version, args.split, res, tables=tables)
            print(json.dumps({"tracker": args.tracker, "split": args.split, "score_threshold": th,
                              "amota": s["amota"], "amotp": s["amotp"], "recall": s["recall"], "mota": s["mota"],
                              "ids": s["ids"]}))
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
