"""nuScenes tracking metrics (``tracking_nips_2019``), equal to nuscenes-devkit 1.2.0's TrackingEval.

    from pfjax.eval.tracking import evaluate_tracking
    summary = evaluate_tracking(dataroot, "v1.0-trainval", "val", "results.json")
    summary["amota"], summary["label_metrics"]["ids"]["car"]

What it reproduces (``nuscenes/eval/tracking/{evaluate,algo,loaders}.py``):
  * GT and predictions filtered separately (range, zero points, bike racks, ``gt.py``);
  * per scene, each prediction's score replaced by its track's mean score (after filtering);
  * holes inside GT and predicted tracks filled by interpolation with the devkit's ratio
    ``(t_right - t) / (t_right - t_left)`` used as the *right* weight (nutonomy/nuscenes-devkit
    #1141: a box near its left neighbour in time lands near the right one);
  * recall thresholds: scores of MATCHed predictions sorted, ``np.interp`` at 40 recalls
    ``linspace(0.1, 1, 40)``, unreached recalls NaN; each distinct threshold accumulated once;
  * MOTAR / MOTP NaN -> 0 / 2 in AMOTA / AMOTP; the other metrics at the threshold of best MOTA
    (first, i.e. highest recall, on ties); overall = class mean, except mt/ml/tp/fp/fn/ids/frag
    which are class sums (so overall ``gt`` is a mean, and per class GT = TP + FN + IDS).
"""
from __future__ import annotations

import time
from bisect import bisect
from collections import defaultdict

import numpy as np

from pfjax.eval.gt import TRACKING_NAMES, Box, Tables
from pfjax.eval.mot import accumulate, clear_metrics, pairwise_distances
from pfjax.eval.validate import parse_results, read_results

CONFIG = {
    "tracking_names": list(TRACKING_NAMES),
    "pretty_tracking_names": {n: n.capitalize() for n in TRACKING_NAMES},
    "tracking_colors": {"bicycle": "C9", "bus": "C2", "car": "C0", "motorcycle": "C6", "pedestrian": "C5",
                        "trailer": "C3", "truck": "C1"},
    "class_range": {"car": 50, "truck": 50, "bus": 50, "trailer": 50, "pedestrian": 40, "motorcycle": 40, "bicycle": 40},
    "dist_fcn": "center_distance", "dist_th_tp": 2.0, "min_recall": 0.1, "max_boxes_per_sample": 500,
    "metric_worst": {"amota": 0.0, "amotp": 2.0, "recall": 0.0, "motar": 0.0, "mota": 0.0, "motp": 2.0, "mt": 0.0,
                     "ml": -1.0, "faf": 500, "gt": -1, "tp": 0.0, "fp": -1.0, "fn": -1.0, "ids": -1.0,
                     "frag": -1.0, "tid": 20, "lgd": 20},
    "num_thresholds": 40,
}
METRICS = ("amota", "amotp", "recall", "motar", "gt", "mota", "motp", "mt", "ml", "faf", "tp", "fp", "fn", "ids",
           "frag", "tid", "lgd")
THRESHOLD_METRICS = ("gt", "tp", "motar", "mota", "motp", "faf", "mt", "ml", "fp", "fn", "ids", "frag", "recall",
                     "tid", "lgd")
SUMMED = ("mt", "ml", "tp", "fp", "fn", "ids", "frag")


def interpolate_tracks(frames: dict) -> dict:
    """The devkit's ``interpolate_tracks`` on {timestamp: [Box]} (in place), ratio as it is."""
    by_id, ts_by_id = defaultdict(list), defaultdict(list)
    for ts, boxes in frames.items():
        for b in boxes:
            by_id[b.tracking_id].append(b)
            ts_by_id[b.tracking_id].append(ts)
    present = {k: set(v) for k, v in ts_by_id.items()}
    for ts in list(frames.keys()):
        for tid, track in by_id.items():
            tss = ts_by_id[tid]
            if tss[0] <= ts <= tss[-1] and ts not in present[tid]:
                ri = bisect(tss, ts)
                left, right = track[ri - 1], track[ri]
                r = float(tss[ri] - ts) / (tss[ri] - tss[ri - 1])
                trans = tuple((1.0 - r) * np.array(left.translation, dtype=float) + r * np.array(right.translation, dtype=float))
                score = (1.0 - r) * float(left.score) + r * float(right.score)
                frames[ts].append(Box(right.sample_token, trans, right.size, right.rotation, right.velocity, -1,
                                      right.name, score, tracking_id=tid))
    return frames


