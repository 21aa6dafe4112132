"""CenterPoint-style tracker: greedy closest-distance association with detection velocities.

Each detection is moved back in time by its own velocity (``centre - velocity * dt``) and
matched greedily (detections in descending score order, each to its closest free track of the
same class) when within the class's ``CLS_VELOCITY_ERROR`` distance (CenterPoint's
``NUSCENE_CLS_VELOCITY_ERROR``). A matched track takes the detection's box, velocity and score;
unmatched detections start new tracks (output at once). An unmatched track is carried forward,
not output, and moved each frame by the offset stored at its last detection (velocity x that
frame's time step, CenterPoint's ``tracking`` field; at the 2 Hz keyframe rate the same as velocity
x the current step). ``max_age`` means what CenterPoint's means: a track has age 1 on the frame it
is matched and +1 per missed frame, and is kept while its age is below ``max_age``, so it survives
``max_age - 1`` missed frames (max_age 3: two).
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
                tid = self.tracks[det_to_trk[i]]["id"]
            else:
                tid = self.next_id
                self.next_id += 1
            new_tracks.append({"id": tid, "box": box[i].copy(), "vel": vel[i].copy(), "score": float(score[i]),
                               "name": name[i], "ct": box[i, :2].copy(), "offset": vel[i] * dt, "age": 1,
                               "active": True})
        out = [dict(trk) for trk in new_tracks]
        used = set(det_to_trk.values())
        for j, trk in enumerate(self.tracks):
            if j in used or trk["age"] >= self.max_age:
                continue
            trk = dict(trk, age=trk["age"] + 1, active=False)
            trk["ct"] = trk["ct"] + trk["offset"]
            trk["box"] = trk["box"].copy()
            trk["box"][:2] = trk["ct"]
            new_tracks.append(trk)
        self.tracks = new_tracks
        return out
