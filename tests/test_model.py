"""Model shapes and switches at shape level (jax.eval_shape: no compute), paper configs."""
import dataclasses
import functools

import jax
import numpy as np
import pytest

from pfjax import models, tracker
from pfjax.configs import CONFIGS, get_config, override

RNG = jax.random.PRNGKey(0)


@functools.lru_cache(maxsize=None)
def param_shapes(cfg):
    return jax.eval_shape(lambda r: models.init(r, cfg), RNG)


def count(tree):
    return sum(int(np.prod(x.shape)) for x in jax.tree_util.tree_leaves(tree))


def check_outputs(cfg, out):
    m, K = cfg.model, cfg.tracker.num_slots
    Q, L, F, H, C = m.num_queries + K, m.num_decoder_layers, m.fut_len, m.hist_len, m.embed_dim
    assert out.cls_logits.shape == (L, Q, 10) and out.boxes.shape == (L, Q, 10)
    assert out.refined_logits.shape == (Q, 10) and out.refined_boxes.shape == (Q, 10)
    assert out.motion.shape == (Q, F, 2)
    assert out.features.shape == (Q, C) and out.decoded_features.shape == (Q, C)
    assert out.query_ref.shape == (Q, 3) and out.refined_ref.shape == (Q, 3)
    assert out.queue_feat.shape == (Q, H, C) and out.queue_mask.shape == (Q, H)
    assert out.valid.shape == (Q,) and out.valid.dtype == bool


def forward_and_step_shapes(cfg, p, train=False):
    """One trace: FrameOutputs shapes of frame_forward and (state, outputs) of a step."""
    def both(p, r):
        s0, f0 = tracker.init_state(cfg), models.dummy_frame(cfg)
        out, _ = models.frame_forward(p, cfg, s0, f0, train=train, rng=r)
        return out, tracker.step(p, cfg, s0, f0)

    return jax.eval_shape(both, p, RNG)


# Every ablation switch of the paper, grouped so that each code path is traced once.
SWITCHES = [
    dict(),
    dict(cross_frame=False, prediction=False, hist_len=1, emit_extended=False, output_threshold=0.4),
    dict(cross_object=False, track_refinement=False, extension=False, fut_len=6, max_age=5),
    dict(query_refinement=False, hist_len=5, class_filter=False),
]
SMALLER = {1: True, 2: True, 3: True}   # sets that remove modules -> fewer parameters


@pytest.mark.parametrize("i", range(len(SWITCHES)),
                         ids=[",".join(f"{k}={v}" for k, v in s.items()) or "all_on" for s in SWITCHES])
def test_every_ablation_switch_builds_and_steps(i):
    cfg = override(get_config("tiny"), **SWITCHES[i])
    p = param_shapes(cfg)
    out, (state, outs) = forward_and_step_shapes(cfg, p, train=True)
    check_outputs(cfg, out)
    assert outs["boxes"].shape == (150, 10) and outs["forecast"].shape == (150, cfg.model.fut_len, 2)
    assert outs["ids"].dtype == np.int32 and outs["valid"].dtype == bool
    if SMALLER.get(i):
        assert count(p) < count(param_shapes(get_config("tiny")))


@pytest.mark.parametrize("name", ["paper_s", "paper_f"])
def test_paper_configs_build_and_run_one_frame_at_shape_level(name):
    cfg = get_config(name)
    m = cfg.model
    assert m.embed_dim == 256 and m.num_queries == 500 and m.num_decoder_layers == 6
    assert m.backbone.name == "vovnet99"
    assert m.image_size == {"paper_s": (800, 320), "paper_f": (1600, 640)}[name]
    n = count(param_shapes(cfg))
    assert 40e6 < n < 120e6, n      # VoVNetV2-99 (~ 50-60 M) + PETR head + PF-Track modules
    out, (state, outs) = forward_and_step_shapes(cfg, param_shapes(cfg))
    check_outputs(cfg, out)
    assert outs["boxes"].shape == (150, 10) and outs["ids"].shape == (150,)
    assert state.feat.shape == (cfg.tracker.num_slots, 256)


def test_backbones_are_stride_16():
    from pfjax.models.backbone import make_backbone
    import jax.numpy as jnp
    for name in ["small_cnn", "resnet50", "vovnet99"]:
        bcfg = get_config("paper_s").model.backbone.replace(name=name)
        net = make_backbone(bcfg)
        x = jax.ShapeDtypeStruct((1, 128, 352, 3), jnp.float32)
        y, _ = jax.eval_shape(lambda r, x: net.init_with_output(r, x), RNG, x)
        assert y.shape == (1, 8, 22, 256), (name, y.shape)


def test_conv3x3_matches_flax_conv_and_its_gradients():
    """The im2col Conv3x3 of SmallCNN is nn.Conv(3x3, padding 1): same parameters, output, gradients."""
    import flax.linen as nn
    import jax.numpy as jnp
    from pfjax.models.backbone import Conv3x3

    x = jax.random.normal(RNG, (2, 5, 7, 6))
    ref = nn.Conv(4, (3, 3), padding=1)
    params = ref.init(RNG, x)
    params = jax.tree.map(lambda p: p + 0.1 * jax.random.normal(jax.random.key(3), p.shape), params)  # bias != 0
    ours = Conv3x3(4)
    assert jax.tree.map(jnp.shape, ours.init(RNG, x)) == jax.tree.map(jnp.shape, params)
    np.testing.assert_allclose(ours.apply(params, x), ref.apply(params, x), atol=1e-5)
    loss = lambda m: lambda p, x: (jnp.sin(m.apply(p, x)) ** 2).sum()   # noqa: E731
    g_ours, g_ref = jax.grad(loss(ours), (0, 1))(params, x), jax.grad(loss(ref), (0, 1))(params, x)
    for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref)):
        np.testing.assert_allclose(a, b, atol=1e-4)


