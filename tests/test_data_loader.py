"""The loader on a nuScenes-format dataset it did not write (tests/nuscenes_fixture.py).

Expectations are computed independently in float64 with scipy rotations, following the
devkit (box into the LiDAR frame: translate/rotate by ego pose then sensor calibration) and
mmdet3d (``obtain_sensor2top`` + ``lidar2cam_rt`` + ``viewpad``) literally.
"""
import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nuscenes_fixture import OBJECTS, make_dataset
from pfjax.classes import CAMERAS, DETECTION_CLASSES, category_to_detection_name
from pfjax.data import LoaderConfig, load_scenes

CFG = LoaderConfig(final_size=(160, 64), gt_capacity=8, future_len=3)  # 320x180 -> 160x90 -> bottom 64 rows


def rot(q):
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


@pytest.fixture(scope="module")
def handmade(tmp_path_factory):
    root = tmp_path_factory.mktemp("handmade")
    truth = make_dataset(root)
    scenes = load_scenes(root, truth["version"], "all",
                         LoaderConfig(**{**CFG.__dict__, "cache_dir": str(root / "cache")}), progress=False)
    return truth, scenes


def mmdet3d_lidar2img(lidar, cam):
    """mmdet3d nuscenes_converter.obtain_sensor2top + NuScenesDataset.get_data_info, literally."""
    l2e_r, l2e_t = rot(lidar["calib"]["rotation"]), np.array(lidar["calib"]["translation"])
    e2g_r, e2g_t = lidar["ego_r"].as_matrix(), lidar["ego_t"]
    l2e_r_s, l2e_t_s = rot(cam["calib"]["rotation"]), np.array(cam["calib"]["translation"])
    e2g_r_s, e2g_t_s = cam["ego_r"].as_matrix(), cam["ego_t"]
    R = (l2e_r_s.T @ e2g_r_s.T) @ (np.linalg.inv(e2g_r).T @ np.linalg.inv(l2e_r).T)
    T = (l2e_t_s @ e2g_r_s.T + e2g_t_s) @ (np.linalg.inv(e2g_r).T @ np.linalg.inv(l2e_r).T)
    T -= e2g_t @ (np.linalg.inv(e2g_r).T @ np.linalg.inv(l2e_r).T) + l2e_t @ np.linalg.inv(l2e_r).T
    s2l_r, s2l_t = R.T, T
    lidar2cam_r = np.linalg.inv(s2l_r)
    lidar2cam_t = s2l_t @ lidar2cam_r.T
    rt = np.eye(4)
    rt[:3, :3] = lidar2cam_r.T
    rt[3, :3] = -lidar2cam_t
    viewpad = np.eye(4)
    viewpad[:3, :3] = np.array(cam["calib"]["camera_intrinsic"])
    return viewpad @ rt.T  # of the original 320x180 image


def devkit_box_in_lidar(a, lidar):
    """Box.translate(-ego.t); rotate(ego.q^-1); translate(-cs.t); rotate(cs.q^-1); yaw = yaw_pitch_roll[0]."""
    l2e_r, l2e_t = rot(lidar["calib"]["rotation"]), np.array(lidar["calib"]["translation"])
    e2g_r, e2g_t = lidar["ego_r"].as_matrix(), lidar["ego_t"]
    c = l2e_r.T @ (e2g_r.T @ (a["centre"] - e2g_t) - l2e_t)
    r = l2e_r.T @ e2g_r.T @ Rotation.from_euler("z", a["yaw"]).as_matrix()
    yaw = np.arctan2(r[1, 0], r[0, 0])
    v = l2e_r.T @ e2g_r.T @ np.array([a["velocity"][0], a["velocity"][1], 0.0])
    return c, yaw, v


def test_tables_poses_and_lidar2img(handmade):
    truth, scenes = handmade
    assert [s.name for s in scenes] == [s["name"] for s in truth["scenes"]]
    for sc, ts in zip(scenes, truth["scenes"]):
        assert sc.sample_tokens == ts["samples"] and sc.token == ts["token"]
        assert sc.images.shape == (5, 6, 64, 160, 3) and sc.images.dtype == np.uint8
        assert sc.lidar2img.shape == (5, 6, 4, 4) and sc.lidar2img.dtype == np.float32
        for t, fr in enumerate(ts["frames"]):
            assert sc.timestamp[t] == pytest.approx(fr["timestamp"] * 1e-6)
            lid = fr["lidar"]
            l2g = np.eye(4)
            l2g[:3, :3] = lid["ego_r"].as_matrix() @ rot(lid["calib"]["rotation"])
            l2g[:3, 3] = lid["ego_r"].as_matrix() @ np.array(lid["calib"]["translation"]) + lid["ego_t"]
            np.testing.assert_allclose(sc.l2g[t], l2g, atol=1e-9)
            pts = np.array([[10.0, 2.0, -1.0], [-3.0, 8.0, 0.5], [0.5, -12.0, 1.0], [-9.0, -4.0, 0.0]])
            for n, ch in enumerate(CAMERAS):
                want = mmdet3d_lidar2img(lid, fr["cams"][ch])
                got = sc.lidar2img[t, n].astype(np.float64)
                hw, hg = pts @ want[:3, :3].T + want[:3, 3], pts @ got[:3, :3].T + got[:3, 3]
                np.testing.assert_allclose(hg[:, 2], hw[:, 2], atol=1e-4)  # depth
                front = hw[:, 2] > 0.5
                uv = hw[front, :2] / hw[front, 2:]
                # PF-Track resize 0.5 (320x180 -> 160x90), then keep the bottom 64 rows (drop 26)
                uv_final = np.stack([0.5 * uv[:, 0], 0.5 * uv[:, 1] - 26], -1)
                np.testing.assert_allclose(hg[front, :2] / hg[front, 2:], uv_final, atol=2e-3)


