"""nuScenes detection metrics (``detection_cvpr_2019``: mAP, TP errors, NDS), equal to the devkit's DetectionEval.

    from pfjax.eval.detection import evaluate_detection
    summary = evaluate_detection(dataroot, "v1.0-trainval", "val", "results.json")
    summary["mean_ap"], summary["nd_score"], summary["tp_errors"]["trans_err"]

Reproduces ``nuscenes/eval/detection/algo.py``: predictions of a class ranked by score
(ties: later box first), each greedily matched to the nearest untaken GT of its sample
(first on ties) if the xy distance is < the threshold; precision/recall interpolated at 101
recalls; TP errors are cumulative means resampled at the interpolated confidences; AP over
recall > 0.1 and precision - 0.1; TP errors averaged over recall in (0.1, max recall];
NDS = (5 mAP + sum of max(0, 1 - mean TP error)) / 10.
"""
from __future__ import annotations

import time

import numpy as np

from pfjax.classes import CLASS_RANGE, DETECTION_CLASSES
from pfjax.eval.gt import Tables
from pfjax.eval.validate import parse_results, read_results
from pfjax.geometry import quaternion_yaw

CLASS_NAMES = ("car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian", "motorcycle", "bicycle",
               "traffic_cone", "barrier")  # the devkit config's class_range order
CONFIG = {"class_range": {c: CLASS_RANGE[c] for c in CLASS_NAMES}, "dist_fcn": "center_distance",
          "dist_ths": [0.5, 1.0, 2.0, 4.0], "dist_th_tp": 2.0, "min_recall": 0.1, "min_precision": 0.1,
          "max_boxes_per_sample": 500, "mean_ap_weight": 5}
TP_METRICS = ("trans_err", "scale_err", "orient_err", "vel_err", "attr_err")
NELEM = 101
assert set(CLASS_NAMES) == set(DETECTION_CLASSES)


def _cummean(x: np.ndarray) -> np.ndarray:
    if np.sum(np.isnan(x)) == len(x):
        return np.ones(len(x))
    s = np.nancumsum(x.astype(float))
    n = np.cumsum(~np.isnan(x))
    return np.divide(s, n, out=np.zeros_like(s), where=n != 0)


def _no_predictions() -> dict:
    return dict(recall=np.linspace(0, 1, NELEM), precision=np.zeros(NELEM), confidence=np.zeros(NELEM),
                **{k: np.ones(NELEM) for k in TP_METRICS})


def _yaws(boxes) -> np.ndarray:
    """Yaw of each box's rotation (the devkit's ``quaternion_yaw``), vectorised."""
    if not boxes:
        return np.zeros(0)
    q = np.array([x for b in boxes for x in b.rotation], dtype=float).reshape(len(boxes), 4)
    return quaternion_yaw(q / np.linalg.norm(q, axis=-1, keepdims=True))


def _columns(boxes, sample_ids) -> dict:
    """One class's boxes as arrays (float64, the boxes' own float values)."""
    n = len(boxes)

    def flat(field, k):  # a flat list of floats converts much faster than a list of tuples
        return np.array([x for b in boxes for x in getattr(b, field)[:k]], dtype=float).reshape(n, k)

    return dict(n=n, sid=np.asarray(sample_ids, dtype=np.int64), xy=flat("translation", 2), vel=flat("velocity", 2),
                size=flat("size", 3), yaw=_yaws(boxes), score=np.array([b.score for b in boxes], dtype=float),
                attr=[b.attribute_name for b in boxes])


def split_by_class(gt: dict, pred: dict) -> dict:
    """class name -> (GT columns in sample order, prediction columns in results order).

    GT boxes are grouped by sample in ``gt``'s order (table order within a sample); predictions
    keep the results' order (sample by sample, list order), as the devkit's box lists."""
    sid_of = {tok: i for i, tok in enumerate(gt)}
    g = {c: ([], []) for c in CLASS_NAMES}
    p = {c: ([], []) for c in CLASS_NAMES}
    for table, out in ((gt, g), (pred, p)):
        for tok, bs in table.items():
            sid = sid_of[tok]
            for b in bs:
                boxes, sids = out[b.name]
                boxes.append(b)
                sids.append(sid)
    return {c: (_columns(*g[c]), _columns(*p[c])) for c in CLASS_NAMES}


