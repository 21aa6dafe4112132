"""Camera rendering of a synthetic scene with OpenCV, plus the per-pixel instance-id map.

    from pfjax.world import render_view
    out = render_view(scene, frame, "CAM_FRONT")  # at the written resolution
    out["image"]       # uint8 [H, W, 3], BGR (what cv2.imwrite wrote as the JPEG)
    out["ids"]         # int32 [H, W]: 0 sky/ground, i + 1 = scene object i, < 0 occluders
    out["visible_px"]  # int [N] pixels of each object in this view
    out["area_px"]     # float [N] unoccluded silhouette area of each object in this view

Pixel centres are at integer coordinates (OpenCV's convention): a point projecting to
(u, v) lands in pixel (row round(v), col round(u)). Box faces are convex polygons,
clipped in 3-D against the near plane z > 0.1 and a widened frustum, and filled with a
per-pixel inverse-depth test (each face's plane gives 1/z as an affine function of the
pixel); the ground is painted first, under everything. Faces are shaded by the sun;
vehicles show a windshield and headlights on their front face (+x, the heading) and red
lights on their back; these details are painted only where their own face won the depth
test. `ids` is exactly the set of pixels where each box won.
"""
from __future__ import annotations

import cv2
import numpy as np

from pfjax.geometry import box_corners, invert_transform, transform_points
from pfjax.world import road as R
from pfjax.world.cameras import ego_pose_matrix

NEAR = 0.1
# box faces as corner indices (devkit corner order): top edge c0->c1, bottom edge c3->c2.
FACES = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [0, 4, 7, 3], [1, 5, 6, 2], [0, 1, 5, 4]])
FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
GLASS, LAMP, RED, WHITE, SKIN, HAIR = (75, 60, 50), (200, 235, 245), (30, 30, 200), (235, 235, 235), (120, 160, 205), (30, 35, 45)
# detail quads on faces: (face, u0, u1, v0, v1, colour or None = darkened body colour)
_CAR = [(0, .08, .92, .05, .45, GLASS), (0, .05, .22, .6, .75, LAMP), (0, .78, .95, .6, .75, LAMP),
        (1, .12, .88, .05, .4, GLASS), (1, .04, .2, .55, .7, RED), (1, .8, .96, .55, .7, RED),
        (2, .22, .75, .05, .4, GLASS), (3, .22, .75, .05, .4, GLASS)]
_TRUCK = [(0, .06, .94, .06, .38, GLASS), (0, .05, .2, .7, .82, LAMP), (0, .8, .95, .7, .82, LAMP),
          (2, .02, .22, .06, .38, GLASS), (3, .02, .22, .06, .38, GLASS), (1, .03, .15, .75, .85, RED),
          (1, .85, .97, .75, .85, RED)]
_BUS = [(0, .05, .95, .05, .55, GLASS), (0, .05, .2, .78, .88, LAMP), (0, .8, .95, .78, .88, LAMP),
        (2, .04, .96, .12, .45, GLASS), (3, .04, .96, .12, .45, GLASS), (1, .05, .18, .75, .85, RED),
        (1, .82, .95, .75, .85, RED)]
_TRAILER = [(1, .03, .15, .8, .9, RED), (1, .85, .97, .8, .9, RED), (0, .0, 1.0, .0, 1.0, None)]
_CYCLE = [(0, .3, .7, .5, .62, LAMP), (1, .3, .7, .5, .62, RED)]
_RIDER = [(f, 0, 1, 0, .45, "rider") for f in range(5)]
_PED = [(f, 0, 1, .55, 1, None) for f in range(4)] + [(0, .15, .85, 0, .13, SKIN), (1, .1, .9, 0, .13, HAIR),
                                                     (2, 0, 1, 0, .13, SKIN), (3, 0, 1, 0, .13, SKIN), (4, 0, 1, 0, 1, HAIR)]
