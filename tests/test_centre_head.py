"""The centre head (pfjax.models.centre_head, pfjax.train.centre_targets): the ownership rule against a
float64 loop, dense LiDAR depth against NumPy, targets that decode back to their boxes, proposals, and
a training step with every term."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train_synthetic as syn
from pfjax import models, tracker
from pfjax.configs import get_config, override
from pfjax.geometry import encode_boxes
from pfjax.models.centre_head import (DEPTH, NUM_CLASSES, SLOT_FIELDS, decode_slots, lift_proposals,
                                      unproject, viewing_rays)
from pfjax.train.centre_targets import centre_loss, centre_owners, lidar_depth_map, slot_targets

W, H, STRIDE = 64, 32, 4


def _boxes(rng, g, spread=15.0):
    centre = np.c_[rng.choice([-1, 1], g) * rng.uniform(3, spread, g), rng.uniform(-6, 6, g), rng.uniform(-1.5, 0.5, g)]
    size = np.c_[rng.uniform(0.5, 2.5, g), rng.uniform(0.5, 5, g), rng.uniform(1, 2, g)]
    yaw, vel = rng.uniform(-np.pi, np.pi, g), rng.uniform(-3, 3, (g, 2))
    return encode_boxes(centre, size, yaw, vel).astype(np.float32)


def reference_owners(boxes, mask, lidar2img, h, w, stride, owners):
    """Box by box in float64: the a-th nearest box whose centre falls in a location owns its slot a."""
    out = np.full((lidar2img.shape[0], h, w, owners), -1)
    for n in range(lidar2img.shape[0]):
        claims = {}
        for g in range(len(boxes)):
            p = lidar2img[n].astype(np.float64) @ np.r_[boxes[g, [0, 1, 4]], 1.0]
            if not mask[g] or p[2] <= 0.5:
                continue
            col, row = int(np.floor(p[0] / p[2] / stride)), int(np.floor(p[1] / p[2] / stride))
            if 0 <= col < w and 0 <= row < h:
                claims.setdefault((row, col), []).append((p[2], g))
        for (row, col), gs in claims.items():
            for a, (_, g) in enumerate(sorted(gs)[:owners]):
                out[n, row, col, a] = g
    return out


@pytest.mark.parametrize("owners", [1, 2])
def test_owners_match_float64_reference(owners):
    rng = np.random.default_rng(3)
    boxes = _boxes(rng, 24)
    boxes[0, [0, 1, 4]] = [8.0, 0.5, -0.5]                  # in view of the front camera
    boxes[1, [0, 1, 4]] = boxes[0, [0, 1, 4]] * 1.5       # the same ray, farther: shares box 0's location
    mask = np.ones(24, bool)
    mask[5] = False
    l2i = syn.cameras(W, H, f=24.0)
    owner, geo = centre_owners(gt_boxes=jnp.asarray(boxes), gt_mask=jnp.asarray(mask), lidar2img=jnp.asarray(l2i),
                               h=H // STRIDE, w=W // STRIDE, stride=STRIDE, owners=owners)
    want = reference_owners(boxes, mask, l2i, H // STRIDE, W // STRIDE, STRIDE, owners)
    np.testing.assert_array_equal(np.asarray(owner), want)
    assert (np.asarray(owner) == 0).any() and ((np.asarray(owner) == 1).any() == (owners == 2))
    # a box owns a slot in a camera exactly when the owner map names it there
    owned = np.asarray(geo["owned"])
    for n in range(2):
        np.testing.assert_array_equal(owned[n], np.isin(np.arange(24), want[n]))


def test_lidar_depth_map_is_the_nearest_point_per_location():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-20, 20, 500), rng.uniform(-8, 8, 500), rng.uniform(-2, 1, 500)].astype(np.float32)
    pts[-50:] = np.nan                                     # padding
    l2i = syn.cameras(W, H, f=24.0)
    got = np.asarray(lidar_depth_map(jnp.asarray(pts), jnp.asarray(l2i), h=H // STRIDE, w=W // STRIDE, stride=STRIDE))
    want = np.zeros_like(got)
    for n in range(2):
        for p in pts[:-50].astype(np.float64):
            q = l2i[n].astype(np.float64) @ np.r_[p, 1.0]
            if q[2] <= 0.5:
                continue
            col, row = int(np.floor(q[0] / q[2] / STRIDE)), int(np.floor(q[1] / q[2] / STRIDE))
            if 0 <= col < W // STRIDE and 0 <= row < H // STRIDE and (want[n, row, col] == 0 or q[2] < want[n, row, col]):
                want[n, row, col] = q[2]
    np.testing.assert_allclose(got, want, rtol=1e-5)
    assert (want > 0).sum() > 20


def test_slot_targets_decode_back_to_their_boxes():
    """Write each owned slot's regression target (and a one-hot class) into the head's output layout:
    decode_slots gives the GT box back (centre, size, yaw, velocity), so targets and decoding agree."""
    rng = np.random.default_rng(1)
    boxes = _boxes(rng, 10, spread=12.0)
    l2i = jnp.asarray(syn.cameras(W, H, f=24.0))
    owner, geo = centre_owners(gt_boxes=jnp.asarray(boxes), gt_mask=jnp.ones(10, bool), lidar2img=l2i,
                               h=H // STRIDE, w=W // STRIDE, stride=STRIDE, owners=2)
    tgt = slot_targets(jnp.asarray(boxes), geo, owner, STRIDE)                     # [N, h, w, A, 10]
    slots = jnp.zeros(owner.shape + (SLOT_FIELDS,)).at[..., DEPTH:].set(tgt)
    dec = decode_slots(slots, l2i, STRIDE)
    own = np.asarray(owner)
    n, r, c, a = np.nonzero(own >= 0)
    assert len(n) >= 8
    got = np.asarray(dec["box"])[n, r, c, a]
    want = boxes[own[n, r, c, a]]
    np.testing.assert_allclose(got[:, [0, 1, 4]], want[:, [0, 1, 4]], atol=2e-3)     # centre
    np.testing.assert_allclose(got[:, [2, 3, 5]], want[:, [2, 3, 5]], atol=1e-4)     # log size
    np.testing.assert_allclose(np.arctan2(got[:, 6], got[:, 7]), np.arctan2(want[:, 6], want[:, 7]), atol=1e-4)
    np.testing.assert_allclose(got[:, 8:], want[:, 8:], atol=1e-4)                   # velocity


def test_viewing_rays_pass_through_their_pixels():
    l2i = jnp.asarray(syn.cameras(W, H, f=24.0))
    dirs, origin = viewing_rays(l2i, H // STRIDE, W // STRIDE, STRIDE)
    p = origin[:, None, None] + 7.0 * dirs                                           # 7 m along each ray
    uv = jnp.einsum("nij,nhwj->nhwi", l2i, jnp.concatenate([p, jnp.ones(p.shape[:-1] + (1,))], -1))
    u, v = uv[..., 0] / uv[..., 2], uv[..., 1] / uv[..., 2]
    np.testing.assert_allclose(np.asarray(u[0, 0]), (np.arange(W // STRIDE) + 0.5) * STRIDE, atol=1e-3)
    np.testing.assert_allclose(np.asarray(v[1, :, 0]), (np.arange(H // STRIDE) + 0.5) * STRIDE, atol=1e-3)
    np.testing.assert_allclose(np.asarray(unproject(l2i, jnp.full((2, 1, 2), 8.0), jnp.full((2, 1), 5.0)))[0, 0, 0], 5.0,
                               atol=1e-4)   # the front camera looks along +x: depth 5 m is x = 5


def test_proposals_are_the_top_slots_lifted():
    l2i = jnp.asarray(syn.cameras(W, H, f=24.0))
    n, h, w, a = 2, H // STRIDE, W // STRIDE, 2
    slots = jnp.full((n, h, w, a, SLOT_FIELDS), -5.0).at[..., DEPTH].set(jnp.log(10.0))
    slots = slots.at[0, 3, 4, 1, 2].set(4.0).at[1, 5, 9, 0, 7].set(3.0)              # two confident slots
    out = jnp.concatenate([slots.reshape(n, h, w, -1), jnp.zeros((n, h, w, 1))], -1)
    props = lift_proposals(out, l2i, k=2, stride=STRIDE, owners=a)
    np.testing.assert_array_equal(np.asarray(props["logits"]).argmax(-1), [2, 7])
    centre = np.asarray(props["centre"])
    assert centre[0, 0] > 0 and centre[1, 0] < 0                                     # front camera, back camera
    np.testing.assert_allclose(np.abs(centre[:, 0]), 10.0, atol=1e-3)                # at the predicted depth


def test_proposals_equal_decoding_every_slot_then_taking_scipys_peaks():
    """lift_proposals decodes only its k slots: the same boxes as decoding all slots and taking the top-k
    peaks found with scipy's 3x3 maximum filter (a slot is a peak when it is the best of its 9 locations)."""
    from scipy.ndimage import maximum_filter

    l2i = jnp.asarray(syn.cameras(W, H, f=24.0))
    n, h, w, a, k = 2, H // STRIDE, W // STRIDE, 2, 12
    rng = np.random.default_rng(5)
    slots = rng.normal(0, 1, (n, h, w, a, SLOT_FIELDS)).astype(np.float32)
    slots[..., DEPTH] = np.log(rng.uniform(3, 50, (n, h, w, a)))
    out = jnp.asarray(np.concatenate([slots.reshape(n, h, w, -1), np.zeros((n, h, w, 1), np.float32)], -1))
    props = lift_proposals(out, l2i, k=k, stride=STRIDE, owners=a)
    raw = slots[..., :NUM_CLASSES].max(-1)                                           # [n, h, w, a]
    pooled = maximum_filter(raw.max(-1), size=(1, 3, 3), mode="constant", cval=-np.inf)
    peak = raw >= pooled[..., None]
    assert 0 < peak.sum() and k < raw.size
    order = np.argsort(-np.where(peak, raw, raw - 1e4).reshape(-1), kind="stable")[:k]
    dec = decode_slots(jnp.asarray(slots), l2i, STRIDE)
    for key in ("centre", "box", "logits"):
        want = np.asarray(dec[key]).reshape(n * h * w * a, -1)[order]
        np.testing.assert_allclose(np.asarray(props[key]), want, rtol=1e-5, atol=1e-4)


