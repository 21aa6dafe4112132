"""Training losses of docs/METHOD.md §6.4: focal classification, weighted L1 on the box code, motion L1.

Plain functions of one frame's predictions and that frame's targets (``gt_index [Q]``
from ``pfjax.train.matching``, -1 = background). Each returns a scalar already weighted
and normalised: classification and box terms by the number of positives (matched queries,
at least 1), motion by the number of supervised (query, step) pairs (at least 1).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

FOCAL_ALPHA = 0.25
FOCAL_GAMMA = 2.0
CLS_WEIGHT = 2.0
L1_WEIGHT = 0.25
CODE_WEIGHTS = (1.0,) * 8 + (0.2, 0.2)
MOTION_WEIGHT = 0.5                       # lambda_f


def sigmoid_focal_loss(logits, targets, *, alpha: float = FOCAL_ALPHA, gamma: float = FOCAL_GAMMA):
    """logits, targets [..., C] (targets in {0,1}) -> elementwise focal loss [..., C]."""
    p = jax.nn.sigmoid(logits)
    ce = optax_sigmoid_bce(logits, targets)
    p_t = p * targets + (1 - p) * (1 - targets)
    a_t = alpha * targets + (1 - alpha) * (1 - targets)
    return a_t * (1 - p_t) ** gamma * ce


def optax_sigmoid_bce(logits, targets):
    """Numerically stable binary cross-entropy with logits."""
    return jnp.maximum(logits, 0) - logits * targets + jnp.log1p(jnp.exp(-jnp.abs(logits)))


def detection_losses(*, logits, boxes, gt_index, gt_boxes, gt_labels, query_mask,
                     cls_weight: float = CLS_WEIGHT, l1_weight: float = L1_WEIGHT,
                     code_weights=CODE_WEIGHTS, alpha: float = FOCAL_ALPHA, gamma: float = FOCAL_GAMMA):
    """One decoder layer (or the refined outputs) of one frame -> dict(cls=, l1=, num_pos=).

    logits [Q, C], boxes [Q, 10], gt_index [Q] int (-1 background), gt_boxes [G, 10],
    gt_labels [G], query_mask [Q] bool (queries that exist; dead slots contribute nothing).
    """
    num_classes = logits.shape[-1]
    pos = (gt_index >= 0) & query_mask                                   # [Q]
    idx = jnp.clip(gt_index, 0, gt_boxes.shape[0] - 1)
    labels = jnp.where(pos, gt_labels[idx], -1)
    targets = jax.nn.one_hot(labels, num_classes)                        # -1 -> all zeros
    num_pos = jnp.maximum(pos.sum(), 1).astype(jnp.float32)
    focal = sigmoid_focal_loss(logits, targets, alpha=alpha, gamma=gamma).sum(-1)
    cls = jnp.where(query_mask, focal, 0.0).sum() / num_pos
    tgt = gt_boxes[idx]                                                  # [Q, 10]
    w = jnp.asarray(code_weights, boxes.dtype) * jnp.isfinite(tgt)       # NaN velocity -> unsupervised
    err = jnp.abs(boxes - jnp.nan_to_num(tgt)) * w
    l1 = jnp.where(pos[:, None], err, 0.0).sum() / num_pos
    return dict(cls=cls_weight * cls, l1=l1_weight * l1, num_pos=pos.sum())


def motion_targets(*, gt_boxes, gt_future, gt_future_mask):
    """Per-step GT displacements: gt_boxes [G, 10], gt_future [G, F, 2], mask [G, F] ->
    (disp [G, F, 2], mask [G, F]); step k = future[k] - future[k-1] (future[-1] = now)."""
    now = gt_boxes[:, None, :2]
    prev = jnp.concatenate([now, gt_future[:, :-1]], axis=1)
    prev_ok = jnp.concatenate([jnp.ones_like(gt_future_mask[:, :1]), gt_future_mask[:, :-1]], axis=1)
    return gt_future - prev, gt_future_mask & prev_ok


def motion_loss(*, motion, gt_index, gt_boxes, gt_future, gt_future_mask, query_mask,
                weight: float = MOTION_WEIGHT):
    """motion [Q, F, 2] predicted per-step displacements (metres, current LiDAR frame)."""
    disp, mask = motion_targets(gt_boxes=gt_boxes, gt_future=gt_future, gt_future_mask=gt_future_mask)
    pos = (gt_index >= 0) & query_mask
    idx = jnp.clip(gt_index, 0, gt_boxes.shape[0] - 1)
    f = min(motion.shape[1], disp.shape[1])
    m = mask[idx][:, :f] & pos[:, None]                                   # [Q, f]
    err = jnp.abs(motion[:, :f] - jnp.nan_to_num(disp[idx][:, :f])).sum(-1)
    return weight * jnp.where(m, err, 0.0).sum() / jnp.maximum(m.sum(), 1)
