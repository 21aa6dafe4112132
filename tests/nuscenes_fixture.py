"""A hand-made nuScenes-format dataset in a style pfjax's world generator does not write.

Differences from the world: LIDAR_TOP rotated -90 deg about z and pitched (like real nuScenes),
cameras with their own ego poses a few ms after the LiDAR, LiDAR sweeps and camera sweeps
(non-keyframe sample_data; their files are not written), a RADAR_FRONT sensor, per-scene
calibration, no log/map/attribute tables, JSON with unusual key order, images of another size,
a non-detection category, and an instance missing from one keyframe. Geometry is made with
scipy's Rotation (scalar-last), independent of pfjax.geometry.

``make_dataset(root)`` returns a ``truth`` dict the tests compare the loader against.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image
from scipy.spatial.transform import Rotation

CAMS = {  # channel -> yaw of the optical axis (deg) about the ego z axis
    "CAM_FRONT": 0.0, "CAM_FRONT_RIGHT": -55.0, "CAM_FRONT_LEFT": 55.0,
    "CAM_BACK": 180.0, "CAM_BACK_LEFT": 110.0, "CAM_BACK_RIGHT": -110.0,
}
# (category, size wlh, start xy (ego frame at t=0), velocity xy m/s, frames absent)
OBJECTS = [
    ("vehicle.car", (1.9, 4.5, 1.6), (14.0, 3.0), (0.0, 0.0), ()),        # parked
    ("vehicle.car", (1.8, 4.2, 1.5), (-12.0, -3.5), (6.0, 0.5), (2,)),    # moving, absent in frame 2
    ("human.pedestrian.adult", (0.7, 0.7, 1.8), (6.0, 8.0), (0.0, -1.2), ()),
    ("movable_object.barrier", (2.0, 0.5, 1.0), (9.0, -6.0), (0.0, 0.0), ()),
    ("animal", (0.5, 1.0, 0.6), (5.0, -4.0), (0.5, 0.0), ()),              # not a detection class
    ("vehicle.bicycle", (0.6, 1.7, 1.3), (-7.0, 5.0), (1.0, 1.0), (0, 1, 2, 4)),  # a lone annotation
]


def quat_wxyz(rot: Rotation) -> list:
    x, y, z, w = rot.as_quat()
    return [float(w), float(x), float(y), float(z)]


def ego_state(t: float):
    """Ego pose at time t (s): drives a gentle left curve from (1000, 2000) at 5 m/s."""
    yaw0, yawrate, v = 0.3, 0.05, 5.0
    yaw = yaw0 + yawrate * t
    x = 1000.0 + v / yawrate * (np.sin(yaw) - np.sin(yaw0))
    y = 2000.0 - v / yawrate * (np.cos(yaw) - np.cos(yaw0))
    return np.array([x, y, 0.1 * t]), Rotation.from_euler("zyx", [yaw, 0.01 * t, 0.005])


class _Tok:
    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def __call__(self):
        return self.rng.bytes(16).hex()


def make_dataset(root, version: str = "v1.0-custom", scene_names=("scene-0061", "scene-0103"),
                 n_samples: int = 5, image_wh=(320, 180), seed: int = 0) -> dict:
    root = Path(root)
    tok = _Tok(seed)
    W, H = image_wh
    T = {n: [] for n in ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor",
                         "sample_annotation", "instance", "category", "visibility")}
    sensors = {ch: tok() for ch in [*CAMS, "LIDAR_TOP", "RADAR_FRONT"]}
    for ch, st in sensors.items():
        T["sensor"].append({"modality": "camera" if ch.startswith("CAM") else ch.split("_")[0].lower(),
                            "channel": ch, "token": st})
    cats = {}
    for name, *_ in OBJECTS:
        if name not in cats:
            cats[name] = tok()
            T["category"].append({"name": name, "description": "", "token": cats[name]})
    for i, lvl in enumerate(["v0-40", "v40-60", "v60-80", "v80-100"]):
        T["visibility"].append({"description": "", "token": str(i + 1), "level": lvl})
    truth = {"scenes": []}
    rng = np.random.default_rng(seed)
    for s_i, sname in enumerate(scene_names):
        t0 = 1_600_000_000_000_000 + s_i * 100_000_000
        fx = 0.55 * W * (1 + 0.02 * s_i)
        K = [[fx, 0.0, W / 2 + 3.0], [0.0, fx, H / 2 - 2.0], [0.0, 0.0, 1.0]]
        calib = {}
        lidar_rot = Rotation.from_euler("zyx", [-np.pi / 2, 0.01, -0.005])
        calib["LIDAR_TOP"] = dict(translation=[0.94, 0.0, 1.84], rotation=quat_wxyz(lidar_rot), camera_intrinsic=[])
        calib["RADAR_FRONT"] = dict(translation=[3.4, 0.0, 0.5], rotation=[1.0, 0.0, 0.0, 0.0], camera_intrinsic=[])
        optical = Rotation.from_matrix([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # camera axes (x right, y down, z fwd)
        for ch, yaw in CAMS.items():
            r = Rotation.from_euler("z", np.deg2rad(yaw)) * optical * Rotation.from_euler("x", 0.02)
            pos = [1.5 * np.cos(np.deg2rad(yaw)) + 0.5, 0.4 * np.sin(np.deg2rad(yaw)), 1.55]
            calib[ch] = dict(translation=pos, rotation=quat_wxyz(r), camera_intrinsic=K)
        cs_tok = {}
        for ch, c in calib.items():
            cs_tok[ch] = tok()
            T["calibrated_sensor"].append({"token": cs_tok[ch], "sensor_token": sensors[ch], **c})

        def add_sd(ch, ts, sample_tok, key, fname, prev_sd):
            pt, pr = ego_state((ts - t0) * 1e-6)
            ep = tok()
            T["ego_pose"].append({"timestamp": ts, "rotation": quat_wxyz(pr), "translation": pt.tolist(), "token": ep})
            sd = {"token": tok(), "sample_token": sample_tok, "ego_pose_token": ep, "calibrated_sensor_token": cs_tok[ch],
                  "timestamp": ts, "fileformat": fname.rsplit(".", 1)[-1], "is_key_frame": key,
                  "height": H if ch.startswith("CAM") else 0, "width": W if ch.startswith("CAM") else 0,
                  "filename": fname, "prev": prev_sd["token"] if prev_sd else "", "next": ""}
            if prev_sd:
                prev_sd["next"] = sd["token"]
            T["sample_data"].append(sd)
            return sd, pt, pr

        scene_tok, sample_toks = tok(), [tok() for _ in range(n_samples)]
        inst_toks = [tok() for _ in OBJECTS]
        last_sd = {}
        last_ann = [None] * len(OBJECTS)
        frames = []
        for k in range(n_samples):
            ts = t0 + k * 500_000
            T["sample"].append({"token": sample_toks[k], "timestamp": ts, "scene_token": scene_tok,
                                "prev": sample_toks[k - 1] if k else "",
                                "next": sample_toks[k + 1] if k + 1 < n_samples else ""})
            frame = {"timestamp": ts, "cams": {}, "anns": []}
            # sweeps between the previous keyframe and this one (lidar 20 Hz, cameras 12 Hz)
            if k:
                for j in range(1, 10):
                    last_sd["LIDAR_TOP"] = add_sd("LIDAR_TOP", ts - 500_000 + j * 50_000, sample_toks[k - (j < 5)],
                                                  False, f"sweeps/LIDAR_TOP/{sname}_{ts}_{j}.pcd.bin",
                                                  last_sd.get("LIDAR_TOP"))[0]
                for j in range(1, 6):
                    for ch in CAMS:
                        last_sd[ch] = add_sd(ch, ts - 500_000 + j * 83_000, sample_toks[k - (j < 3)], False,
                                             f"sweeps/{ch}/{sname}_{ch}_{ts}_{j}.jpg", last_sd.get(ch))[0]
            sd, lpt, lpr = add_sd("LIDAR_TOP", ts, sample_toks[k], True, f"samples/LIDAR_TOP/{sname}_{ts}.pcd.bin",
                                  last_sd.get("LIDAR_TOP"))
            last_sd["LIDAR_TOP"] = sd
            frame["lidar"] = dict(ego_t=lpt, ego_r=lpr, calib=calib["LIDAR_TOP"], token=sd["token"])
            for c_i, ch in enumerate(CAMS):
                cts = ts + 1_000 * (3 + 7 * c_i)  # cameras fire a few ms after the LiDAR
                fname = f"samples/{ch}/{sname}__{ch}__{cts}.jpg"
                sd, cpt, cpr = add_sd(ch, cts, sample_toks[k], True, fname, last_sd.get(ch))
                last_sd[ch] = sd
                frame["cams"][ch] = dict(ego_t=cpt, ego_r=cpr, calib=calib[ch], filename=fname, token=sd["token"])
                img = (rng.random((H, W, 3)) * 60 + np.linspace(0, 190, W)[None, :, None]).astype(np.uint8)
                img[: H // 3] = (30 + 40 * c_i, 120, 200)
                (root / fname).parent.mkdir(parents=True, exist_ok=True)
                Image.fromarray(img).save(root / fname, quality=92)
            # annotations (global frame): object start relative to the ego at t0 of the scene
            e0_t, e0_r = ego_state(0.0)
            tsec = (ts - t0) * 1e-6
            for o_i, (cat, size, xy, vel, absent) in enumerate(OBJECTS):
                if k in absent:
                    continue
                start = e0_t + e0_r.apply([xy[0], xy[1], size[2] / 2])
                v_g = e0_r.apply([vel[0], vel[1], 0.0])
                centre = start + v_g * tsec
                yaw = e0_r.as_euler("zyx")[0] + np.arctan2(vel[1], vel[0]) if any(vel) else 0.7 + o_i
                ann = {"token": tok(), "sample_token": sample_toks[k], "instance_token": inst_toks[o_i],
                       "visibility_token": str(1 + (k + o_i) % 4), "attribute_tokens": [],
                       "translation": centre.tolist(), "size": list(size),
                       "rotation": quat_wxyz(Rotation.from_euler("z", yaw)), "prev": "", "next": "",
                       "num_lidar_pts": 0 if o_i == 2 and k == 0 else 10 + o_i, "num_radar_pts": o_i % 2}
                if last_ann[o_i]:
                    last_ann[o_i]["next"], ann["prev"] = ann["token"], last_ann[o_i]["token"]
                last_ann[o_i] = ann
                T["sample_annotation"].append(ann)
                frame["anns"].append(dict(object=o_i, category=cat, centre=centre, size=size, yaw=yaw,
                                          velocity=v_g, token=ann["token"], instance=inst_toks[o_i]))
            frames.append(frame)
        for o_i, (cat, *_) in enumerate(OBJECTS):
            anns = [a for a in T["sample_annotation"] if a["instance_token"] == inst_toks[o_i]]
            if not anns:
                continue
            T["instance"].append({"token": inst_toks[o_i], "category_token": cats[cat], "nbr_annotations": len(anns),
                                  "first_annotation_token": anns[0]["token"], "last_annotation_token": anns[-1]["token"]})
        T["scene"].append({"token": scene_tok, "log_token": tok(), "nbr_samples": n_samples,
                           "first_sample_token": sample_toks[0], "last_sample_token": sample_toks[-1],
                           "name": sname, "description": "hand-made"})
        truth["scenes"].append(dict(name=sname, token=scene_tok, samples=sample_toks, frames=frames))
    (root / version).mkdir(parents=True, exist_ok=True)
    for name, recs in T.items():
        recs = [dict(reversed(list(r.items()))) for r in recs]  # unusual key order
        (root / version / f"{name}.json").write_text(json.dumps(recs, indent=1))
    truth["root"], truth["version"] = root, version
    return truth
