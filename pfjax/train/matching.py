"""Set matching of queries to GT boxes (docs/METHOD.md §6.3), scenic-style.

Costs are built with keyword-only arguments and return ``[Q, G]`` matrices; padded GT
columns and invalid query rows are pushed to one finite upper bound, then ``nan_to_num``,
so the solver always sees finite numbers. Every match is computed under
``stop_gradient``. Matching strategies are named in ``MATCHERS``:

* ``"hungarian_host"``: ``scipy.optimize.linear_sum_assignment`` on the host (``jax.pure_callback``),
  on the real sub-matrix only, as the released code's assigner: the default (``TrainConfig.matcher``);
* ``"hungarian"``: the same optimum from ``optax.assignment.hungarian_algorithm`` (jittable,
  vmappable; the tiny test configs). Its sequential loops took ~0.6 of a 3.3 s f1 step in one
  profile on 2 CPU cores, but on fresh weights the two are within noise (BENCHMARKS.md "Training step time");
* ``"greedy"``: lowest cost first, one pass (cheap, not optimal; for ablations/debug).

A match is returned as ``gt_index [Q] int32``: the GT column matched to each query, or
``NO_MATCH = -1``. Only real (valid query, real GT) pairs are reported.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

NO_MATCH = -1

# docs/METHOD.md §6.3: focal cost 2.0 + L1 cost 0.25 on the first 8 box dims.
CLS_COST_WEIGHT = 2.0
L1_COST_WEIGHT = 0.25
COST_BOX_DIMS = 8
# Costs of real pairs are clipped to +-COST_CLIP before the padding bound is built.
COST_CLIP = 1e4


def focal_cost(*, logits, labels, alpha: float = 0.25, gamma: float = 2.0, eps: float = 1e-8):
    """logits [Q, C], labels [G] int (-1 padding allowed) -> [Q, G] focal classification cost.

    The DETR/PETR focal cost: pos - neg of the focal terms at the GT class.
    """
    prob = jax.nn.sigmoid(logits)                                     # [Q, C]
    neg = (1 - alpha) * prob ** gamma * -jnp.log(1 - prob + eps)
    pos = alpha * (1 - prob) ** gamma * -jnp.log(prob + eps)
    diff = pos - neg                                                  # [Q, C]
    return jnp.take(diff, jnp.clip(labels, 0, logits.shape[-1] - 1), axis=1)  # [Q, G]


def l1_cost(*, pred_boxes, gt_boxes, dims: int = COST_BOX_DIMS):
    """pred_boxes [Q, 10], gt_boxes [G, 10] box code -> [Q, G] L1 over the first ``dims``."""
    return jnp.abs(pred_boxes[:, None, :dims] - gt_boxes[None, :, :dims]).sum(-1)


def match_cost(*, logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask=None,
               cls_weight: float = CLS_COST_WEIGHT, l1_weight: float = L1_COST_WEIGHT):
    """Total matching cost [Q, G]; padded GT columns / invalid query rows at a finite bound.

    logits [Q, C], boxes [Q, 10], gt_boxes [G, 10], gt_labels [G], gt_mask [G] bool,
    query_mask [Q] bool or None (all valid).
    """
    q, g = logits.shape[0], gt_boxes.shape[0]
    if query_mask is None:
        query_mask = jnp.ones((q,), bool)
    cost = (cls_weight * focal_cost(logits=logits, labels=gt_labels)
            + l1_weight * l1_cost(pred_boxes=boxes, gt_boxes=jnp.nan_to_num(gt_boxes)))
    cost = jnp.clip(jnp.nan_to_num(cost, nan=COST_CLIP, posinf=COST_CLIP, neginf=-COST_CLIP),
                    -COST_CLIP, COST_CLIP)
    real = query_mask[:, None] & gt_mask[None, :]                     # [Q, G]
    # A bound that makes any real pair cheaper than trading it for a padded one, even
    # along an augmenting path of min(Q, G) swaps: max + (min(Q, G) + 1) * range + 1.
    cmax = jnp.max(jnp.where(real, cost, -jnp.inf), initial=-jnp.inf)
    cmin = jnp.min(jnp.where(real, cost, jnp.inf), initial=jnp.inf)
    span = jnp.where(jnp.isfinite(cmax), cmax - cmin, 0.0)
    bound = jnp.where(jnp.isfinite(cmax), cmax, 0.0) + (min(q, g) + 1) * span + 1.0
    cost = jnp.where(real, cost, bound)
    return jnp.nan_to_num(cost)


def _pairs_to_index(rows, cols, real, q):
    ok = real[rows, cols]
    gt_index = jnp.full((q,), NO_MATCH, jnp.int32)
    return gt_index.at[jnp.where(ok, rows, q)].set(cols.astype(jnp.int32), mode="drop")


def hungarian_matcher(cost, real):
    """cost [Q, G], real [Q, G] bool -> gt_index [Q] (optimal assignment on real pairs)."""
    q, g = cost.shape
    if q == 0 or g == 0:
        return jnp.full((q,), NO_MATCH, jnp.int32)
    rows, cols = optax.assignment.hungarian_algorithm(cost)
    return _pairs_to_index(rows, cols, real, q)


def _host_assignment(cost, real):
    """numpy: cost [Q, G], real [Q, G] bool -> gt_index [Q] int32, scipy on the real rows/columns."""
    from scipy.optimize import linear_sum_assignment

    rows, cols = np.flatnonzero(real.any(1)), np.flatnonzero(real.any(0))
    gt_index = np.full(cost.shape[0], NO_MATCH, np.int32)
    if rows.size and cols.size:
        r, c = linear_sum_assignment(cost[np.ix_(rows, cols)])    # finite: match_cost bounds the rest
        ok = real[rows[r], cols[c]]
        gt_index[rows[r][ok]] = cols[c][ok]
    return gt_index


def host_hungarian_matcher(cost, real):
    """cost [Q, G], real [Q, G] bool -> gt_index [Q]: scipy's optimal assignment via pure_callback."""
    q = cost.shape[0]
    if q == 0 or cost.shape[1] == 0:
        return jnp.full((q,), NO_MATCH, jnp.int32)
    out = jax.ShapeDtypeStruct((q,), jnp.int32)
    return jax.pure_callback(lambda c, r: _host_assignment(np.asarray(c), np.asarray(r)), out, cost, real,
                             vmap_method="sequential")


