"""nuScenes-format DATAROOT -> list of :class:`SceneData` (fixed-shape per-scene arrays).

    scenes = load_scenes("/data/nuscenes", "v1.0-trainval", "val")

Per keyframe: the cameras' images resized + bottom-cropped like PF-Track, each camera's
lidar2img after that, l2g, timestamp; GT boxes of the 10 detection classes in that frame's
LiDAR coordinates (box code of docs/METHOD.md §1.3), velocity as the devkit's ``box_velocity``
rotated into the LiDAR frame (z velocity zeroed first, as mmdet3d does; an undefined velocity
-- a lone annotation, or neighbours more than 1.5 s (centred: 3 s) apart -- becomes 0 with ``gt_velocity_valid`` False,
mmdet3d's NaN -> 0 rule), stable instance ids, future centres of up to ``future_len``
keyframes (same instance, frame-t LiDAR coordinates) with a mask, visibility and point counts.
GT boxes of all point counts are kept (evaluation drops empty ones; training may too).
"""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from pfjax.classes import CAMERAS, DETECTION_CLASSES, category_to_detection_name
from pfjax.data import validate as V
from pfjax.data.cache import ImageCache, config_hash, default_cache_dir, sources_hash
from pfjax.data.calib import ground_plane, lidar_to_global, lidar_to_image, resize_crop
from pfjax.data.images import decode_all, image_size
from pfjax.data.scene import annotation_neighbours, keyframe_sample_data, scene_samples
from pfjax.data.splits import split_source
from pfjax.data.tables import Tables
from pfjax.data.types import SceneData
from pfjax.errors import DatasetError
from pfjax.geometry import encode_boxes, invert_transform, quaternion_to_matrix

LIDAR = "LIDAR_TOP"


@dataclasses.dataclass(frozen=True)
class LoaderConfig:
    """How scenes become arrays. Defaults = PF-Track-S on nuScenes (1600x900 -> x0.5 -> bottom
    800x320). For the world at its default 640x360, ``final_size=(640, 256)`` keeps the same
    fraction of rows without resizing. The image cache holds W*H*3 bytes per camera image
    (800x320: 0.77 MB, i.e. 4.6 MB per six-camera keyframe), one file per scene and config."""

    final_size: tuple = (800, 320)      # (W, H) of every image after resize + crop (PF-Track-S)
    resize_scale: float | None = None   # resize factor; None: max(fH/H, fW/W) (PF-Track test-time)
    cameras: tuple = CAMERAS            # channels stacked, in this order
    gt_capacity: int = 256              # G: GT slots per frame; extra boxes: the farthest dropped, warned
    future_len: int = 12                # F: future keyframes per GT box
    velocity_max_time_diff: float = 1.5  # devkit box_velocity's max_time_diff (s)
    cache: bool = True                  # cache decoded images on disk
    cache_dir: str | None = None        # None: $PFJAX_CACHE_DIR or ~/.cache/pfjax/images
    mmap: bool = True                   # cached images come back as read-only memory maps
    num_workers: int | None = None      # image decoding threads; None: min(8, cpus)
    lidar_points: int = 0               # P: LIDAR_TOP keyframe points per frame (evenly subsampled, NaN-padded)
                                        # for dense depth targets; 0: the sweeps are not read

    def __post_init__(self):
        w, h = self.final_size
        if not (int(w) == w > 0 and int(h) == h > 0):
            raise ValueError(f"final_size must be two positive integers (W, H), got {self.final_size}")
        if self.resize_scale is not None and not self.resize_scale > 0:
            raise ValueError(f"resize_scale must be > 0 or None, got {self.resize_scale}")
        if self.gt_capacity < 1 or self.future_len < 0:
            raise ValueError(f"need gt_capacity >= 1 and future_len >= 0, got {self.gt_capacity}, {self.future_len}")
        if not self.cameras:
            raise ValueError("cameras must name at least one channel")
        if self.lidar_points < 0:
            raise ValueError(f"lidar_points must be >= 0, got {self.lidar_points}")

    def preprocess_key(self) -> dict:
        return dict(final_size=list(self.final_size), resize_scale=self.resize_scale, method="pil-draft+cv2-area/linear")


def loader_config(cfg, *, training: bool = False, **kw) -> LoaderConfig:
    """The loader settings a model config (``pfjax.configs.Config``) asks for: its cameras and image size;
    ``training``: also the images at the largest random scale (``train.resize_range``, the clip sampler
    crops them), ``train.gt_capacity`` GT slots and ``model.fut_len`` future keyframes. ``kw`` on top."""
    m = cfg.model
    w, h = m.image_size
    s = max(cfg.train.resize_range) if training else 1.0
    base = dict(final_size=(int(round(w * s)), int(round(h * s))), cameras=tuple(CAMERAS[: m.num_cameras]))
    if training:
        base.update(gt_capacity=cfg.train.gt_capacity, future_len=m.fut_len,
                    lidar_points=cfg.train.lidar_points if m.centre_head and cfg.train.depth_weight > 0 else 0)
    return LoaderConfig(**{**base, **kw})