def class_data(gcol: dict, pcol: dict, max_dist: float) -> dict:
    """What ``accumulate`` needs for one class, shared by its distance thresholds.

    Predictions are ranked by score (ties: later box first, as the devkit's sort); ``pairs``
    are every (prediction rank, GT index) of the same sample closer than ``max_dist`` in xy,
    sorted by rank, then distance, then GT index (the devkit's argmin takes the first)."""
    order = np.argsort(pcol["score"], kind="stable")[::-1]
    p = {k: v[order] for k, v in pcol.items() if isinstance(v, np.ndarray)}
    p.update(n=pcol["n"], attr=[pcol["attr"][i] for i in order.tolist()])
    # All (prediction, GT of its sample) pairs: GT of sample s are gcol rows off[s]:off[s + 1].
    n_gt = np.bincount(gcol["sid"], minlength=int(max(gcol["sid"].max(initial=-1), p["sid"].max(initial=-1)) + 1))
    off = np.concatenate([[0], np.cumsum(n_gt)])
    cnt = n_gt[p["sid"]]
    pk = np.repeat(np.arange(p["n"]), cnt)
    gi = np.repeat(off[p["sid"]] - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()))
    dx, dy = gcol["xy"][gi, 0] - p["xy"][pk, 0], gcol["xy"][gi, 1] - p["xy"][pk, 1]
    dist = np.sqrt(dx * dx + dy * dy)
    keep = dist < max_dist
    pk, gi, dist = pk[keep], gi[keep], dist[keep]
    o = np.lexsort((gi, dist, pk))
    return dict(npos=gcol["n"], g=gcol, p=p, pairs=(pk[o], gi[o], dist[o]))


def _greedy(pairs, n: int, n_gt: int, dist_th: float):
    """Each prediction in rank order takes its nearest untaken GT closer than dist_th ->
    (GT index per prediction or -1, its distance)."""
    pk, gi, dist = pairs
    sel = dist < dist_th
    match, best = [-1] * n, [np.inf] * n
    taken = bytearray(n_gt)
    last = -1
    for k, g, d in zip(pk[sel].tolist(), gi[sel].tolist(), dist[sel].tolist()):
        if k == last or taken[g]:  # k already matched, or g taken: k's next candidate
            continue
        taken[g] = 1
        match[k], best[k], last = g, d, k
    return np.array(match, np.int64), np.array(best, float)


def accumulate(data: dict, class_name: str, dist_th: float) -> dict:
    """The devkit's ``accumulate`` (greedy by score, nearest untaken GT) -> [101] metric arrays."""
    if data["npos"] == 0:
        return _no_predictions()
    g, p = data["g"], data["p"]
    match, best = _greedy(data["pairs"], p["n"], g["n"], dist_th)
    is_tp = match >= 0
    if not is_tp.any():
        return _no_predictions()
    mk = np.flatnonzero(is_tp)  # matched predictions in rank order
    mg = match[mk]
    period = np.pi if class_name == "barrier" else 2 * np.pi
    dv = p["vel"][mk] - g["vel"][mg]
    sa, sr = g["size"][mg], p["size"][mk]
    mn = np.minimum(sa, sr)
    inter = mn[:, 0] * mn[:, 1] * mn[:, 2]
    diff = (g["yaw"][mg] - p["yaw"][mk] + period / 2) % period - period / 2
    diff = np.where(diff > np.pi, diff - 2 * np.pi, diff)
    gattr, pattr = g["attr"], p["attr"]
    match_err = dict(
        trans_err=best[mk],
        vel_err=np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1]),
        scale_err=1 - inter / (sa[:, 0] * sa[:, 1] * sa[:, 2] + sr[:, 0] * sr[:, 1] * sr[:, 2] - inter),
        orient_err=np.abs(diff),
        attr_err=np.array([np.nan if gattr[j] == "" else 1 - float(gattr[j] == pattr[k])
                           for k, j in zip(mk.tolist(), mg.tolist())], dtype=float))
    fp = np.cumsum(~is_tp).astype(float)
    tp = np.cumsum(is_tp).astype(float)
    prec = tp / (fp + tp)
    rec = tp / float(data["npos"])
    conf = p["score"]
    rec_interp = np.linspace(0, 1, NELEM)
    out = dict(recall=rec_interp, precision=np.interp(rec_interp, rec, prec, right=0),
               confidence=np.interp(rec_interp, rec, conf, right=0))
    mconf = conf[mk]
    for k in TP_METRICS:
        tmp = _cummean(match_err[k])
        out[k] = np.interp(out["confidence"][::-1], mconf[::-1], tmp[::-1])[::-1]
    return out


