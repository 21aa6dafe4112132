"""What a detector's boxes are, by range: every predicted box with score >= ``--min-score``, best first per
sample, is one of

* **hit**: the nearest still-unmatched scored GT box of its class within 2 m (greedy, as the devkit's
  matching at its 2 m threshold);
* **duplicate**: a GT box of its class lies within 2 m but is already matched by a better box;
* **wrong class**: a scored GT box of another class lies within 2 m;
* **misplaced**: a scored GT box (any class) lies within 2-4 m;
* **unscored GT**: within 2 m of a GT box the devkit does not score (no LiDAR / radar point, or out of
  its class range);
* **background**: nothing within 4 m;

and the scored GT boxes no box hits are **missed**. Counts per ego-distance bin (of the box; of the GT box
for missed), and score quartiles per kind (a kind scored like the hits costs AP).

    pfjax track --checkpoint RUN/f1 --dataroot W --split val --task detection --out det.json
    python experiments/false_positives.py --results det.json --dataroot W --split val [--min-score 0.05] [--json]

Results: docs/RESEARCH_LOG.md, "Moved from BENCHMARKS.md" (Depth first, "Circle NMS of the detector's output").
"""
from __future__ import annotations

import argparse
import json

import numpy as np

KINDS = ("hit", "duplicate", "wrong class", "misplaced", "unscored GT", "background")
BINS = ((0.0, 20.0), (20.0, 30.0), (30.0, 60.0))


def classify(pred: list, gt: list, gt_all: list) -> tuple:
    """One sample: predicted boxes, its scored GT boxes and all its GT boxes (pfjax.eval.gt.Box) ->
    (kind per predicted box, best score first, with the boxes in that order; hit flag per scored GT box)."""
    pred = sorted(pred, key=lambda p: -p.score)
    gxy = np.array([g.translation[:2] for g in gt], float).reshape(-1, 2)
    axy = np.array([g.translation[:2] for g in gt_all], float).reshape(-1, 2)
    names = np.array([g.name for g in gt])
    hit = np.zeros(len(gt), bool)
    kinds = []
    for p in pred:
        xy = np.asarray(p.translation[:2], float)
        d = np.linalg.norm(gxy - xy, axis=1)
        same = (names == p.name) & (d < 2.0)
        if (same & ~hit).any():
            hit[np.flatnonzero(same & ~hit)[np.argmin(d[same & ~hit])]] = True
            kinds.append("hit")
        elif same.any():
            kinds.append("duplicate")
        elif (d < 2.0).any():
            kinds.append("wrong class")
        elif (d < 4.0).any():
            kinds.append("misplaced")
        elif len(axy) and (np.linalg.norm(axy - xy, axis=1) < 2.0).any():
            kinds.append("unscored GT")
        else:
            kinds.append("background")
    return kinds, pred, hit


def breakdown(tables, results: dict, split: str, min_score: float = 0.05, bins=BINS) -> dict:
    from pfjax.eval.detection import CONFIG
    from pfjax.eval.validate import parse_results

    tokens = tables.split_sample_tokens(split)
    pred = tables.filter_boxes(parse_results(results, tokens, "detection", path="results"), CONFIG["class_range"])
    gt_all = tables.load_gt(tokens, "detection")
    gt = tables.filter_boxes(gt_all, CONFIG["class_range"])
    names = [f"{lo:g}-{hi:g} m" for lo, hi in bins]
    counts = {b: dict.fromkeys(KINDS + ("missed",), 0) for b in names}
    scores = {k: [] for k in KINDS}

    def bin_of(dist):
        return next((n for n, (lo, hi) in zip(names, bins) if lo <= dist < hi), None)
    for t in tokens:
        kinds, boxes, hit = classify([p for p in pred[t] if p.score >= min_score], gt[t], gt_all[t])
        for k, p in zip(kinds, boxes):
            scores[k].append(p.score)
            if bin_of(p.ego_dist):
                counts[bin_of(p.ego_dist)][k] += 1
        for g, h in zip(gt[t], hit):
            if not h and bin_of(g.ego_dist):
                counts[bin_of(g.ego_dist)]["missed"] += 1
    quart = {k: [round(float(q), 3) for q in np.percentile(v, [25, 50, 75])] if v else None for k, v in scores.items()}
    return dict(min_score=min_score, counts=counts, score_quartiles=quart)


def main(argv=None):
    from pfjax.data.splits import add_dataset_arguments

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", required=True, help="detection results JSON (pfjax track --task detection --out)")
    add_dataset_arguments(p)
    p.add_argument("--min-score", type=float, default=0.05, help="boxes below this score are left out")
    p.add_argument("--json", action="store_true", help="print the breakdown as JSON")
    args = p.parse_args(argv)
    from pfjax.eval.gt import Tables
    from pfjax.eval.validate import read_results

    res = breakdown(Tables(args.dataroot, args.version), read_results(args.results), args.split, args.min_score)
    if args.json:
        print(json.dumps(res))
        return 0
    cols = KINDS + ("missed",)
    print(f"boxes with score >= {args.min_score:g}")
    print("| range | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for b, c in res["counts"].items():
        print(f"| {b} | " + " | ".join(str(c[k]) for k in cols) + " |")
    q = res["score_quartiles"]
    print("| score quartiles | " + " | ".join("/".join(f"{x:.2f}" for x in q[k]) if q[k] else "-" for k in KINDS) + " | - |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
