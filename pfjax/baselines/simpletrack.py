"""SimpleTrack-style tracker: two-stage association with BEV GIoU and the Kalman motion model.

Stage 1: detections scoring >= ``score_threshold`` (high) are matched to all predicted tracks
by Hungarian on BEV GIoU (match when GIoU > ``giou_threshold``, default -0.5, same class).
Stage 2: detections in [``low_threshold``, high) are matched only to tracks left unmatched
by stage 1; they update the track's Kalman state and keep it alive (its miss count resets) but
do not count as hits, and an unmatched low-score detection never starts a track. Unmatched
high-score detections start tracks. Output and death rules as ``KalmanTracker``.

``track_split`` filters detections below its own ``score_threshold`` before the tracker sees
them, so run SimpleTrack with ``track_split(..., score_threshold=low)``; ``__main__`` does.
"""
from __future__ import annotations

from pfjax.baselines.common import subset
from pfjax.baselines.kalman import KalmanTracker


class SimpleTracker(KalmanTracker):
    def __init__(self, score_threshold: float = 0.5, low_threshold: float = 0.1, giou_threshold: float = -0.5,
                 min_hits: int = 1, max_age: int = 2, **kw):
        super().__init__(metric="giou", threshold=giou_threshold, min_hits=min_hits, max_age=max_age, **kw)
        self.high, self.low = score_threshold, low_threshold

    def step(self, dets: dict, t: float) -> list:
        self.predict(t)
        high_mask = dets["score"] >= self.high
        high = subset(dets, high_mask)
        low = subset(dets, ~high_mask & (dets["score"] >= self.low))
        m1 = self.match(high, self.tracks)
        self.update(high, m1, hit=True)
        taken = {id(trk) for _, trk in m1}
        rest = [trk for trk in self.tracks if id(trk) not in taken]
        m2 = self.match(low, rest)
        self.update(low, m2, hit=False)
        used = {j for j, _ in m1}
        for j in range(len(high["score"])):
            if j not in used:
                self._new(high, j)
        return self.finish()
