"""What happens in one synthetic scene: road, ego drive, traffic, pedestrians, clutter, occluders.

``build_scene(seed, split, index, samples, difficulty)`` is a pure function of its
arguments (its own ``np.random.default_rng`` stream), so a scene can be rebuilt exactly,
e.g. to render its instance-id maps again (``pfjax.world.render_ids``).

Vehicles (ego included) follow their lanes with the Intelligent Driver Model: they keep
gaps, accelerate and brake, and queue at red traffic lights; some change lanes where the
target lane stays clear; they turn with the road's curves; pedestrians walk and stop on
the sidewalks and cross at the lights; trucks may tow trailers; parked vehicles, barriers,
cones and parked bicycles stand at the kerb. Walls between the parking strip and the
sidewalk, and buildings along the road, occlude what is behind them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pfjax.classes import CLASS_RANGE, category_to_detection_name
from pfjax.world import road as R
from pfjax.world.cameras import make_rig

FRAME_DT = 0.5  # keyframes at 2 Hz
# nuScenes mean sizes (w, l, h) of the categories the world spawns.
SIZES = {
    "vehicle.car": (1.95, 4.62, 1.73), "vehicle.truck": (2.51, 6.93, 2.84),
    "vehicle.bus.rigid": (2.94, 11.19, 3.47), "vehicle.trailer": (2.90, 12.28, 3.87),
    "vehicle.motorcycle": (0.77, 2.11, 1.47), "vehicle.bicycle": (0.61, 1.70, 1.30),
    "human.pedestrian.adult": (0.67, 0.73, 1.77), "movable_object.barrier": (2.53, 0.50, 0.98),
    "movable_object.trafficcone": (0.41, 0.41, 1.07), "vehicle.construction": (2.85, 6.37, 3.19),
}


@dataclass(frozen=True)
class Tier:
    """A difficulty tier. ``default`` and ``hard`` use only the first four fields (their worlds
    stay byte-identical across versions); the rest make detection easier in ``easy`` while the
    tracking problem (traffic, walkers, crossings, occlusion, ego turns and stops) stays."""
    density: float                     # object density (traffic gaps, walkers, parked cars)
    occluders: float                   # wall / building density
    annotation_range: float            # m: objects annotated within this distance of the ego
    haze: float                        # m: haze distance (inf: none)
    class_colours: bool = False        # one colour family per class (CLASS_COLOURS): class readable from colour
    front_marks: bool = False          # a bright panel on every object's front face, a dark one on its back
    class_range_only: bool = False     # objects drawn only within their class's evaluation range of the ego
    building_height: tuple = (5.0, 25.0)
    building_presence: float = 0.9
    contrast: bool = False             # darker road, brighter sidewalk


DIFFICULTY = {
    "easy": Tier(0.9, 0.5, 50.0, np.inf, class_colours=True, front_marks=True, class_range_only=True,
                 building_height=(3.0, 7.0), building_presence=0.6, contrast=True),
    "default": Tier(1.0, 1.0, 60.0, 350.0),
    "hard": Tier(1.5, 1.6, 70.0, 130.0),
}
PALETTE = {  # BGR base colours
    "vehicle.car": [(230, 230, 230), (185, 185, 190), (35, 35, 38), (40, 40, 175), (150, 75, 30),
                    (105, 105, 110), (60, 110, 60), (40, 160, 210), (90, 60, 120)],
    "vehicle.truck": [(225, 225, 225), (30, 120, 230), (40, 200, 230), (120, 90, 60)],
    "vehicle.bus.rigid": [(40, 40, 190), (170, 110, 40), (60, 140, 60), (220, 220, 220)],
    "vehicle.trailer": [(210, 210, 210), (150, 150, 150), (60, 90, 160)],
    "vehicle.motorcycle": [(30, 30, 30), (40, 40, 170), (160, 80, 40)],
    "vehicle.bicycle": [(40, 40, 40), (50, 120, 200), (60, 160, 60)],
    "human.pedestrian.adult": [(50, 50, 170), (170, 90, 40), (60, 150, 60), (200, 200, 200), (40, 40, 40),
                               (40, 170, 220), (130, 60, 130)],
    "movable_object.barrier": [(40, 110, 240), (230, 230, 230)],
    "movable_object.trafficcone": [(30, 110, 250)],
    "vehicle.construction": [(20, 170, 240), (30, 120, 230), (40, 200, 220)],
}
# easy tier: one saturated colour family per class (BGR), none of them road, sidewalk or ground grey.
CLASS_COLOURS = {
    "vehicle.car": [(200, 90, 30), (230, 130, 60), (170, 60, 20)],                 # blue
    "vehicle.truck": [(30, 70, 130), (40, 90, 150)],                               # brown
    "vehicle.bus.rigid": [(40, 40, 210), (60, 50, 230)],                           # red
    "vehicle.trailer": [(120, 30, 60), (135, 40, 75)],                             # dark purple
    "vehicle.motorcycle": [(210, 200, 40), (230, 220, 60)],                        # cyan
    "vehicle.bicycle": [(50, 180, 60), (70, 200, 80)],                             # green
    "human.pedestrian.adult": [(200, 40, 255), (215, 70, 255)],                    # pink
    "movable_object.barrier": [(235, 235, 235)],                                   # white
    "movable_object.trafficcone": [(30, 110, 250)],                                # orange
    "vehicle.construction": [(20, 200, 230)],                                      # yellow
}


@dataclass
class Scene:
    name: str
    split: str
    index: int
    seed: int
    difficulty: str
    times: np.ndarray            # [T] seconds since the first keyframe
    ego_xy: np.ndarray           # [T, 2] ego (rear axle) position, global
    ego_yaw: np.ndarray          # [T]
    category: list               # [N] nuScenes category names
    wlh: np.ndarray              # [N, 3]
    color: np.ndarray            # [N, 3] BGR
    center: np.ndarray           # [T, N, 3] global gravity centre
    yaw: np.ndarray              # [T, N]
    attribute: np.ndarray        # [T, N] attribute name ('' for none)
    occ_center: np.ndarray       # [M, 3] static occluders (walls, buildings), not annotated
    occ_wlh: np.ndarray          # [M, 3]
    occ_yaw: np.ndarray          # [M]
    occ_color: np.ndarray        # [M, 3]
    road: R.Road
    map_size: tuple
    rig: dict = field(default_factory=dict)
    style: dict = field(default_factory=dict)
    annotation_range: float = 60.0
    resolution: tuple = (800, 450)  # the written image size the rig's intrinsics are for
    draw_range: np.ndarray | None = None  # [N] m: object drawn only within this distance of the ego (None: always)


class _Agents:
    """Accumulates agents in road coordinates: s, d, yaw relative to the road heading [T] each."""

    def __init__(self, rng, T, palette=PALETTE):
        self.rng, self.T, self.rows, self.palette = rng, T, [], palette

    def add(self, category, s, d, rel_yaw, attr, wlh=None):
        T = self.T
        base = np.asarray(SIZES[category])
        wlh = base * self.rng.uniform(0.9, 1.1, 3) if wlh is None else np.asarray(wlh)
        colours = self.palette[category]
        c = np.asarray(colours[self.rng.integers(len(colours))], float) * self.rng.uniform(0.85, 1.12)
        c = np.clip(c + self.rng.normal(0, 8, 3), 0, 255)
        arr = lambda v, dt=float: np.broadcast_to(np.asarray(v, dtype=dt), (T,)).copy()
        self.rows.append((category, wlh, c, arr(s), arr(d), arr(rel_yaw), arr(attr, object)))


def _idm_traffic(rng, agents, T, s_ego0, s_hi, density, lights):
    """Lane traffic with the Intelligent Driver Model; returns the ego's centre s [T]."""
    dt, sub = 0.1, 5
    ego_s, lanes_out = None, []
    for lane, (d_lane, direction) in enumerate(R.LANES):
        lo, hi = ((s_ego0 - 120, s_ego0 + 260) if direction > 0 else (s_ego0 - 60, s_hi))
        members, cursor = [], lo
        while cursor < hi:
            r = rng.random()
            if lane in (1, 3) and r < 0.08:
                cats = ["vehicle.bicycle"]
            elif r < 0.13:
                cats = ["vehicle.motorcycle"]
            elif r < 0.22:
                cats = ["vehicle.truck"] + (["vehicle.trailer"] if rng.random() < 0.35 else [])
            elif r < 0.28:
                cats = ["vehicle.bus.rigid"]
            else:
                cats = ["vehicle.car"]
            wl = [np.asarray(SIZES[c]) * rng.uniform(0.9, 1.1, 3) for c in cats]
            length = sum(w[1] for w in wl) + 1.0 * (len(cats) - 1)
            vbase = {"vehicle.bicycle": (3.5, 6), "vehicle.motorcycle": (9, 15), "vehicle.truck": (7, 11),
                     "vehicle.bus.rigid": (6, 10)}.get(cats[0], (8, 14))
            members.append(dict(cats=cats, wlh=wl, length=length, u=direction * (cursor + length / 2),
                                v0=rng.uniform(*vbase), ego=False))
            cursor += length + 6.0 + rng.exponential(32.0 / density)
        if lane == 0:  # the ego drives lane 0
            members = [m for m in members if abs(m["u"] - s_ego0) > m["length"] / 2 + 9]
            members.append(dict(cats=[], wlh=[], length=4.6, u=s_ego0, v0=rng.uniform(7, 12), ego=True))
        members.sort(key=lambda m: -m["u"])
        u = np.array([m["u"] for m in members])
        ln = np.array([m["length"] for m in members])
        v0 = np.array([m["v0"] for m in members])
        v = v0 * rng.uniform(0.3, 0.9, len(members))
        period, phase = rng.uniform(6, 20, len(members)), rng.uniform(0, 2 * np.pi, len(members))
        stops = [(direction * (sl - 1.0) if direction > 0 else -(sl + 10.0), t0, t1) for sl, t0, t1 in lights]
        out_u = np.zeros((T, len(members)))
        out_v = np.zeros((T, len(members)))
        for step in range((T - 1) * sub + 1):
            t = step * dt
            if step % sub == 0:
                out_u[step // sub], out_v[step // sub] = u, v
            gap = np.full(len(u), np.inf)
            lead_v = v.copy()
            gap[1:] = (u[:-1] - ln[:-1] / 2) - (u[1:] + ln[1:] / 2)
            lead_v[1:] = v[:-1]
            for u_stop, t0, t1 in stops:
                if t0 <= t < t1:
                    gl = u_stop - (u + ln / 2)
                    obey = (gl > 0) & (v * v / (2 * np.maximum(gl, 1e-3)) < 5.0) & (gl < gap)
                    gap = np.where(obey, gl, gap)
                    lead_v = np.where(obey, 0.0, lead_v)
            vdes = v0 * (1 + 0.2 * np.sin(2 * np.pi * t / period + phase))
            s_star = 2.0 + v * 1.3 + v * (v - lead_v) / (2 * np.sqrt(1.5 * 2.5))
            acc = 1.5 * (1 - (v / vdes) ** 4 - (np.maximum(s_star, 0) / np.maximum(gap, 0.1)) ** 2)
            v = np.maximum(v + np.clip(acc, -9.0, 1.5) * dt, 0.0)
            u = u + v * dt
        for j, m in enumerate(members):
            s_centre = direction * out_u[:, j]
            if m["ego"]:
                ego_s = s_centre
                continue
            lanes_out.append(dict(lane=lane, d=np.full(T, d_lane), s=s_centre, v=out_v[:, j], m=m))
    _lane_changes(rng, lanes_out, ego_s, T)
    for r in lanes_out:
        m, direction = r["m"], R.LANES[r["lane"]][1]
        front = r["s"] + direction * m["length"] / 2
        rel_yaw = (0.0 if direction > 0 else np.pi) + direction * np.arctan2(
            np.gradient(r["d"], FRAME_DT), np.maximum(r["v"], 1.0))
        for c, wl in zip(m["cats"], m["wlh"]):
            s = front - direction * wl[1] / 2
            front = front - direction * (wl[1] + 1.0)
            if c in ("vehicle.bicycle", "vehicle.motorcycle"):
                attr = np.full(T, "cycle.with_rider", dtype=object)
            else:
                attr = np.where(r["v"] > 0.2, "vehicle.moving", "vehicle.stopped").astype(object)
            d = r["d"] + (np.sign(r["d"]) * 1.0 if c == "vehicle.bicycle" else 0.0)
            agents.add(c, s, d, rel_yaw, attr, wlh=wl)
    return ego_s


def _lane_changes(rng, lanes_out, ego_s, T, p=0.2):
    """Move some vehicles to the neighbouring same-direction lane (3-4 s manoeuvre), only
    where they stay clear of that lane's traffic (and the ego) for the rest of the scene."""
    partner = {0: 1, 1: 0, 2: 3, 3: 2}
    for r in lanes_out:
        m = r["m"]
        if len(m["cats"]) != 1 or m["cats"][0] == "vehicle.bicycle" or rng.random() > p or T < 12:
            continue
        k0, n = int(rng.integers(1, T - 8)), int(rng.integers(6, 9))
        target = partner[r["lane"]]
        others = [(o["s"], o["m"]["length"]) for o in lanes_out if o["lane"] == target and o is not r
                  and np.allclose(o["d"], R.LANES[target][0])]
        if target == 0:
            others.append((ego_s, 4.6))
        if np.any(r["v"][k0:] < 0.5) or any(
                np.any(np.abs(s_o[k0:] - r["s"][k0:]) < (l_o + m["length"]) / 2 + 3.0) for s_o, l_o in others):
            continue
        ramp = np.clip((np.arange(T) - k0) / n, 0, 1)
        ramp = ramp * ramp * (3 - 2 * ramp)  # smoothstep
        r["d"] = r["d"] + (R.LANES[target][0] - R.LANES[r["lane"]][0]) * ramp
        r["lane"] = target


def _walker(rng, T, s0, d0, direction, always_stand=False):
    """Sidewalk pedestrian: walking / standing episodes. Returns s, d, rel_yaw, attr [T]."""
    speed = np.zeros(T)
    k = 0
    walking = rng.random() < 0.7 and not always_stand
    while k < T:
        n = int(rng.uniform(6, 24) if walking else rng.uniform(2, 12))
        speed[k:k + n] = rng.uniform(0.9, 1.7) if walking else 0.0
        k, walking = k + n, (not walking) and not always_stand
    s = s0 + direction * np.concatenate([[0.0], np.cumsum(speed[:-1] * FRAME_DT)])
    d = d0 + 0.25 * np.sin(np.arange(T) * rng.uniform(0.05, 0.2) + rng.uniform(0, 6))
    rel_yaw = (0.0 if direction > 0 else np.pi) + rng.normal(0, 0.05, T)
    attr = np.where(speed > 0.2, "pedestrian.moving", "pedestrian.standing").astype(object)
    return s, d, rel_yaw, attr


def build_scene(seed: int, split: str, index: int, name: str, samples: int = 40,
                difficulty: str = "default", resolution=(800, 450)) -> Scene:
    tier = DIFFICULTY[difficulty]
    density = tier.density
    rng = np.random.default_rng([seed, 0 if split == "train" else 1, index])
    T = samples
    times = np.arange(T) * FRAME_DT
    s_ego0 = 160.0
    length = s_ego0 + 15.0 * T * FRAME_DT + 300.0
    road, map_size = R.place_road(R.build_road(rng, length), rng)
    # traffic lights (stop line s, red from t0 to t1); the first one usually stops the ego.
    lights = []
    if rng.random() < 0.75:
        t0 = rng.uniform(-10, -4)
        lights.append((s_ego0 + rng.uniform(25, 60), t0, t0 + rng.uniform(14, 19)))
    t0 = rng.uniform(6, 14)
    lights.append(((lights[0][0] if lights else s_ego0) + rng.uniform(100, 170), t0, t0 + rng.uniform(14, 18)))
    agents = _Agents(rng, T, CLASS_COLOURS if tier.class_colours else PALETTE)
    ego_s = _idm_traffic(rng, agents, T, s_ego0, length - 10, density, lights)
    lo, hi = s_ego0 - 80, ego_s[-1] + 100
    # pedestrians on both sidewalks, and crossing at the lights while they are red.
    for side in (-1, 1):
        cursor = lo + rng.exponential(10 / density)
        while cursor < hi:
            direction = rng.choice([-1, 1])
            s, d, ry, at = _walker(rng, T, cursor, side * rng.uniform(10.4, 11.8), direction, rng.random() < 0.2)
            agents.add("human.pedestrian.adult", s, d, ry, at)
            cursor += rng.exponential(12 / density) + 1.0
    for s_l, t0, t1 in lights:
        for _ in range(rng.integers(1, 4)):
            side = rng.choice([-1, 1])
            v, tc = rng.uniform(1.4, 1.8), t0 + rng.uniform(0.5, 3)
            prog = np.clip((times - tc) * v, 0, 21.0)
            d = side * (10.5 - prog)
            ry = np.where((prog > 0) & (prog < 21), -side * np.pi / 2, rng.uniform(-np.pi, np.pi))
            attr = np.where((prog > 0) & (prog < 21), "pedestrian.moving", "pedestrian.standing").astype(object)
            agents.add("human.pedestrian.adult", s_l + rng.uniform(2.5, 6), d, ry, attr)
    # parked vehicles along the kerb, construction zones (cones, barriers, works vehicle), parked bicycles.
    # one zone near the ego's start (so short scenes have one too), sometimes more further on
    starts = np.concatenate([[s_ego0 + rng.uniform(-25, 35)], rng.uniform(lo, hi, 2)])
    zones = list(zip(rng.choice([-1, 1], 3), starts))[: 1 + min(rng.poisson(0.5 * density), 2)]
    for side, a in zones:
        n = int(rng.uniform(6, 12))
        for k in range(n):
            agents.add("movable_object.trafficcone", a + 2.5 * k, side * 7.4, 0.0, "")
            if k % 2 == 0:
                agents.add("movable_object.barrier", a + 2.5 * k, side * 8.6, np.pi / 2, "")
        if rng.random() < 0.6:  # a works vehicle parked at the end of the zone
            agents.add("vehicle.construction", a + 2.5 * n + 5.0, side * 8.1,
                       (0 if side < 0 else np.pi) + rng.normal(0, 0.05), "vehicle.parked")
    for side in (-1, 1):
        cursor = lo
        while cursor < hi:
            r = rng.random()
            cat = "vehicle.car" if r < 0.85 else ("vehicle.truck" if r < 0.95 else "vehicle.trailer")
            size = np.asarray(SIZES[cat]) * rng.uniform(0.9, 1.1, 3)
            blocked = any(z_side == side and a - 8 < cursor < a + 45 for z_side, a in zones)
            if rng.random() < 0.35 * density and not blocked:
                agents.add(cat, cursor + size[1] / 2, side * 8.25, (0 if side < 0 else np.pi) + rng.normal(0, 0.04),
                           "vehicle.parked", wlh=size)
            cursor += size[1] + rng.uniform(1, 5)
        for _ in range(rng.poisson(3 * density)):
            agents.add("vehicle.bicycle", rng.uniform(lo, hi), side * 12.75, rng.choice([0, np.pi]) + rng.normal(0, 0.05),
                       "cycle.without_rider")  # parked along the building line, clear of walkers
    occ = _occluders(rng, road, lo - 60, hi + 80, tier)
    # road -> global coordinates.
    cats = [r[0] for r in agents.rows]
    s = np.stack([r[3] for r in agents.rows], 1)
    d = np.stack([r[4] for r in agents.rows], 1)
    x, y, heading = road.frame(s, d)
    wlh = np.stack([r[1] for r in agents.rows])
    center = np.stack([x, y, np.broadcast_to(wlh[:, 2] / 2, x.shape)], -1)
    yaw = np.angle(np.exp(1j * (heading + np.stack([r[5] for r in agents.rows], 1))))
    ex, ey, eh = road.frame(ego_s - 1.3, np.full(T, R.LANES[0][0]))
    style = _style(rng, tier)
    draw_range = None
    if tier.class_range_only:
        draw_range = np.array([CLASS_RANGE[category_to_detection_name(c)] for c in cats], float)
    return Scene(name=name, split=split, index=index, seed=seed, difficulty=difficulty, times=times,
                 ego_xy=np.stack([ex, ey], -1), ego_yaw=eh, category=cats, wlh=wlh,
                 color=np.stack([r[2] for r in agents.rows]), center=center, yaw=yaw,
                 attribute=np.stack([r[6] for r in agents.rows], 1), road=road, map_size=map_size,
                 rig=make_rig(rng, resolution), style=style, annotation_range=tier.annotation_range,
                 resolution=(int(resolution[0]), int(resolution[1])), draw_range=draw_range, **occ)


def _occluders(rng, road, lo, hi, tier):
    """Buildings (|d| >= 14 m) and walls (|d| = 9.7 m) as static boxes; chords kept off the sidewalk."""
    rows, density = [], tier.occluders
    for side in (-1, 1):
        for kind in ("building", "wall"):
            cursor = lo + rng.uniform(0, 20)
            while cursor < hi:
                if kind == "building":
                    seg, gap, present = rng.uniform(12, 45), rng.uniform(4, 30) / density, rng.random() < tier.building_presence
                else:
                    seg, gap, present = rng.uniform(5, 14), rng.uniform(10, 45) / density, rng.random() < 0.35 * density
                kappa = road.max_curvature(cursor, cursor + seg)
                seg = min(seg, np.sqrt(8 * (0.6 if kind == "building" else 0.1) / max(kappa, 1e-6)))
                if present and seg > 2:
                    depth = rng.uniform(10, 25) if kind == "building" else 0.3
                    d_in = (R.BUILDING_D + rng.uniform(0, 4)) if kind == "building" else R.WALL_D - 0.15
                    h = rng.uniform(*tier.building_height) if kind == "building" else rng.uniform(1.2, 2.5)
                    x, y, hd = road.frame(cursor + seg / 2, side * (d_in + depth / 2))
                    if kind == "building":
                        c = np.asarray([(150, 160, 170), (120, 130, 150), (90, 100, 110), (170, 190, 200),
                                        (100, 120, 160)][rng.integers(5)], float) * rng.uniform(0.8, 1.15)
                    else:
                        c = np.asarray([(70, 90, 140), (140, 140, 140), (60, 110, 70)][rng.integers(3)], float)
                    rows.append(((x, y, h / 2), (depth, seg, h), hd, np.clip(c, 0, 255)))
                cursor += seg + gap
    return dict(occ_center=np.array([r[0] for r in rows]), occ_wlh=np.array([r[1] for r in rows]),
                occ_yaw=np.array([r[2] for r in rows]), occ_color=np.array([r[3] for r in rows]))


def _style(rng, tier):
    """Per-scene lighting and palette: sky, ground, road, sun, noise, haze (and the easy tier's
    front marks, read by the renderer)."""
    road, sidewalk = ((45, 60), (175, 200)) if tier.contrast else ((70, 100), (140, 175))
    sun_az, sun_el = rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 1.2)
    sky = np.array([rng.uniform(170, 235), rng.uniform(140, 200), rng.uniform(100, 170)])
    return dict(
        sky_top=sky * rng.uniform(0.75, 0.9), sky_bottom=np.minimum(sky * 1.12, 255),
        ground=np.array([rng.uniform(60, 90), rng.uniform(100, 130), rng.uniform(90, 115)]),
        road=np.full(3, rng.uniform(*road)), parking=np.full(3, rng.uniform(90, 115)),
        sidewalk=np.full(3, rng.uniform(*sidewalk)), marking=np.array([230.0, 235, 235]),
        sun=np.array([np.cos(sun_az) * np.cos(sun_el), np.sin(sun_az) * np.cos(sun_el), np.sin(sun_el)]),
        ambient=rng.uniform(0.45, 0.65), noise=rng.uniform(1.5, 4.0), haze=tier.haze,
        exposure=rng.uniform(0.85, 1.1), front_marks=tier.front_marks,
    )
