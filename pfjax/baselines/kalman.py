"""AB3DMOT-style tracker: 3-D constant-velocity Kalman filter + Hungarian association.

State ``[x, y, z, yaw, w, l, h, vx, vy, vz]`` (velocities in m/s, real time steps), measurement
``[x, y, z, yaw, w, l, h]``. Noise as AB3DMOT (P0 = 10 I with 1e4 on velocities, Q = I with
0.01 on velocities, R = I). Association per class by Hungarian on 3-D IoU (``metric="iou"``,
match when IoU > ``threshold``, default 0.01) or centre distance (``metric="dist"``, match
when distance < the class's CenterPoint threshold). Birth: every unmatched detection starts
a track, shown once it has ``min_hits`` hits (or in the first ``min_hits`` frames of a scene);
death after more than ``max_age`` consecutive misses. Unlike AB3DMOT, a new track's velocity
is initialised from the detection's velocity when ``use_det_velocity`` (nuScenes detections
carry one), with variance ``vel_var0``.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from pfjax.baselines.boxes import iou_3d, pairwise
from pfjax.baselines.common import CLS_VELOCITY_ERROR

DIM_X, DIM_Z = 10, 7
H = np.eye(DIM_Z, DIM_X)


def wrap(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def transition(dt: float) -> np.ndarray:
    f = np.eye(DIM_X)
    f[0, 7] = f[1, 8] = f[2, 9] = dt
    return f


class KalmanBox:
    """One box's constant-velocity Kalman filter (float64)."""

    def __init__(self, box, vel=None, p0: float = 10.0, vel_var0: float = 1e4, q: float = 1.0, q_vel: float = 0.01,
                 r: float = 1.0):
        self.x = np.zeros(DIM_X)
        self.x[:7] = np.asarray(box, dtype=float)
        self.P = np.eye(DIM_X) * p0
        if vel is not None:
            self.x[7:9] = np.asarray(vel, dtype=float)[:2]
        self.P[7:, 7:] = np.eye(3) * vel_var0
        self.Q = np.eye(DIM_X) * q
        self.Q[7:, 7:] *= q_vel
        self.R = np.eye(DIM_Z) * r

    def predict(self, dt: float) -> np.ndarray:
        f = transition(dt)
        self.x = f @ self.x
        self.x[3] = wrap(self.x[3])
        self.P = f @ self.P @ f.T + self.Q
        return self.x

    def update(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=float).copy()
        d = wrap(z[3] - self.x[3])
        if abs(d) > np.pi / 2:  # AB3DMOT: a detection facing backwards is the same box turned round
            z[3] = z[3] + np.pi
            d = wrap(z[3] - self.x[3])
        y = z - H @ self.x
        y[3] = d
        s = H @ self.P @ H.T + self.R
        k = self.P @ H.T @ np.linalg.inv(s)
        self.x = self.x + k @ y
        self.x[3] = wrap(self.x[3])
        self.P = (np.eye(DIM_X) - k @ H) @ self.P
        return self.x

    @property
    def box(self):
        return self.x[:7].copy()

    @property
    def vel(self):
        return self.x[7:9].copy()


def hungarian(affinity: np.ndarray, valid: np.ndarray):
    """Matched (row, col) pairs maximising affinity over ``valid`` pairs only."""
    if affinity.size == 0 or not valid.any():
        return []
    cost = np.where(valid, -affinity, 1e6)
    rows, cols = linear_sum_assignment(cost)
    return [(r, c) for r, c in zip(rows, cols) if valid[r, c]]


