"""The training step (docs/METHOD.md §6): a ``lax.scan`` over a clip's frames with the training
track state, ``vmap`` over the B clips of a batch, AdamW update, jitted with donated state.

    state = init_train_state(cfg, rng, tx)
    step_fn = make_train_step(cfg, tx, mesh=None)        # jit(donate_argnums=0)
    state, metrics = step_fn(state, batch)               # batch: pfjax.train.clips layout

Per frame the loss is: every decoder layer focal + L1 (per-layer matching of fresh queries,
tracks keep their GT), the same on the refined outputs (last layer's assignment), and the
motion L1 on GT per-step displacements; plus, when switched on, the auxiliary 2-D term of
pfjax.train.aux2d (``model.aux_2d``), the centre head's terms of pfjax.train.centre_targets
(``model.centre_head``) and the denoising queries' term of pfjax.train.denoising
(``train.dn_queries``). Frames are summed, clips averaged. Gradients flow across frames
through the track features and reference points; the query queue and the motion used for
propagation are detached.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from pfjax import models
from pfjax.models.precision import checkpoint_fn
from pfjax.train import assignment, losses
from pfjax.train.optim import IMAGE_BRANCH

LOSS_TERMS = ("layers_cls", "layers_l1", "refined_cls", "refined_l1", "motion", "aux_2d", "centre_head", "lidar_depth", "dn")


@struct.dataclass
class TrainState:
    step: jax.Array          # [] int32, completed optimiser steps
    params: dict
    opt_state: tuple
    rng: jax.Array           # [2] uint32 base key (raw key data); step k uses fold_in(rng, k)


def init_train_state(cfg, rng, tx, *, params=None) -> TrainState:
    init_rng, base = jax.random.split(rng)
    if params is None:
        params = models.init(init_rng, cfg)
    return TrainState(step=jnp.zeros((), jnp.int32), params=params, opt_state=tx.init(params),
                      rng=jax.random.key_data(base))


def aux_2d_term(image_logits, targets, lidar2img, cfg):
    """The weighted auxiliary 2-D loss of one frame (pfjax.train.aux2d; GT seen by a sensor only).
    image_logits [N, h, w, 10 + 1], lidar2img [N, 4, 4]."""
    from pfjax.train.aux2d import aux_2d_loss, aux_2d_targets

    t = cfg.train
    _, h, w, _ = image_logits.shape
    labels, depth = aux_2d_targets(gt_boxes=targets["gt_boxes"], gt_labels=targets["gt_labels"],
                                   gt_mask=targets["gt_mask"] & (targets["gt_num_lidar_pts"] > 0),
                                   lidar2img=lidar2img, h=h, w=w, stride=cfg.model.stride)
    return t.aux_2d_weight * aux_2d_loss(image_logits, labels, depth, alpha=t.focal_alpha, gamma=t.focal_gamma)


def centre_term(centre_out, targets, lidar2img, cfg, ground=None):
    """The weighted centre-head terms of one frame (pfjax.train.centre_targets; GT seen by a sensor own slots,
    dense depth from ``targets["lidar_points"]`` when the batch has them; ``ground`` [4] the frame's ground plane,
    for the contact targets of ``model.ground_depth``)."""
    from pfjax.train.centre_targets import centre_loss

    t, m = cfg.train, cfg.model
    terms = centre_loss(centre_out, gt_boxes=targets["gt_boxes"], gt_labels=targets["gt_labels"],
                        gt_mask=targets["gt_mask"] & (targets["gt_num_lidar_pts"] > 0), lidar2img=lidar2img,
                        points=targets.get("lidar_points"), stride=m.centre_stride, owners=m.centre_owners,
                        alpha=t.focal_alpha, gamma=t.focal_gamma, ground=ground if m.ground_depth else None)
    return dict(centre_head=t.centre_weight * terms["centre"], lidar_depth=t.depth_weight * terms["depth"])


def frame_loss(outputs, live, slot_gt, targets, cfg, lidar2img=None, ground=None):
    """One frame -> (dict of loss terms, refined_index [Q], num_pos). ``lidar2img`` [N, 4, 4] is
    needed only for the image terms (``model.aux_2d``, ``model.centre_head``), ``ground`` [4] for
    ``model.ground_depth``'s."""
    t = cfg.train
    m = cfg.model.num_queries
    layer_index, refined_index = assignment.assign(outputs, live, slot_gt, targets, num_queries=m,
                                                   strategy=t.matcher, cls_weight=t.cls_weight,
                                                   l1_weight=t.l1_weight, fresh_on_tracked=t.fresh_on_tracked)
    kw = dict(gt_boxes=targets["gt_boxes"], gt_labels=targets["gt_labels"], query_mask=outputs.valid,
              cls_weight=t.cls_weight, l1_weight=t.l1_weight, code_weights=t.code_weights,
              alpha=t.focal_alpha, gamma=t.focal_gamma)
    per_layer = jax.vmap(lambda lg, bx, gi: losses.detection_losses(logits=lg, boxes=bx, gt_index=gi, **kw))(
        outputs.cls_logits, outputs.boxes, layer_index)
    refined = losses.detection_losses(logits=outputs.refined_logits, boxes=outputs.refined_boxes,
                                      gt_index=refined_index, **kw)
    motion = losses.motion_loss(motion=outputs.motion, gt_index=refined_index, gt_boxes=targets["gt_boxes"],
                                gt_future=targets["gt_future"], gt_future_mask=targets["gt_future_mask"],
                                query_mask=outputs.valid, weight=t.motion_weight)
    aux = dn = jnp.zeros((), jnp.float32)
    if cfg.model.aux_2d and t.aux_2d_weight > 0:
        aux = aux_2d_term(outputs.image_logits, targets, lidar2img, cfg)
    centre = dict(centre_head=jnp.zeros((), jnp.float32), lidar_depth=jnp.zeros((), jnp.float32))
    if cfg.model.centre_head:
        centre = centre_term(outputs.centre_out, targets, lidar2img, cfg, ground)
    if outputs.dn_logits is not None:
        from pfjax.train.denoising import denoising_loss
        dn = denoising_loss(outputs, targets, cfg)
    terms = dict(layers_cls=per_layer["cls"].sum(), layers_l1=per_layer["l1"].sum(),
                 refined_cls=refined["cls"], refined_l1=refined["l1"], motion=motion, aux_2d=aux, dn=dn, **centre)
    return terms, refined_index, refined["num_pos"]


