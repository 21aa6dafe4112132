"""BEV rotated-box geometry in NumPy: polygons, Sutherland-Hodgman clipping, convex hull, IoU/GIoU.

A box here is ``(x, y, z, yaw, w, l, h)`` (nuScenes size order w, l, h; ``l`` along the heading).
"""
from __future__ import annotations

import numpy as np


def bev_corners(x, y, yaw, w, l) -> np.ndarray:
    """(4, 2) counter-clockwise BEV corners of a rotated rectangle."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[l / 2, w / 2], [-l / 2, w / 2], [-l / 2, -w / 2], [l / 2, -w / 2]], dtype=float)
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([x, y], dtype=float)


def polygon_area(p: np.ndarray) -> float:
    """Signed shoelace area (positive for counter-clockwise)."""
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def clip_polygon(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: ``subject`` clipped by the convex counter-clockwise polygon ``clip``."""
    out = [tuple(p) for p in subject]
    n = len(clip)
    for i in range(n):
        if not out:
            break
        a, b = clip[i], clip[(i + 1) % n]
        ex, ey = b[0] - a[0], b[1] - a[1]

        def side(p):  # > 0 inside (left of a->b)
            return ex * (p[1] - a[1]) - ey * (p[0] - a[0])

        inp, out = out, []
        for j in range(len(inp)):
            cur, prev = inp[j], inp[j - 1]
            sc, sp = side(cur), side(prev)
            if sc >= 0:
                if sp < 0:
                    t = sp / (sp - sc)
                    out.append((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])))
                out.append(cur)
            elif sp >= 0:
                t = sp / (sp - sc)
                out.append((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])))
    return np.array(out, dtype=float).reshape(-1, 2)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain; counter-clockwise hull vertices."""
    pts = sorted(set(map(tuple, np.asarray(points, dtype=float))))
    if len(pts) <= 2:
        return np.array(pts, dtype=float).reshape(-1, 2)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def _bev(box):
    return bev_corners(box[0], box[1], box[3], box[4], box[5])


def bev_giou(a, b) -> float:
    """BEV generalised IoU of two boxes (x, y, z, yaw, w, l, h): IoU - (C - U) / C."""
    pa, pb = _bev(a), _bev(b)
    inter = max(polygon_area(clip_polygon(pa, pb)), 0.0)
    area_a, area_b = a[4] * a[5], b[4] * b[5]
    union = area_a + area_b - inter
    hull = polygon_area(convex_hull(np.concatenate([pa, pb])))
    iou = inter / union if union > 0 else 0.0
    return float(iou - (hull - union) / hull) if hull > 0 else float(iou)


def iou_3d(a, b) -> float:
    """3-D IoU of two yaw-rotated boxes (BEV intersection x z overlap)."""
    inter_bev = max(polygon_area(clip_polygon(_bev(a), _bev(b))), 0.0)
    if inter_bev <= 0:
        return 0.0
    za0, za1 = a[2] - a[6] / 2, a[2] + a[6] / 2
    zb0, zb1 = b[2] - b[6] / 2, b[2] + b[6] / 2
    inter = inter_bev * max(0.0, min(za1, zb1) - max(za0, zb0))
    union = a[4] * a[5] * a[6] + b[4] * b[5] * b[6] - inter
    return float(inter / union) if union > 0 else 0.0


def pairwise(fn, boxes_a: np.ndarray, boxes_b: np.ndarray, gate: float = 20.0, fill: float = 0.0,
             mask=None) -> np.ndarray:
    """[N, M] of ``fn`` over box pairs; pairs whose centres are more than ``gate`` m apart, or
    where ``mask`` [N, M] (optional) is False, get ``fill`` (``fn`` is not called for them)."""
    out = np.full((len(boxes_a), len(boxes_b)), fill, dtype=float)
    if out.size == 0:
        return out
    a, b = np.asarray(boxes_a, dtype=float), np.asarray(boxes_b, dtype=float)
    near = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1]) <= gate
    if mask is not None:
        near &= np.asarray(mask, dtype=bool)
    for i, j in zip(*np.nonzero(near)):
        out[i, j] = fn(a[i], b[j])
    return out
