"""Depth from the ground (model.ground_depth, pfjax.models.centre_head): the contact pixel lifted onto the
ground plane against a float64 ray-plane reference, the fusion, the plane from the calibration, the
targets and the loss, and a model trained without the option starting where it was."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train_synthetic as syn
from pfjax import models
from pfjax.configs import get_config, override
from pfjax.data.calib import ground_plane
from pfjax.geometry import encode_boxes, make_transform, transform_points, yaw_to_quaternion
from pfjax.models.centre_head import (BEHIND, COARSE, CONTACT, DEPTH, DIRECT, GROUND, LOG_B, NO_GROUND, SLOT_FIELDS,
                                      fuse_depths, ground_lift, split_outputs)
from pfjax.train.centre_targets import centre_owners, ground_terms, slot_targets

W, H, STRIDE = 64, 32, 8
# the LiDAR 1.8 m above the ground, tilted 2 degrees about y; ground plane (n, d) in LiDAR coordinates
TILT = 0.035


def _calib():
    q = np.array([np.cos(TILT / 2), 0.0, np.sin(TILT / 2), 0.0])
    return dict(translation=[0.9, 0.0, 1.8], rotation=list(q))


def _standing_boxes(rng, g, plane):
    """Boxes whose bottom centre lies on ``plane`` (LiDAR frame, upright in it): [g, 10] codes."""
    xy = np.c_[rng.choice([-1, 1], g) * rng.uniform(4, 25, g), rng.uniform(-5, 5, g)]
    n, d = plane[:3].astype(np.float64), float(plane[3])
    z_bottom = (d - n[0] * xy[:, 0] - n[1] * xy[:, 1]) / n[2]
    size = np.c_[rng.uniform(1.5, 2.5, g), rng.uniform(3, 5, g), rng.uniform(1.2, 3.0, g)]
    centre = np.c_[xy, z_bottom + size[:, 2] / 2]
    return encode_boxes(centre, size, rng.uniform(-np.pi, np.pi, g), np.zeros((g, 2))).astype(np.float32)


def test_ground_plane_is_the_ego_floor_in_lidar_coordinates():
    cal = _calib()
    plane = ground_plane(cal)
    lidar2ego = make_transform(np.array(cal["translation"]), np.array(cal["rotation"]))
    pts = np.random.default_rng(0).uniform(-30, 30, (50, 3))
    on = pts - (pts @ plane[:3] - plane[3])[:, None] * plane[:3]           # projected onto the plane
    np.testing.assert_allclose(transform_points(lidar2ego, on)[:, 2], 0.0, atol=1e-4)
    assert np.linalg.norm(plane[:3]) == pytest.approx(1.0, abs=1e-6) and plane[2] > 0.99


def test_visible_contact_is_the_bottom_of_the_silhouette_float64():
    """The target contact lies in the column of the projected centre, on the boundary of the box's bottom face
    (lifted onto the ground: float64 ray-plane intersection); a fiftieth of a pixel lower the ray meets the ground
    outside the face, higher inside it; behind + the lifted depth = the centre's depth; the top row misses."""
    rng = np.random.default_rng(1)
    plane = ground_plane(_calib())
    boxes = _standing_boxes(rng, 12, plane)
    l2i = syn.cameras(W, H, f=24.0)
    g = boxes.shape[0]
    _, geo = centre_owners(gt_boxes=jnp.asarray(boxes), gt_mask=jnp.ones(g, bool), lidar2img=jnp.asarray(l2i),
                           h=H // STRIDE, w=W // STRIDE, stride=STRIDE, owners=1, ground=jnp.asarray(plane))
    contact, behind, uv = (np.asarray(geo[k], np.float64) for k in ("contact", "behind", "uv"))
    ok = np.isfinite(behind) & (np.asarray(geo["depth"]) > 1.0)
    assert ok.sum() >= 8
    np.testing.assert_allclose(contact[..., 0][ok], uv[..., 0][ok])

    def lift(cam, u, v):   # float64: the ray through (u, v) meets the plane
        inv = np.linalg.inv(l2i[cam].astype(np.float64))
        o, p1 = (inv @ np.r_[0.0, 0.0, 0.0, 1.0])[:3], (inv @ np.r_[u, v, 1.0, 1.0])[:3]
        t = (plane[3] - plane[:3] @ o) / (plane[:3] @ (p1 - o))
        return o + t * (p1 - o), t

    def inside(j, p):   # the point in box j's frame, as a fraction of its half extents (<= 1: inside the face)
        c, yaw = boxes[j, [0, 1]], np.arctan2(boxes[j, 6], boxes[j, 7])
        d = p[:2] - c
        x, y = np.cos(yaw) * d[0] + np.sin(yaw) * d[1], -np.sin(yaw) * d[0] + np.cos(yaw) * d[1]
        return max(abs(x) / (np.exp(boxes[j, 3]) / 2), abs(y) / (np.exp(boxes[j, 2]) / 2))
    for cam, j in zip(*np.nonzero(ok)):
        u, v = contact[cam, j]
        p, t = lift(cam, u, v)
        assert inside(j, p) == pytest.approx(1.0, abs=2e-3)
        assert inside(j, lift(cam, u, v + 0.02)[0]) > 1.0 > inside(j, lift(cam, u, v - 0.02)[0])
        assert t + behind[cam, j] == pytest.approx(float(geo["depth"][cam, j]), rel=1e-4)
    plane2 = jnp.broadcast_to(jnp.asarray(plane), (2, 4))
    sky = jnp.asarray([[[W / 2, 0.0]], [[W / 2, 0.0]]])                   # the top row looks above the horizon
    assert not np.asarray(ground_lift(jnp.asarray(l2i), sky, plane2)[1]).any()


def test_contact_window_and_refinement_learn_an_edge_to_a_tenth_of_a_pixel():
    """contact_window reads the pixels numpy slicing reads; ContactRefinement starts on the rounded coarse row and,
    trained on images with a horizontal edge at a random sub-pixel row (area-sampled), finds it to < 0.15 px
    (median) from coarse rows up to 5 px off."""
    import optax

    from pfjax.models.centre_head import WINDOW, ContactRefinement, contact_window

    rng = np.random.default_rng(7)
    n, hh, ww = 64, 48, 16
    edge = rng.uniform(18, 30, n)                                        # the edge's row (pixel centres at integers)
    rows = np.arange(hh)[None, :, None]
    frac = np.clip(rows + 0.5 - edge[:, None, None], 0.0, 1.0)           # share of each pixel below the edge
    grey = 0.8 - 1.6 * frac                                              # bright body above, dark road below
    images = np.repeat((grey + rng.normal(0, 0.02, (n, hh, ww)))[..., None], 3, -1).astype(np.float32)
    coarse = np.stack([np.full(n, 8.0), edge + rng.uniform(-5, 5, n)], -1)[:, None]   # [n, 1, 2]
    cam = jnp.arange(n)[:, None]
    pix, row, inside = contact_window(jnp.asarray(images), cam, jnp.asarray(coarse))
    r0 = int(np.round(coarse[0, 0, 1]))
    want = images[0, r0 - WINDOW:r0 + WINDOW + 1][:, [6, 8, 10]].reshape(-1)
    np.testing.assert_allclose(np.asarray(pix[0, 0]), want)
    assert np.asarray(inside).all()
    model = ContactRefinement()
    params = model.init(jax.random.PRNGKey(0), jnp.asarray(images), cam, jnp.asarray(coarse))
    start = model.apply(params, jnp.asarray(images), cam, jnp.asarray(coarse))
    np.testing.assert_allclose(np.asarray(start[..., 1]), np.round(coarse[..., 1]))
    opt = optax.adam(3e-3)
    state = opt.init(params)
    loss = lambda p: jnp.abs(model.apply(p, jnp.asarray(images), cam, jnp.asarray(coarse))[:, 0, 1] - edge).mean()

    @jax.jit
    def step(p, s):
        g = jax.grad(loss)(p)
        u, s = opt.update(g, s)
        return optax.apply_updates(p, u), s
    for _ in range(1500):
        params, state = step(params, state)
    err = np.abs(np.asarray(model.apply(params, jnp.asarray(images), cam, jnp.asarray(coarse)))[:, 0, 1] - edge)
    assert np.median(err) < 0.15, np.median(err)


def test_fusion_weighs_by_inverse_variance():
    direct, ground = jnp.asarray([2.0, 2.0, 2.0]), jnp.asarray([3.0, 3.0, 3.0])
    log_b = jnp.log(jnp.asarray([[1.0, 1.0], [1.0, 2.0], [1.0, 1.0]]))
    fused = fuse_depths(direct, ground, log_b, jnp.asarray([True, True, False]))
    np.testing.assert_allclose(np.asarray(fused), [2.5, 2.0 + 0.25 / 1.25, 2.0], rtol=1e-6)


def _cfg(ground=True, **kw):
    return override(get_config("tiny"), centre_head=True, centre_skip=True, centre_skip4=ground, ground_depth=ground,
                    dropout=0.0, num_proposals=6, **kw)


def _frame(cfg):
    frame = models.dummy_frame(cfg)
    return dict(frame, lidar2img=jnp.asarray(syn.cameras(W, H)), ground=jnp.asarray(ground_plane(_calib())),
                images=jax.random.randint(jax.random.PRNGKey(1), frame["images"].shape, 0, 255).astype(jnp.uint8))


def test_option_starts_where_the_model_without_it_was():
    """Params of a model without ground_depth, the new parts freshly initialised: the fused depth equals the
    direct one within 0.1%; the output has 29 fields per slot."""
    base, new = _cfg(False), _cfg(True)
    p0 = models.init(jax.random.PRNGKey(0), base)
    p1 = models.init(jax.random.PRNGKey(3), new)
    from flax.traverse_util import flatten_dict, unflatten_dict
    flat, old = flatten_dict(p1), flatten_dict(p0)
    assert {k[:2] for k in flat if k not in old} == {("centre_head", n) for n in ("ground_out", "ground_height",
                                                                                  "fine4_proj", "refine_contact")}
    merged = unflatten_dict({k: old.get(k, v) for k, v in flat.items()})
    frame = _frame(new)
    a = models.image_branch(p0, base, frame)
    b = models.image_branch(merged, new, frame)
    sa, _ = split_outputs(a, 2)
    sb, _ = split_outputs(b, 2)
    assert sa.shape[-1] == SLOT_FIELDS and sb.shape[-1] == SLOT_FIELDS + 9
    np.testing.assert_allclose(np.asarray(sb[..., :DEPTH]), np.asarray(sa[..., :DEPTH]), atol=1e-5)
    np.testing.assert_allclose(np.asarray(sb[..., DIRECT]), np.asarray(sa[..., DEPTH]), atol=1e-5)
    np.testing.assert_allclose(np.exp(np.asarray(sb[..., DEPTH] - sa[..., DEPTH])), 1.0, atol=1e-3)
    assert np.isfinite(np.asarray(b)).all()


def test_ground_loss_learns_and_ignores_a_missed_ray():
    """Gradient descent on the ground fields from zero lowers the ground terms, b goes to the mean absolute
    error of its depth, and a slot whose ray misses the ground ignores its ground depth and its b."""
    rng = np.random.default_rng(4)
    plane = ground_plane(_calib())
    boxes = jnp.asarray(_standing_boxes(rng, 10, plane))
    l2i = jnp.asarray(syn.cameras(W, H, f=24.0))
    owner, geo = centre_owners(gt_boxes=boxes, gt_mask=jnp.ones(10, bool), lidar2img=l2i, h=H // STRIDE,
                               w=W // STRIDE, stride=STRIDE, owners=2, ground=jnp.asarray(plane))
    tgt = slot_targets(boxes, geo, owner, STRIDE)                                 # [N, h, w, A, 13]
    fg = np.asarray(owner >= 0) & np.isfinite(np.asarray(tgt[..., 12]))
    assert fg.sum() >= 6

    def slots_of(e):   # e [.., 7]: coarse du, dv, refined du, dv, behind, log b direct, ground; depths target +- 0.3
        s = jnp.zeros(owner.shape + (SLOT_FIELDS + 9,))
        s = s.at[..., COARSE].set(e[..., :2]).at[..., CONTACT].set(e[..., 2:4]).at[..., BEHIND].set(e[..., 4])
        s = s.at[..., LOG_B].set(e[..., 5:])
        return s.at[..., DIRECT].set(tgt[..., 0] + 0.3).at[..., GROUND].set(tgt[..., 0] - 0.3)

    loss = lambda e: jnp.where(fg, ground_terms(slots_of(e), tgt, STRIDE), 0.0).sum()
    e = jnp.zeros(owner.shape + (7,))
    first = float(loss(e))
    for _ in range(300):
        e = e - 0.05 * jax.grad(loss)(e)
    assert float(loss(e)) < 0.3 * first
    b = np.exp(np.asarray(e[..., 5:]))[fg]
    assert np.median(b) == pytest.approx(0.3, rel=0.35)                 # b -> the mean absolute error
    np.testing.assert_allclose(np.asarray(e[..., 4])[fg], np.asarray(tgt[..., 12])[fg], atol=0.2)
    missed = slots_of(e).at[..., GROUND].set(NO_GROUND)
    far = missed.at[..., LOG_B.start + 1].set(5.0)
    np.testing.assert_allclose(np.asarray(ground_terms(missed, tgt, STRIDE)), np.asarray(ground_terms(far, tgt, STRIDE)))


def test_config_checks_ground():
    with pytest.raises(ValueError, match="ground_depth"):
        override(get_config("tiny"), ground_depth=True)
    with pytest.raises(ValueError, match="centre_skip4"):
        override(get_config("tiny"), centre_head=True, centre_skip4=True)
    cfg = _cfg(True)
    frame = {k: v for k, v in _frame(cfg).items() if k != "ground"}
    params = models.init(jax.random.PRNGKey(0), cfg)
    with pytest.raises(ValueError, match="ground plane"):
        models.image_branch(params, cfg, frame)


def test_ground_contact_probe_reads_exact_slots_as_zero_error():
    """experiments/ground_contact.py: slots holding their owners' exact targets (centre offset, contact, the
    true log depth in every depth field) give 0 px and 0 m in every bin, and every owned slot is counted."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))
    import ground_contact

    rng = np.random.default_rng(5)
    plane = ground_plane(_calib())
    boxes = _standing_boxes(rng, 10, plane)
    l2i = jnp.asarray(syn.cameras(W, H, f=24.0))
    owner, geo = centre_owners(gt_boxes=jnp.asarray(boxes), gt_mask=jnp.ones(10, bool), lidar2img=l2i, h=H // STRIDE,
                               w=W // STRIDE, stride=STRIDE, owners=2, ground=jnp.asarray(plane))
    tgt = np.asarray(slot_targets(jnp.asarray(boxes), geo, owner, STRIDE))
    slots = np.zeros(owner.shape + (SLOT_FIELDS + 9,), np.float32)
    slots[..., DEPTH:DEPTH + 10] = tgt[..., :10]
    slots[..., CONTACT] = slots[..., COARSE] = tgt[..., 10:12]
    slots[..., DIRECT] = slots[..., GROUND] = tgt[..., 0]
    rows = ground_contact.slot_errors(slots, np.asarray(owner), {k: np.asarray(v) for k, v in geo.items()}, boxes, STRIDE)
    assert len(rows["g"]) == int((np.asarray(owner) >= 0).sum()) >= 6
    for r in ground_contact.report(rows, bins=((0, 15), (15, 60))):
        if r["slots"]:
            for k in ("centre_px", "coarse_row_px", "contact_px", "contact_row_px", "direct_depth_m", "ground_depth_m",
                      "fused_depth_m"):
                assert r[k] < 1e-3, (k, r)
