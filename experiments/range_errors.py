"""Detection quality by range: AP (the devkit's matching, per distance threshold) and centre error of
the matched boxes split into radial (along the ego-to-object ray: the depth error of a camera) and
lateral, for GT and predictions in each ego-distance bin (default 0-20, 20-30, 30-50 m).

    pfjax track --checkpoint runs/f1 --dataroot W --split val --task detection --out det.json
    python experiments/range_errors.py --results det.json --dataroot W [--split val] [--json]
    python experiments/range_errors.py --results det.json --dataroot W --vehicles   # per class, 0-20 / ... / 40-50 m

AP per bin: the devkit's class data and greedy matching (pfjax.eval.detection), both GT and
predictions restricted to the bin (a box near an edge can lose its partner across it), averaged over
the classes with GT in the bin. Centre error: every GT of the bin gets the nearest same-class
prediction of its sample within 4 m with score >= ``--min-score`` (default 0.2); median radial /
lateral |error| and the share of GT with such a box (recall at 4 m).
"""
from __future__ import annotations

import argparse
import json
import math

import numpy as np

BINS = ((0.0, 20.0), (20.0, 30.0), (30.0, 50.0))


def matched_error(box, preds, ego, radius: float, min_score: float):
    """GT ``box``'s nearest same-class prediction of ``preds`` (score >= ``min_score``) within ``radius`` m (xy) ->
    (its error along the ego-to-GT ray, > 0 too far; its error across it), metres; None without one."""
    cand = np.array([q.translation[:2] for q in preds if q.name == box.name and q.score >= min_score])
    if not len(cand):
        return None
    d = np.linalg.norm(cand - np.asarray(box.translation[:2]), axis=1)
    if d.min() >= radius:
        return None
    e = cand[int(np.argmin(d))] - np.asarray(box.translation[:2])
    ray = np.asarray(box.translation[:2]) - ego
    ray = ray / max(np.linalg.norm(ray), 1e-6)
    return float(e @ ray), float(e[0] * ray[1] - e[1] * ray[0])


def range_report(tables, results: dict, split: str, bins=BINS, min_score: float = 0.2) -> list:
    from pfjax.eval.detection import CLASS_NAMES, CONFIG, accumulate, calc_ap, class_data, split_by_class
    from pfjax.eval.validate import parse_results

    tokens = tables.split_sample_tokens(split)
    pred = parse_results(results, tokens, "detection", path="results")
    pred = tables.filter_boxes(pred, CONFIG["class_range"])
    gt = tables.filter_boxes(tables.load_gt(tokens, "detection"), CONFIG["class_range"])
    rows = []
    for lo, hi in bins:
        g = {t: [b for b in bs if lo <= b.ego_dist < hi] for t, bs in gt.items()}
        p = {t: [b for b in pred[t] if lo <= b.ego_dist < hi] for t in gt}
        cols = split_by_class(g, p)
        aps = {th: [] for th in CONFIG["dist_ths"]}
        for c in CLASS_NAMES:
            if cols[c][0]["n"] == 0:
                continue
            data = class_data(*cols[c], max(CONFIG["dist_ths"]))
            for th in CONFIG["dist_ths"]:
                aps[th].append(calc_ap(accumulate(data, c, th), CONFIG["min_recall"], CONFIG["min_precision"]))
        radial, lateral, n_gt = [], [], 0
        for t, bs in g.items():
            ego = np.asarray(tables.ego_translation[t][:2])
            for b in bs:
                n_gt += 1
                e = matched_error(b, p[t], ego, 4.0, min_score)
                if e is not None:
                    radial.append(abs(e[0]))
                    lateral.append(abs(e[1]))
        rows.append(dict(range=f"{lo:g}-{hi:g} m", gt=n_gt, classes=len(aps[4.0]),
                         ap={str(th): round(float(np.mean(v)), 4) if v else math.nan for th, v in aps.items()},
                         recall_4m=round(len(radial) / max(n_gt, 1), 3),
                         radial_m=round(float(np.median(radial)), 3) if radial else math.nan,
                         lateral_m=round(float(np.median(lateral)), 3) if lateral else math.nan))
    return rows