def create_tracks(boxes: dict, tables: Tables, gt: bool) -> dict:
    """scene token -> {timestamp: [Box]} in scene order, mean track scores, interpolated (``create_tracks``)."""
    scene_tokens = list(dict.fromkeys(tables.samples[t]["scene_token"] for t in boxes))
    tracks = {}
    for sc in scene_tokens:
        tracks[sc] = {tables.samples[t]["timestamp"]: [] for t in tables.scene_sample_chain(sc)}
    for tok, bs in boxes.items():
        s = tables.samples[tok]
        tracks[s["scene_token"]][s["timestamp"]] = bs
    if not gt:
        for frames in tracks.values():
            scores = defaultdict(list)
            for bs in frames.values():
                for b in bs:
                    scores[b.tracking_id].append(b.score)
            mean = {k: np.mean(v) for k, v in scores.items()}
            for bs in frames.values():
                for b in bs:
                    b.score = mean[b.tracking_id]
    for sc in tracks:
        tracks[sc] = interpolate_tracks(tracks[sc])
    return tracks


def _class_frames(tracks_gt: dict, tracks_pred: dict, name: str, dist_th: float):
    """Per scene, per frame: (gt ids, pred ids, pred scores, distances with NaN >= dist_th) of one class."""
    scenes, n_gt, gt_ids = [], 0, set()
    for sc, frames_gt in tracks_gt.items():
        gmap, pmap, frames = {}, {}, []
        for ts, gboxes in frames_gt.items():
            g = [b for b in gboxes if b.name == name]
            p = [b for b in tracks_pred[sc][ts] if b.name == name]
            n_gt += len(g)
            gt_ids.update(b.tracking_id for b in g)
            gids = [gmap.setdefault(b.tracking_id, len(gmap)) for b in g]
            pids = np.array([pmap.setdefault(b.tracking_id, len(pmap)) for b in p], dtype=np.int64)
            scores = np.array([b.score for b in p], dtype=float)
            if g and p:
                d = pairwise_distances(np.array([b.translation[:2] for b in g], dtype=float),
                                       np.array([b.translation[:2] for b in p], dtype=float))
                d[d >= dist_th] = np.nan
            else:
                d = np.zeros((len(g), len(p)))
            frames.append((gids, pids, scores, d))
        scenes.append(frames)
    return scenes, n_gt, len(gt_ids)


def compute_thresholds(tp_scores, n_gt: int, min_recall: float, num: int):
    """The devkit's ``compute_thresholds``: (thresholds, recall_hypo), ascending thresholds, NaN first."""
    if len(tp_scores) == 0:
        return [np.nan] * num, [np.nan] * num
    scores = np.sort(np.array(tp_scores, dtype=float))[::-1]
    rec = np.arange(1, len(scores) + 1) / n_gt
    rec_interp = np.linspace(min_recall, 1, num).round(12)
    thresholds = np.interp(rec_interp, rec, scores, right=0)
    thresholds[rec_interp > np.max(rec)] = np.nan
    return thresholds.tolist()[::-1], rec_interp.tolist()[::-1]


