"""model.image_queries (pfjax.models.image_queries): the geometry of the lift and the model wiring.
(That it makes the toy detector read images is measured by experiments/read_images_probe.py,
~100 s a run: too slow for the suite; BENCHMARKS.md "Session 5".)"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train_synthetic as syn
from pfjax.classes import PC_RANGE as PC
from pfjax.configs import get_config, override
from pfjax.geometry import project_points
from pfjax.models.heads import denormalize_centre
from pfjax.models.image_queries import lift_image_queries, local_peaks


def test_lifted_reference_points_project_back_onto_their_tokens_at_the_predicted_depth():
    n, h, w, stride, k = 2, 4, 8, 8, 5
    l2i = syn.cameras(w * stride, h * stride, 100.0)     # [2, 4, 4]; every lifted point inside pc_range
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(n, h, w, k + 1)).astype(np.float32)
    logits[..., -1] = np.log(rng.uniform(3.0, 15.0, (n, h, w)))
    memory = np.arange(n * h * w, dtype=np.float32)[:, None] * np.ones((1, 3), np.float32)   # row i holds i
    content, ref = lift_image_queries(jnp.asarray(logits), jnp.asarray(memory), jnp.asarray(l2i), 6,
                                      stride, (1.0, 61.2), PC)
    idx = np.asarray(content[:, 0]).astype(int)
    assert sorted(idx) == sorted(np.argsort(-logits[..., :k].max(-1).reshape(-1))[:6])   # the top-6 tokens
    pts = np.asarray(denormalize_centre(ref, PC))
    for i, p in zip(idx, pts):
        cam, row, col = i // (h * w), (i % (h * w)) // w, i % w
        uv, d = project_points(l2i[cam], p[None].astype(np.float64))
        np.testing.assert_allclose(uv[0], [(col + 0.5) * stride, (row + 0.5) * stride], atol=1e-2)
        np.testing.assert_allclose(d[0], np.exp(logits[cam, row, col, -1]), rtol=1e-4)


def test_peaks_keep_one_token_per_blob():
    score = np.full((2, 5, 6), -5.0, np.float32)
    score[0, 1:4, 1:4] = [[1, 2, 1], [2, 3, 2], [1, 2, 1]]              # one blob, max at (2, 2)
    score[1, 0, 5] = 0.5                                               # a lone token on camera 1
    peaks = np.asarray(local_peaks(jnp.asarray(score)))
    assert set(zip(*np.nonzero(peaks > -5))) == {(0, 2, 2), (1, 0, 5)}   # the blob's neighbours are out
    logits = np.zeros((2, 5, 6, 2), np.float32)
    logits[..., 0], logits[..., 1] = score, np.log(10.0)
    memory = np.arange(60, dtype=np.float32)[:, None]
    content, _ = lift_image_queries(jnp.asarray(logits), jnp.asarray(memory), jnp.asarray(syn.cameras(96, 80, 50.0)),
                                    2, 16, (1.0, 61.2), PC, peaks=True)
    assert sorted(np.asarray(content[:, 0]).astype(int).tolist()) == [0 * 30 + 2 * 6 + 2, 1 * 30 + 0 * 6 + 5]


def test_image_queries_need_the_2d_head_and_add_fresh_queries():
    from pfjax import models, tracker

    with pytest.raises(ValueError, match="aux_2d"):
        models.init(jax.random.PRNGKey(0), override(get_config("tiny"), image_queries=4))
    cfg = override(get_config("tiny"), aux_2d=True, image_queries=4)
    p = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
    plain = jax.eval_shape(lambda r: models.init(r, override(get_config("tiny"), aux_2d=True)), jax.random.PRNGKey(0))
    assert jax.tree.map(lambda a: a.shape, p) == jax.tree.map(lambda a: a.shape, plain)   # no new parameters
    out, _ = jax.eval_shape(lambda p: models.frame_forward(p, cfg, tracker.init_state(cfg), models.dummy_frame(cfg),
                                                            train=False), p)
    assert cfg.model.num_fresh == 20 and out.refined_logits.shape[0] == 20 + cfg.tracker.num_slots