def _cfg(**kw):
    return override(get_config("tiny"), centre_head=True, point_sampling=True, point_sampling_layers=True,
                    dropout=0.0, **kw)


def test_fresh_queries_start_at_the_proposals():
    cfg = _cfg(num_proposals=5)
    params = jax.jit(lambda r: models.init(r, cfg))(jax.random.PRNGKey(0))
    frame = models.dummy_frame(cfg)
    frame = dict(frame, lidar2img=jnp.asarray(syn.cameras(W, H)),
                 images=jax.random.randint(jax.random.PRNGKey(1), frame["images"].shape, 0, 255).astype(jnp.uint8))
    out, _ = jax.jit(lambda p, s, f: models.frame_forward(p, cfg, s, f, train=False))(params, tracker.init_state(cfg), frame)
    m, k = cfg.model.num_queries, cfg.model.num_proposals
    assert params["det_ref"].shape == (m - k, 3)
    props = lift_proposals(out.centre_out, frame["lidar2img"], k=k, stride=cfg.model.centre_stride, owners=cfg.model.centre_owners)
    from pfjax.models.heads import normalize_centre
    want = np.clip(np.asarray(normalize_centre(props["centre"], cfg.model.pc_range)), 0, 1)
    np.testing.assert_allclose(np.asarray(out.query_ref[m - k:m]), want, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out.query_ref[:m - k]), np.asarray(params["det_ref"]), atol=1e-6)
    assert out.centre_out.shape == (2, H // 8, W // 8, cfg.model.centre_owners * SLOT_FIELDS + 1)


def test_config_checks():
    with pytest.raises(ValueError, match="replaces the aux 2-D head"):
        override(get_config("tiny"), centre_head=True, aux_2d=True)
    with pytest.raises(ValueError, match="num_proposals"):
        override(get_config("tiny"), num_proposals=4)
    with pytest.raises(ValueError, match="centre_stride"):
        override(get_config("tiny"), centre_head=True, centre_stride=5)


def test_loss_ignores_padding_and_learns():
    """The loss ignores boxes outside the mask, and a few steps of gradient descent on the head's raw output
    lower every term (the targets are consistent)."""
    rng = np.random.default_rng(2)
    boxes = jnp.asarray(_boxes(rng, 8))
    labels = jnp.asarray(rng.integers(0, NUM_CLASSES, 8), jnp.int32)
    mask = jnp.asarray([True] * 6 + [False] * 2)
    l2i = jnp.asarray(syn.cameras(W, H, f=24.0))
    pts = jnp.asarray(np.c_[rng.uniform(-20, 20, 300), rng.uniform(-8, 8, 300), np.full(300, -1.5)], jnp.float32)
    out = jnp.zeros((2, H // STRIDE, W // STRIDE, 2 * SLOT_FIELDS + 1))
    kw = dict(gt_boxes=boxes, gt_labels=labels, lidar2img=l2i, points=pts, stride=STRIDE, owners=2)
    moved = boxes.at[6:, 0].set(3.0)                                                  # padding rows changed
    a = centre_loss(out, gt_mask=mask, **kw)
    b = centre_loss(out, gt_mask=mask, **dict(kw, gt_boxes=moved))
    assert float(a["centre"]) == pytest.approx(float(b["centre"])) and float(a["depth"]) > 0
    loss = lambda o: sum(centre_loss(o, gt_mask=mask, **kw).values())
    grad = jax.jit(jax.grad(loss))
    for _ in range(200):
        out = out - 0.5 * grad(out)
    c = centre_loss(out, gt_mask=mask, **kw)
    assert float(c["centre"]) < 0.3 * float(a["centre"]) and float(c["depth"]) < 0.2 * float(a["depth"])


def test_a_training_step_with_the_centre_head_and_lidar_depth():
    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler
    from pfjax.train.optim import make_optimizer

    cfg = get_config("tiny_f1:centre_head=True,num_proposals=8,point_sampling=True,ref_refinement=True,dn_queries=True")
    sc = syn.scene(0)
    rng = np.random.default_rng(0)
    sc.lidar_points = np.c_[rng.uniform(-20, 20, (3, 400, 1)), rng.uniform(-8, 8, (3, 400, 1)),
                            np.full((3, 400, 1), -1.5)].astype(np.float32)
    tx = make_optimizer(cfg.train, cfg.train.total_steps)
    state = jax.jit(lambda r: S.init_train_state(cfg, r, tx))(jax.random.PRNGKey(0))
    batch = make_sampler(cfg, [sc]).batch(0, batch_size=2, seed=0)
    assert batch["targets"]["lidar_points"].shape == (2, 1, 400, 3)
    step = S.make_train_step(cfg, tx, donate=False)
    terms = []
    for _ in range(3):
        state, m = step(state, batch)
        terms.append((float(m["centre_head"]), float(m["lidar_depth"])))
    assert all(np.isfinite(terms).ravel()) and terms[0][0] > 0 and terms[0][1] > 0
    assert terms[-1][1] < terms[0][1]


def moved_after_two_steps(cfg, params, batch) -> dict:
    """Two training steps of ``cfg`` from ``params`` on ``batch`` -> {top-level name: whether any leaf changed}."""
    from pfjax.train import step as S
    from pfjax.train.optim import make_optimizer

    tx = make_optimizer(cfg.train, cfg.train.total_steps)
    state = S.init_train_state(cfg, jax.random.PRNGKey(2), tx, params=params)
    step = S.make_train_step(cfg, tx, donate=False)
    for _ in range(2):
        state, _ = step(state, batch)
    return {name: any(bool(np.any(np.asarray(a) != np.asarray(b)))
                      for a, b in zip(jax.tree.leaves(params[name]), jax.tree.leaves(state.params[name])))
            for name in params}

def test_image_only_trains_the_image_branch_alone():
    """train.image_only: its loss is the full step's centre-head terms on the same parameters and batch, only the
    image branch (optim.IMAGE_BRANCH) moves, every other parameter (decoder, heads, queries) stays bit-equal."""
    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler
    from pfjax.train.optim import IMAGE_BRANCH

    full = get_config("tiny_f1:centre_head=True,num_proposals=8,point_sampling=True")
    cfg = override(full, image_only=True)
    with pytest.raises(ValueError, match="image_only"):
        override(get_config("tiny_f1"), image_only=True)
    sc = syn.scene(0)
    rng = np.random.default_rng(0)
    sc.lidar_points = np.c_[rng.uniform(-20, 20, (3, 400, 1)), rng.uniform(-8, 8, (3, 400, 1)),
                            np.full((3, 400, 1), -1.5)].astype(np.float32)
    batch = make_sampler(cfg, [sc]).batch(0, batch_size=2, seed=0)
    params = jax.jit(lambda r: models.init(r, cfg))(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    loss, terms = jax.jit(lambda p, b: S.batch_loss(p, cfg, b, key))(params, batch)
    _, want = jax.jit(lambda p, b: S.batch_loss(p, full, b, key))(params, batch)
    for k in ("centre_head", "lidar_depth"):
        assert float(terms[k]) == pytest.approx(float(want[k]), rel=1e-5) and float(terms[k]) > 0
    assert float(loss) == pytest.approx(float(terms["centre_head"] + terms["lidar_depth"]), rel=1e-6)
    assert float(terms["layers_cls"]) == 0.0 and float(want["layers_cls"]) > 0
    for name, moved in moved_after_two_steps(cfg, params, batch).items():
        assert moved if name in IMAGE_BRANCH else not moved, name



def test_freeze_image_trains_everything_but_the_image_branch():
    """train.freeze_image (f3): the same loss as without it, the image branch (optim.IMAGE_BRANCH) bit-equal after
    steps, every other parameter moves; its gradient is exactly zero (stop_gradient, no backward)."""
    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler
    from pfjax.train.optim import IMAGE_BRANCH

    full = get_config("tiny_f3:centre_head=True,num_proposals=8,point_sampling=True,relocalise_radius=2")
    cfg = override(full, freeze_image=True)
    with pytest.raises(ValueError, match="freeze_image"):
        override(full, freeze_image=True, image_only=True)
    batch = make_sampler(cfg, [syn.scene(0)]).batch(0, batch_size=1, seed=0)
    params = jax.jit(lambda r: models.init(r, cfg))(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    loss, _ = jax.jit(lambda p, b: S.batch_loss(p, cfg, b, key))(params, batch)
    want, _ = jax.jit(lambda p, b: S.batch_loss(p, full, b, key))(params, batch)
    assert float(loss) == pytest.approx(float(want), rel=1e-5)
    grads = jax.jit(jax.grad(lambda p, b: S.batch_loss(p, cfg, b, key)[0]))(params, batch)
    for name in params:
        norm = sum(float(jnp.abs(g).sum()) for g in jax.tree.leaves(grads[name]))
        assert (norm == 0.0) if name in IMAGE_BRANCH else True, name
    assert sum(float(jnp.abs(g).sum()) for g in jax.tree.leaves(grads["cls_head"])) > 0
    moved = moved_after_two_steps(cfg, params, batch)
    assert not any(moved[name] for name in IMAGE_BRANCH) and moved["cls_head"]

def test_centre_skip_starts_where_the_model_without_it_was_and_learns():
    """model.centre_skip: the stride-8 lateral is zero-initialised, so parameters of a model without it (its
    fresh fine_proj added) give the same outputs; its kernel gets a gradient; other backbones are refused."""
    base, skip = _cfg(), _cfg(centre_skip=True)
    with pytest.raises(ValueError, match="centre_skip"):
        _cfg(centre_skip=True, centre_stride=16)
    p0 = jax.jit(lambda r: models.init(r, base))(jax.random.PRNGKey(0))
    p1 = jax.jit(lambda r: models.init(r, skip))(jax.random.PRNGKey(0))
    assert set(p1["centre_head"]) - set(p0["centre_head"]) == {"fine_proj"}
    params = dict(p0, centre_head=dict(p0["centre_head"], fine_proj=p1["centre_head"]["fine_proj"]))
    frame = dict(models.dummy_frame(base), lidar2img=jnp.asarray(syn.cameras(W, H)),
                 images=jax.random.randint(jax.random.PRNGKey(1), models.dummy_frame(base)["images"].shape, 0, 255).astype(jnp.uint8))
    a = jax.jit(lambda p: models.image_branch(p, base, frame))(p0)
    b = jax.jit(lambda p: models.image_branch(p, skip, frame))(params)
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-5, atol=1e-5)
    g = jax.grad(lambda p: jnp.square(models.image_branch(p, skip, frame)[..., DEPTH]).sum())(params)
    assert float(jnp.abs(g["centre_head"]["fine_proj"]["kernel"]).sum()) > 0


def test_key_stride_32_pools_the_keys_and_keeps_the_parameters():
    """model.key_stride=32: the decoder's keys are the stride-16 map averaged over 2x2 cells, their 3-D position
    embedding is taken at the pooled cells' pixel centres (which are the means of the four stride-16 frustum
    points: the frustum is linear in the pixel), and the parameters are those of key_stride=16 (a checkpoint
    carries over); other strides are refused."""
    from pfjax.models.petr import frustum_points
    with pytest.raises(ValueError, match="key_stride"):
        _cfg(key_stride=24)
    lidar2img = jnp.asarray(syn.cameras(W, H))
    depths = jnp.array([2.0, 9.0, 30.0])
    fine = np.asarray(frustum_points(lidar2img, H // 16, W // 16, 16, depths))            # [N, 2, 4, D, 3]
    coarse = np.asarray(frustum_points(lidar2img, H // 32, W // 32, 32, depths))          # [N, 1, 2, D, 3]
    n = fine.shape[0]
    pooled = fine.reshape(n, H // 32, 2, W // 32, 2, *fine.shape[3:]).mean((2, 4))
    np.testing.assert_allclose(coarse, pooled, rtol=1e-4, atol=1e-3)
    base, pool = _cfg(num_proposals=5), _cfg(num_proposals=5, key_stride=32)
    p16 = jax.jit(lambda r: models.init(r, base))(jax.random.PRNGKey(0))
    p32 = jax.jit(lambda r: models.init(r, pool))(jax.random.PRNGKey(0))
    assert jax.tree_util.tree_structure(p16) == jax.tree_util.tree_structure(p32)
    frame = dict(models.dummy_frame(pool), lidar2img=lidar2img,
                 images=jax.random.randint(jax.random.PRNGKey(1), models.dummy_frame(pool)["images"].shape, 0, 255).astype(jnp.uint8))
    fwd = lambda cfg: jax.jit(lambda p, s, f: models.frame_forward(p, cfg, s, f, train=False))(p16, tracker.init_state(cfg), frame)[0]
    a, b = fwd(base), fwd(pool)
    assert np.isfinite(np.asarray(b.boxes)).all()
    np.testing.assert_allclose(np.asarray(b.centre_out), np.asarray(a.centre_out), atol=1e-6)   # the image side is unchanged
    assert not np.allclose(np.asarray(b.decoded_features), np.asarray(a.decoded_features))     # the decoder reads other keys