def affinity(metric: str, det_boxes, trk_boxes, det_names, trk_names, threshold=None):
    """(affinity [N, M], valid [N, M]) for 'iou' (3-D IoU), 'giou' (BEV GIoU) or 'dist' (-distance)."""
    same = np.asarray(det_names)[:, None] == np.asarray(trk_names)[None, :]
    if metric == "dist":
        d = np.hypot(det_boxes[:, None, 0] - trk_boxes[None, :, 0], det_boxes[:, None, 1] - trk_boxes[None, :, 1])
        lim = np.array([CLS_VELOCITY_ERROR[n] for n in det_names])[:, None] if threshold is None else threshold
        return -d, same & (d < lim)
    # Only same-class pairs can match, so only they are computed (pure speed: the others' values
    # are never read); for IoU also only pairs whose BEV circumcircles meet (else IoU is 0 = fill).
    if metric == "iou":
        r_d, r_t = np.hypot(det_boxes[:, 4], det_boxes[:, 5]) / 2, np.hypot(trk_boxes[:, 4], trk_boxes[:, 5]) / 2
        d = np.hypot(det_boxes[:, None, 0] - trk_boxes[None, :, 0], det_boxes[:, None, 1] - trk_boxes[None, :, 1])
        a = pairwise(iou_3d, det_boxes, trk_boxes, fill=0.0, mask=same & (d <= r_d[:, None] + r_t[None, :] + 1e-6))
        return a, same & (a > (0.01 if threshold is None else threshold))
    if metric == "giou":
        from pfjax.baselines.boxes import bev_giou
        a = pairwise(bev_giou, det_boxes, trk_boxes, fill=-1.0, mask=same)
        return a, same & (a > (-0.5 if threshold is None else threshold))
    raise ValueError(f"unknown metric {metric!r}")


class Track:
    def __init__(self, tid, kf: KalmanBox, name, score):
        self.id, self.kf, self.name, self.score = tid, kf, name, score
        self.hits, self.misses, self.updated = 1, 0, True

    def out(self) -> dict:
        return {"id": self.id, "box": self.kf.box, "vel": self.kf.vel, "score": self.score, "name": self.name}


class KalmanTracker:
    """AB3DMOT-style multi-object tracker (see module docstring)."""

    def __init__(self, metric: str = "iou", threshold: float | None = None, min_hits: int = 1, max_age: int = 2,
                 use_det_velocity: bool = True, vel_var0: float = 10.0, dt0: float = 0.5):
        self.metric, self.threshold, self.min_hits, self.max_age = metric, threshold, min_hits, max_age
        self.use_det_velocity, self.vel_var0, self.dt0 = use_det_velocity, vel_var0, dt0
        self.reset()

    def reset(self):
        self.tracks, self.next_id, self.frame, self.t = [], 0, 0, None

    def _new(self, dets, j):
        vel = dets["vel"][j] if self.use_det_velocity else None
        kf = KalmanBox(dets["box"][j], vel, vel_var0=self.vel_var0 if self.use_det_velocity else 1e4)
        self.tracks.append(Track(self.next_id, kf, dets["name"][j], float(dets["score"][j])))
        self.next_id += 1

    def predict(self, t: float):
        dt = self.dt0 if self.t is None else t - self.t
        self.t = t
        for trk in self.tracks:
            trk.kf.predict(dt)
            trk.updated = False

    def match(self, dets, tracks, metric=None, threshold=None):
        """Hungarian matches (det index, track) of ``dets`` against ``tracks``."""
        if not len(dets["score"]) or not tracks:
            return []
        a, valid = affinity(metric or self.metric, dets["box"], np.array([t.kf.box for t in tracks]), dets["name"],
                            [t.name for t in tracks], self.threshold if threshold is None else threshold)
        return [(j, tracks[i]) for j, i in hungarian(a, valid)]

    def update(self, dets, matches, hit: bool = True):
        for j, trk in matches:
            trk.kf.update(dets["box"][j])
            trk.score, trk.misses, trk.updated = float(dets["score"][j]), 0, True
            trk.hits += int(hit)

    def finish(self) -> list:
        for trk in self.tracks:
            if not trk.updated:
                trk.misses += 1
        self.tracks = [t for t in self.tracks if t.misses <= self.max_age]
        out = [t.out() for t in self.tracks if t.updated and (t.hits >= self.min_hits or self.frame < self.min_hits)]
        self.frame += 1
        return out

    def step(self, dets: dict, t: float) -> list:
        self.predict(t)
        matches = self.match(dets, self.tracks)
        self.update(dets, matches)
        used = {j for j, _ in matches}
        for j in range(len(dets["score"])):
            if j not in used:
                self._new(dets, j)
        return self.finish()