def image_clip_loss(params, cfg, clip):
    """``train.image_only``: the centre head's terms of every frame of a clip, from the image branch alone
    (pfjax.models.pftrack.image_branch) -> (loss, aux) shaped as ``clip_loss``'s (decoder terms zero)."""
    def frame(frame, targets):
        return centre_term(models.image_branch(params, cfg, frame), targets, frame["lidar2img"], cfg, frame.get("ground"))
    terms = {k: v.sum() for k, v in jax.vmap(frame)(clip["frames"], clip["targets"]).items()}
    zero = jnp.zeros((), jnp.float32)
    terms = {k: terms.get(k, zero) for k in LOSS_TERMS}
    aux = dict(terms, num_pos=jnp.zeros((), jnp.int32), num_tracks=jnp.zeros((), jnp.int32), centre_err_sum=zero,
               centre_err_max=zero, overflow=jnp.zeros((), bool))
    return sum(terms.values()), aux


def clip_loss(params, cfg, clip, rng):
    """One clip ({"frames": [L, ...], "targets": [L, ...]}) -> (loss, aux).

    The carry is the tracker's ``TrackerState`` (training mode: only matched queries are
    written, no extension) plus ``slot_gt``; each frame: propagate -> frame_forward ->
    assignment + losses -> write the matched queries."""
    from pfjax.tracker import init_state, propagate
    from pfjax.tracker.propagation import remember_frame

    if cfg.train.image_only:
        return image_clip_loss(params, cfg, clip)
    if cfg.train.freeze_image:   # constants to autodiff: the image branch's backward is pruned
        params = {k: jax.lax.stop_gradient(v) if k in IMAGE_BRANCH else v for k, v in params.items()}
    num_frames = clip["frames"]["images"].shape[0]

    def body(carry, xs):
        state, slot_gt = carry
        t, frame, targets = xs
        state = propagate(cfg, state, frame)
        dn = {}
        if cfg.train.dn_queries:   # noised GT boxes as extra queries (pfjax.train.denoising)
            from pfjax.train.denoising import denoising_queries
            tc = cfg.train
            dn_ref, dn_valid = denoising_queries(targets["gt_boxes"], targets["gt_mask"],
                                                 jax.random.fold_in(rng, num_frames + t), noise=tc.dn_noise,
                                                 noise_m=tc.dn_noise_m, pc_range=tuple(cfg.model.pc_range))
            dn = dict(dn_ref=dn_ref, dn_valid=dn_valid)
        outputs, _ = models.frame_forward(params, cfg, state, frame, train=True,
                                         rng=jax.random.fold_in(rng, t), **dn)
        terms, refined_index, num_pos = frame_loss(outputs, state.live, slot_gt, targets, cfg, frame["lidar2img"],
                                                   frame.get("ground"))
        num_tracks = state.live.sum()
        born = refined_index
        if cfg.train.fresh_on_tracked:   # fresh queries on held GT are positives, not births
            born = assignment.untracked(refined_index, state.live, slot_gt, targets, num_queries=cfg.model.num_queries)
        state, slot_gt = assignment.next_state(cfg, state, outputs, born, targets["gt_ids"])
        state = remember_frame(state, outputs, frame)
        # Centre error of every matched refined box (metrics; the learning test's criterion).
        pos = refined_index >= 0
        gt_c = targets["gt_boxes"][jnp.clip(refined_index, 0)][:, :2]
        err = jnp.where(pos, jnp.linalg.norm(outputs.refined_boxes[:, :2] - gt_c, axis=-1), 0.0)
        stats = dict(num_pos=num_pos, num_tracks=num_tracks, centre_err_sum=err.sum(),
                     centre_err_max=err.max(initial=0.0))
        return (state, slot_gt), (terms, stats)

    carry0 = (init_state(cfg), jnp.full((cfg.tracker.num_slots,), assignment.NO_GT, jnp.int32))
    # model.remat "frames": the scan keeps each frame's carry only and recomputes the frame in the backward
    body = checkpoint_fn(body, "frames" in cfg.model.remat, cfg.model.remat_policy)
    (state, _), (terms, stats) = jax.lax.scan(
        body, carry0, (jnp.arange(num_frames), clip["frames"], clip["targets"]))
    terms = {k: v.sum() for k, v in terms.items()}
    loss = sum(terms[k] for k in LOSS_TERMS)
    aux = dict(terms, num_pos=stats["num_pos"].sum(), num_tracks=stats["num_tracks"].sum(),
               centre_err_sum=stats["centre_err_sum"].sum(), centre_err_max=stats["centre_err_max"].max(),
               overflow=state.overflow)
    return loss, aux


