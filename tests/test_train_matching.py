"""Matcher: total cost equals scipy's linear_sum_assignment on the real (query, GT) pairs."""
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from pfjax.train import matching


def _problem(seed, q, g, n_pad_gt, n_bad_q, c=10):
    rng = np.random.default_rng(seed)
    logits = rng.normal(size=(q, c)).astype(np.float32)
    boxes = rng.normal(size=(q, 10)).astype(np.float32) * 5
    gt_boxes = rng.normal(size=(g, 10)).astype(np.float32) * 5
    gt_labels = rng.integers(0, c, size=g).astype(np.int32)
    gt_mask = np.ones(g, bool)
    gt_mask[g - min(n_pad_gt, g):] = False
    gt_labels[~gt_mask] = -1
    gt_boxes[~gt_mask] = np.nan  # padding must not leak
    query_mask = np.ones(q, bool)
    if q:
        query_mask[rng.permutation(q)[:min(n_bad_q, q)]] = False
    return logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask


_match = jax.jit(matching.match, static_argnames="strategy")  # one compile per shape

GRID = list(itertools.product(
    [(8, 5), (5, 8), (1, 4), (0, 3), (3, 0), (20, 12)],  # (Q, G): more GT than queries too
    [0, 2],        # padded GT
    [0, 3],        # invalid queries (dead track slots)
    ["hungarian"],
)) + [(shape, 2, 3, "hungarian_host") for shape in [(8, 5), (5, 8), (1, 4), (0, 3), (3, 0), (20, 12)]]


@pytest.mark.parametrize("shape,n_pad,n_bad,strategy", GRID)
def test_total_cost_equals_scipy(shape, n_pad, n_bad, strategy):
    q, g = shape
    logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask = _problem(q * 100 + g, q, g, n_pad, n_bad)
    gt_index = np.asarray(_match(logits=jnp.asarray(logits), boxes=jnp.asarray(boxes),
                                         gt_boxes=jnp.asarray(gt_boxes), gt_labels=jnp.asarray(gt_labels),
                                         gt_mask=jnp.asarray(gt_mask), query_mask=jnp.asarray(query_mask),
                                         strategy=strategy))
    assert gt_index.shape == (q,)
    # The oracle: scipy on the real sub-matrix of the same cost.
    vq, vg = np.flatnonzero(query_mask), np.flatnonzero(gt_mask)
    cost = np.asarray(matching.match_cost(logits=logits, boxes=boxes, gt_boxes=np.nan_to_num(gt_boxes),
                                          gt_labels=gt_labels, gt_mask=gt_mask, query_mask=query_mask))
    sub = cost[np.ix_(vq, vg)]
    r, c = linear_sum_assignment(sub) if sub.size else (np.zeros(0, int), np.zeros(0, int))
    want = sub[r, c].sum()
    got_q = np.flatnonzero(gt_index >= 0)
    # invariants: only real pairs, each GT at most once, cardinality min(#valid Q, #real G)
    assert query_mask[got_q].all() and gt_mask[gt_index[got_q]].all()
    assert len(set(gt_index[got_q].tolist())) == len(got_q)
    assert len(got_q) == min(len(vq), len(vg))
    got = cost[got_q, gt_index[got_q]].sum()
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-3)


def test_empty_and_all_padded():
    logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask = _problem(0, 6, 4, 4, 0)
    gt_index = matching.match(logits=logits, boxes=boxes, gt_boxes=gt_boxes, gt_labels=gt_labels,
                              gt_mask=gt_mask)
    assert (np.asarray(gt_index) == matching.NO_MATCH).all()


def test_jit_vmap_and_no_gradient():
    logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask = _problem(1, 7, 5, 1, 1)
    stack = lambda x: jnp.stack([jnp.asarray(x)] * 3)
    f = jax.jit(jax.vmap(lambda lg, bx: matching.match(logits=lg, boxes=bx, gt_boxes=gt_boxes,
                                                       gt_labels=gt_labels, gt_mask=gt_mask,
                                                       query_mask=query_mask)))
    out = np.asarray(f(stack(logits), stack(boxes)))
    assert (out == out[0]).all()
    g = jax.grad(lambda b: matching.match(logits=logits, boxes=b, gt_boxes=gt_boxes, gt_labels=gt_labels,
                                          gt_mask=gt_mask).astype(jnp.float32).sum())(jnp.asarray(boxes))
    assert not np.asarray(g).any()


def test_greedy_is_a_valid_matching():
    logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask = _problem(2, 9, 6, 1, 2)
    gi = np.asarray(matching.match(logits=logits, boxes=boxes, gt_boxes=gt_boxes, gt_labels=gt_labels,
                                   gt_mask=gt_mask, query_mask=query_mask, strategy="greedy"))
    got = gi[gi >= 0]
    assert len(set(got.tolist())) == len(got) == min(query_mask.sum(), gt_mask.sum())
