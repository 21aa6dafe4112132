"""The learning-speed options (model.zero_box_init, model.ref_refinement, train.dn_queries): what each
promises, checked on the tiny model with point sampling on (the shipped model's layout)."""
import jax
import jax.numpy as jnp
import numpy as np

from pfjax import models, tracker
from pfjax.configs import get_config, override
from pfjax.models.heads import CENTRE, RegHead, box_ref, decode_box, denormalize_centre
from pfjax.models.pftrack import PFTrack
from pfjax.train.denoising import denoising_loss, denoising_queries

RNG = jax.random.PRNGKey(0)


def _cfg(**kw):
    return override(get_config("tiny"), aux_2d=True, point_sampling=True, point_sampling_layers=True,
                    dropout=0.0, **kw)


def _frame(cfg, seed=0):
    f = models.dummy_frame(cfg)
    imgs = jax.random.randint(jax.random.PRNGKey(seed), f["images"].shape, 0, 255).astype(jnp.uint8)
    return dict(f, images=imgs)


def _forward(cfg, params, **kw):
    return models.frame_forward(params, cfg, tracker.init_state(cfg), _frame(cfg), train=False, **kw)[0]


def test_zero_box_init_puts_every_box_on_its_reference_point():
    cfg = _cfg(zero_box_init=True)
    out = _forward(cfg, models.init(RNG, cfg))
    pc = cfg.model.pc_range
    want = np.asarray(denormalize_centre(out.query_ref, pc))
    for layer in range(cfg.model.num_decoder_layers):
        np.testing.assert_allclose(np.asarray(out.boxes[layer][:, CENTRE]), want, atol=1e-4)
    # ... and the refined box on the last layer's box
    np.testing.assert_allclose(np.asarray(out.refined_boxes[:, CENTRE]), want, atol=1e-4)
    base = _forward(_cfg(), models.init(RNG, _cfg()))
    assert np.abs(np.asarray(base.boxes[0][:, CENTRE]) - want).max() > 0.5   # Flax's init: boxes off their refs


def test_ref_refinement_decodes_each_layer_around_the_previous_layers_box():
    cfg = _cfg(ref_refinement=True)
    params = models.init(RNG, cfg)
    f = _frame(cfg)
    inputs = tracker.init_state(cfg)
    _, inter = PFTrack(cfg.model).apply(
        {"params": params}, f["images"], f["lidar2img"], jnp.zeros((cfg.tracker.num_slots, cfg.model.embed_dim)),
        jnp.full((cfg.tracker.num_slots, 3), 0.5), inputs.queue_feat * 0, inputs.queue_mask & False,
        inputs.live & False, capture_intermediates=lambda mdl, _: isinstance(mdl, RegHead) and mdl.name == "reg_head")
    out = _forward(cfg, params)
    reg = inter["intermediates"]["reg_head"]["__call__"][-1]          # [L, Q, 10]: the heads on every layer
    pc = cfg.model.pc_range
    ref = out.query_ref
    for layer in range(cfg.model.num_decoder_layers):
        np.testing.assert_allclose(np.asarray(out.boxes[layer]), np.asarray(decode_box(reg[layer], ref, pc)), atol=1e-4)
        ref = box_ref(out.boxes[layer], pc)
    off = _forward(_cfg(), params)   # without refinement every layer decodes around the input refs
    assert np.abs(np.asarray(off.boxes[-1]) - np.asarray(out.boxes[-1])).max() > 1e-3


