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


def _angle_diff(x, y, period):
    diff = (x - y + period / 2) % period - period / 2
    return diff - 2 * np.pi if diff > np.pi else diff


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
    q = np.array([b.rotation for b in boxes], dtype=float)
    return quaternion_yaw(q / np.linalg.norm(q, axis=-1, keepdims=True))


def class_data(gt: dict, pred: dict, class_name: str) -> dict:
    """What ``accumulate`` needs for one class, shared by its 4 distance thresholds."""
    gts = {tok: [b for b in bs if b.name == class_name] for tok, bs in gt.items()}
    npos = sum(len(v) for v in gts.values())
    plist = [b for bs in pred.values() for b in bs if b.name == class_name]
    confs = [b.score for b in plist]
    order = [i for (_, i) in sorted((v, i) for (i, v) in enumerate(confs))][::-1]
    plist = [plist[i] for i in order]
    dists = []  # per prediction (in rank order): xy distances to the GT of its sample, GT order
    gxy = {tok: np.array([g.translation[:2] for g in v], dtype=float).reshape(-1, 2) for tok, v in gts.items()}
    for p in plist:
        g = gxy[p.sample_token]
        dx, dy = g[:, 0] - p.translation[0], g[:, 1] - p.translation[1]
        dists.append(np.sqrt(dx * dx + dy * dy))
    return dict(npos=npos, gts=gts, plist=plist, dists=dists, pyaw=_yaws(plist),
                gyaw={tok: _yaws(v) for tok, v in gts.items()})


def accumulate(data: dict, class_name: str, dist_th: float) -> dict:
    """The devkit's ``accumulate`` (greedy by score, nearest untaken GT) -> [101] metric arrays."""
    if data["npos"] == 0:
        return _no_predictions()
    tp, conf, match = [], [], {k: [] for k in TP_METRICS + ("conf",)}
    taken = {tok: np.zeros(len(v), bool) for tok, v in data["gts"].items()}
    period = np.pi if class_name == "barrier" else 2 * np.pi
    for k, (p, d) in enumerate(zip(data["plist"], data["dists"])):
        tk = taken[p.sample_token]
        best = np.inf
        if len(d):
            dd = np.where(tk, np.inf, d)
            gi = int(np.argmin(dd))
            best = dd[gi]
        is_match = best < dist_th
        tp.append(1 if is_match else 0)
        conf.append(p.score)
        if is_match:
            tk[gi] = True
            g = data["gts"][p.sample_token][gi]
            match["trans_err"].append(best)
            dv = np.array(p.velocity) - np.array(g.velocity)
            match["vel_err"].append(np.sqrt(dv[0] * dv[0] + dv[1] * dv[1]))
            sa, sr = np.array(g.size), np.array(p.size)
            inter = np.prod(np.minimum(sa, sr))
            match["scale_err"].append(1 - inter / (np.prod(sa) + np.prod(sr) - inter))
            match["orient_err"].append(abs(_angle_diff(data["gyaw"][p.sample_token][gi], data["pyaw"][k], period)))
            match["attr_err"].append(1 - (np.nan if g.attribute_name == "" else float(g.attribute_name == p.attribute_name)))
            match["conf"].append(p.score)
    if not match["trans_err"]:
        return _no_predictions()
    fp = np.cumsum([1 - t for t in tp]).astype(float)
    tp = np.cumsum(tp).astype(float)
    prec = tp / (fp + tp)
    rec = tp / float(data["npos"])
    rec_interp = np.linspace(0, 1, NELEM)
    out = dict(recall=rec_interp, precision=np.interp(rec_interp, rec, prec, right=0),
               confidence=np.interp(rec_interp, rec, np.array(conf), right=0))
    for k in TP_METRICS:
        tmp = _cummean(np.array(match[k]))
        out[k] = np.interp(out["confidence"][::-1], np.array(match["conf"])[::-1], tmp[::-1])[::-1]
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
    for c in CLASS_NAMES:
        label_aps[c] = {}
        data_c = class_data(gt, pred, c)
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
