"""Tracking-by-detection baselines on a detection results file (docs/METHOD.md §8, issue 6 item 3).

    from pfjax.baselines import run_baseline
    results = run_baseline("kalman", dataroot, version, "val", "det.json", score_threshold=0.3)

Trackers: ``kalman`` (AB3DMOT-style, ``kalman.KalmanTracker``), ``greedy`` (CenterPoint-style,
``greedy.GreedyTracker``), ``simpletrack`` (SimpleTrack-style, ``simpletrack.SimpleTracker``).
Score thresholds are tuned with ``tune.tune_threshold``; CLI: ``python -m pfjax.baselines``.
"""
from __future__ import annotations

TRACKERS = ("kalman", "greedy", "simpletrack")


def make_factory(name: str, score_threshold: float = 0.0, **kw):
    """(factory returning a fresh tracker, threshold for ``track_split``'s detection filter)."""
    if name == "kalman":
        from pfjax.baselines.kalman import KalmanTracker
        return (lambda: KalmanTracker(**kw)), score_threshold
    if name == "greedy":
        from pfjax.baselines.greedy import GreedyTracker
        return (lambda: GreedyTracker(**kw)), score_threshold
    if name == "simpletrack":
        from pfjax.baselines.simpletrack import SimpleTracker
        low = min(kw.pop("low_threshold", 0.1), score_threshold)
        return (lambda: SimpleTracker(score_threshold=score_threshold, low_threshold=low, **kw)), low
    raise ValueError(f"unknown tracker {name!r} (choose from {', '.join(TRACKERS)})")


def run_baseline(name: str, dataroot, version: str, split: str, detections, score_threshold: float = 0.0,
                 tables=None, **kw) -> dict:
    """Tracking results dict of tracker ``name`` on ``split`` from a detection results path/dict."""
    from pfjax.baselines.common import track_split
    from pfjax.eval.gt import Tables
    tables = tables or Tables(dataroot, version)
    factory, filt = make_factory(name, score_threshold, **kw)
    meta = {"tracker": name, "score_threshold": score_threshold}
    return track_split(factory, tables, split, detections, filt, meta=meta)
