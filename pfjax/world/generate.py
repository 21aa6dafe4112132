"""Write a synthetic world as a nuScenes v1.0-trainval dataset.

    summary = pfjax.world.generate("worlds/w", scenes=4, val_scenes=2, samples=40)

Layout: ``v1.0-trainval/*.json`` (the 13 tables), ``samples/CAM_*/*.jpg``,
``samples/LIDAR_TOP/*.pcd.bin`` (the keyframe sweep of a simulated 32-beam LiDAR,
pfjax.world.lidar: x, y, z, intensity, ring as float32, as nuScenes stores it and the devkit's
``LidarPointCloud.from_file`` reads it), ``maps/<token>.png`` (the
drivable area, 0.1 m/pixel, one per log), ``splits.json`` and ``pfjax_world.json`` (the
generator arguments, used by ``render_ids`` to rebuild a scene).
"""
from __future__ import annotations

import functools
import json
import time
from pathlib import Path

import cv2
import numpy as np

from pfjax.classes import CAMERAS
from pfjax.world import render as RD
from pfjax.world import road as R
from pfjax.world import tables as TB
from pfjax.world.lidar import lidar_sweep
from pfjax.world.scenario import DIFFICULTY, build_scene

VERSION = "v1.0-trainval"
DEFAULT_RESOLUTION = (640, 360)
_SPLITS = json.loads((Path(__file__).parent / "nuscenes_splits.json").read_text())


def scene_names(scenes: int, val_scenes: int) -> list[tuple[str, str, int]]:
    """(name, split, index) of every scene: train names from the official train list, val from val."""
    if scenes > len(_SPLITS["train"]) or val_scenes > len(_SPLITS["val"]):
        raise ValueError(f"at most {len(_SPLITS['train'])} train and {len(_SPLITS['val'])} val scenes")
    return ([(_SPLITS["train"][i], "train", i) for i in range(scenes)]
            + [(_SPLITS["val"][i], "val", i) for i in range(val_scenes)])


def _annotate(scene, resolution, images=None):
    """Render all views of all frames; per-frame annotation data (active, visibility, points)."""
    T, N = scene.center.shape[:2]
    lidar_xy = scene.ego_xy + 0.94 * np.stack([np.cos(scene.ego_yaw), np.sin(scene.ego_yaw)], -1)
    dist = np.linalg.norm(scene.center[..., :2] - lidar_xy[:, None], axis=-1)  # [T, N]
    active = _annotate_active(scene)
    tile = RD.noise_tile(scene, resolution)
    vis = np.zeros((T, N))
    lidar = np.zeros((T, N), np.int64)
    radar = np.zeros((T, N), np.int64)
    for k in range(T):
        px, area = np.zeros(N), np.zeros(N)
        for c, ch in enumerate(CAMERAS):
            out = RD.render_view(scene, k, ch, resolution)
            px += out["visible_px"]
            area += out["area_px"]
            if images is not None:
                images(k, ch, RD.finish_image(out["image"], scene, k, c, tile))
        frac = np.where(px > 0, np.minimum(px / np.maximum(area, 1e-9), 1.0), 0.0)
        face = np.maximum(scene.wlh[:, 0], scene.wlh[:, 1]) * scene.wlh[:, 2]
        d2 = np.maximum(dist[k], 2.0) ** 2
        lidar[k] = np.where(px > 0, np.clip(np.round(frac * face * 7500 / d2), 1, 8000), 0)
        vehicle = np.array([c.startswith("vehicle") for c in scene.category])
        radar[k] = np.where(px > 0, np.round(frac * np.where(vehicle, 8.0, 1.5) * 30 / np.maximum(dist[k], 5)), 0)
        vis[k] = frac
    return dict(active=active, visibility=vis, lidar=lidar, radar=radar)


def _write_scene(job):
    """Build, render and write one scene's files; returns (table records, (wall s, CPU s))."""
    out, seed, name, split, index, samples, difficulty, resolution = job
    out = Path(out)
    t0, c0 = time.perf_counter(), time.process_time()
    scene = build_scene(seed, split, index, name, samples, difficulty, resolution)
    ts0 = TB.BASE_TIMESTAMP + ((0 if split == "train" else 1000) + index) * 1_000_000_000
    jpgs = {}
    ann = _annotate(scene, resolution, images=lambda k, ch, img: jpgs.__setitem__((k, ch), img))
    recs, files = TB.scene_records(scene, seed, resolution, ts0, ann)
    for k in range(samples):
        for ch in CAMERAS:
            sd_tok = TB.token(seed, "sample_data", name, ch, k)
            cv2.imwrite(str(out / files[sd_tok]), jpgs[(k, ch)], [cv2.IMWRITE_JPEG_QUALITY, 90])
        lidar_sweep(scene, k).tofile(str(out / files[TB.token(seed, "sample_data", name, "LIDAR_TOP", k)]))
    cv2.imwrite(str(out / recs["map"][0]["filename"]), R.drivable_mask(scene.road, scene.map_size))
    return recs, (time.perf_counter() - t0, time.process_time() - c0)