def test_configs_registry_and_overrides():
    for name in CONFIGS:
        cfg = get_config(name)
        hash(cfg)                                   # static jit argument
        assert cfg.tracker.max_age < cfg.model.fut_len
        assert dataclasses.is_dataclass(cfg.train)
    cfg = get_config("cpu_default:max_age=3,extension=False,embed_dim=64")
    assert cfg.tracker.max_age == 3 and not cfg.tracker.extension and cfg.model.embed_dim == 64
    with pytest.raises(KeyError):
        get_config("nope")
    with pytest.raises(KeyError):
        get_config("tiny:no_such_field=1")
    with pytest.raises(ValueError, match="stride=8"):          # the backbones end at stride 16
        get_config("tiny:stride=8")
    with pytest.raises(ValueError, match="max_age='abc'"):      # not a silent string
        get_config("tiny:max_age=abc")
    assert get_config("tiny:matcher=greedy").train.matcher == "greedy"
    cfg = get_config("tiny:image_size=(64, 32),max_age=2,widths=(8,16,32)")   # tuples keep their commas
    assert cfg.model.image_size == (64, 32) and cfg.tracker.max_age == 2 and cfg.model.backbone.widths == (8, 16, 32)
    # the config's own fields come first; a section name picks the section
    cfg = get_config('tiny:name="mine",seed=3,backbone.name="resnet50",tracker.num_slots=5')
    assert (cfg.name, cfg.seed, cfg.model.backbone.name, cfg.tracker.num_slots) == ("mine", 3, "resnet50", 5)
    with pytest.raises(KeyError, match="train.max_age"):
        get_config("tiny:train.max_age=1")


def test_config_from_dict_round_trips_and_fills_legacy_fields():
    import json
    from pfjax.configs import LEGACY_VALUES, config_from_dict
    for name in CONFIGS:
        cfg = get_config(name)
        assert config_from_dict(json.loads(json.dumps(cfg.to_dict(), default=list))) == cfg, name
    # a record written before multiview_pe / valid_flag existed had them off, whatever today's default
    old = json.loads(json.dumps(get_config("f1").to_dict(), default=list))
    del old["model"]["multiview_pe"], old["train"]["valid_flag"]
    cfg = config_from_dict(old)
    assert (cfg.model.multiview_pe, cfg.train.valid_flag) == (False, False)
    # a removed option reads back when it holds the value that is today's behaviour, and is refused otherwise
    old = json.loads(json.dumps(get_config("f3").to_dict(), default=list))
    old["tracker"]["reanchor"], old["model"]["image_queries"], old["train"]["extra"] = 0.0, 0, []
    assert config_from_dict(old) == get_config("f3")
    old["tracker"]["reanchor"] = 2.0
    with pytest.raises(KeyError, match="reanchor"):
        config_from_dict(old)
    assert get_config("f1").model.multiview_pe and get_config("f1").train.valid_flag
    assert set(LEGACY_VALUES) == {type(cfg.model), type(cfg.train)}
    with pytest.raises(KeyError, match="no_such"):
        config_from_dict(dict(old, model=dict(old["model"], no_such=1)))


def test_multiview_embedding_is_petr_sine_positional_encoding_3d():
    """multiview_coords == SinePositionalEncoding3D(normalize=True)'s cumsum / last (float64 NumPy,
    unpadded mask), and the term separates cameras that share one lidar2img."""
    import jax.numpy as jnp
    from pfjax.models.petr import multiview_coords
    n, h, w = 3, 2, 4
    not_mask = np.ones((n, h, w))
    ref = np.stack([np.cumsum(not_mask, a) / np.cumsum(not_mask, a).take([-1], a) for a in range(3)], -1)
    np.testing.assert_allclose(np.asarray(multiview_coords(n, h, w)), ref, rtol=1e-6)

    cfg = get_config("tiny")
    frame = models.dummy_frame(cfg)            # every camera has the same lidar2img
    def mem_pos(mv):
        c = override(cfg, multiview_pe=mv)
        p = models.init(RNG, c)
        m = models.PFTrack(c.model)
        return m.apply({"params": p}, frame["lidar2img"], 2, 4,
                       method=lambda mod, l2i, hh, ww: mod.position_embedding(l2i, hh, ww)
                       + (mod.multiview_embedding(l2i.shape[0], hh, ww) if mv else 0.0)), p
    same, p_off = mem_pos(False)
    diff, p_on = mem_pos(True)
    np.testing.assert_allclose(same[0], same[1], atol=1e-6)
    assert float(jnp.abs(diff[0] - diff[1]).max()) > 1e-3
    assert "multiview_embedding" in p_on and "multiview_embedding" not in p_off
