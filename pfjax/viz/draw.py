"""Drawing primitives: colours, results -> per-frame boxes, camera views, bird's-eye view, frame layout.

Images are RGB uint8 NumPy arrays (as the loader gives them); OpenCV draws on them in place.
Boxes drawn in a camera are clipped against the camera's near plane in 3-D before projection,
so an edge that passes behind the camera is cut where it crosses the plane instead of being
mirrored through the image, and a box wholly behind the camera is not drawn at all.
"""
from __future__ import annotations

import colorsys
import dataclasses
import zlib

import cv2
import numpy as np

from pfjax.classes import DETECTION_CLASSES
from pfjax.errors import DatasetError
from pfjax.geometry import box_corners, invert_transform, quaternion_to_matrix

# nuScenes 2 x 3 layout (as the devkit's render_sample): front row, then back row.
LAYOUT = (("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"), ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"))
NEAR = 0.1  # metres: near plane for clipping box edges in camera views
# Box edges in the devkit's corner order: front face 0-3, back face 4-7, and the four joins.
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
FRONT_CROSS = ((0, 2), (1, 3))
GT_COLOR = (150, 150, 150)
BG_BEV = (24, 26, 30)
FONT = cv2.FONT_HERSHEY_SIMPLEX

CLASS_COLORS = {
    "car": (255, 158, 0), "truck": (255, 99, 71), "construction_vehicle": (233, 150, 70), "bus": (255, 69, 0),
    "trailer": (255, 140, 0), "barrier": (112, 128, 144), "motorcycle": (255, 61, 99), "bicycle": (220, 20, 60),
    "pedestrian": (0, 0, 230), "traffic_cone": (47, 79, 79),
}


def id_color(key) -> tuple:
    """A stable, saturated RGB colour for a track id (any value; its string form is hashed)."""
    h = zlib.crc32(str(key).encode())
    hue = ((h & 0xFFFF) * 0.618033988749895 / 7.0) % 1.0
    sat = 0.65 + 0.35 * ((h >> 16) & 0xFF) / 255.0
    val = 0.85 + 0.15 * ((h >> 24) & 0xFF) / 255.0
    r, g, b = colorsys.hsv_to_rgb(hue, sat, val)
    return int(round(r * 255)), int(round(g * 255)), int(round(b * 255))


def class_color(name) -> tuple:
    if name in CLASS_COLORS:
        return CLASS_COLORS[name]
    return id_color(f"class:{name}")


@dataclasses.dataclass
class FrameBoxes:
    """The boxes of one frame in that frame's LiDAR coordinates."""

    center: np.ndarray     # [K, 3]
    size: np.ndarray       # [K, 3] w, l, h
    yaw: np.ndarray        # [K]
    keys: list             # [K] tracking id (str) or None
    names: list            # [K] class name
    scores: np.ndarray     # [K]
    colors: list           # [K] RGB tuple
    forecast: list         # [K] None or [F, 2] xy future centres, this frame's LiDAR frame
    center_global: np.ndarray  # [K, 3]

    def __len__(self):
        return len(self.keys)


def _vec(box, field, n, token):
    v = box.get(field)
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise DatasetError(f"box field needs {n} finite numbers", token=token, field=field, value=v)
    return a


def results_map(results) -> dict:
    """A results dict (``{"results": {...}}``) or its inner mapping -> sample token -> list of boxes."""
    if isinstance(results, dict) and isinstance(results.get("results"), dict):
        return results["results"]
    if isinstance(results, dict):
        return results
    raise DatasetError("results must be a dict of sample token -> list of boxes", value=type(results).__name__)


def scene_boxes(scene, results, min_score: float = 0.0) -> list:
    """Every frame's result boxes converted from global to that frame's LiDAR frame (inv(l2g)).

    Raises DatasetError when the results lack any of the scene's samples or a box is malformed.
    """
    res = results_map(results)
    missing = [t for t in scene.sample_tokens if t not in res]
    if missing:
        raise DatasetError(f"results lack {len(missing)} of the {len(scene.sample_tokens)} samples of scene "
                           f"{scene.name}", token=missing[0])
    frames = []
    for t, token in enumerate(scene.sample_tokens):
        boxes = res[token]
        if not isinstance(boxes, list):
            raise DatasetError("sample's results must be a list of boxes", token=token, value=boxes)
        g2l = invert_transform(np.asarray(scene.l2g[t], dtype=np.float64))
        rot, trans = g2l[:3, :3], g2l[:3, 3]
        cg, size, yaw, keys, names, scores, colors, fc = [], [], [], [], [], [], [], []
        for b in boxes:
            if not isinstance(b, dict):
                raise DatasetError("box must be an object", token=token, value=b)
            score = b.get("tracking_score", b.get("detection_score", 1.0))
            score = float(score) if isinstance(score, (int, float)) else 1.0
            if score < min_score:
                continue
            c = _vec(b, "translation", 3, token)
            s = _vec(b, "size", 3, token)
            q = _vec(b, "rotation", 4, token)
            if not np.linalg.norm(q) > 0:
                raise DatasetError("box rotation is a zero quaternion", token=token, field="rotation", value=b["rotation"])
            r = rot @ quaternion_to_matrix(q)
            name = b.get("tracking_name", b.get("detection_name", "?"))
            key = b.get("tracking_id")
            key = None if key is None else str(key)
            f = b.get("forecast")
            if f is not None:
                try:
                    f = np.asarray(f, dtype=np.float64).reshape(-1, 2)
                except (TypeError, ValueError):
                    raise DatasetError("box forecast must be a list of [x, y] points", token=token,
                                       field="forecast", value=f) from None
                fz = np.concatenate([f, np.full((len(f), 1), c[2])], axis=1)
                f = (fz @ rot.T + trans)[:, :2]
            cg.append(c), size.append(s), yaw.append(np.arctan2(r[1, 0], r[0, 0]))
            keys.append(key), names.append(str(name)), scores.append(score), fc.append(f)
            colors.append(id_color(key) if key is not None else class_color(name))
        cg = np.asarray(cg, dtype=np.float64).reshape(-1, 3)
        frames.append(FrameBoxes(center=cg @ rot.T + trans, size=np.asarray(size, dtype=np.float64).reshape(-1, 3),
                                 yaw=np.asarray(yaw, dtype=np.float64), keys=keys, names=names,
                                 scores=np.asarray(scores, dtype=np.float64), colors=colors, forecast=fc,
                                 center_global=cg))
    return frames


# ----------------------------------------------------------------------------------------- cameras

def _clip_rect(p, q, w, h, margin=0.0):
    """Liang-Barsky: the part of segment p-q inside [-m, w+m] x [-m, h+m], or None."""
    x0, y0 = p
    dx, dy = q[0] - x0, q[1] - y0
    t0, t1 = 0.0, 1.0
    for pk, qk in ((-dx, x0 + margin), (dx, w + margin - x0), (-dy, y0 + margin), (dy, h + margin - y0)):
        if pk == 0:
            if qk < 0:
                return None
            continue
        r = qk / pk
        if pk < 0:
            if r > t1:
                return None
            t0 = max(t0, r)
        else:
            if r < t0:
                return None
            t1 = min(t1, r)
    return (x0 + t0 * dx, y0 + t0 * dy), (x0 + t1 * dx, y0 + t1 * dy)


def project_segment(lidar2img, a, b, width, height, near=NEAR):
    """3-D segment a-b (LiDAR frame) -> its visible 2-D part ((u0, v0), (u1, v1)) or None.

    Clipped against the near plane (depth >= ``near``) in 3-D first, then to the image.
    """
    m = np.asarray(lidar2img, dtype=np.float64)
    ha = m[:3, :3] @ a + m[:3, 3]
    hb = m[:3, :3] @ b + m[:3, 3]
    da, db = ha[2], hb[2]
    if da < near and db < near:
        return None
    if da < near:
        ha = ha + (near - da) / (db - da) * (hb - ha)
    elif db < near:
        hb = hb + (near - db) / (da - db) * (ha - hb)
    pa, pb = ha[:2] / ha[2], hb[:2] / hb[2]
    return _clip_rect(pa, pb, width - 1, height - 1)


def draw_box_camera(img, lidar2img, corners, color, thickness=2, near=NEAR) -> bool:
    """Draw one box's 12 edges (and a cross on its front face) into ``img``; True if anything drawn."""
    h, w = img.shape[:2]
    drawn = False
    for edges, th in ((EDGES, thickness), (FRONT_CROSS, max(1, thickness - 1))):
        for i, j in edges:
            seg = project_segment(lidar2img, corners[i], corners[j], w, h, near)
            if seg is None:
                continue
            (u0, v0), (u1, v1) = seg
            cv2.line(img, (int(round(u0)), int(round(v0))), (int(round(u1)), int(round(v1))), color, th, cv2.LINE_AA)
            drawn = True
    return drawn


class _Labels:
    """Places id tags, skipping any that would overlap a tag already placed (first come first served)."""

    def __init__(self, img, scale=0.4):
        self.img, self.scale, self.rects = img, scale, []

    def place(self, text, org, color, box=True) -> bool:
        img = self.img
        (tw, th), base = cv2.getTextSize(text, FONT, self.scale, 1)
        h, w = img.shape[:2]
        x = int(min(max(0, org[0]), max(0, w - tw - 2)))
        y = int(min(max(th + 2, org[1]), h - 2))
        r = (x, y - th - 2, x + tw + 2, y + base - 1)
        if any(r[0] < q[2] and q[0] < r[2] and r[1] < q[3] and q[1] < r[3] for q in self.rects):
            return False
        self.rects.append(r)
        if box:
            cv2.rectangle(img, r[:2], r[2:], color, -1)
            lum = 0.299 * color[0] + 0.587 * color[1] + 0.114 * color[2]
            cv2.putText(img, text, (x + 1, y - 1), FONT, self.scale, (0, 0, 0) if lum > 140 else (255, 255, 255), 1,
                        cv2.LINE_AA)
        else:
            cv2.putText(img, text, (x + 1, y - 1), FONT, self.scale, color, 1, cv2.LINE_AA)
        return True


def draw_camera(img, lidar2img, boxes: FrameBoxes, name: str | None = None, near=NEAR, thickness=2, labels=True,
                min_label_px=16):
    """Project every box of one frame into one camera image (in place); returns ``img``.

    Each visible box gets its 12 edges, a cross on its front face, a filled dot of its colour at
    its projected centre (when the centre is in front of the camera and in the image) and, when
    it is wholly in front of the camera and at least ``min_label_px`` tall, a tag with its id (or
    class) above it (tags that would overlap a nearer box's tag are left out).
    """
    h, w = img.shape[:2]
    if len(boxes):
        corners = box_corners(boxes.center, boxes.size, boxes.yaw)
        m = np.asarray(lidar2img, dtype=np.float64)
        hc = boxes.center @ m[:3, :3].T + m[:3, 3]
        order = np.argsort(-hc[:, 2])  # far boxes first, near ones drawn on top
        tags = []
        for k in order:
            if not draw_box_camera(img, m, corners[k], boxes.colors[k], thickness, near):
                continue
            if hc[k, 2] >= near:
                u, v = hc[k, :2] / hc[k, 2]
                if 0 <= u < w and 0 <= v < h:
                    cv2.circle(img, (int(round(u)), int(round(v))), 4, boxes.colors[k], -1, cv2.LINE_8)
            hk = corners[k] @ m[:3, :3].T + m[:3, 3]
            front = hk[:, 2] >= near
            if labels and front.all():
                uv = hk[:, :2] / hk[:, 2:3]
                if uv[:, 1].max() - uv[:, 1].min() >= min_label_px:
                    tags.append((k, uv[:, 0].min(), uv[:, 1].min() - 2))
        placer = _Labels(img)
        if name:
            placer.rects.append((0, 0, 12 + 10 * len(name), 22))  # the camera's name, top-left
        for k, u, v in reversed(tags):  # nearest first: they win the space
            text = boxes.keys[k] if boxes.keys[k] is not None else boxes.names[k]
            placer.place(_short(text), (u, v), boxes.colors[k])
    if name:
        cv2.putText(img, name.replace("CAM_", ""), (6, 16), FONT, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, name.replace("CAM_", ""), (6, 16), FONT, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _short(text) -> str:
    text = str(text)
    return text if len(text) <= 6 else text[:6]


# ------------------------------------------------------------------------------------ bird's-eye

def forward_axis(lidar2img_front) -> np.ndarray:
    """Unit xy heading of a camera's optical axis in the LiDAR frame (the BEV's 'up')."""
    if lidar2img_front is None:
        return np.array([1.0, 0.0])
    f = np.asarray(lidar2img_front, dtype=np.float64)[2, :2]
    n = np.linalg.norm(f)
    return f / n if n > 1e-9 else np.array([1.0, 0.0])


class BEV:
    """Maps LiDAR-frame xy (metres) to pixels of a square image: ego at the centre, ``forward`` up."""

    def __init__(self, size: int, range_m: float, forward=(1.0, 0.0)):
        self.size, self.range_m = int(size), float(range_m)
        self.scale = self.size / (2 * self.range_m)
        f = np.asarray(forward, dtype=np.float64)
        self.fwd = f / np.linalg.norm(f)
        self.right = np.array([self.fwd[1], -self.fwd[0]])

    def px(self, xy) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)[..., :2]
        c = self.size / 2
        u = c + (xy @ self.right) * self.scale
        v = c - (xy @ self.fwd) * self.scale
        return np.stack([u, v], axis=-1)


def _footprint(center, size, yaw):
    return box_corners(center, size, yaw)[..., [0, 1, 5, 4], :2]  # top face: front-left, front-right, back-r, back-l


def draw_gt_camera(img, lidar2img, gt, near=NEAR):
    """Ground-truth boxes (center [G,3], size [G,3], yaw [G]) as thin grey wire frames in one camera (in place)."""
    corners = box_corners(*gt)
    m = np.asarray(lidar2img, dtype=np.float64)
    for k in range(len(corners)):
        draw_box_camera(img, m, corners[k], GT_COLOR, 1, near)
    return img


def draw_legend(img, tracking: bool, gt: bool):
    """The BEV's key, bottom-left: ego, ground truth, and for tracking results what colour, tag, trail and
    forecast mean (detections: colour = class, tag = class)."""
    rows = [("ego", "ego")]
    if gt:
        rows.append(("gt", "ground truth (grey outline)"))
    if tracking:
        rows += [("box", "track: colour and tag = track id"), ("trail", "trail: its past positions"),
                 ("forecast", "forecast: predicted path (dots)")]
    else:
        rows.append(("box", "detection: colour and tag = class"))
    x0, y0 = 8, img.shape[0] - 8 - 15 * len(rows)
    cv2.rectangle(img, (x0 - 4, y0 - 6), (x0 + 218, y0 + 15 * len(rows) - 2), (34, 37, 42), -1)
    for i, (kind, text) in enumerate(rows):
        y = y0 + 15 * i + 4
        if kind == "ego":
            cv2.rectangle(img, (x0, y - 3), (x0 + 18, y + 3), (235, 235, 235), -1)
        elif kind == "gt":
            cv2.rectangle(img, (x0, y - 4), (x0 + 18, y + 4), GT_COLOR, 1, cv2.LINE_AA)
        elif kind == "box":
            cv2.rectangle(img, (x0, y - 4), (x0 + 18, y + 4), (80, 200, 255), 2, cv2.LINE_AA)
        elif kind == "trail":
            cv2.line(img, (x0, y), (x0 + 18, y), (80, 200, 255), 2, cv2.LINE_AA)
        else:
            _dotted(img, np.array([[x0, y], [x0 + 18, y]], float), (80, 200, 255))
        cv2.putText(img, text, (x0 + 26, y + 4), FONT, 0.36, (215, 215, 215), 1, cv2.LINE_AA)
    return img


def draw_bev(boxes: FrameBoxes, gt=None, trails=None, size=540, range_m=55.0, forward=(1.0, 0.0),
             title: str | None = None, labels=True, legend: bool | None = None):
    """Bird's-eye view of one frame (new RGB image).

    ``gt``: optional (center [G,3], size [G,3], yaw [G]) drawn faint grey; ``trails``: optional
    {key: ([P, 2] LiDAR-frame xy of past centres, colour)} drawn as polylines; each box's
    ``forecast`` (when present) is a dotted line from its centre. ``legend`` (a tracking-results
    key when True, a detection key when False, none when None) is drawn bottom-left.
    """
    img = np.empty((size, size, 3), np.uint8)
    img[:] = BG_BEV
    bev = BEV(size, range_m, forward)
    c = (size // 2, size // 2)
    for r in range(10, int(range_m) + 1, 10):
        cv2.circle(img, c, int(r * bev.scale), (52, 56, 62), 1, cv2.LINE_AA)
        p = bev.px(bev.fwd * r + bev.right * 0.0)
        cv2.putText(img, f"{r}m", (int(p[0]) + 3, int(p[1]) + 12), FONT, 0.33, (90, 96, 104), 1, cv2.LINE_AA)
    # ego: a 4.5 x 1.9 m rectangle pointing forward
    ego = _footprint(np.zeros(3), np.array([1.9, 4.5, 1.6]), np.arctan2(bev.fwd[1], bev.fwd[0]))
    cv2.fillPoly(img, [np.round(bev.px(ego)).astype(np.int32)], (235, 235, 235), cv2.LINE_AA)
    if gt is not None and len(gt[0]):
        fp = np.round(bev.px(_footprint(*gt))).astype(np.int32)
        cv2.polylines(img, list(fp), True, GT_COLOR, 1, cv2.LINE_AA)
    if trails:
        for pts, color in trails.values():
            if len(pts) >= 2:
                cv2.polylines(img, [np.round(bev.px(pts)).astype(np.int32)], False, color, 2, cv2.LINE_AA)
    if len(boxes):
        fp = bev.px(_footprint(boxes.center, boxes.size, boxes.yaw))
        overlay = img.copy()
        for k in range(len(boxes)):
            cv2.fillPoly(overlay, [np.round(fp[k]).astype(np.int32)], boxes.colors[k], cv2.LINE_AA)
        img[:] = cv2.addWeighted(overlay, 0.45, img, 0.55, 0)
        ctr = bev.px(boxes.center)
        for k in range(len(boxes)):
            col = boxes.colors[k]
            cv2.polylines(img, [np.round(fp[k]).astype(np.int32)], True, col, 2, cv2.LINE_AA)
            front = (fp[k][0] + fp[k][1]) / 2
            cv2.line(img, tuple(np.round(ctr[k]).astype(int)), tuple(np.round(front).astype(int)), col, 1, cv2.LINE_AA)
            f = boxes.forecast[k]
            if f is not None and len(f):
                pts = np.concatenate([boxes.center[k:k + 1, :2], f], axis=0)
                _dotted(img, bev.px(pts), col)
        if labels:  # nearest to the ego first; overlapping tags left out
            placer = _Labels(img, scale=0.35)
            for k in np.argsort(np.hypot(boxes.center[:, 0], boxes.center[:, 1])):
                p = ctr[k]
                if 0 <= p[0] < size and 0 <= p[1] < size:
                    text = boxes.keys[k] if boxes.keys[k] is not None else boxes.names[k]
                    placer.place(_short(text), (p[0] + 6, p[1] - 4), boxes.colors[k], box=False)
    if title:
        cv2.putText(img, title, (8, 18), FONT, 0.45, (230, 230, 230), 1, cv2.LINE_AA)
    if legend is not None:
        draw_legend(img, tracking=legend, gt=gt is not None)
    return img


def _dotted(img, pts, color, step=6.0):
    """Dots every ``step`` pixels along a polyline."""
    pts = np.asarray(pts, dtype=np.float64)
    carry = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        d = float(np.linalg.norm(b - a))
        s = carry
        while s <= d:
            p = a + (b - a) * (s / d if d > 0 else 0)
            cv2.circle(img, (int(round(p[0])), int(round(p[1]))), 2, color, -1, cv2.LINE_AA)
            s += step
        carry = s - d
    cv2.circle(img, tuple(np.round(pts[-1]).astype(int)), 3, color, 1, cv2.LINE_AA)


# ---------------------------------------------------------------------------------------- layout

def compose_frame(cams: dict, bev, header: str | None = None, tile_wh=None):
    """Cameras in the nuScenes 2 x 3 layout with the BEV (resized to the grid's height) on the right.

    ``cams``: channel -> RGB image (missing channels are black tiles). Output RGB, even width/height.
    """
    if tile_wh is None:
        any_img = next(iter(cams.values()))
        tile_wh = (any_img.shape[1], any_img.shape[0])
    tw, th = tile_wh
    rows = []
    for row in LAYOUT:
        tiles = []
        for ch in row:
            im = cams.get(ch)
            if im is None:
                im = np.zeros((th, tw, 3), np.uint8)
                cv2.putText(im, f"{ch.replace('CAM_', '')}: no image", (8, 20), FONT, 0.45, (160, 160, 160), 1)
            elif im.shape[:2] != (th, tw):
                im = cv2.resize(im, (tw, th), interpolation=cv2.INTER_AREA)
            tiles.append(im)
        rows.append(np.concatenate(tiles, axis=1))
    grid = np.concatenate(rows, axis=0)
    gh = grid.shape[0]
    if bev.shape[0] != gh:
        bev = cv2.resize(bev, (gh, gh), interpolation=cv2.INTER_AREA)
    frame = np.concatenate([grid, bev], axis=1)
    if header:
        bar = np.full((24, frame.shape[1], 3), 16, np.uint8)
        cv2.putText(bar, header, (8, 17), FONT, 0.5, (235, 235, 235), 1, cv2.LINE_AA)
        frame = np.concatenate([bar, frame], axis=0)
    h, w = frame.shape[:2]
    return np.ascontiguousarray(frame[: h - h % 2, : w - w % 2])


def class_name(label: int) -> str:
    return DETECTION_CLASSES[int(label)] if 0 <= int(label) < len(DETECTION_CLASSES) else "?"
