"""The simulated LIDAR_TOP sweep (pfjax.world.lidar): hits on the ground and on drawn boxes, agreement with
a float64 ray march and with the camera renders, and the loader reading it as nuScenes files are read."""
import numpy as np
import pytest

from pfjax.geometry import invert_transform, transform_points
from pfjax.world.cameras import ego_pose_matrix
from pfjax.world.lidar import GROUND_INTENSITY, OBJECT_INTENSITY, lidar_sweep, ray_box_hits


@pytest.fixture(scope="module")
def easy_scene():
    from pfjax.world import build_scene

    return build_scene(0, "val", 0, "scene-0003", samples=3, difficulty="easy", resolution=(320, 180))


def _lidar_to_world(scene, frame):
    ego = ego_pose_matrix([*scene.ego_xy[frame], 0.0], scene.ego_yaw[frame])
    return ego @ scene.rig["LIDAR_TOP"]["sensor2ego"]


def test_points_lie_on_the_ground_or_on_a_drawn_box(easy_scene):
    sc = easy_scene
    pts = lidar_sweep(sc, 1)
    assert pts.dtype == np.float32 and pts.shape[1] == 5 and len(pts) > 3000
    world = transform_points(_lidar_to_world(sc, 1), pts[:, :3].astype(np.float64))
    ground = pts[:, 3] == GROUND_INTENSITY
    np.testing.assert_allclose(world[ground, 2], 0.0, atol=1e-3)
    obj = pts[:, 3] == OBJECT_INTENSITY
    assert obj.sum() > 100 and (ground | obj).all()
    centers = np.concatenate([sc.center[1], sc.occ_center])
    half = np.concatenate([sc.wlh, sc.occ_wlh])[:, [1, 0, 2]] / 2
    yaws = np.concatenate([sc.yaw[1], sc.occ_yaw])
    c, s = np.cos(yaws), np.sin(yaws)
    rel = world[obj][:, None] - centers[None]                                   # [P, B, 3]
    local = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1], rel[..., 2]], -1)
    outside = np.abs(local) - half                                               # <= 0 inside along an axis
    on_surface = (outside.max(-1) > -1e-3) & (outside.max(-1) < 1e-3)           # on the boundary of box b
    assert on_surface.any(1).all()
    assert np.hypot(pts[:, 0], pts[:, 1]).max() < 80.0


def test_ray_box_hits_match_a_float64_ray_march():
    rng = np.random.default_rng(0)
    centers = np.c_[rng.uniform(-15, 15, 6), rng.uniform(-15, 15, 6), rng.uniform(0.5, 1.5, 6)]
    half = rng.uniform(0.3, 2.0, (6, 3))
    yaws = rng.uniform(-np.pi, np.pi, 6)
    origin = np.array([0.3, -0.2, 1.8])
    aim = centers[rng.integers(0, 6, 400)] + rng.uniform(-2.5, 2.5, (400, 3))   # near a box: hits and misses
    dirs = aim - origin
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    got = ray_box_hits(origin, dirs, centers, half, yaws)
    ts = np.arange(0, 40, 0.002)
    for i in range(0, 400, 7):
        p = origin + ts[:, None] * dirs[i]
        rel = p[:, None] - centers[None]
        c, s = np.cos(yaws), np.sin(yaws)
        local = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1], rel[..., 2]], -1)
        inside = (np.abs(local) <= half).all(-1).any(-1)
        want = ts[np.argmax(inside)] if inside.any() else np.inf
        assert got[i] == pytest.approx(want, abs=0.003) if np.isfinite(want) else np.isinf(got[i])
    assert 50 < np.isfinite(got).sum() < 390


def test_object_returns_fall_on_the_objects_the_cameras_draw(easy_scene):
    """Points the LiDAR returns from scene objects project, in CAM_FRONT, onto pixels the renderer gave to
    an object (the sensors sit ~1 m apart, so a few land on a neighbour or the background)."""
    from pfjax.world import render_view

    sc = easy_scene
    pts = lidar_sweep(sc, 1)
    obj = pts[pts[:, 3] == OBJECT_INTENSITY, :3].astype(np.float64)
    cal = sc.rig["CAM_FRONT"]
    w2c = invert_transform(ego_pose_matrix([*sc.ego_xy[1], 0.0], sc.ego_yaw[1]) @ cal["sensor2ego"])
    cam = transform_points(w2c @ _lidar_to_world(sc, 1), obj)
    cam = cam[cam[:, 2] > 1.0]
    uv = cam @ cal["camera_intrinsic"].T
    u, v = np.round(uv[:, 0] / uv[:, 2]).astype(int), np.round(uv[:, 1] / uv[:, 2]).astype(int)
    w, h = sc.resolution
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    assert ok.sum() > 50
    ids = render_view(sc, 1, "CAM_FRONT")["ids"]
    assert (ids[v[ok], u[ok]] != 0).mean() > 0.9


def test_loader_reads_the_sweeps(tiny_world):
    from pfjax.data import LoaderConfig, load_scenes

    root, version = tiny_world
    scenes = load_scenes(root, version, "val", LoaderConfig(final_size=(64, 32), lidar_points=1500, cache=False),
                         progress=False)
    sc = scenes[0]
    assert sc.lidar_points.shape == (sc.num_frames, 1500, 3)
    raw = np.fromfile(sorted((root / "samples" / "LIDAR_TOP").glob("*"))[0], np.float32).reshape(-1, 5)
    assert len(raw) > 1500                                       # subsampled evenly, so no NaN padding
    assert np.isfinite(sc.lidar_points).all()
    assert load_scenes(root, version, "val", LoaderConfig(final_size=(64, 32), cache=False), progress=False)[0].lidar_points is None


def test_a_truncated_sweep_names_its_file(tiny_world, tmp_path):
    import shutil

    from pfjax.data import LoaderConfig, load_scenes
    from pfjax.errors import DatasetError

    root, version = tiny_world
    copy = tmp_path / "w"
    shutil.copytree(root, copy)
    f = sorted((copy / "samples" / "LIDAR_TOP").glob("*"))
    for p in f:
        p.write_bytes(p.read_bytes()[:-4])
    with pytest.raises(DatasetError, match="whole points") as e:
        load_scenes(copy, version, "all", LoaderConfig(final_size=(64, 32), lidar_points=100, cache=False), progress=False)
    assert "LIDAR_TOP" in str(e.value)
