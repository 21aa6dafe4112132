"""A PNG of one frame of a Rerun recording (``pfjax viz --rerun``), drawn from the recording's own contents
read back with Rerun's reader (``rerun.chunk.RrdReader``), for places without a viewer (the README's
picture). Not the viewer's screenshot: the 3-D view is a perspective drawing of what the recording holds at
that frame (LiDAR points, GT and track boxes, trails, forecasts, in the ego's LiDAR frame), beside the six
camera images with their 2-D box outlines as logged.

    python experiments/rerun_snapshot.py scene.rrd --frame 10 --out docs/images/rerun_scene.png
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

LAYOUT = ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT")


def frame_contents(path, frame: int) -> dict:
    """entity path -> {component column (short name): value} as of ``frame`` (latest at or before it; static too)."""
    from rerun.chunk import RrdReader

    latest = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        frames = batch.column("frame").to_pylist() if "frame" in names else [None] * batch.num_rows
        for i, f in enumerate(frames):
            if f is not None and f > frame:
                continue
            entity = latest.setdefault(str(chunk.entity_path), {})
            for n in names:
                if ":" not in n:
                    continue
                v = batch.column(n)[i].as_py()
                key = n.split(":")[-1]
                if v is not None and (key not in entity or (f or -1) >= entity[key][0]):
                    entity[key] = (f or -1, v)
    return {e: {k: v for k, (_, v) in d.items()} for e, d in latest.items()}


def _quat_yaw(q):
    x, y, z, w = q
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def draw_3d(ax, contents):
    """A perspective view from behind and above the ego, in its LiDAR frame."""
    from pfjax.geometry import box_corners

    def project(p):   # camera 30 m behind and 22 m above the ego, looking forward and down
        d = p - np.array([0.0, -30.0, 22.0])
        pitch = np.deg2rad(35)
        y, z = d[:, 1] * np.cos(pitch) - d[:, 2] * np.sin(pitch), d[:, 1] * np.sin(pitch) + d[:, 2] * np.cos(pitch)
        ok = y > 1
        return np.stack([d[:, 0] / np.maximum(y, 1e-3), z / np.maximum(y, 1e-3)], -1), ok
    lidar = contents.get("/world/ego/lidar", {})
    if "positions" in lidar:
        pts = np.asarray(lidar["positions"], float)
        col = np.asarray(lidar.get("colors", [0xAAAAAAFF] * len(pts)), np.uint32)
        rgb = np.stack([(col >> 24) & 255, (col >> 16) & 255, (col >> 8) & 255], -1) / 255
        uv, ok = project(pts)
        ax.scatter(uv[ok, 0], uv[ok, 1], s=0.3, c=rgb[ok], linewidths=0)
    for entity, grey in (("/world/ego/gt", True), ("/world/ego/tracks", False), ("/world/ego/detections", False)):
        e = contents.get(entity, {})
        if "centers" not in e:
            continue
        sizes = 2 * np.asarray(e["half_sizes"], float)
        yaw = np.array([_quat_yaw(q) for q in e.get("quaternions", [[0, 0, 0, 1]] * len(sizes))])
        corners = box_corners(np.asarray(e["centers"], float), sizes[:, [1, 0, 2]], yaw)
        cols = np.asarray(e.get("colors", [0xFFFFFFFF] * len(sizes)), np.uint32)
        for c, colour in zip(corners, cols):
            rgb = (0.6, 0.6, 0.6) if grey else tuple(((int(colour) >> s) & 255) / 255 for s in (24, 16, 8))
            uv, ok = project(c)
            if not ok.all():
                continue
            for a, b in ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)):
                ax.plot(uv[[a, b], 0], uv[[a, b], 1], color=rgb, lw=0.8 if grey else 1.3)
    for entity, style in (("/world/ego/trails", "-"), ("/world/ego/forecasts", ":")):
        e = contents.get(entity, {})
        for strip, colour in zip(e.get("strips", []), e.get("colors", [])):
            uv, ok = project(np.asarray(strip, float))
            rgb = tuple(((int(colour) >> s) & 255) / 255 for s in (24, 16, 8))
            ax.plot(uv[ok, 0], uv[ok, 1], style, color=rgb, lw=1.2)
    ax.set_xlim(-1.3, 1.3)
    ax.set_ylim(-0.9, 0.5)
    ax.set_facecolor("black")
    ax.set_xticks([]), ax.set_yticks([])


def draw_camera(ax, contents, ch):
    import cv2

    e = contents.get(f"/world/ego/{ch}", {})
    if "blob" not in e:
        ax.axis("off")
        return
    blob = e["blob"][0] if isinstance(e["blob"][0], list) else e["blob"]   # (one image: a batch of one blob)
    img = cv2.imdecode(np.asarray(blob, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    ax.imshow(img)
    for entity, grey in ((f"/world/ego/{ch}/gt", True), (f"/world/ego/{ch}/boxes", False)):
        d = contents.get(entity, {})
        for strip, colour in zip(d.get("strips", []), d.get("colors", [])):
            s = np.asarray(strip, float)
            rgb = (0.8, 0.8, 0.8) if grey else tuple(((int(colour) >> k) & 255) / 255 for k in (24, 16, 8))
            ax.plot(s[:, 0], s[:, 1], color=rgb, lw=0.7)
    ax.set_xlim(0, img.shape[1]), ax.set_ylim(img.shape[0], 0)
    ax.set_title(ch, fontsize=7)
    ax.axis("off")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path)
    p.add_argument("--frame", type=int, default=10, help="keyframe number on the recording's frame timeline (from 1)")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    contents = frame_contents(args.recording, args.frame)
    fig = plt.figure(figsize=(12, 7.2), dpi=110)
    gs = fig.add_gridspec(4, 3, height_ratios=[1, 1, 0.55, 0.55], hspace=0.12, wspace=0.03)
    draw_3d(fig.add_subplot(gs[:2, :]), contents)
    for i, ch in enumerate(LAYOUT):
        draw_camera(fig.add_subplot(gs[2 + i // 3, i % 3]), contents, ch)
    fig.suptitle(f"{args.recording.name}, frame {args.frame}: what the recording holds (3-D view above the six "
                 "cameras; GT grey, tracks by id)", fontsize=9)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, bbox_inches="tight", facecolor="white")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
