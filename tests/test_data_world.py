"""The loader on the synthetic world: projected GT boxes land on the pixels the renderer drew,
static objects stay put in global coordinates, future targets are the instance's later boxes."""
import functools
import json

import cv2
import numpy as np
import pytest

from pfjax.classes import CAMERAS
from pfjax.data import LoaderConfig, load_scenes
from pfjax.data.check import check_dataset
from pfjax.geometry import box_corners, decode_boxes, project_points, transform_points


@pytest.fixture(scope="module")
def world(tiny_world, tmp_path_factory):
    root, version = tiny_world
    src_w, src_h = json.loads((root / "pfjax_world.json").read_text())["resolution"]
    # resize by 0.5, then keep the bottom 70% of the rows (PF-Track-S keeps 320 of 450)
    final = (src_w // 2, int(src_h // 2 * 0.7))
    cfg = LoaderConfig(final_size=final, gt_capacity=256, future_len=4,
                       cache_dir=str(tmp_path_factory.mktemp("world_cache")))
    return root, version, load_scenes(root, version, "all", cfg, progress=False), (src_w, src_h), final


def test_projected_corners_match_rendered_pixels(world):
    from pfjax.world import rebuild_scene, render_view

    root, _, scenes, (src_w, src_h), (fw, fh) = world
    sx, sy = (src_w // 2) / src_w, (src_h // 2) / src_h  # the loader's resize ...
    x0, y0 = 0, src_h // 2 - fh                           # ... and bottom crop
    checked = 0
    for sc in scenes:
        scene, _ = rebuild_scene(root, sc.name)  # what render_ids re-renders, built once per scene
        for t in range(0, sc.num_frames, 2):
            for n, ch in enumerate(CAMERAS):
                view = render_view(scene, t, ch, (src_w, src_h))
                for oid in np.unique(view["ids"][view["ids"] > 0]):
                    inst = _instance_token(root, sc.name, oid - 1)
                    if view["area_px"][oid - 1] < 150 or inst not in sc.instance_tokens:
                        continue  # only objects large enough to measure
                    g = np.flatnonzero(sc.gt_ids[t] == sc.instance_tokens.index(inst))
                    if len(g) != 1:
                        continue  # not annotated at this frame (out of range)
                    box = decode_boxes(sc.gt_boxes[t, g[0]].astype(np.float64))
                    corners = box_corners(box["center"], box["size_wlh"], box["yaw"])
                    uv, depth = project_points(sc.lidar2img[t, n].astype(np.float64), corners)
                    if depth.min() < 1.0 or uv[:, 0].min() < 1 or uv[:, 0].max() > fw - 2 \
                            or uv[:, 1].min() < 1 or uv[:, 1].max() > fh - 2:
                        continue  # box must lie wholly inside the final (cropped) image
                    # unoccluded: every pixel inside the projected silhouette (less a 1 px rim) is this object
                    src = np.stack([(uv[:, 0] + x0) / sx, (uv[:, 1] + y0) / sy], -1)
                    inside = np.zeros((src_h, src_w), np.uint8)
                    cv2.fillConvexPoly(inside, cv2.convexHull(np.round(src).astype(np.int32)), 1)
                    inside = cv2.erode(inside, np.ones((3, 3), np.uint8)).astype(bool)
                    if inside.sum() < 30 or not np.all(view["ids"][inside] == oid):
                        continue
                    rows, cols = np.nonzero(view["ids"] == oid)
                    drawn = np.array([cols.min() * sx - x0, cols.max() * sx - x0, rows.min() * sy - y0,
                                      rows.max() * sy - y0])
                    proj = np.array([uv[:, 0].min(), uv[:, 0].max(), uv[:, 1].min(), uv[:, 1].max()])
                    assert np.abs(drawn - proj).max() < 1.0, (sc.name, t, ch, inst, drawn, proj)
                    checked += 1
    print(f"projection checked on {checked} unoccluded boxes")
    assert checked >= 5, checked


def test_static_objects_fixed_in_global_frame(world):
    from pfjax.world import rebuild_scene

    root, _, scenes, _, _ = world
    n_static = 0
    for sc in scenes:
        truth, _ = rebuild_scene(root, sc.name)
        for i in np.flatnonzero(np.ptp(truth.center, axis=0).max(-1) < 1e-9):
            tok = _instance_token(root, sc.name, i)
            if tok not in sc.instance_tokens:
                continue  # never annotated (out of range)
            positions = []
            for t, g in zip(*np.nonzero(sc.gt_ids == sc.instance_tokens.index(tok))):
                c = sc.gt_boxes[t, g, [0, 1, 4]].astype(np.float64)
                positions.append(transform_points(sc.l2g[t], c[None])[0])
            if len(positions) >= 2:
                positions = np.array(positions)
                assert np.abs(positions - positions[0]).max() < 0.01, (sc.name, i)
                assert np.abs(positions - truth.center[0, i]).max() < 0.01, (sc.name, i)
                n_static += 1
    assert n_static >= 3, n_static


@functools.lru_cache(maxsize=None)
def _seed(root):
    return json.loads((root / "pfjax_world.json").read_text())["seed"]


def _instance_token(root, scene_name, index):
    from pfjax.world.tables import token
    return token(_seed(root), "instance", scene_name, int(index))


def test_future_targets_are_later_boxes(world):
    _, _, scenes, _, _ = world
    n = 0
    for sc in scenes:
        T, G, F = sc.gt_future_mask.shape
        for t in range(T):
            for g in np.flatnonzero(sc.gt_mask[t]):
                inst = sc.gt_ids[t, g]
                for j in range(F):
                    later = t + 1 + j
                    where = np.flatnonzero(sc.gt_ids[later] == inst) if later < T else []
                    assert sc.gt_future_mask[t, g, j] == (len(where) == 1)
                    if len(where):
                        c = sc.gt_boxes[later, where[0], [0, 1, 4]].astype(np.float64)
                        to_t = np.linalg.inv(sc.l2g[t]) @ sc.l2g[later]
                        np.testing.assert_allclose(sc.gt_future[t, g, j], transform_points(to_t, c[None])[0, :2],
                                                   atol=0.01)
                        n += 1
    assert n > 50


def test_check_accepts_world(world):
    root, version, scenes, _, _ = world
    s = check_dataset(root, version, progress=False)
    assert s["usable"] and s["scenes"] == len(scenes)
    assert s["samples"] == sum(sc.num_frames for sc in scenes) and s["camera_images"] == 6 * s["samples"]
    assert sum(s["annotations_per_class"].values()) == sum(int(sc.gt_mask.sum()) for sc in scenes)
