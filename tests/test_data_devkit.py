"""The loader's GT against the official devkit on the synthetic world: boxes in the LiDAR frame
(``NuScenes.get_sample_data``), velocity (``box_velocity``, then mmdet3d's rotation into the
LiDAR frame), and the camera calibration chain of mmdet3d's converter."""
import json

import numpy as np
import pytest

from pfjax.classes import CAMERAS
from pfjax.data import LoaderConfig, load_scenes

DEVKIT_SCRIPT = r'''
import json, sys, contextlib, io
import numpy as np
from pyquaternion import Quaternion
from nuscenes import NuScenes
from nuscenes.eval.detection.utils import category_to_detection_name
with contextlib.redirect_stdout(io.StringIO()):
    nusc = NuScenes(version=sys.argv[2], dataroot=sys.argv[1], verbose=False)
out = {}
for sample in nusc.sample:
    lidar = nusc.get('sample_data', sample['data']['LIDAR_TOP'])
    cs = nusc.get('calibrated_sensor', lidar['calibrated_sensor_token'])
    ep = nusc.get('ego_pose', lidar['ego_pose_token'])
    l2e_r, e2g_r = Quaternion(cs['rotation']).rotation_matrix, Quaternion(ep['rotation']).rotation_matrix
    _, boxes, _ = nusc.get_sample_data(lidar['token'])
    for box in boxes:
        ann = nusc.get('sample_annotation', box.token)
        if category_to_detection_name(ann['category_name']) is None:
            continue
        v = nusc.box_velocity(box.token)[:2]
        velo = np.array([*v, 0.0]) @ np.linalg.inv(e2g_r).T @ np.linalg.inv(l2e_r).T  # mmdet3d converter
        out[box.token] = dict(center=box.center.tolist(), yaw=box.orientation.yaw_pitch_roll[0],
                              wlh=box.wlh.tolist(), velo=velo[:2].tolist(), nan=bool(np.isnan(v).any()))
json.dump(out, sys.stdout)
'''


@pytest.fixture(scope="module")
def world(tiny_world):
    root, version = tiny_world
    return root, version


def test_boxes_and_velocity_match_devkit(world):
    from pfjax.eval.devkit import devkit_python, run_devkit

    if devkit_python(create=False) is None:
        pytest.skip("devkit venv not built (python -m pfjax.eval.devkit)")
    root, version = world
    ref = json.loads(run_devkit(DEVKIT_SCRIPT, str(root), version).stdout)
    cfg = LoaderConfig(final_size=(64, 24), cache=False, future_len=2)
    scenes = load_scenes(root, version, "all", cfg, progress=False)
    n = 0
    for sc in scenes:
        for t, g in zip(*np.nonzero(sc.gt_mask)):
            r = ref.pop(sc.gt_tokens[t, g])
            code = sc.gt_boxes[t, g].astype(np.float64)
            np.testing.assert_allclose(code[[0, 1, 4]], r["center"], atol=2e-4)
            np.testing.assert_allclose(np.exp(code[[2, 3, 5]]), r["wlh"], rtol=1e-5)
            np.testing.assert_allclose(code[6:8], [np.sin(r["yaw"]), np.cos(r["yaw"])], atol=1e-5)
            assert sc.gt_velocity_valid[t, g] == (not r["nan"])
            np.testing.assert_allclose(code[8:10], [0.0, 0.0] if r["nan"] else r["velo"], atol=1e-4)
            n += 1
    assert not ref and n > 50  # every devkit detection box was loaded, and only those
    assert all(sc.camera_names == CAMERAS for sc in scenes)