def generate(out, scenes: int = 4, val_scenes: int = 2, samples: int = 40, seed: int = 0,
             resolution=DEFAULT_RESOLUTION, difficulty: str = "default", progress: bool = True,
             workers: int = 1) -> dict:
    """Write the world to ``out``; returns a summary dict (counts, seconds, bytes).

    ``workers`` > 1 renders scenes in parallel processes; the output is byte-identical.
    """
    from tqdm import tqdm
    if difficulty not in DIFFICULTY:
        raise ValueError(f"difficulty must be one of {sorted(DIFFICULTY)}, got {difficulty!r}")
    if samples < 2:
        raise ValueError("samples must be >= 2")
    if scenes < 0 or val_scenes < 0 or scenes + val_scenes == 0:
        raise ValueError(f"need at least one scene, got scenes={scenes}, val_scenes={val_scenes}")
    if min(resolution) < 16:
        raise ValueError(f"resolution must be at least 16x16, got {resolution}")
    out = Path(out)
    resolution = (int(resolution[0]), int(resolution[1]))
    names = scene_names(scenes, val_scenes)
    for ch in list(CAMERAS) + ["LIDAR_TOP"]:
        (out / "samples" / ch).mkdir(parents=True, exist_ok=True)
    (out / "maps").mkdir(parents=True, exist_ok=True)
    tables = {t: [] for t in TB.TABLES}
    tables.update(TB.fixed_tables(seed))
    start = time.perf_counter()
    jobs = [(str(out), seed, name, split, index, samples, difficulty, resolution) for name, split, index in names]
    if workers > 1 and len(jobs) > 1:
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
            results = list(tqdm(pool.imap(_write_scene, jobs), total=len(jobs), desc="world", unit="scene",
                                disable=not progress))
    else:
        results = [_write_scene(j) for j in tqdm(jobs, desc="world", unit="scene", disable=not progress)]
    per_scene = [r[1] for r in results]
    for recs, _ in results:  # scene order, whatever the worker order
        for t in TB.TABLES:
            if t not in ("category", "attribute", "visibility", "sensor"):
                tables[t].extend(recs[t])
    TB.write_tables(out / VERSION, tables)
    splits = {"train": [n for n, s, _ in names if s == "train"], "val": [n for n, s, _ in names if s == "val"]}
    (out / "splits.json").write_text(json.dumps(splits, indent=1))
    (out / "pfjax_world.json").write_text(json.dumps(dict(
        version=VERSION, seed=seed, samples=samples, resolution=list(resolution), difficulty=difficulty,
        scenes={n: [s, i] for n, s, i in names}), indent=1))
    seconds = time.perf_counter() - start
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    summary = dict(dataroot=str(out), version=VERSION, scenes=len(names), train=len(splits["train"]),
                   val=len(splits["val"]), samples=len(tables["sample"]), images=len(tables["sample"]) * len(CAMERAS),
                   instances=len(tables["instance"]), annotations=len(tables["sample_annotation"]),
                   zero_point_annotations=sum(a["num_lidar_pts"] == 0 for a in tables["sample_annotation"]),
                   resolution=list(resolution), difficulty=difficulty, seconds=round(seconds, 2),
                   seconds_per_scene=round(float(np.mean([p[0] for p in per_scene])), 3),
                   cpu_seconds_per_scene=round(float(np.mean([p[1] for p in per_scene])), 3),
                   megabytes=round(size / 1e6, 2), megabytes_per_scene=round(size / 1e6 / max(len(names), 1), 2))
    if progress:
        print(f"pfjax world: {summary['scenes']} scenes in {seconds:.1f} s ({summary['seconds_per_scene']:.2f} s/scene, "
              f"{summary['cpu_seconds_per_scene']:.2f} CPU s/scene), {summary['megabytes']:.1f} MB -> {out}")
    return summary


def rebuild_scene(dataroot, scene_name: str):
    """The in-memory Scene behind a generated scene (from ``pfjax_world.json``) and its resolution."""
    meta = (Path(dataroot) / "pfjax_world.json").read_text()
    return _rebuild(meta, scene_name)


@functools.lru_cache(maxsize=8)
def _rebuild(meta_text: str, scene_name: str):
    meta = json.loads(meta_text)
    split, index = meta["scenes"][scene_name]
    res = tuple(meta["resolution"])
    return build_scene(meta["seed"], split, index, scene_name, meta["samples"], meta["difficulty"], res), res


def render_ids(dataroot, scene_name: str, frame: int, channel: str) -> dict:
    """Re-render one camera view of a generated world with its instance-id map.

    The rebuilt scene is cached (a few scenes), so looping over frames and cameras is cheap.
    Returns ``render_view``'s dict plus ``instance_tokens``: {id: instance token} for the
    object ids present in the view that are annotated at this frame (ids are i + 1 for
    scene object i; 0 = sky/ground; negative = unannotated occluders).
    """
    meta = json.loads((Path(dataroot) / "pfjax_world.json").read_text())
    scene, res = rebuild_scene(dataroot, scene_name)
    out = RD.render_view(scene, frame, channel, res)
    ann = _annotate_active(scene)
    out["instance_tokens"] = {int(i): TB.token(meta["seed"], "instance", scene_name, int(i) - 1)
                              for i in np.unique(out["ids"]) if i > 0 and ann[frame, i - 1]}
    return out


def _annotate_active(scene):
    """bool [T, N]: one contiguous annotation interval per object, spanning its frames in range."""
    T, N = scene.center.shape[:2]
    inside = np.linalg.norm(scene.center[..., :2] - scene.ego_xy[:, None], axis=-1) < scene.annotation_range
    active = np.zeros((T, N), bool)
    for i in np.flatnonzero(inside.any(0)):
        f = np.flatnonzero(inside[:, i])
        active[f[0]:f[-1] + 1, i] = True
    return active