def test_gt_boxes_velocity_future(handmade):
    truth, scenes = handmade
    for sc, ts in zip(scenes, truth["scenes"]):
        frames = ts["frames"]
        inst_index = {tok: i for i, tok in enumerate(sc.instance_tokens)}
        for t, fr in enumerate(frames):
            anns = [a for a in fr["anns"] if category_to_detection_name(a["category"])]
            assert sc.gt_mask[t].sum() == len(anns) and not sc.gt_mask[t, len(anns):].any()
            for g, a in enumerate(anns):
                assert sc.gt_tokens[t, g] == a["token"]
                assert sc.gt_labels[t, g] == DETECTION_CLASSES.index(category_to_detection_name(a["category"]))
                assert sc.gt_ids[t, g] == inst_index[a["instance"]]
                c, yaw, v = devkit_box_in_lidar(a, fr["lidar"])
                code = sc.gt_boxes[t, g].astype(np.float64)
                np.testing.assert_allclose(code[[0, 1, 4]], c, atol=1e-4)
                np.testing.assert_allclose(np.exp(code[[2, 3, 5]]), a["size"], rtol=1e-5)
                np.testing.assert_allclose(code[6:8], [np.sin(yaw), np.cos(yaw)], atol=1e-5)
                lone = OBJECTS[a["object"]][0] == "vehicle.bicycle"
                assert sc.gt_velocity_valid[t, g] == (not lone)
                np.testing.assert_allclose(code[8:10], [0, 0] if lone else v[:2], atol=1e-4)
                # future: same instance in frames t+1..t+F, frame-t LiDAR coordinates
                for j in range(CFG.future_len):
                    later = [b for b in frames[t + 1 + j]["anns"] if b["instance"] == a["instance"]] \
                        if t + 1 + j < len(frames) else []
                    assert sc.gt_future_mask[t, g, j] == bool(later)
                    if later:
                        c2, _, _ = devkit_box_in_lidar(later[0], fr["lidar"])
                        np.testing.assert_allclose(sc.gt_future[t, g, j], c2[:2], atol=1e-4)
                assert sc.gt_visibility[t, g] == 1 + (t + a["object"]) % 4
                assert sc.gt_num_lidar_pts[t, g] == (0 if a["object"] == 2 and t == 0 else 10 + a["object"])
                assert sc.gt_num_radar_pts[t, g] == a["object"] % 2
        # the moving car is missing from frame 2: its future mask has a hole there
        car = inst_index[[a for a in frames[0]["anns"] if a["object"] == 1][0]["instance"]]
        g0 = list(sc.gt_ids[0]).index(car)
        assert sc.gt_future_mask[0, g0].tolist() == [True, False, True]


def test_images_match_independent_resize_crop(handmade):
    truth, scenes = handmade
    sc, ts = scenes[0], truth["scenes"][0]
    for t in (0, 4):
        for n, ch in enumerate(CAMERAS):
            src = cv2.cvtColor(cv2.imread(str(truth["root"] / ts["frames"][t]["cams"][ch]["filename"])), cv2.COLOR_BGR2RGB)
            want = cv2.resize(src, (160, 90), interpolation=cv2.INTER_AREA)[90 - 64:]
            diff = np.abs(sc.images[t, n].astype(int) - want.astype(int))
            assert diff.mean() < 4.0, (t, ch, diff.mean())


def test_splits_official_and_local(handmade, tmp_path):
    truth, _ = handmade
    root = truth["root"]
    cfg = LoaderConfig(**{**CFG.__dict__, "cache_dir": str(root / "cache")})
    # no splits.json: the official lists (scene-0061 is mini_train, scene-0103 mini_val and val... no: mini only)
    assert [s.name for s in load_scenes(root, truth["version"], "mini_val", cfg, progress=False)] == ["scene-0103"]
    assert [s.name for s in load_scenes(root, truth["version"], "mini_train", cfg, progress=False)] == ["scene-0061"]
    # a local splits.json wins
    (root / "splits.json").write_text('{"train": ["scene-0103"], "val": ["scene-0061"]}')
    try:
        assert [s.name for s in load_scenes(root, truth["version"], "val", cfg, progress=False)] == ["scene-0061"]
    finally:
        (root / "splits.json").unlink()


def test_gt_capacity_keeps_nearest(handmade):
    truth, _ = handmade
    cfg = LoaderConfig(**{**CFG.__dict__, "gt_capacity": 2, "cache_dir": str(truth["root"] / "cache")})
    with pytest.warns(UserWarning, match="gt_capacity=2"):
        sc = load_scenes(truth["root"], truth["version"], "mini_val", cfg, progress=False)[0]
    assert sc.gt_mask.all() and sc.gt_dropped > 0
    full = load_scenes(truth["root"], truth["version"], "mini_val",
                       LoaderConfig(**{**CFG.__dict__, "cache_dir": str(truth["root"] / "cache")}), progress=False)[0]
    for t in range(sc.num_frames):
        d_all = np.sort(np.hypot(*full.gt_boxes[t, full.gt_mask[t], :2].T))
        d_kept = np.sort(np.hypot(*sc.gt_boxes[t, :, :2].T))
        np.testing.assert_allclose(d_kept, d_all[:2], rtol=1e-6)


def test_scene_frames_pytree(handmade):
    _, scenes = handmade
    f = scenes[0].frames()
    assert f["images"].shape[:2] == (5, 6) and f["prev2cur"].shape == (5, 4, 4)
    assert f["timestamp"][0] == 0 and np.all(np.diff(f["timestamp"]) > 0.49)