def class_metric_data(scenes, n_gt: int, n_tracks: int, cfg: dict = CONFIG) -> dict:
    """TrackingMetricData of one class: metric name -> [num_thresholds] values (devkit ``accumulate``)."""
    num = cfg["num_thresholds"]
    md = {k: np.full(num, np.nan) for k in ("confidence", "recall_hypo") + THRESHOLD_METRICS}
    if n_gt == 0:
        return md
    thresholds, recalls = compute_thresholds(accumulate(scenes, None)["tp_scores"], n_gt, cfg["min_recall"], num)
    md["confidence"], md["recall_hypo"] = np.array(thresholds), np.array(recalls)
    rows, seen = [], set()
    for t in thresholds:
        if np.isnan(t) or t in seen:
            continue
        seen.add(t)
        rows.append(clear_metrics(accumulate(scenes, t)))
    n_nan = sum(1 for t in thresholds if np.isnan(t))
    valid = [t for t in thresholds if not np.isnan(t)]
    reps = [int(np.sum(np.array(thresholds) == u)) for u in np.unique(valid)]
    for name in THRESHOLD_METRICS:
        if not rows:
            worst = cfg["metric_worst"][name]
            if worst == -1:
                worst = {"ml": n_tracks, "gt": n_gt, "fn": n_gt}.get(name, np.nan)
            md[name] = np.full(num, float(worst))
        else:
            vals = np.concatenate([[r[name]] * k for r, k in zip(rows, reps)]).astype(float)
            md[name] = np.concatenate([np.full(n_nan, np.nan), vals])
    return md


def summarize(mds: dict, cfg: dict = CONFIG) -> dict:
    """label_metrics and overall metrics from per-class metric data (devkit ``evaluate`` + ``serialize``)."""
    names = sorted(cfg["class_range"])
    label = {m: {c: np.nan for c in names} for m in METRICS}
    for c in names:
        md = mds[c]
        if not np.all(np.isnan(md["mota"])):
            best = int(np.nanargmax(md["mota"]))
            for m in THRESHOLD_METRICS:
                label[m][c] = float(md[m][best])
        for m, src in (("amota", "motar"), ("amotp", "motp")):
            v = np.array(md[src], dtype=float)
            if np.all(np.isnan(v)):
                label[m][c] = np.nan
            else:
                v[np.isnan(v)] = cfg["metric_worst"][m]
                label[m][c] = float(np.nanmean(v))
    out = {"label_metrics": label}
    for m in METRICS:
        data = list(label[m].values())
        if all(np.isnan(data)):
            out[m] = float(np.nansum(data)) if m in SUMMED else np.nan
        else:
            out[m] = float(np.nansum(data) if m in SUMMED else np.nanmean(data))
    return out


def evaluate_tracking(dataroot, version: str, split: str, results, tables: Tables | None = None,
                       source=None) -> dict:
    """The devkit's ``metrics_summary.json`` (same keys) for a results file path or dict.

    Extra key ``_metric_data``: class -> per-threshold arrays (for curves); drop it to compare.
    """
    t0 = time.time()
    tables = tables or Tables(dataroot, version)
    data = results if isinstance(results, dict) else read_results(results)
    tokens = tables.split_sample_tokens(split)
    pred = parse_results(data, tokens, "tracking", path=source if isinstance(results, dict) else str(results))
    if split not in ("train", "val", "test", "mini_train", "mini_val"):
        pred = {t: pred[t] for t in tokens}  # the devkit's custom-split loader keeps split order
    gt = tables.load_gt(tokens, "tracking")
    cfg = CONFIG
    pred = tables.filter_boxes(pred, cfg["class_range"])
    gt = tables.filter_boxes(gt, cfg["class_range"])
    tracks_gt = create_tracks(gt, tables, gt=True)
    tracks_pred = create_tracks(pred, tables, gt=False)
    mds = {}
    for c in sorted(cfg["class_range"]):
        scenes, n_gt, n_tracks = _class_frames(tracks_gt, tracks_pred, c, cfg["dist_th_tp"])
        mds[c] = class_metric_data(scenes, n_gt, n_tracks, cfg)
    out = summarize(mds, cfg)
    summary = {"label_metrics": out["label_metrics"], "eval_time": time.time() - t0, "cfg": cfg}
    summary.update({m: out[m] for m in METRICS})
    summary["meta"] = dict(data.get("meta") or {})
    summary["_metric_data"] = {c: {k: np.asarray(v).tolist() for k, v in md.items()} for c, md in mds.items()}
    return summary