def split_scene_names(tables: Tables, split: str) -> list[str]:
    """Scene names of ``split`` present in the scene table, in table order.

    'all': every scene; otherwise the first of DATAROOT/VERSION/splits.json, DATAROOT/splits.json
    and the official nuScenes lists that names the split (:mod:`pfjax.data.splits`).
    """
    names = [rec["name"] for rec in tables.tables["scene"].values()]
    if split == "all":
        chosen, source = names, tables.file("scene")
    else:
        wanted, source, _ = split_source(tables.root, tables.version, split)
        wanted = set(wanted)
        chosen = [n for n in names if n in wanted]
    if not chosen:
        raise DatasetError("split selects no scene of this dataset", file=source, field="split", value=split)
    return chosen


def load_scenes(dataroot, version: str, split: str, cfg: LoaderConfig | None = None,
                progress: bool = True, tables: Tables | None = None) -> list[SceneData]:
    """Every scene of ``split`` as a SceneData; bad data raises one DatasetError.

    ``tables``: DATAROOT/VERSION already read (``Tables(dataroot, version)``), to read it once."""
    cfg = cfg or LoaderConfig()
    tables = tables if tables is not None else Tables(dataroot, version)
    names = split_scene_names(tables, split)
    by_name = tables.scenes_by_name()
    cache = ImageCache(cfg.cache_dir or default_cache_dir()) if cfg.cache else None
    it = names
    if progress:
        from tqdm import tqdm
        it = tqdm(names, desc=f"load {split}", unit="scene")
    return [load_scene(tables, by_name[n], cfg, cache) for n in it]


def load_scene(tables: Tables, scene: dict, cfg: LoaderConfig, cache: ImageCache | None) -> SceneData:
    samples = scene_samples(tables, scene)
    T, N, G, F = len(samples), len(cfg.cameras), cfg.gt_capacity, cfg.future_len
    f_cs, f_ep = tables.file("calibrated_sensor"), tables.file("ego_pose")
    l2g = np.zeros((T, 4, 4))
    ground = np.zeros((T, 4), np.float32)
    lidar2img = np.zeros((T, N, 4, 4))
    jobs = []
    points = np.full((T, cfg.lidar_points, 3), np.nan, np.float32)
    for t, sample in enumerate(samples):
        sds = keyframe_sample_data(tables, sample, (LIDAR,) + tuple(cfg.cameras))
        lid = sds[LIDAR]
        l_cs = _checked(tables, "calibrated_sensor", lid["calibrated_sensor_token"], lid, f_cs)
        l_ep = _checked(tables, "ego_pose", lid["ego_pose_token"], lid, f_ep)
        l2g[t] = lidar_to_global(l_cs, l_ep)
        ground[t] = ground_plane(l_cs)
        if cfg.lidar_points:
            xyz = lidar_sweep(V.safe_path(tables.root, lid["filename"], tables.file("sample_data"), lid["token"]),
                              tables.file("sample_data"), lid["token"], lid["filename"])
            keep = np.linspace(0, len(xyz) - 1, cfg.lidar_points).astype(int) if len(xyz) > cfg.lidar_points else slice(None)
            xyz = xyz[keep]
            points[t, :len(xyz)] = xyz
        for n, ch in enumerate(cfg.cameras):
            sd = sds[ch]
            cs = _checked(tables, "calibrated_sensor", sd["calibrated_sensor_token"], sd, f_cs, camera=True)
            ep = _checked(tables, "ego_pose", sd["ego_pose_token"], sd, f_ep)
            path = V.safe_path(tables.root, sd["filename"], tables.file("sample_data"), sd["token"])
            wh = (sd.get("width") or 0, sd.get("height") or 0)
            if not (wh[0] > 0 and wh[1] > 0):
                wh = image_size(path, tables.file("sample_data"), sd["token"], sd["filename"])
            _, _, aug = resize_crop(wh[0], wh[1], cfg.final_size, cfg.resize_scale)
            lidar2img[t, n] = lidar_to_image(l2g[t], cs, ep, aug)
            jobs.append(dict(path=path, file=tables.file("sample_data"), token=sd["token"],
                             filename=sd["filename"], expect_wh=wh))
    gt = _ground_truth(tables, samples, l2g, G, F, cfg.velocity_max_time_diff)
    images = _images(tables, scene, jobs, cfg, cache).reshape(T, N, cfg.final_size[1], cfg.final_size[0], 3)
    if gt["dropped"]:
        warnings.warn(f"scene {scene['name']}: {gt['dropped']} GT boxes beyond gt_capacity={G} dropped "
                      f"(farthest first): a frame held more boxes than the {G} slots training matches against, so "
                      f"the farthest are neither targets nor scored in training; raise it with "
                      f"--config NAME:gt_capacity=N (128 holds every box of a synthetic frame in range)", stacklevel=3)
    return SceneData(
        name=scene["name"], token=scene["token"], sample_tokens=[s["token"] for s in samples],
        camera_names=tuple(cfg.cameras), images=images, lidar2img=lidar2img.astype(np.float32), l2g=l2g,
        timestamp=np.array([s["timestamp"] for s in samples], np.float64) * 1e-6,
        gt_boxes=gt["boxes"], gt_labels=gt["labels"], gt_ids=gt["ids"], gt_mask=gt["mask"],
        gt_future=gt["future"], gt_future_mask=gt["future_mask"], gt_visibility=gt["visibility"],
        gt_num_lidar_pts=gt["lidar_pts"], gt_num_radar_pts=gt["radar_pts"], gt_tokens=gt["tokens"],
        instance_tokens=gt["instances"], gt_velocity_valid=gt["velocity_valid"], gt_dropped=gt["dropped"],
        lidar_points=points if cfg.lidar_points else None, ground=ground)


