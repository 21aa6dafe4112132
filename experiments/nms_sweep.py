"""Circle-NMS radii of the detector's output (``tracker.nms_radius``), swept offline on one detection
submission made without NMS: each candidate (one radius for the five vehicle classes, one for the other
five) is applied to every sample's boxes exactly as ``pfjax.tracker.nms.circle_nms`` does inside
``pfjax track --task detection`` (xy distances do not change from the LiDAR frame to the global one), and
the result is scored by the devkit-equal evaluator. Tune on a world that is not the one you report on.

    pfjax track --checkpoint RUN/f1 --config ":nms_radius=()" --dataroot W --split val --task detection --out det.json
    python experiments/nms_sweep.py --results det.json --dataroot W --split val --radii 0:0 2:0.75 3:2

Prints one row per candidate (mAP, NDS, per-class AP); ``--json`` prints them as JSON.
Results: BENCHMARKS.md "Depth first".
"""
from __future__ import annotations

import argparse
import json

import numpy as np

PAD = 512   # boxes per sample the jitted NMS sees (one compile); a submission holds at most 500


def apply_nms(sub: dict, radius) -> dict:
    """A detection submission -> the same with ``circle_nms`` of ``radius`` (10 radii, DETECTION_CLASSES
    order) applied per sample (boxes taken best score first)."""
    from pfjax.classes import DETECTION_CLASSES
    from pfjax.tracker.nms import circle_nms

    results = {}
    for token, boxes in sub["results"].items():
        boxes = sorted(boxes, key=lambda b: -b["detection_score"])
        n = len(boxes)
        xy = np.zeros((PAD, 2), np.float32)
        labels = np.full(PAD, -1, np.int32)
        xy[:n] = [b["translation"][:2] for b in boxes]
        labels[:n] = [DETECTION_CLASSES.index(b["detection_name"]) for b in boxes]
        keep = np.asarray(circle_nms(xy, labels, np.arange(PAD) < n, tuple(radius)))
        results[token] = [b for b, k in zip(boxes, keep) if k]
    return dict(sub, results=results)


def parse_radii(text: str):
    """'3:2' -> 10 radii: 3 m for the five vehicle classes (DETECTION_CLASSES[:5]), 2 m for the rest."""
    vehicles, others = (float(x) for x in text.split(":"))
    return (vehicles,) * 5 + (others,) * 5


def main(argv=None):
    from pfjax.data.splits import add_dataset_arguments

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", required=True, help="detection submission made without NMS (nms_radius=())")
    add_dataset_arguments(p)
    p.add_argument("--radii", nargs="+", default=["0:0", "2:0.75", "2:1.5", "3:1.5", "3:2", "3:2.5", "4:2"],
                   help="candidates VEHICLES:OTHERS in metres (0:0 = no NMS)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = p.parse_args(argv)
    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.validate import read_results

    sub = read_results(args.results)
    rows = []
    for text in args.radii:
        radius = parse_radii(text)
        m = evaluate_detection(args.dataroot, args.version, args.split, apply_nms(sub, radius))
        rows.append(dict(radii=text, mean_ap=round(m["mean_ap"], 4), nd_score=round(m["nd_score"], 4),
                         class_ap={c: round(v, 3) for c, v in m["mean_dist_aps"].items()}))
    if args.json:
        print(json.dumps(rows))
        return 0
    names = list(rows[0]["class_ap"])
    print("| vehicles : others (m) | mAP | NDS | " + " | ".join(names) + " |")
    print("|---" * (3 + len(names)) + "|")
    for r in rows:
        print(f"| {r['radii']} | {r['mean_ap']:.4f} | {r['nd_score']:.4f} | " + " | ".join(f"{v:.3f}" for v in r["class_ap"].values()) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