# How each per-batch statistic combines over the devices' shares of a batch.
_REDUCE = dict({k: "mean" for k in LOSS_TERMS}, num_pos="sum", num_tracks="sum", centre_err_sum="sum",
               centre_err_max="max", overflow="max")


def _finish(stats, axis_name=None):
    """Batch statistics -> metrics; with ``axis_name`` (inside ``shard_map``) ``stats`` are one
    device's share and the metrics those of the global batch."""
    if axis_name is not None:
        ops = dict(mean=jax.lax.pmean, sum=jax.lax.psum, max=jax.lax.pmax)
        stats = {k: ops[_REDUCE[k]](v, axis_name) for k, v in stats.items()}
    out = {k: stats[k] for k in LOSS_TERMS}
    out.update(num_pos=stats["num_pos"], num_tracks=stats["num_tracks"],
               centre_err=stats["centre_err_sum"] / jnp.maximum(stats["num_pos"], 1),
               centre_err_max=stats["centre_err_max"], overflow=stats["overflow"] > 0)
    return out


def _batch_stats(params, cfg, batch, rng, *, offset=0):
    """-> (mean loss, statistics) of the clips of ``batch``; clip b uses fold_in(rng, offset + b)
    (``offset``: the global index of the first row, under ``shard_map``)."""
    b = batch["frames"]["images"].shape[0]
    rngs = jax.vmap(lambda i: jax.random.fold_in(rng, offset + i))(jnp.arange(b))
    loss, aux = jax.vmap(lambda c, r: clip_loss(params, cfg, c, r))(batch, rngs)
    stats = {k: aux[k].mean() for k in LOSS_TERMS}
    stats.update(num_pos=aux["num_pos"].sum(), num_tracks=aux["num_tracks"].sum(),
                 centre_err_sum=aux["centre_err_sum"].sum(), centre_err_max=aux["centre_err_max"].max(),
                 overflow=aux["overflow"].any().astype(jnp.int32))
    return loss.mean(), stats


def batch_loss(params, cfg, batch, rng):
    """Mean over the B clips of a batch ([B, L, ...]); clip b uses fold_in(rng, b)."""
    loss, stats = _batch_stats(params, cfg, batch, rng)
    return loss, _finish(stats)


