"""How clean a tracking results file is, as detections: per-class AP, precision at a few recalls on
the 2 m curve (tracking's MOTAR at recall r is 1 - (FP + IDS) / TP, so AMOTA needs precision > 1/2
there) and the share of duplicate boxes, inference-free (reads the JSON only).

    python experiments/track_precision.py --results R.json --dataroot worlds/val_s2 [--split val]

Each box is scored with its ``tracking_score`` (``--score mean``: its track's mean score, the
ranking the tracking protocol uses) by ``pfjax.eval.detection`` (the devkit's detection protocol); a box is a duplicate when a higher-scoring box of its class lies within ``--radius`` m
(xy) in the same sample. Track fates: per track, whether its first box (score >= --min-score) was
within 2 m of a same-class GT (the tracking protocol's class ranges, GT with points), and how many
of its boxes are. Compare with ``detection_f1.py`` on the model's own single-frame detections.

Result (2026-12-14, 2-vCPU Xeon box), f3_ps4 (f3 150 steps from f1_ps4 step 2348) tracked with
record_threshold 0.3 (``pfjax track --checkpoint runs/f3_ps4 --config ":record_threshold=0.3"
--dataroot worlds/val_s2 --split val --out R.json``): car precision at recall 0.1 / 0.2 0.138 /
0.073, pedestrian 0.233 / 0.116 (its f1 detector: car 0.501 / 0.315, pedestrian 0.731 / 0.587);
39.0% of the boxes are duplicates; with ``birth_suppression=2.0``: 17.6%, car 0.190 / 0.104,
pedestrian 0.235 / 0.150; tracks: 2232, 575 born within 2 m of an object, their boxes true / false
2316 / 4921, the false-born tracks' 1559 / 18347. f3_fp (the same f3 with ``fp_tracks=8``): 1922
tracks, 597 / 2761 / 4483 / 1484 / 15003, pedestrian precision 0.321 / 0.183 (docs/RESEARCH_LOG.md "2026-12-14: f1_ps4 and false-positive tracks").
"""
from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from detection_f1 import precision_report  # noqa: E402


def duplicate_share(results: dict, radius: float = 1.5) -> float:
    """Share of boxes with a higher-scoring same-class box within ``radius`` m (xy), same sample."""
    n = dup = 0
    for boxes in results.values():
        names = np.array([b["tracking_name"] for b in boxes])
        for c in set(names):
            xy = np.array([b["translation"][:2] for b, k in zip(boxes, names) if k == c])
            s = np.array([b["tracking_score"] for b, k in zip(boxes, names) if k == c])
            d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
            dup += int(((d < radius) & (s[None] > s[:, None])).any(1).sum())
            n += len(s)
    return dup / max(n, 1)


def track_fates(results: dict, gt: dict, samples: dict, min_score: float = 0.0, radius: float = 2.0) -> dict:
    """Per track (scene, tracking_id), boxes with score >= ``min_score``: was its first box within
    ``radius`` m of a same-class GT box? -> {"tracks", "born_on_object", (born, box) -> count} with
    born in {"on object", "false"} and box in {"true", "false"} (each box against every GT of its
    class in its sample), and the quartiles of each group's mean track scores (("mean score", born)).
    ``gt``: sample token -> [Box]; ``samples``: token -> sample record."""
    boxes_of = collections.defaultdict(list)
    for tok, boxes in results.items():
        for b in boxes:
            if b["tracking_score"] < min_score:
                continue
            same = [g.translation[:2] for g in gt.get(tok, []) if g.name == b["tracking_name"]]
            d = np.min(np.linalg.norm(np.array(same) - np.array(b["translation"][:2]), axis=-1)) if same else np.inf
            boxes_of[(samples[tok]["scene_token"], b["tracking_id"])].append(
                (samples[tok]["timestamp"], bool(d < radius), b["tracking_score"]))
    out = collections.Counter()
    means = collections.defaultdict(list)
    for track in boxes_of.values():
        track.sort()
        born = "on object" if track[0][1] else "false"
        out["born_on_object"] += born == "on object"
        means[born].append(np.mean([s for _, _, s in track]))
        for _, hit, _ in track:
            out[(born, "true" if hit else "false")] += 1
    out["tracks"] = len(boxes_of)
    for born, m in means.items():   # quartiles of the tracks' mean scores, as the protocol ranks them
        out[("mean score", born)] = tuple(float(q) for q in np.percentile(m, [25, 50, 75]))
    return dict(out)


