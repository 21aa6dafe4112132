"""pfjax.train.pe_align: the position-embedding alignment loss (float64 NumPy reference, gradient
reach, and that optimising it makes the position-only attention geometric)."""
import jax
import jax.numpy as jnp
import numpy as np
import optax

from pfjax import models
from pfjax.configs import get_config
from pfjax.train import pe_align
from pftrack_helpers import camera_rig


def test_alignment_loss_matches_float64_reference():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(2, 5, 7)) * 3
    on = rng.random((5, 7)) < 0.3
    on[1] = False                                              # a query near no ray: left out
    got = float(pe_align.alignment_loss(jnp.asarray(logits, jnp.float32), jnp.asarray(on)))
    p = np.exp(logits - logits.max(-1, keepdims=True))
    p /= p.sum(-1, keepdims=True)
    rows = [-np.log(p[h, q][on[q]].sum()) for h in range(2) for q in range(5) if on[q].any()]
    np.testing.assert_allclose(got, np.mean(rows), rtol=1e-5)


def test_on_ray_mask_hand_case():
    frustum = jnp.array([[[x, 0.0, 0.0] for x in (1.0, 5.0, 10.0)], [[x, 50.0, 0.0] for x in (1.0, 5.0, 10.0)]])
    on = pe_align.on_ray_mask(frustum, jnp.array([[5.0, 1.5], [5.0, 3.0], [1.0, 49.0]]), 2.0)
    assert np.asarray(on).tolist() == [[True, False], [False, False], [False, True]]


def test_gradient_reaches_position_embeddings_only_and_descent_aligns():
    cfg = get_config("tiny")
    params = models.init(jax.random.PRNGKey(0), cfg)
    l2i = jnp.asarray(camera_rig(cfg), jnp.float32)
    loss_fn = jax.jit(lambda p: pe_align.pe_alignment_loss(p, cfg, l2i, radius=10.0))
    g = jax.grad(loss_fn)(params)
    norm = lambda t: float(optax.tree.norm(t))  # noqa: E731
    for path in (["query_pe"], ["position_embedding"], ["decoder", "layer0", "cross_attn", "attn", "query"],
                 ["decoder", "layer0", "cross_attn", "attn", "key"]):
        sub = g
        for k in path:
            sub = sub[k]
        assert norm(sub) > 0, path
    assert norm(g["cls_head"]) == 0 and norm(g["backbone"]) == 0 and norm(g["det_ref"]) == 0
    assert norm(g["decoder"]["layer1"]) == 0

    tx = optax.adam(3e-3)
    state = tx.init(params)
    step = jax.jit(lambda p, s: (lambda l, gr: (l, *tx.update(gr, s, p)))(*jax.value_and_grad(loss_fn)(p)))
    first = None
    for _ in range(40):
        loss, upd, state = step(params, state)
        params = optax.apply_updates(params, upd)
        first = float(loss) if first is None else first
    assert float(loss_fn(params)) < 0.5 * first, (first, float(loss_fn(params)))