def train_step(state: TrainState, batch, *, cfg, tx, mesh=None):
    """One optimiser step on the global batch. With ``mesh`` (1-D, axis "data") the loss and
    its gradient run under ``shard_map``: each device computes its own clips with no
    communication (the matchers' data-dependent loops stay on their device), then the loss,
    the metrics and the gradients are averaged over the mesh -- a few collectives per step, not
    one per matcher iteration as when jit partitions the whole batch itself."""
    import optax

    rng = jax.random.fold_in(jax.random.wrap_key_data(state.rng), state.step)
    grad_fn = jax.value_and_grad(_batch_stats, has_aux=True)
    if mesh is None or mesh.size == 1:   # (one device: the same step without shard_map, cheaper to compile)
        (loss, stats), grads = grad_fn(state.params, cfg, batch, rng)
        aux = _finish(stats)
    else:
        from jax.sharding import PartitionSpec as P

        def local(params, shard, key):
            offset = jax.lax.axis_index("data") * shard["frames"]["images"].shape[0]
            (loss, stats), grads = grad_fn(params, cfg, shard, key, offset=offset)
            return jax.lax.pmean(loss, "data"), _finish(stats, "data"), jax.lax.pmean(grads, "data")
        # (check_vma=False: optax's Hungarian starts its loops from fresh, unvarying carries)
        loss, aux, grads = jax.shard_map(local, mesh=mesh, in_specs=(P(), P("data"), P()), out_specs=P(),
                                         check_vma=False)(state.params, batch, rng)
    updates, opt_state = tx.update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    metrics = dict(aux, loss=loss, grad_norm=optax.global_norm(grads))
    return state.replace(step=state.step + 1, params=params, opt_state=opt_state), metrics


# ---------------------------------------------------------------------------------------
# Data parallel: the batch is sharded over a 1-D mesh axis "data", the state replicated;
# the loss runs per device under shard_map and the gradients are averaged over the mesh.
# ---------------------------------------------------------------------------------------
def make_mesh(devices=None):
    """1-D mesh (axis "data") over ``devices`` (default: every device of every process), ordered
    by (process, id) so each process's devices hold one contiguous block of the batch rows."""
    devices = jax.devices() if devices is None else devices
    devices = sorted(devices, key=lambda d: (d.process_index, d.id))
    return jax.sharding.Mesh(np.asarray(devices), ("data",))


def shardings(mesh):
    from jax.sharding import NamedSharding, PartitionSpec as P
    return NamedSharding(mesh, P()), NamedSharding(mesh, P("data"))


def make_train_step(cfg, tx, *, mesh=None, donate: bool = True):
    """-> jitted ``step(state, batch) -> (state, metrics)``; with ``mesh``, the batch's leading
    axis is sharded over mesh axis "data" and the state replicated."""
    import functools

    fn = functools.partial(train_step, cfg=cfg, tx=tx, mesh=mesh)
    kw = dict(donate_argnums=(0,) if donate else ())
    if mesh is not None:
        rep, data = shardings(mesh)
        kw.update(in_shardings=(rep, data), out_shardings=(rep, rep))
    return jax.jit(fn, **kw)


def local_rows(mesh, batch_size: int) -> tuple[int, int]:
    """(lo, hi): the rows of a global batch of ``batch_size`` that this process's devices hold
    on ``mesh`` (one contiguous block with ``make_mesh``'s device order; all rows on one process)."""
    _, data = shardings(mesh)
    spans = sorted({idx[0].indices(batch_size)[:2] for idx in data.addressable_devices_indices_map((batch_size,)).values()})
    lo, hi = spans[0][0], spans[-1][1]
    covered = sum(b - a for a, b in spans)
    if covered != hi - lo:
        raise ValueError(f"this process's batch rows are not one block: {spans}")
    return lo, hi


def put_batch(batch, mesh, batch_size=None):
    """Host batch -> global arrays sharded on "data"; each process materialises only its
    addressable shards. ``batch_size=None``: ``batch`` is the whole global batch (the same in
    every process). Otherwise ``batch`` holds only this process's rows of a global batch of
    ``batch_size`` (``local_rows(mesh, batch_size)``, in order): multi-process data loading."""
    _, data = shardings(mesh)
    if batch_size is None:
        return jax.tree.map(lambda x: jax.make_array_from_callback(x.shape, data, lambda idx: x[idx]), batch)
    lo, hi = local_rows(mesh, batch_size)

    def put(x):
        if x.shape[0] != hi - lo:
            raise ValueError(f"local batch has {x.shape[0]} rows, this process holds rows {lo}..{hi - 1}")

        def shard(idx):
            a, b, _ = idx[0].indices(batch_size)
            return x[(slice(a - lo, b - lo),) + tuple(idx[1:])]
        return jax.make_array_from_callback((batch_size,) + x.shape[1:], data, shard)
    return jax.tree.map(put, batch)


def put_replicated(tree, mesh):
    rep, _ = shardings(mesh)
    return jax.tree.map(lambda x: jax.make_array_from_callback(np.shape(x), rep,
                                                               lambda idx: np.asarray(x)[idx]), tree)
