"""pfjax.geometry against independent references (scipy Rotation, the devkit's Box formulas)."""
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pfjax import geometry as g

RNG = np.random.default_rng(0)
QUATS = RNG.normal(size=(16, 4))


def test_quaternion_to_matrix_matches_scipy():
    # scipy uses (x, y, z, w)
    ref = Rotation.from_quat(QUATS[:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(g.quaternion_to_matrix(QUATS), ref, atol=1e-12)


def test_matrix_to_quaternion_roundtrip():
    for q in QUATS:
        m = g.quaternion_to_matrix(q)
        np.testing.assert_allclose(g.quaternion_to_matrix(g.matrix_to_quaternion(m)), m, atol=1e-12)


def test_yaw_roundtrip_and_devkit_quaternion_yaw():
    yaw = RNG.uniform(-np.pi, np.pi, size=32)
    np.testing.assert_allclose(g.quaternion_yaw(g.yaw_to_quaternion(yaw)), yaw, atol=1e-12)
    # devkit: yaw of R @ [1,0,0]
    v = np.einsum("nij,j->ni", g.quaternion_to_matrix(QUATS), [1.0, 0, 0])
    np.testing.assert_allclose(g.quaternion_yaw(QUATS), np.arctan2(v[:, 1], v[:, 0]), atol=1e-12)


def test_transform_inverse_and_points():
    m = g.make_transform(RNG.normal(size=(5, 3)), QUATS[:5])
    eye = np.einsum("nij,njk->nik", g.invert_transform(m), m)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(4), eye.shape), atol=1e-12)
    p = RNG.normal(size=(5, 7, 3))
    ph = np.concatenate([p, np.ones((5, 7, 1))], -1)
    np.testing.assert_allclose(g.transform_points(m, p), np.einsum("nij,nkj->nki", m, ph)[..., :3], atol=1e-12)


def _devkit_corners(center, wlh, yaw):
    """The devkit's Box.corners(), written out: x along length, rotate by yaw, translate."""
    w, l, h = wlh
    x = l / 2 * np.array([1, 1, 1, 1, -1, -1, -1, -1])
    y = w / 2 * np.array([1, -1, -1, 1, 1, -1, -1, 1])
    z = h / 2 * np.array([1, 1, -1, -1, 1, 1, -1, -1])
    r = Rotation.from_euler("z", yaw).as_matrix()
    return (r @ np.vstack([x, y, z])).T + center


def test_box_corners_match_devkit_order():
    for _ in range(8):
        c, wlh, yaw = RNG.normal(size=3) * 10, RNG.uniform(0.5, 5, size=3), RNG.uniform(-3, 3)
        np.testing.assert_allclose(g.box_corners(c, wlh, np.asarray(yaw)), _devkit_corners(c, wlh, yaw), atol=1e-12)


@pytest.mark.parametrize("xp", [np, jnp])
def test_box_code_roundtrip(xp):
    c = RNG.normal(size=(6, 3)) * 20
    wlh = RNG.uniform(0.3, 12, size=(6, 3))
    yaw = RNG.uniform(-np.pi, np.pi, size=6)
    vel = RNG.normal(size=(6, 2))
    code = g.encode_boxes(xp.asarray(c), xp.asarray(wlh), xp.asarray(yaw), xp.asarray(vel), xp=xp)
    assert code.shape == (6, g.CODE_SIZE)
    d = g.decode_boxes(code, xp=xp)
    np.testing.assert_allclose(d["center"], c, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(d["size_wlh"], wlh, rtol=1e-5)
    np.testing.assert_allclose(np.angle(np.exp(1j * (np.asarray(d["yaw"]) - yaw))), 0, atol=1e-5)
    np.testing.assert_allclose(d["velocity"], vel, rtol=1e-5, atol=1e-6)


def test_project_points_pinhole():
    k = np.array([[800.0, 0, 400, 0], [0, 800, 225, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    p = np.array([[1.0, -0.5, 10.0], [0.0, 0.0, 5.0]])
    uv, depth = g.project_points(k, p)
    np.testing.assert_allclose(uv, [[480, 185], [400, 225]])
    np.testing.assert_allclose(depth, [10, 5])