_BARRIER = [(f, u, u + .25, .1, .5, WHITE) for f in (0, 1) for u in (0.0, 0.5)]
_CONE = [(f, 0, 1, .35, .5, WHITE) for f in range(4)]
# easy tier (scene.style["front_marks"]): a bright panel low on every object's front face and a dark
# one on its back, so heading (and a walker's direction) reads from one frame.
FRONT, BACK = (120, 245, 255), (20, 20, 20)
_MARKS = [(0, .1, .9, .6, .9, FRONT), (1, .1, .9, .6, .9, BACK)]
_PED_MARKS = [(0, .15, .85, .2, .5, FRONT), (1, .15, .85, .2, .5, BACK)]
DETAILS = {"vehicle.car": _CAR, "vehicle.truck": _TRUCK, "vehicle.construction": _TRUCK, "vehicle.bus.rigid": _BUS, "vehicle.trailer": _TRAILER,
           "vehicle.motorcycle": _CYCLE, "vehicle.bicycle": _CYCLE, "human.pedestrian.adult": _PED,
           "movable_object.barrier": _BARRIER, "movable_object.trafficcone": _CONE}


def _planes(k, w, h):
    """Inward normals [5, 3] and offsets [5]: near plane and a frustum widened to [-8W, 9W] x [-8H, 9H]."""
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    n = np.array([[0, 0, 1], [fx, 0, cx + 8 * w], [-fx, 0, 9 * w - cx], [0, fy, cy + 8 * h], [0, -fy, 9 * h - cy]], float)
    return n, np.array([NEAR, 0, 0, 0, 0])


def _clip(poly, n, o):
    """Sutherland-Hodgman clip of a convex polygon [k, 3] against half-spaces n.p >= o."""
    pts = [tuple(p) for p in poly.tolist()]
    for (a, b, c), oi in zip(n.tolist(), o.tolist()):
        dist = [a * x + b * y + c * z - oi for x, y, z in pts]
        if min(dist) >= 0:
            continue
        if max(dist) < 0:
            return None
        out = []
        for i in range(len(pts)):
            j = (i + 1) % len(pts)
            di, dj = dist[i], dist[j]
            if di >= 0:
                out.append(pts[i])
            if (di >= 0) != (dj >= 0):
                t = di / (di - dj)
                p, q = pts[i], pts[j]
                out.append((p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t, p[2] + (q[2] - p[2]) * t))
        pts = out
    return np.asarray(pts)


def _project(poly, k):
    p = poly @ k.T
    return p[:, :2] / p[:, 2:3]


def _ground(scene):
    """Static ground layers [Q, 4, 3] with colours, in drawing order (cached on the scene)."""
    if getattr(scene, "_ground_cache", None) is None:
        road, st, L = scene.road, scene.style, scene.road.length + 150
        layers = [((-150, L, -R.ROAD_HALF, R.ROAD_HALF, 8.0, None), st["road"]),
                  ((-150, L, -R.PARKING_OUT, -R.ROAD_HALF, 8.0, None), st["parking"]),
                  ((-150, L, R.ROAD_HALF, R.PARKING_OUT, 8.0, None), st["parking"]),
                  ((-150, L, -R.SIDEWALK[1], -R.SIDEWALK[0] + 0.4, 8.0, None), st["sidewalk"]),
                  ((-150, L, R.SIDEWALK[0] - 0.4, R.SIDEWALK[1], 8.0, None), st["sidewalk"]),
                  ((-150, L, -0.25, -0.1, 8.0, None), (60, 200, 230)), ((-150, L, 0.1, 0.25, 8.0, None), (60, 200, 230)),
                  ((-150, L, -3.6, -3.45, 9.0, 3.0), st["marking"]), ((-150, L, 3.45, 3.6, 9.0, 3.0), st["marking"])]
        quads, colours = [], []
        for (s0, s1, d0, d1, step, dash), c in layers:
            q = R.strip_quads(road, s0, s1, d0, d1, step, dash)
            quads.append(q)
            colours.append(np.broadcast_to(np.asarray(c, float), (len(q), 3)))
        scene._ground_cache = (np.concatenate(quads), np.concatenate(colours))
    return scene._ground_cache