def greedy_matcher(cost, real):
    """cost [Q, G], real [Q, G] -> gt_index [Q]: repeatedly take the cheapest free real pair."""
    q, g = cost.shape
    if q == 0 or g == 0:
        return jnp.full((q,), NO_MATCH, jnp.int32)
    big = jnp.finfo(cost.dtype).max

    def body(_, carry):
        c, gt_index = carry
        flat = jnp.argmin(c)
        i, j = flat // g, flat % g
        ok = c[i, j] < big
        gt_index = jnp.where(ok, gt_index.at[i].set(j.astype(jnp.int32)), gt_index)
        c = jnp.where(ok, c.at[i, :].set(big).at[:, j].set(big), c)
        return c, gt_index

    c0 = jnp.where(real, cost, big)
    _, gt_index = jax.lax.fori_loop(0, min(q, g), body, (c0, jnp.full((q,), NO_MATCH, jnp.int32)))
    return gt_index


MATCHERS = {"hungarian": hungarian_matcher, "hungarian_host": host_hungarian_matcher, "greedy": greedy_matcher}


def match(*, logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask=None, strategy: str = "hungarian",
          cls_weight: float = CLS_COST_WEIGHT, l1_weight: float = L1_COST_WEIGHT):
    """Match queries to GT: -> gt_index [Q] int32 (NO_MATCH = -1), under stop_gradient.

    logits [Q, C], boxes [Q, 10], gt_boxes [G, 10], gt_labels [G], gt_mask [G] bool,
    query_mask [Q] bool (None = all valid). GT with gt_mask False (padding, or GT already
    held by a track) are never matched; nor are queries with query_mask False.
    """
    logits, boxes, gt_boxes = (jax.lax.stop_gradient(jnp.asarray(x)) for x in (logits, boxes, gt_boxes))
    gt_labels, gt_mask = jnp.asarray(gt_labels), jnp.asarray(gt_mask)
    q = logits.shape[0]
    query_mask = jnp.ones((q,), bool) if query_mask is None else jnp.asarray(query_mask)
    cost = match_cost(logits=logits, boxes=boxes, gt_boxes=gt_boxes, gt_labels=gt_labels,
                      gt_mask=gt_mask, query_mask=query_mask, cls_weight=cls_weight, l1_weight=l1_weight)
    real = query_mask[:, None] & gt_mask[None, :]
    return jax.lax.stop_gradient(MATCHERS[strategy](cost, real))


def match_layers(*, logits, boxes, gt_boxes, gt_labels, gt_mask, query_mask=None,
                 strategy: str = "hungarian", **weights):
    """Per-decoder-layer matching: logits [L, Q, C], boxes [L, Q, 10] -> gt_index [L, Q]."""
    fn = lambda lg, bx: match(logits=lg, boxes=bx, gt_boxes=gt_boxes, gt_labels=gt_labels,
                              gt_mask=gt_mask, query_mask=query_mask, strategy=strategy, **weights)
    return jax.vmap(fn)(logits, boxes)
