"""The road a synthetic scene happens on: a curving centreline with a fixed cross-section.

Positions on the road are given in road coordinates (s, d): arc length s along the
centreline (metres) and lateral offset d (metres, positive = left of the driving direction
of +s). Traffic drives on the right: lanes 0/1 (d < 0) travel towards +s, lanes 2/3
(d > 0) towards -s. Cross-section, by |d|:

    0 - 7      four 3.5 m lanes (two per direction)
    7 - 9.5    parking strip (parked vehicles, cones, barriers)
    9.55-9.85  optional walls / fences (occluders)
    10 - 13    sidewalk (pedestrians, parked bicycles)
    >= 14      buildings (occluders)
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

LANE_WIDTH = 3.5
ROAD_HALF = 7.0
PARKING_OUT = 9.5
WALL_D = 9.7
SIDEWALK = (10.0, 13.0)
BUILDING_D = 14.0
# lane index -> (lateral offset d, travel direction along s)
LANES = ((-1.75, 1), (-5.25, 1), (1.75, -1), (5.25, -1))
DS = 0.5  # centreline sampling step (m)


@dataclass
class Road:
    xy: np.ndarray       # [S, 2] global centreline points, one every DS metres
    heading: np.ndarray  # [S] heading of +s (rad)
    kappa: np.ndarray    # [S] curvature (1/m)

    @property
    def length(self) -> float:
        return (len(self.xy) - 1) * DS

    def frame(self, s, d):
        """Road coordinates (s, d) (broadcastable arrays) -> global x, y and heading of +s.

        Beyond either end the road is extended straight.
        """
        s = np.asarray(s, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        i = np.clip(s / DS, 0, len(self.xy) - 1.000001)
        i0 = np.floor(i).astype(np.int64)
        f = i - i0
        h0, h1 = self.heading[i0], self.heading[i0 + 1]
        heading = h0 + f * (h1 - h0)
        base = self.xy[i0] * (1 - f)[..., None] + self.xy[i0 + 1] * f[..., None]
        extra = s - np.clip(s, 0, self.length)  # straight extension beyond the ends
        tangent = np.stack([np.cos(heading), np.sin(heading)], -1)
        normal = np.stack([-np.sin(heading), np.cos(heading)], -1)
        p = base + tangent * extra[..., None] + normal * d[..., None]
        return p[..., 0], p[..., 1], heading

    def max_curvature(self, s0, s1) -> float:
        i0, i1 = int(np.clip(s0 / DS, 0, len(self.xy) - 1)), int(np.clip(s1 / DS, 0, len(self.xy) - 1))
        return float(np.abs(self.kappa[min(i0, i1):max(i0, i1) + 1]).max(initial=0.0))


def build_road(rng: np.random.Generator, length: float, curviness: float = 1.0) -> Road:
    """Random smooth road: straight pieces and arcs (radius 30-150 m), heading kept within +-100 deg."""
    n = int(length / DS) + 1
    kappa = np.zeros(n)
    i, heading = 0, 0.0
    while i < n:
        seg = int(rng.uniform(30, 110) / DS)
        if rng.random() < 0.55 * curviness:
            radius = rng.uniform(30, 150)
            sign = rng.choice([-1.0, 1.0])
            if abs(heading) > np.radians(50):
                sign = -np.sign(heading)
            turn = min(seg * DS / radius, np.radians(80))
            seg = max(int(turn * radius / DS), 1)
            kappa[i:i + seg] = sign / radius
            heading += sign * seg * DS / radius
        i += seg
    kernel = np.ones(int(15 / DS)) / int(15 / DS)  # 15 m clothoid-like transitions
    kappa = np.convolve(kappa, kernel, mode="same")
    heading = np.concatenate([[0.0], np.cumsum(kappa[:-1] * DS)]) + rng.uniform(-np.pi, np.pi)
    step = np.stack([np.cos(heading), np.sin(heading)], -1) * DS
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(step[:-1], axis=0)])
    return Road(xy=xy, heading=heading, kappa=kappa)


def place_road(road: Road, rng: np.random.Generator, margin: float = 80.0) -> tuple[Road, tuple[int, int]]:
    """Shift the road to positive global coordinates (nuScenes-like) and size its map.

    Returns the shifted road and the map size (width, height) in 0.1 m pixels, the map
    origin being global (0, 0).
    """
    lo = road.xy.min(0)
    offset = margin - lo + rng.uniform(0, 200, size=2).round(1)
    xy = road.xy + offset
    hi = xy.max(0) + margin
    return Road(xy=xy, heading=road.heading, kappa=road.kappa), (int(np.ceil(hi[0] * 10)), int(np.ceil(hi[1] * 10)))


def strip_quads(road: Road, s0: float, s1: float, d0: float, d1: float, step: float, dash: float | None = None):
    """Ground quads [Q, 4, 3] (z = 0) covering s in [s0, s1], d in [d0, d1], `step` metres long.

    With ``dash`` only the first ``dash`` metres of every step are kept (dashed markings).
    """
    a = np.arange(s0, s1, step)
    b = a + (dash if dash is not None else step)
    pts = []
    for s, d in ((a, d0), (a, d1), (b, d1), (b, d0)):
        x, y, _ = road.frame(s, np.full_like(s, d))
        pts.append(np.stack([x, y, np.zeros_like(x)], -1))
    return np.stack(pts, axis=1)


def drivable_mask(road: Road, size: tuple[int, int]) -> np.ndarray:
    """uint8 [H, W] map mask (255 = drivable, road and parking strip), 0.1 m per pixel.

    Pixel (row, col) covers global x = col / 10, y = (H - row) / 10, like the devkit's MapMask.
    """
    w, h = size
    mask = np.zeros((h, w), np.uint8)
    quads = strip_quads(road, -30.0, road.length + 30.0, -PARKING_OUT, PARKING_OUT, 2.0)
    px = np.stack([quads[..., 0] * 10, h - quads[..., 1] * 10], -1)
    cv2.fillPoly(mask, list(np.round(px).astype(np.int32)), 255)
    return mask