def test_denoising_queries_leave_the_matched_queries_unchanged():
    cfg = _cfg(ref_refinement=True)
    params = models.init(RNG, cfg)
    d = 7
    dn_ref = jax.random.uniform(jax.random.PRNGKey(3), (d, 3))
    dn_valid = jnp.arange(d) < 5
    plain = _forward(cfg, params)
    with_dn = _forward(cfg, params, dn_ref=dn_ref, dn_valid=dn_valid)
    for field in ("cls_logits", "boxes", "refined_logits", "refined_boxes", "features", "motion"):
        np.testing.assert_allclose(np.asarray(getattr(with_dn, field)), np.asarray(getattr(plain, field)),
                                   rtol=1e-5, atol=1e-4, err_msg=field)
    L = cfg.model.num_decoder_layers
    assert with_dn.dn_logits.shape == (L, d, 10) and with_dn.dn_boxes.shape == (L, d, 10)
    assert plain.dn_logits is None
    # The denoising queries do see the matched ones: another frame's queries change their outputs.
    other = _forward(cfg, jax.tree.map(lambda p: p * 1.01, params), dn_ref=dn_ref, dn_valid=dn_valid)
    assert np.abs(np.asarray(other.dn_boxes) - np.asarray(with_dn.dn_boxes)).max() > 0


def test_denoising_noise_is_bounded_by_box_size_and_the_loss_sees_only_real_boxes():
    from pfjax.classes import PC_RANGE

    g = 6
    boxes = np.zeros((g, 10), np.float32)
    boxes[:, :2] = [[5, 5], [-10, 3], [20, -20], [0, 1], [7, 7], [1, 1]]
    boxes[:, 2:4] = np.log([[2.0, 4.5]] * g)          # w, l
    boxes[:, 5] = np.log(1.6)
    boxes[:, 7] = 1.0
    mask = jnp.arange(g) < 4
    lo, hi = np.asarray(PC_RANGE[:3]), np.asarray(PC_RANGE[3:])
    for seed in range(5):
        ref, valid = denoising_queries(jnp.asarray(boxes), mask, jax.random.PRNGKey(seed), noise=0.4, noise_m=1.0,
                                       pc_range=PC_RANGE)
        xyz = np.asarray(ref) * (hi - lo) + lo
        err = np.abs(xyz - boxes[:, [0, 1, 4]])
        assert (err[:, :2] <= 0.4 * 4.5 / 2 + 1.0 + 1e-4).all() and (err[:, 2] <= 0.4 * 1.6 / 2 + 1e-4).all()
        np.testing.assert_array_equal(np.asarray(valid), np.asarray(mask))
    cfg = _cfg()
    L = cfg.model.num_decoder_layers
    targets = dict(gt_boxes=jnp.asarray(boxes), gt_labels=jnp.zeros((g,), jnp.int32), gt_mask=mask)

    class Out:
        dn_logits = jnp.zeros((L, g, 10))
        dn_boxes = jnp.broadcast_to(jnp.asarray(boxes), (L, g, 10))
    exact = float(denoising_loss(Out, targets, cfg))
    Out.dn_boxes = Out.dn_boxes.at[:, 4:].add(3.0)     # errors on the padding rows only: no change
    assert abs(float(denoising_loss(Out, targets, cfg)) - exact) < 1e-5
    Out.dn_boxes = Out.dn_boxes.at[:, 0, 0].add(1.0)
    assert float(denoising_loss(Out, targets, cfg)) > exact


def test_a_training_step_with_every_option_is_finite_and_trains_the_denoising_term():
    import optax
    import train_synthetic as syn

    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler
    from pfjax.train.optim import make_optimizer

    cfg = get_config("tiny_f1:aux_2d=True,point_sampling=True,point_sampling_layers=True,ref_refinement=True,"
                     "zero_box_init=True,dn_queries=True")
    tx = make_optimizer(cfg.train, cfg.train.total_steps)
    state = S.init_train_state(cfg, RNG, tx)
    batch = make_sampler(cfg, [syn.scene(0)]).batch(0, batch_size=2, seed=0)
    step = S.make_train_step(cfg, tx, donate=False)
    losses = []
    for _ in range(3):
        state, m = step(state, batch)
        losses.append(float(m["dn"]))
    assert all(np.isfinite(losses)) and losses[0] > 0
    assert float(optax.tree.norm(state.params)) > 0