def lidar_sweep(path, file: str, token: str, filename: str) -> np.ndarray:
    """A nuScenes ``.pcd.bin`` sweep (float32 x, y, z, intensity, ring per point, LiDAR frame) -> [P, 3]
    float32 x, y, z; a missing or truncated file is one DatasetError naming it."""
    try:
        raw = np.fromfile(path, dtype=np.float32)
    except OSError as e:
        raise DatasetError(f"cannot read LiDAR sweep ({e.strerror})", file=file, token=token, field="filename",
                           value=filename) from None
    if raw.size % 5:
        raise DatasetError(f"LiDAR sweep of {raw.size} floats is not whole points of 5 (x, y, z, intensity, ring)",
                           file=file, token=token, field="filename", value=filename)
    xyz = raw.reshape(-1, 5)[:, :3]
    return xyz[np.isfinite(xyz).all(1)]


def _checked(tables: Tables, table: str, token: str, sd: dict, file: str, camera: bool = False) -> dict:
    field = "calibrated_sensor_token" if table == "calibrated_sensor" else "ego_pose_token"
    rec = tables.get(table, token, referrer="sample_data", ref_token=sd["token"], ref_field=field)
    V.pose(rec, file)
    if camera:
        V.intrinsic(rec, file)
    return rec


def _images(tables, scene, jobs, cfg, cache) -> np.ndarray:
    """[T*N, fH, fW, 3] uint8: from the cache when its key matches, else decoded (into the cache)."""
    shape = (len(jobs), cfg.final_size[1], cfg.final_size[0], 3)
    if cache is None:
        return decode_all(jobs, cfg.final_size, cfg.resize_scale, cfg.num_workers)
    names = [j["filename"] for j in jobs]
    path = cache.path(scene["token"], config_hash(cfg.preprocess_key()), sources_hash(tables.root, names))
    arr = cache.load(path, cfg.mmap)
    if arr is not None and arr.shape == shape:
        return arr
    arr = decode_all(jobs, cfg.final_size, cfg.resize_scale, cfg.num_workers)
    try:
        cache.save(path, arr)
    except OSError as e:  # unwritable or full cache folder: go on without it
        warnings.warn(f"image cache not written ({e}); loading without it", stacklevel=3)
        return arr
    return cache.load(path, True) if cfg.mmap else arr