VEHICLE_BINS = ((0.0, 20.0), (20.0, 30.0), (30.0, 40.0), (40.0, 50.0))


def vehicle_report(tables, results: dict, split: str, classes=("car", "truck", "bus"), bins=VEHICLE_BINS,
                   radius: float = 6.0, min_score: float = 0.2) -> list:
    """Per class and ego-distance bin: every GT box gets the nearest same-class prediction of its sample
    (score >= ``min_score``) within ``radius`` m (xy); the median |range error| (along the ego-to-GT ray), its
    signed median (> 0: placed too far), the median lateral error and the share matched. The issue "Vehicles
    where they stand" states its aims on these rows."""
    from pfjax.eval.detection import CONFIG
    from pfjax.eval.validate import parse_results

    tokens = tables.split_sample_tokens(split)
    pred = tables.filter_boxes(parse_results(results, tokens, "detection", path="results"), CONFIG["class_range"])
    gt = tables.filter_boxes(tables.load_gt(tokens, "detection"), CONFIG["class_range"])
    err = {(c, b): [] for c in classes for b in bins}
    count = {(c, b): 0 for c in classes for b in bins}
    for t, boxes in gt.items():
        ego = np.asarray(tables.ego_translation[t][:2])
        for b in boxes:
            where = [r for r in bins if r[0] <= b.ego_dist < r[1]]
            if b.name not in classes or not where:
                continue
            count[b.name, where[0]] += 1
            e = matched_error(b, pred[t], ego, radius, min_score)
            if e is not None:
                err[b.name, where[0]].append(e)
    rows = []
    for (c, (lo, hi)), e in err.items():
        e = np.asarray(e).reshape(-1, 2)
        med = (lambda x: round(float(np.median(x)), 3) if len(x) else math.nan)
        rows.append(dict(cls=c, range=f"{lo:g}-{hi:g} m", gt=count[c, (lo, hi)],
                         matched=round(len(e) / max(count[c, (lo, hi)], 1), 3), range_m=med(np.abs(e[:, 0])),
                         range_signed_m=med(e[:, 0]), lateral_m=med(np.abs(e[:, 1]))))
    return rows


def main(argv=None):
    from pfjax.data.splits import add_dataset_arguments

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", required=True, help="detection results JSON (pfjax track --task detection --out)")
    add_dataset_arguments(p)
    p.add_argument("--min-score", type=float, default=0.2, help="score of a box that counts for the centre error")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--vehicles", action="store_true", help="the per-class (car, truck, bus), per-range table of range "
                   "and lateral errors (matched within 6 m) instead")
    args = p.parse_args(argv)
    from pfjax.eval.gt import Tables
    from pfjax.eval.validate import read_results

    report = vehicle_report if args.vehicles else range_report
    rows = report(Tables(args.dataroot, args.version), read_results(args.results), args.split, min_score=args.min_score)
    if args.json:
        print(json.dumps(rows))
        return 0
    if args.vehicles:
        print("| class | range | GT | matched within 6 m | median range error (signed) | median lateral error |")
        print("|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['cls']} | {r['range']} | {r['gt']} | {r['matched']:.2f} | {r['range_m']:.2f} m "
                  f"({r['range_signed_m']:+.2f}) | {r['lateral_m']:.2f} m |")
        return 0
    print("| range | GT | AP@0.5 / 1 / 2 / 4 m | recall at 4 m | median radial / lateral error |")
    print("|---|---|---|---|---|")
    for r in rows:
        ap = " / ".join(f"{v:.3f}" for v in r["ap"].values())
        print(f"| {r['range']} | {r['gt']} | {ap} | {r['recall_4m']:.2f} | {r['radial_m']:.2f} / {r['lateral_m']:.2f} m |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
