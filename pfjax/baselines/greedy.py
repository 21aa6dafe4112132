"""CenterPoint-style tracker: greedy closest-distance association with detection velocities.

Each detection is moved back in time by its own velocity (``centre - velocity * dt``) and
matched greedily (detections in descending score order, each to its closest free track of the
same class) when within the class's ``CLS_VELOCITY_ERROR`` distance (CenterPoint's
``NUSCENE_CLS_VELOCITY_ERROR``). A matched track takes the detection's box, velocity and score;
an unmatched track is carried forward by its last velocity for up to ``max_age`` frames and
is not output while carried; unmatched detections start new tracks (output at once).
"""
from __future__ import annotations

import numpy as np

from pfjax.baselines.common import CLS_VELOCITY_ERROR


def greedy_assignment(dist: np.ndarray):
    """CenterPoint's ``greedy_assignment``: rows in order, each takes its closest free column (< 1e16)."""
    pairs = []
    if dist.size == 0:
        return pairs
    dist = dist.copy()
    for i in range(dist.shape[0]):
        j = int(dist[i].argmin())
        if dist[i, j] < 1e16:
            dist[:, j] = 1e18
            pairs.append((i, j))
    return pairs


class GreedyTracker:
    """CenterPoint's ``PubTracker.step_centertrack`` on one scene."""

    def __init__(self, max_age: int = 3, thresholds: dict | None = None, dt0: float = 0.5):
        self.max_age, self.dt0 = max_age, dt0
        self.thresholds = dict(CLS_VELOCITY_ERROR, **(thresholds or {}))
        self.reset()

    def reset(self):
        self.tracks, self.next_id, self.t = [], 0, None

    def step(self, dets: dict, t: float) -> list:
        dt = self.dt0 if self.t is None else t - self.t
        self.t = t
        order = np.argsort(-dets["score"], kind="stable")
        box, vel, score, name = (dets[k][order] for k in ("box", "vel", "score", "name"))
        n, m = len(score), len(self.tracks)
        back = box[:, :2] - vel * dt
        if m and n:
            ct = np.array([trk["ct"] for trk in self.tracks])
            dist = np.sqrt(((back[:, None, :] - ct[None, :, :]) ** 2).sum(-1))
            lim = np.array([self.thresholds[c] for c in name])[:, None]
            same = name[:, None] == np.array([trk["name"] for trk in self.tracks])[None, :]
            dist = dist + ((dist > lim) | ~same) * 1e18
            pairs = greedy_assignment(dist)
        else:
            pairs = []
        det_to_trk = dict(pairs)
        new_tracks = []
        for i in range(n):
            if i in det_to_trk:
                tid, age = self.tracks[det_to_trk[i]]["id"], self.tracks[det_to_trk[i]]["age"]
            else:
                tid, age = self.next_id, 1
                self.next_id += 1
            new_tracks.append({"id": tid, "box": box[i].copy(), "vel": vel[i].copy(), "score": float(score[i]),
                               "name": name[i], "ct": box[i, :2].copy(), "age": age, "active": True, "misses": 0})
        out = [dict(trk) for trk in new_tracks]
        used = set(det_to_trk.values())
        for j, trk in enumerate(self.tracks):
            if j in used or trk["misses"] >= self.max_age:
                continue
            trk = dict(trk, misses=trk["misses"] + 1, active=False)
            trk["ct"] = trk["ct"] + trk["vel"] * dt
            trk["box"] = trk["box"].copy()
            trk["box"][:2] = trk["ct"]
            new_tracks.append(trk)
        self.tracks = new_tracks
        return out
