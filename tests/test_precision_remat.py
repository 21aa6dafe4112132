"""Mixed precision and rematerialisation (issue 48, pfjax.models.precision) at the tiny shapes: remat gives the
loss and gradients of the plain step to float32 rounding; bfloat16's stay within a stated tolerance of float32's
and the bfloat16 model still learns; the memory report (pfjax.train.memory) sees remat's saving."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train_synthetic as syn
from pfjax import models, tracker
from pfjax.configs import get_config
from pfjax.models.precision import REMAT_PARTS
from pfjax.train import step as S
from pfjax.train.loop import make_sampler

BASE = "tiny_f3"
REMAT = f"{BASE}:remat={REMAT_PARTS}"
BF16 = f"{BASE}:precision=bfloat16"
# bfloat16 against float32 on the same clips and parameters (measured at tiny_f3's random init: loss 7e-4
# relative, gradient cosine 0.992, gradient norm 16.5 % lower): the loss within 1 %, the gradient's direction
# within cos >= 0.98 and its norm within 25 %. The norm is the loosest: at the random init it is dominated by the
# first decoder layer's self-attention biases, whose post-norm LayerNorm sees nearly constant (zero-content)
# queries and so amplifies the rounding of its bfloat16 input.
BF16_LOSS_RTOL, BF16_GRAD_COS, BF16_NORM_RTOL = 1e-2, 0.98, 0.25


def _loss_and_grads(name, params, batch):
    cfg = get_config(name)
    fn = jax.jit(jax.value_and_grad(lambda p: S._batch_stats(p, cfg, batch, jax.random.PRNGKey(1)), has_aux=True))
    (loss, _), grads = fn(params)
    return float(loss), grads


@pytest.fixture(scope="module")
def setup():
    cfg = get_config(BASE)
    params = models.init(jax.random.PRNGKey(0), cfg)
    batch = make_sampler(cfg, [syn.scene(0)]).batch(0, batch_size=2, seed=0)
    return params, batch, _loss_and_grads(BASE, params, batch)


def _flat(tree):
    return np.concatenate([np.ravel(np.asarray(x, np.float64)) for x in jax.tree.leaves(tree)])


def test_remat_gives_the_same_loss_and_gradients(setup):
    params, batch, (loss0, g0) = setup
    loss, g = _loss_and_grads(REMAT, params, batch)
    np.testing.assert_allclose(loss, loss0, rtol=1e-6)
    a, b = _flat(g), _flat(g0)
    assert np.linalg.norm(a - b) <= 1e-5 * np.linalg.norm(b)   # float32 rounding of a recomputed forward
    for x, y in zip(jax.tree.leaves(g), jax.tree.leaves(g0)):
        np.testing.assert_allclose(x, y, rtol=1e-3, atol=1e-5 * np.abs(b).max())


def test_bfloat16_loss_and_gradients_near_float32(setup):
    params, batch, (loss0, g0) = setup
    loss, g = _loss_and_grads(BF16, params, batch)
    assert loss != loss0   # it did compute in bfloat16
    np.testing.assert_allclose(loss, loss0, rtol=BF16_LOSS_RTOL)
    a, b = _flat(g), _flat(g0)
    assert a @ b / np.linalg.norm(a) / np.linalg.norm(b) >= BF16_GRAD_COS
    np.testing.assert_allclose(np.linalg.norm(a), np.linalg.norm(b), rtol=BF16_NORM_RTOL)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(g))   # float32 master parameters, float32 gradients


def test_bfloat16_computes_in_bfloat16_and_returns_float32():
    cfg, cfg16 = get_config("tiny"), get_config("tiny:precision=bfloat16")
    params = models.init(jax.random.PRNGKey(0), cfg)
    frame = models.dummy_frame(cfg)
    state = tracker.init_state(cfg)

    def fwd(c):
        return jax.jit(lambda p: models.frame_forward(p, c, state, frame, train=False)[0])
    assert "bf16" not in fwd(cfg).lower(params).as_text()
    assert "bf16" in fwd(cfg16).lower(params).as_text()
    out = fwd(cfg16)(params)
    floats = [x for x in jax.tree.leaves(out) if jnp.issubdtype(x.dtype, jnp.floating)]
    assert floats and all(x.dtype == jnp.float32 for x in floats)    # the tracker state stays float32
    _, seq = tracker.track_sequence(params, cfg16, {k: jnp.stack([v] * 2) for k, v in frame.items()})
    assert all(x.dtype != jnp.bfloat16 for x in jax.tree.leaves(seq))


def test_config_fields_are_checked():
    with pytest.raises(ValueError, match="remat"):
        get_config("tiny:remat=('decoders',)")
    with pytest.raises(ValueError, match="remat_policy"):
        get_config("tiny:remat_policy=save_only_these_names")
    with pytest.raises(ValueError, match="precision"):
        get_config("tiny:precision=float16")
    assert get_config("tiny").train.precision == "float32" and get_config("tiny").model.remat == ()


def test_memory_report_sees_remat_trade_memory_for_flops():
    from pfjax.train import memory

    cfg = get_config(BASE)
    real = make_sampler(cfg, [syn.scene(0)]).batch(0, batch_size=2, seed=0)
    shapes = jax.tree.map(lambda x: (x.shape, np.dtype(x.dtype)), real)
    assert jax.tree.map(lambda x: (x.shape, np.dtype(x.dtype)), memory.abstract_batch(cfg, 2)) == shapes
    plain, remat = memory.step_memory(cfg), memory.step_memory(get_config(REMAT))
    for r in (plain, remat):
        assert r["peak_gib"] == pytest.approx(r["arguments_gib"] + r["outputs_gib"] - r["alias_gib"] + r["temp_gib"])
        assert r["arguments_gib"] > 3 * r["params_gib"] > 0          # parameters + Adam's two moments + the clip
    assert remat["arguments_gib"] == plain["arguments_gib"]
    assert remat["temp_gib"] < 0.7 * plain["temp_gib"]                 # activations recomputed, not kept
    assert remat["flops"] > plain["flops"]                             # ... at the cost of a second forward


def test_bench_memory_prints_a_row_per_variant(capsys, monkeypatch):
    from pfjax.cli import main
    from pfjax.train import memory

    seen = []

    def fake(cfg, batch_size=1):
        seen.append((cfg.train.precision, cfg.model.remat))
        return dict(arguments_gib=1.0, outputs_gib=1.0, alias_gib=1.0, temp_gib=2.0, peak_gib=3.0, params_gib=0.25,
                    flops=1e12, compile_s=1.0, backend="cpu")
    monkeypatch.setattr(memory, "step_memory", fake)
    assert main(["bench", "--memory", "--config", "tiny_f3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["variant"] for r in rows] == [v for v, _ in memory.MEMORY_VARIANTS]
    assert seen == [("float32", ()), ("float32", REMAT_PARTS), ("bfloat16", ()), ("bfloat16", REMAT_PARTS)]


@pytest.mark.slow
def test_bfloat16_training_learns(tmp_path):
    """The end-to-end learning test of tests/test_train_loop.py, in bfloat16: the tiny model overfits one
    synthetic scene (loss falls clearly, matched refined boxes end within 1 m of their GT). On one-frame clips
    (tiny_f1: a third of tiny_f3's step; the reasoning blocks' bfloat16 is checked against float32 above)."""
    from pfjax.train.loop import train

    cfg = get_config("tiny_f1:precision=bfloat16")
    cfg = cfg.replace(train=cfg.train.replace(checkpoint_every=10 ** 6))
    assert train(cfg, workdir=tmp_path, scenes=[syn.scene(0)], progress=False, log=lambda m: None) == 0
    ms = [json.loads(ln) for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert len(ms) == cfg.train.total_steps
    first, last = np.mean([m["loss"] for m in ms[:5]]), np.mean([m["loss"] for m in ms[-5:]])
    assert last < 0.3 * first, (first, last)
    assert min(m["centre_err_max"] for m in ms[-10:]) < 1.0, [m["centre_err_max"] for m in ms[-10:]]
    assert np.mean([m["centre_err"] for m in ms[-10:]]) < 0.5
    assert ms[-1]["num_pos"] > 0