def _frame_geometry(scene, frame):
    """Per-frame boxes (objects then occluders) with face and detail polygons (cached)."""
    cache = getattr(scene, "_frame_cache", None)
    if cache is not None and cache[0] == frame:
        return cache[1]
    n_obj = len(scene.category)
    centers = np.concatenate([scene.center[frame], scene.occ_center.reshape(-1, 3)])
    wlh = np.concatenate([scene.wlh, scene.occ_wlh.reshape(-1, 3)])
    yaws = np.concatenate([scene.yaw[frame], scene.occ_yaw.reshape(-1)])
    corners = box_corners(centers, wlh, yaws)  # [B, 8, 3]
    c, s = np.cos(yaws), np.sin(yaws)
    rot = np.zeros((len(yaws), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1
    normals = np.einsum("bij,fj->bfi", rot, FACE_NORMALS)  # [B, 5, 3] world
    base = np.concatenate([scene.color, scene.occ_color.reshape(-1, 3)])
    d_poly, d_owner, d_face, d_col = [], [], [], []
    rider = np.array([scene.attribute[frame, i] == "cycle.with_rider" for i in range(n_obj)], bool)
    groups = {}
    for i, cat in enumerate(scene.category):
        groups.setdefault((cat, bool(rider[i])), []).append(i)
    for (cat, with_rider), members in groups.items():
        details = DETAILS.get(cat, []) + (_RIDER if with_rider and cat in ("vehicle.bicycle", "vehicle.motorcycle") else [])
        if scene.style.get("front_marks"):
            details = details + (_PED_MARKS if cat == "human.pedestrian.adult" else _MARKS)
        if not details:
            continue
        members = np.array(members)
        faces = np.array([dd[0] for dd in details])
        spec = np.array([dd[1:5] for dd in details], float)  # [D, 4] u0 u1 v0 v1
        q = corners[members][:, FACES[faces]]  # [M, D, 4, 3]
        u0, u1, v0, v1 = (spec[None, :, j, None] for j in range(4))
        top0, top1 = q[:, :, 0] + (q[:, :, 1] - q[:, :, 0]) * u0, q[:, :, 0] + (q[:, :, 1] - q[:, :, 0]) * u1
        bot0, bot1 = q[:, :, 3] + (q[:, :, 2] - q[:, :, 3]) * u0, q[:, :, 3] + (q[:, :, 2] - q[:, :, 3]) * u1
        d_poly.append(np.stack([top0 + (bot0 - top0) * v0, top1 + (bot1 - top1) * v0,
                                top1 + (bot1 - top1) * v1, top0 + (bot0 - top0) * v1], 2).reshape(-1, 4, 3))
        d_owner.append(np.repeat(members, len(details)))
        d_face.append(np.tile(faces, len(members)))
        b = base[members][:, None, :]
        cols = np.stack([np.broadcast_to(b[:, 0] * 0.35 + 15, (len(members), 3)) if dd[5] is None else
                         (255 - b[:, 0]) * 0.7 + 30 if isinstance(dd[5], str) else
                         np.broadcast_to(np.asarray(dd[5], float), (len(members), 3)) for dd in details], 1)
        d_col.append(cols.reshape(-1, 3))
    cat0 = lambda xs, shape, dt: np.concatenate(xs) if xs else np.zeros(shape, dt)
    geo = dict(n_obj=n_obj, centers=centers, wlh=wlh, yaws=yaws, corners=corners, normals=normals, base=base,
               d_poly=cat0(d_poly, (0, 4, 3), float), d_owner=cat0(d_owner, (0,), int),
               d_face=cat0(d_face, (0,), int), d_col=cat0(d_col, (0, 3), float))
    scene._frame_cache = (frame, geo)
    return geo


def render_view(scene, frame: int, channel: str, resolution=None) -> dict:
    """Render camera `channel` at keyframe `frame`; see the module docstring for the outputs.

    ``resolution`` (W, H) defaults to the scene's written resolution; another size scales
    the intrinsics with it (as the written calibration would be).
    """
    w, h = resolution if resolution is not None else scene.resolution
    st = scene.style
    cal = scene.rig[channel]
    k = np.diag([w / scene.resolution[0], h / scene.resolution[1], 1.0]) @ cal["camera_intrinsic"]
    ego = ego_pose_matrix([*scene.ego_xy[frame], 0.0], scene.ego_yaw[frame])
    cam2world = ego @ cal["sensor2ego"]
    w2c = invert_transform(cam2world)
    cam_pos = cam2world[:3, 3]
    pn, po = _planes(k, w, h)
    sky = getattr(scene, "_sky_cache", None)
    if sky is None or sky.shape[:2] != (h, w):
        rows = np.linspace(0, 1, h)[:, None, None]
        sky = (st["sky_top"] * (1 - rows) + st["sky_bottom"] * rows + np.zeros((1, w, 1))).astype(np.uint8)
        scene._sky_cache = sky
    img = sky.copy()
    ids = np.zeros((h, w), np.int32)
    haze = lambda col, dist: col * np.exp(-dist / st["haze"])[:, None] + st["sky_bottom"] * (
        1 - np.exp(-dist / st["haze"]))[:, None]

    # ground: one large plane, then the road layers near the ego (no ids).
    ex, ey = scene.ego_xy[frame]
    g = np.array([[[ex + 400, ey + 400, 0], [ex - 400, ey + 400, 0], [ex - 400, ey - 400, 0], [ex + 400, ey - 400, 0]]])
    quads, colours = _ground(scene)
    mid = quads.mean(1)
    near = np.flatnonzero(np.hypot(mid[:, 0] - ex, mid[:, 1] - ey) < 160)
    polys = [g, quads[near]]
    cols = [np.asarray(st["ground"], float)[None], haze(colours[near], np.hypot(*(mid[near, :2] - cam_pos[:2]).T))]
    owner = [np.full(1 + len(near), -1)]

    # boxes: scene objects (ids i + 1) and occluders (ids -(j + 1)), z-buffered.
    geo = _frame_geometry(scene, frame)
    n_obj, centers, wlh, yaws = geo["n_obj"], geo["centers"], geo["wlh"], geo["yaws"]
    cam_c = transform_points(w2c, geo["corners"].reshape(-1, 3)).reshape(-1, 8, 3)
    in_view = np.all((cam_c @ pn.T - po >= 0).any(1), axis=1)
    c, s = np.cos(yaws), np.sin(yaws)
    rel = cam_pos[None, :] - centers
    local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], -1)
    half = wlh[:, [1, 0, 2]] / 2
    dist = np.linalg.norm(local - np.clip(local, -half, half), axis=1)  # camera to nearest box point
    in_view &= dist < np.where(np.arange(len(dist)) < n_obj, 130.0, 250.0)
    if scene.draw_range is not None:  # easy tier: objects only within their class's evaluation range
        in_view[:n_obj] &= np.hypot(*(centers[:n_obj, :2] - scene.ego_xy[frame]).T) < scene.draw_range
    face_c = cam_c[:, FACES].mean(2)  # [B, 5, 3]
    normal_c = geo["normals"] @ w2c[:3, :3].T
    front = (np.einsum("bfi,bfi->bf", normal_c, face_c) < 0) & in_view[:, None]
    light = st["ambient"] + (1 - st["ambient"]) * np.maximum(geo["normals"] @ st["sun"], 0)  # [B, 5]
    fb, ff = np.nonzero(front)
    d_ok = front[geo["d_owner"], geo["d_face"]] if len(geo["d_owner"]) else np.zeros(0, bool)
    db, dfc = geo["d_owner"][d_ok], geo["d_face"][d_ok]
    far_first = np.argsort(-dist[db], kind="stable")
    d_sel = np.flatnonzero(d_ok)[far_first]
    db, dfc = db[far_first], dfc[far_first]
    box_polys = np.concatenate([geo["corners"][fb][np.arange(len(fb))[:, None], FACES[ff]], geo["d_poly"][d_sel]])
    shade = lambda base, bb, f: haze(base * (0.6 + 0.55 * light[bb, f])[:, None], dist[bb])
    box_cols = np.concatenate([shade(geo["base"][fb], fb, ff), shade(geo["d_col"][d_sel], db, dfc)])
    oid = lambda bb: np.where(bb < n_obj, bb + 1, -(bb - n_obj + 1))
    # kind: 0 ground (painted), 1 face (z-buffered, writes ids), 2 detail (painted where its face won)
    kind = np.concatenate([np.zeros(len(polys[0]) + len(polys[1]), int), np.ones(len(fb), int), np.full(len(db), 2)])
    pid = np.concatenate([np.zeros(len(polys[0]) + len(polys[1]), int), oid(fb), oid(db)])
    owner = np.concatenate([owner[0], np.where(fb < n_obj, fb, -1), np.full(len(db), -1)])
    # inverse depth of a face over the image: 1/z = m . (u, v, 1), m = K^-T n / (n . p0)
    n_f = normal_c[fb, ff]
    d0 = np.einsum("fi,fi->f", n_f, cam_c[fb][np.arange(len(fb)), FACES[ff][:, 0]])
    zplane = np.zeros((len(kind), 3))
    zplane[kind == 1] = (n_f @ np.linalg.inv(k)) / d0[:, None]
    polys = np.concatenate([polys[0], polys[1], box_polys])
    cols = np.concatenate([cols[0], cols[1], box_cols])

    # clip (only polygons that straddle a plane), project, fill in order.
    pc = transform_points(w2c, polys.reshape(-1, 3)).reshape(-1, 4, 3)
    inside = pc @ pn.T - po >= 0  # [P, 4, 5]
    keep = inside.any(1).all(1)
    full = inside.all((1, 2))
    pj = pc @ k.T
    uv_all = pj[..., :2] / np.where(full[:, None, None], pj[..., 2:3], 1.0)
    uv_all = np.where(full[:, None, None], uv_all, 0)
    pts_all = np.round(uv_all * 16).astype(np.int32)
    box_all = np.concatenate([np.maximum(np.floor(uv_all.min(1)), 0), np.minimum(np.ceil(uv_all.max(1)), [w - 1, h - 1])],
                             1).astype(int).tolist()  # x0, y0, x1, y1 of unclipped polygons
    cols = np.clip(cols, 0, 255)
    cols_l = cols.tolist()
    cols_u8 = np.round(cols).astype(np.uint8)
    pid_l, owner_l, full_l, kind_l = pid.tolist(), owner.tolist(), full.tolist(), kind.tolist()
    hulls = {}
    fill = cv2.fillConvexPoly
    zbuf = np.zeros((h, w), np.float32)  # inverse depth, 0 = infinitely far
    face = np.full((h, w), -1, np.int32)  # index of the face polygon that won each pixel
    detail = np.full((h, w), -1, np.int32)  # index of the detail polygon painted last per pixel
    us, vs = np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)
    for p in np.flatnonzero(keep).tolist():
        if full_l[p]:
            uv, pts = uv_all[p], pts_all[p]
            x0, y0, x1, y1 = box_all[p]
        else:
            poly = _clip(pc[p], pn, po)
            if poly is None:
                continue
            uv = _project(poly, k)
            pts = np.round(uv * 16).astype(np.int32)
            x0, y0 = max(int(np.floor(uv[:, 0].min())), 0), max(int(np.floor(uv[:, 1].min())), 0)
            x1, y1 = min(int(np.ceil(uv[:, 0].max())), w - 1), min(int(np.ceil(uv[:, 1].max())), h - 1)
        if kind_l[p] == 0:
            fill(img, pts, cols_l[p], cv2.LINE_AA, 4)
            continue
        if kind_l[p] == 2:
            fill(detail, pts, p, cv2.LINE_8, 4)
            continue
        if x0 > x1 or y0 > y1:
            continue
        mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
        fill(mask, pts - np.array([x0 * 16, y0 * 16], np.int32), 1, cv2.LINE_8, 4)
        m0, m1, m2 = zplane[p]
        iz = np.add.outer(m1 * vs[y0:y1 + 1] + m2, m0 * us[x0:x1 + 1])
        z_r = zbuf[y0:y1 + 1, x0:x1 + 1]
        win = cv2.bitwise_and(cv2.compare(iz, z_r, cv2.CMP_GT), mask)  # 0 / 1
        cv2.copyTo(iz, win, z_r)  # in place on the view
        wb = win.view(np.bool_)
        ids[y0:y1 + 1, x0:x1 + 1][wb] = pid_l[p]
        face[y0:y1 + 1, x0:x1 + 1][wb] = p
        if owner_l[p] >= 0:
            hulls.setdefault(owner_l[p], []).append(uv)
    # details show where their own box won the depth test (nearer boxes' details are painted last)
    flat = np.flatnonzero(face >= 0)
    img.reshape(-1, 3)[flat] = cols_u8[face.ravel()[flat]]
    flat = np.flatnonzero(detail >= 0)
    sel = detail.ravel()[flat]
    ok = pid[sel] == ids.ravel()[flat]
    img.reshape(-1, 3)[flat[ok]] = cols_u8[sel[ok]]
    area_px = np.zeros(n_obj)
    image_rect = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32) - 0.5
    for b, pts in hulls.items():
        hull = cv2.convexHull(np.concatenate(pts).astype(np.float32))
        inter, _ = cv2.intersectConvexConvex(hull.reshape(-1, 2), image_rect)
        area_px[b] = max(float(inter), 0.0)
    visible_px = np.bincount(ids[ids > 0].ravel() - 1, minlength=n_obj)[:n_obj]
    return dict(image=img, ids=ids, visible_px=visible_px, area_px=area_px)


