"""Synthetic SceneData for the training tests: a few boxes moving in front of/behind two
cameras, small images (shapes of the tiny config). Not a test module."""
import numpy as np

from pfjax.data.types import SceneData
from pfjax.geometry import encode_boxes


def cameras(w=64, h=32, f=32.0):
    k = np.array([[f, 0, w / 2, 0], [0, f, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    front = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)
    back = np.array([[0, 1, 0, 0], [0, 0, -1, 0], [-1, 0, 0, 0], [0, 0, 0, 1]], float)
    return np.stack([k @ front, k @ back]).astype(np.float32)


def scene(seed=0, t=3, g=16, f=4, n_obj=3, w=64, h=32, name="syn"):
    rng = np.random.default_rng(seed)
    centres0 = np.stack([rng.choice([-1, 1], n_obj) * rng.uniform(8, 20, n_obj), rng.uniform(-5, 5, n_obj),
                         np.full(n_obj, -1.0)], -1)
    vel = np.stack([rng.uniform(-2, 2, n_obj), rng.uniform(-1, 1, n_obj)], -1)
    size = np.stack([rng.uniform(1.5, 2.5, n_obj), rng.uniform(3, 5, n_obj), rng.uniform(1.4, 2, n_obj)], -1)
    yaw = rng.uniform(-np.pi, np.pi, n_obj)
    dt = 0.5
    steps = np.arange(t + f)
    pos = centres0[None] + np.concatenate([vel, np.zeros((n_obj, 1))], -1)[None] * dt * steps[:, None, None]
    gt_boxes = np.zeros((t, g, 10), np.float32)
    gt_boxes[:, :n_obj] = encode_boxes(pos[:t], np.broadcast_to(size, (t, n_obj, 3)), np.broadcast_to(yaw, (t, n_obj)),
                                       np.broadcast_to(vel, (t, n_obj, 2)))
    mask = np.zeros((t, g), bool)
    mask[:, :n_obj] = True
    fut = np.zeros((t, g, f, 2), np.float32)
    for i in range(t):
        fut[i, :n_obj] = pos[i + 1:i + 1 + f, :, :2].transpose(1, 0, 2)
    img = rng.integers(0, 255, (t, 2, h, w, 3), dtype=np.uint8)
    return SceneData(
        name=name, token=name, sample_tokens=[f"{name}{i}" for i in range(t)], camera_names=("CAM_FRONT", "CAM_BACK"),
        images=img, lidar2img=np.broadcast_to(cameras(w, h), (t, 2, 4, 4)).copy(), l2g=np.repeat(np.eye(4)[None], t, 0),
        timestamp=np.arange(t) * dt, gt_boxes=gt_boxes, gt_labels=np.where(mask, rng.integers(0, 10, (1, g)), -1).astype(np.int32),
        gt_ids=np.where(mask, np.arange(g), -1).astype(np.int32), gt_mask=mask, gt_future=fut,
        gt_future_mask=np.broadcast_to(mask[..., None], (t, g, f)).copy(), gt_visibility=np.zeros((t, g), np.int32),
        gt_num_lidar_pts=np.ones((t, g), np.int32), gt_num_radar_pts=np.zeros((t, g), np.int32),
        gt_tokens=np.full((t, g), "", object), instance_tokens=[str(i) for i in range(g)])
