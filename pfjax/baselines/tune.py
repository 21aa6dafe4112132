"""Score-threshold tuning of a baseline on a separate split (best AMOTA on that split)."""
from __future__ import annotations

DEFAULT_THRESHOLDS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)


def tune_threshold(name: str, dataroot, version: str, tune_split: str, detections, thresholds=DEFAULT_THRESHOLDS,
                   tables=None, **kw) -> tuple:
    """Grid over ``thresholds``; returns (best threshold, [(threshold, amota, ids)]).

    Ties keep the lowest threshold. ``detections`` must cover the tuning split's samples.
    """
    from pfjax.baselines import run_baseline
    from pfjax.baselines.common import load_detections
    from pfjax.eval.gt import Tables
    from pfjax.eval.tracking import evaluate_tracking
    tables = tables or Tables(dataroot, version)
    dets = {"meta": {}, "results": load_detections(detections)}
    table, best, best_amota = [], None, -1.0
    for th in thresholds:
        res = run_baseline(name, dataroot, version, tune_split, dets, score_threshold=float(th), tables=tables, **kw)
        s = evaluate_tracking(dataroot, version, tune_split, res, tables=tables)
        table.append((float(th), float(s["amota"]), float(s["ids"])))
        if s["amota"] > best_amota:
            best, best_amota = float(th), float(s["amota"])
    return best, table