def calc_ap(md: dict, min_recall: float, min_precision: float) -> float:
    prec = np.copy(md["precision"])[round(100 * min_recall) + 1:]
    prec -= min_precision
    prec[prec < 0] = 0
    return float(np.mean(prec)) / (1.0 - min_precision)


def calc_tp(md: dict, min_recall: float, name: str) -> float:
    first = round(100 * min_recall) + 1
    nz = np.nonzero(md["confidence"])[0]
    last = 0 if len(nz) == 0 else nz[-1]
    return 1.0 if last < first else float(np.mean(md[name][first:last + 1]))


def evaluate_detection(dataroot, version: str, split: str, results, tables: Tables | None = None,
                       source=None) -> dict:
    """The devkit's detection ``metrics_summary.json`` (same keys) for a results file path or dict."""
    t0 = time.time()
    cfg = CONFIG
    tables = tables or Tables(dataroot, version)
    data = results if isinstance(results, dict) else read_results(results)
    tokens = tables.split_sample_tokens(split)
    pred = parse_results(data, tokens, "detection", path=source if isinstance(results, dict) else str(results))
    if split not in ("train", "val", "test", "mini_train", "mini_val"):
        pred = {t: pred[t] for t in tokens}
    gt = tables.load_gt(tokens, "detection")
    pred = tables.filter_boxes(pred, cfg["class_range"])
    gt = tables.filter_boxes(gt, cfg["class_range"])
    label_aps, label_tp, mds = {}, {}, {}
    columns = split_by_class(gt, pred)
    for c in CLASS_NAMES:
        label_aps[c] = {}
        data_c = class_data(*columns[c], max(cfg["dist_ths"]))
        for th in cfg["dist_ths"]:
            mds[(c, th)] = accumulate(data_c, c, th)
            label_aps[c][th] = calc_ap(mds[(c, th)], cfg["min_recall"], cfg["min_precision"])
        label_tp[c] = {}
        for m in TP_METRICS:
            if (c == "traffic_cone" and m in ("attr_err", "vel_err", "orient_err")) or (
                    c == "barrier" and m in ("attr_err", "vel_err")):
                label_tp[c][m] = np.nan
            else:
                label_tp[c][m] = calc_tp(mds[(c, cfg["dist_th_tp"])], cfg["min_recall"], m)
    mean_dist_aps = {c: float(np.mean(list(d.values()))) for c, d in label_aps.items()}
    mean_ap = float(np.mean(list(mean_dist_aps.values())))
    tp_errors = {m: float(np.nanmean([label_tp[c][m] for c in CLASS_NAMES])) for m in TP_METRICS}
    tp_scores = {m: max(0.0, 1.0 - tp_errors[m]) for m in TP_METRICS}
    nds = float(cfg["mean_ap_weight"] * mean_ap + np.sum(list(tp_scores.values())))
    nds = nds / float(cfg["mean_ap_weight"] + len(tp_scores))
    summary = {"label_aps": label_aps, "mean_dist_aps": mean_dist_aps, "mean_ap": mean_ap,
               "label_tp_errors": label_tp, "tp_errors": tp_errors, "tp_scores": tp_scores, "nd_score": nds,
               "eval_time": time.time() - t0, "cfg": cfg, "meta": dict(data.get("meta") or {})}
    summary["_metric_data"] = {f"{c}:{th}": {k: v.tolist() for k, v in md.items()} for (c, th), md in mds.items()}
    return summary