def track_mean_scores(results: dict, samples: dict) -> dict:
    """(scene token, tracking_id) -> mean tracking_score of the track's boxes: the score the tracking
    protocol (devkit and pfjax.eval) gives every box of a track before it picks thresholds."""
    scores = collections.defaultdict(list)
    for tok, boxes in results.items():
        for b in boxes:
            scores[(samples[tok]["scene_token"], b["tracking_id"])].append(b["tracking_score"])
    return {k: float(np.mean(v)) for k, v in scores.items()}


def as_detections(data: dict, samples: dict | None = None) -> dict:
    """A tracking submission -> a detection submission of the same boxes (score = tracking_score,
    or with ``samples`` the track's mean tracking_score, as the tracking protocol ranks)."""
    mean = track_mean_scores(data["results"], samples) if samples is not None else None

    def score(tok, b):
        return mean[(samples[tok]["scene_token"], b["tracking_id"])] if mean is not None else b["tracking_score"]
    res = {t: [dict(b, detection_name=b["tracking_name"], detection_score=score(t, b), attribute_name="")
               for b in boxes] for t, boxes in data["results"].items()}
    return dict(meta=data.get("meta", {}), results=res)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", required=True, help="tracking results JSON (pfjax track --out)")
    p.add_argument("--dataroot", required=True)
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--radius", type=float, default=1.5, help="duplicate radius, metres")
    p.add_argument("--min-score", type=float, default=0.3, help="boxes the track fates count (tracking_score >=)")
    p.add_argument("--score", choices=("box", "mean"), default="box",
                   help="rank boxes by their own tracking_score (box) or by their track's mean score, as the "
                   "tracking protocol does (mean)")
    args = p.parse_args(argv)

    from pfjax.eval.detection import evaluate_detection
    from pfjax.eval.gt import Tables
    from pfjax.eval.tracking import CONFIG as TRACKING
    from pfjax.eval.validate import read_results

    data = read_results(args.results)
    tables = Tables(args.dataroot, args.version)                 # read once: detection scoring and track fates
    r = evaluate_detection(args.dataroot, args.version, args.split,
                           as_detections(data, tables.samples if args.score == "mean" else None), tables=tables,
                           source=args.results)
    print(f"{args.results}: {sum(len(b) for b in data['results'].values())} boxes, "
          f"{duplicate_share(data['results'], args.radius):.3f} duplicates (within {args.radius:g} m)")
    print(f"AP as detections (score: {args.score}): " + ", ".join(f"{k} {v:.3f}" for k, v in r["mean_dist_aps"].items() if v > 0))
    print(precision_report(r))
    gt = tables.filter_boxes(tables.load_gt(list(data["results"]), "tracking"), TRACKING["class_range"])
    f = track_fates(data["results"], gt, tables.samples, args.min_score)
    print(f"tracks (boxes with score >= {args.min_score:g}): {f['tracks']}, {f.get('born_on_object', 0)} born within 2 m "
          f"of an object; their boxes true / false {f.get(('on object', 'true'), 0)} / {f.get(('on object', 'false'), 0)}; "
          f"false-born tracks' boxes {f.get(('false', 'true'), 0)} / {f.get(('false', 'false'), 0)}")
    for born in ("on object", "false"):
        if ("mean score", born) in f:
            print(f"mean track score (quartiles 25/50/75), tracks born {born}: "
                  + " / ".join(f"{q:.3f}" for q in f[("mean score", born)]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