def _ground_truth(tables: Tables, samples: list, l2g: np.ndarray, G: int, F: int, max_dt: float) -> dict:
    T = len(samples)
    f_ann = tables.file("sample_annotation")
    g2l = invert_transform(l2g)
    instances: dict[str, int] = {}
    frames = []  # per frame: list of (ann, label, instance index, global centre)
    for sample in samples:
        rows = []
        for ann in tables.anns_of_sample.get(sample["token"], []):
            label = category_to_detection_name(tables.category_name(ann))
            if label is None:
                continue
            V.annotation(ann, f_ann)
            inst = instances.setdefault(ann["instance_token"], len(instances))
            rows.append((ann, DETECTION_CLASSES.index(label), inst))
        frames.append(rows)
    centre_at = [{inst: np.asarray(a["translation"], np.float64) for a, _, inst in rows} for rows in frames]

    out = dict(boxes=np.zeros((T, G, 10), np.float32), labels=np.full((T, G), -1, np.int32),
               ids=np.full((T, G), -1, np.int32), mask=np.zeros((T, G), bool),
               future=np.zeros((T, G, F, 2), np.float32), future_mask=np.zeros((T, G, F), bool),
               visibility=np.zeros((T, G), np.int32), lidar_pts=np.zeros((T, G), np.int32),
               radar_pts=np.zeros((T, G), np.int32), tokens=np.full((T, G), "", object),
               velocity_valid=np.zeros((T, G), bool), dropped=0, instances=list(instances))
    for t, rows in enumerate(frames):
        if not rows:
            continue
        r_g2l = g2l[t, :3, :3]
        centre = np.stack([np.asarray(a["translation"], np.float64) for a, _, _ in rows]) @ r_g2l.T + g2l[t, :3, 3]
        if len(rows) > G:
            keep = np.sort(np.argsort(np.hypot(centre[:, 0], centre[:, 1]), kind="stable")[:G])
            out["dropped"] += len(rows) - G
            rows, centre = [rows[i] for i in keep], centre[keep]
        rot = r_g2l @ quaternion_to_matrix(np.array([a["rotation"] for a, _, _ in rows], np.float64))
        yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
        vel_g = np.stack([box_velocity(tables, a, max_dt) for a, _, _ in rows])
        valid = np.isfinite(vel_g).all(-1)
        vel_g = np.where(valid[:, None], vel_g, 0.0) * np.array([1.0, 1.0, 0.0])
        vel = vel_g @ r_g2l.T
        size = np.array([a["size"] for a, _, _ in rows], np.float64)
        k = len(rows)
        out["boxes"][t, :k] = encode_boxes(centre, size, yaw, vel[:, :2])
        out["labels"][t, :k] = [lab for _, lab, _ in rows]
        out["ids"][t, :k] = [inst for _, _, inst in rows]
        out["mask"][t, :k] = True
        out["velocity_valid"][t, :k] = valid
        for g, (a, _, inst) in enumerate(rows):
            out["tokens"][t, g] = a["token"]
            out["visibility"][t, g] = _visibility(tables, a)
            out["lidar_pts"][t, g] = V.integer(a, "num_lidar_pts", f_ann, 0)
            out["radar_pts"][t, g] = V.integer(a, "num_radar_pts", f_ann, 0)
        for j in range(min(F, T - 1 - t)):  # future centres: the same instance j + 1 keyframes later
            later = centre_at[t + 1 + j]
            slots = [g for g, (_, _, inst) in enumerate(rows) if inst in later]
            if slots:
                pts = np.stack([later[rows[g][2]] for g in slots])
                out["future"][t, slots, j] = (pts @ r_g2l.T + g2l[t, :3, 3])[:, :2]
                out["future_mask"][t, slots, j] = True
    return out


def _visibility(tables: Tables, ann: dict) -> int:
    """nuScenes visibility token '1'..'4' (or a visibility record's level 'v0-40'...) -> 1..4, else 0."""
    tok = ann.get("visibility_token")
    if isinstance(tok, str) and tok.isdigit():
        return int(tok)
    rec = tables.tables.get("visibility", {}).get(tok) if isinstance(tok, str) else None
    levels = {"v0-40": 1, "v40-60": 2, "v60-80": 3, "v80-100": 4}
    return levels.get(rec.get("level"), 0) if rec else 0


def box_velocity(tables: Tables, ann: dict, max_time_diff: float = 1.5) -> np.ndarray:
    """The devkit's ``NuScenes.box_velocity``: global (vx, vy, vz) m/s, NaN when undefined."""
    prev, nxt = annotation_neighbours(tables, ann)
    if prev is None and nxt is None:
        return np.full(3, np.nan)
    first, last = prev or ann, nxt or ann
    t_first = 1e-6 * tables.get("sample", first["sample_token"], referrer="sample_annotation",
                                ref_token=first["token"], ref_field="sample_token")["timestamp"]
    t_last = 1e-6 * tables.get("sample", last["sample_token"], referrer="sample_annotation",
                               ref_token=last["token"], ref_field="sample_token")["timestamp"]
    dt = t_last - t_first
    if prev is not None and nxt is not None:
        max_time_diff *= 2
    if dt > max_time_diff or dt <= 0:
        return np.full(3, np.nan)
    return (np.asarray(last["translation"], np.float64) - np.asarray(first["translation"], np.float64)) / dt
