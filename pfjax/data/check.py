"""``pfjax data check``: validate a nuScenes-format dataset the way the loader will use it.

Every table is parsed; every record of the tables the loader reads is validated (finite
poses and boxes, unit quaternions, references that resolve, prev/next chains, filenames
inside DATAROOT); for the chosen split every scene's keyframe chain, every keyframe's
sensors and every keyframe camera image (decoded completely) are checked. The first
problem raises one DatasetError; otherwise a summary dict comes back.
"""
from __future__ import annotations

import collections
import os
from concurrent.futures import ThreadPoolExecutor

from pfjax.classes import CAMERAS, DETECTION_CLASSES, category_to_detection_name
from pfjax.data import validate as V
from pfjax.data.images import verify
from pfjax.data.loader import LIDAR, split_scene_names
from pfjax.data.scene import annotation_neighbours, keyframe_sample_data, scene_samples
from pfjax.data.tables import OPTIONAL_TABLES, Tables


def validate_records(tables: Tables) -> None:
    """Record-level checks over whole tables (not only one split)."""
    t = tables.tables
    f_ep, f_cs, f_sd = tables.file("ego_pose"), tables.file("calibrated_sensor"), tables.file("sample_data")
    for rec in t["ego_pose"].values():
        V.pose(rec, f_ep)
    for tok, rec in t["calibrated_sensor"].items():
        V.pose(rec, f_cs)
        if tables.channel_of_calib[tok].startswith("CAM"):
            V.intrinsic(rec, f_cs)
    for tok, sd in t["sample_data"].items():
        tables.get("sample", sd["sample_token"], referrer="sample_data", ref_token=tok, ref_field="sample_token")
        tables.get("ego_pose", sd["ego_pose_token"], referrer="sample_data", ref_token=tok, ref_field="ego_pose_token")
        tables.channel(sd)
        V.safe_path(tables.root, sd["filename"], f_sd, tok)
        for field in ("prev", "next"):
            if sd.get(field):
                tables.get("sample_data", sd[field], referrer="sample_data", ref_token=tok, ref_field=field)
    for tok, rec in t["sample"].items():
        tables.get("scene", rec["scene_token"], referrer="sample", ref_token=tok, ref_field="scene_token")
    f_ann = tables.file("sample_annotation")
    for tok, ann in t["sample_annotation"].items():
        tables.get("sample", ann["sample_token"], referrer="sample_annotation", ref_token=tok, ref_field="sample_token")
        tables.category_name(ann)
        V.annotation(ann, f_ann)
        annotation_neighbours(tables, ann)


def check_dataset(dataroot, version: str, split: str | None = None, progress: bool = True,
                  cameras=CAMERAS, num_workers: int | None = None) -> dict:
    """Validate and summarise; raises DatasetError on the first problem."""
    tables = Tables(dataroot, version)
    validate_records(tables)
    split = split or "all"
    names = split_scene_names(tables, split)
    by_name = tables.scenes_by_name()
    jobs, n_samples = [], 0
    per_class, ignored = collections.Counter(), collections.Counter()
    zero_pts = zero_lidar = n_ann = 0
    for name in names:
        samples = scene_samples(tables, by_name[name])
        n_samples += len(samples)
        for sample in samples:
            sds = keyframe_sample_data(tables, sample, (LIDAR,) + tuple(cameras))
            for ch in cameras:
                sd = sds[ch]
                jobs.append(dict(path=V.safe_path(tables.root, sd["filename"], tables.file("sample_data"), sd["token"]),
                                 token=sd["token"], filename=sd["filename"],
                                 expect_wh=(sd["width"], sd["height"]) if sd.get("width") and sd.get("height") else None))
            for ann in tables.anns_of_sample.get(sample["token"], []):
                n_ann += 1
                cat = tables.category_name(ann)
                det = category_to_detection_name(cat)
                if det is None:
                    ignored[cat] += 1
                    continue
                per_class[det] += 1
                lidar = V.integer(ann, "num_lidar_pts", tables.file("sample_annotation"), 0)
                radar = V.integer(ann, "num_radar_pts", tables.file("sample_annotation"), 0)
                zero_lidar += lidar == 0
                zero_pts += lidar + radar == 0
    f_sd = tables.file("sample_data")

    def one(job):
        return verify(job["path"], file=f_sd, token=job["token"], filename=job["filename"], expect_wh=job["expect_wh"])

    with ThreadPoolExecutor(num_workers or min(8, os.cpu_count() or 1)) as pool:
        results = pool.map(one, jobs)
        if progress:
            from tqdm import tqdm
            results = tqdm(results, total=len(jobs), desc="check images", unit="img")
        sizes = collections.Counter(f"{w}x{h}" for w, h in results)
    channels = sorted(set(tables.channel_of_calib.values()))
    sweeps = sum(1 for sd in tables.tables["sample_data"].values() if not sd["is_key_frame"])
    return dict(
        dataroot=str(tables.root), version=version, split=split, usable=True,
        scenes=len(names), samples=n_samples, cameras=list(cameras), camera_images=len(jobs),
        image_sizes=dict(sizes), sensor_channels=channels, non_keyframe_sample_data=sweeps,
        annotations=n_ann, annotations_per_class={c: per_class[c] for c in DETECTION_CLASSES},
        annotations_ignored=dict(ignored), boxes_zero_points=int(zero_pts), boxes_zero_lidar_points=int(zero_lidar),
        optional_tables_missing=[n for n in OPTIONAL_TABLES if n not in tables.present],
    )


def format_summary(s: dict) -> str:
    lines = [
        f"dataset {s['dataroot']} ({s['version']}), split {s['split']}: usable",
        f"  scenes {s['scenes']}, samples {s['samples']}, camera images {s['camera_images']} "
        f"({', '.join(f'{k}: {v}' for k, v in s['image_sizes'].items())}), sweeps/non-keyframe sample_data "
        f"{s['non_keyframe_sample_data']}",
        f"  cameras {', '.join(s['cameras'])}",
        f"  annotations {s['annotations']}; per detection class:",
    ]
    lines += [f"    {c:<22} {n}" for c, n in s["annotations_per_class"].items()]
    if s["annotations_ignored"]:
        lines.append("  not a detection class (dropped): " + ", ".join(f"{k} {v}" for k, v in s["annotations_ignored"].items()))
    lines.append(f"  boxes with zero points (lidar+radar): {s['boxes_zero_points']} "
                 f"(zero lidar points: {s['boxes_zero_lidar_points']})")
    if s["optional_tables_missing"]:
        lines.append("  optional tables absent (the loader does not need them): " + ", ".join(s["optional_tables_missing"]))
    return "\n".join(lines)