def finish_image(img, scene, frame: int, cam_index: int, noise_tile):
    """Exposure and sensor noise, from a stream fixed by (scene, frame, camera)."""
    rng = np.random.default_rng([scene.seed, 0 if scene.split == "train" else 1, scene.index, frame, cam_index, 7])
    h, w = img.shape[:2]
    oy, ox = rng.integers(0, noise_tile[0].shape[0] - h + 1), rng.integers(0, noise_tile[0].shape[1] - w + 1)
    gain = scene.style["exposure"] * rng.uniform(0.93, 1.07)
    lut = np.clip(np.arange(256) * gain + 0.5, 0, 255).astype(np.uint8)
    out = cv2.LUT(img, lut)
    out = cv2.add(out, noise_tile[0][oy:oy + h, ox:ox + w])
    return cv2.subtract(out, noise_tile[1][oy:oy + h, ox:ox + w])


def noise_tile(scene, resolution):
    """Blurred Gaussian sensor noise for one scene, as (positive, negative) uint8 parts."""
    w, h = resolution
    rng = np.random.default_rng([scene.seed, 0 if scene.split == "train" else 1, scene.index, 11])
    tile = rng.normal(0, scene.style["noise"], (h + 32, w + 32, 3)).astype(np.float32)
    tile = np.round(cv2.GaussianBlur(tile, (3, 3), 0) * 1.6)
    return np.clip(tile, 0, 255).astype(np.uint8), np.clip(-tile, 0, 255).astype(np.uint8)
