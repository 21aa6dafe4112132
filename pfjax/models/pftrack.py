"""The PF-Track composer (paper Fig. 2): backbone + PETR decoder over [M fresh detection
queries ; K track slots], past reasoning, future reasoning. One frame, pure functions.

``frame_forward`` is the one entry point the tracker (inference) and training share.
"""
from __future__ import annotations

import functools
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from pfjax.jit import fast_key
from pfjax.models.backbone import make_backbone, normalize_images
from pfjax.models.centre_head import CentreHead, lift_proposals, read_out
from pfjax.models.decoder import PETRDecoder
from pfjax.models.future_reasoning import MotionHead
from pfjax.models.heads import CENTRE, Aux2DHead, ClsHead, RegHead, box_ref, decode_box, denormalize_centre, normalize_centre
from pfjax.models.past_reasoning import (CrossFrameAttention, CrossObjectAttention, HistorySmoothing,
                                         PastPositionEmbedding, PastVelocity, TrackRefinement)
from pfjax.models.petr import MultiviewEmbedding, PositionEmbedding3D, QueryPositionEmbedding, TimeEmbedding
from pfjax.models.point_sampling import PointSampling
from pfjax.models.precision import compute_dtype, remat, to_float32
from pfjax.models.relocalisation import relocalise


@struct.dataclass
class FrameOutputs:
    """Per-frame model outputs for Q = M + K queries ([M fresh ; K track slots]), L layers."""
    cls_logits: jax.Array       # [L, Q, 10] decoder, every layer
    boxes: jax.Array            # [L, Q, 10] decoder box codes, centres in metres
    refined_logits: jax.Array   # [Q, 10] after track refinement (= cls_logits[-1] if TR off)
    refined_boxes: jax.Array    # [Q, 10] the model's output boxes
    motion: jax.Array           # [Q, F, 2] per-step future (dx, dy) in metres, current LiDAR frame
    decoded_features: jax.Array  # [Q, C] last decoder layer
    features: jax.Array         # [Q, C] after query refinement (what a track carries on)
    query_ref: jax.Array        # [Q, 3] input reference points, normalised
    refined_ref: jax.Array      # [Q, 3] normalised refined centre (the propagated ref point)
    queue_feat: jax.Array       # [Q, H, C] query queue after this frame (current last, detached)
    queue_mask: jax.Array       # [Q, H] bool, real history entries
    valid: jax.Array            # [Q] bool, query exists (fresh queries always; slots if live)
    image_logits: jax.Array = None  # [N, h, w, 10 + 1] auxiliary 2-D head (model.aux_2d): class logits, log depth
                                    # (with model.centre_head: its read-out, per-class max over slots, surface depth)
    centre_out: jax.Array = None    # [N, h', w', A * 20 + 1] centre head (model.centre_head, pfjax.models.centre_head)
    dn_logits: jax.Array = None     # [L, D, 10] denoising queries (training with train.dn_queries), every layer
    dn_boxes: jax.Array = None      # [L, D, 10]
    keys: jax.Array = None          # [N h w, C] this frame's camera tokens (model.prev_frame_keys: the next frame's memory)
    queue_xyz: jax.Array = None     # [Q, H, 3] model.past_positions: the queue entries' refined centres (m; current last,
                                    # before history_smoothing: this frame's own), detached
    queue_age: jax.Array = None     # [Q, H] their ages, s (current: 0)

    @property
    def scores(self):
        """[Q] refined score = max class probability."""
        return jax.nn.sigmoid(jnp.max(self.refined_logits, -1))

    @property
    def labels(self):
        return jnp.argmax(self.refined_logits, -1).astype(jnp.int32)


class PFTrack(nn.Module):
    cfg: object  # ModelConfig
    dtype: Any = None  # compute dtype (``train.precision``, pfjax.models.precision.compute_dtype); outputs float32

    def setup(self):
        c = self.cfg
        C, dt = c.embed_dim, self.dtype
        on = set(c.remat)
        self.backbone = make_backbone(c.backbone, dtype=dt, remat="backbone" in on, policy=c.remat_policy)
        self.input_proj = nn.Dense(C, dtype=dt)
        self.position_embedding = PositionEmbedding3D(C, c.depth_bins, c.depth_start, c.depth_max,
                                                      tuple(c.position_range), c.key_stride, c.pe_pixel_offset, dt)
        if c.multiview_pe:
            self.multiview_embedding = MultiviewEmbedding(C, dt)
        if c.prev_frame_keys:
            self.prev_frame_embedding = self.param("prev_frame_embedding", nn.initializers.zeros, (C,))
        self.query_pe = QueryPositionEmbedding(C)
        self.det_ref = self.param("det_ref", nn.initializers.uniform(1.0), (c.num_queries - c.num_proposals, 3))
        if c.query_feat == "learned":   # the released tracker's query_feat_embedding (zero-initialised)
            self.det_feat = self.param("det_feat", nn.initializers.zeros, (c.num_queries, C))
        released = c.reasoning_layers == "released"
        if released and (c.query_refinement and c.cross_frame or c.prediction):   # one time-PE MLP, past and future
            self.time_pe = TimeEmbedding(C)
        self.decoder = PETRDecoder(C, c.num_heads, c.ffn_dim, c.dropout, c.num_decoder_layers, c.layer_norm_eps,
                                   dt, "decoder" in on, c.remat_policy)
        # the past / future reasoning blocks, each under jax.checkpoint with model.remat "reasoning" (train static)
        rr = "reasoning" in on
        self.cls_head = ClsHead(C, c.num_classes, c.layer_norm_eps)
        self.reg_head = RegHead(C, eps=c.layer_norm_eps, zero_init=c.zero_box_init)
        if c.query_refinement and c.cross_frame:
            self.cross_frame_attention = remat(CrossFrameAttention, rr, c.remat_policy, (4,))(
                C, c.num_heads, c.ffn_dim, c.dropout, c.num_cross_frame_layers, c.reasoning_layers, c.layer_norm_eps, dt)
        if c.query_refinement and c.cross_object:
            self.cross_object_attention = remat(CrossObjectAttention, rr, c.remat_policy, (4,))(
                C, c.num_heads, c.ffn_dim, c.dropout, c.num_cross_object_layers, c.reasoning_layers, c.layer_norm_eps, dt)
        if c.past_positions:
            self.past_position_embedding = PastPositionEmbedding(C)
        if c.history_smoothing:
            self.history_smoothing = HistorySmoothing()
        if c.velocity_from_past:
            self.past_velocity = PastVelocity()
        if c.track_refinement:
            self.track_refinement = TrackRefinement(C, c.num_classes, tuple(c.pc_range), c.layer_norm_eps,
                                                    c.zero_box_init)
        if c.aux_2d:
            self.aux_2d_head = Aux2DHead(c.num_classes)
        if c.centre_head:
            self.centre_head = CentreHead(c.centre_owners, stride=c.centre_stride, ground_depth=c.ground_depth,
                                          b_gain=c.ground_b_gain)
        if c.point_sampling:
            self.point_sampling = PointSampling(C, c.stride, aux_stride=c.centre_stride if c.centre_head else 0)
        if c.prediction:
            md = c.motion_dim or C
            self.motion_head = remat(MotionHead, rr, c.remat_policy, (3,))(
                md, max(1, min(c.num_heads, md // 8)), c.motion_ffn_dim or c.ffn_dim, c.dropout, c.num_motion_layers,
                c.fut_len, c.reasoning_layers, c.layer_norm_eps, dt)

    def image_branch(self, images, lidar2img, ground=None):
        """The image side alone: images uint8 [N, H, W, 3], lidar2img [N, 4, 4] -> the centre head's output
        [N, h', w', A * 20 + 1] (``model.centre_head``; train.image_only trains this on its own)."""
        return self._image_features(images, lidar2img, ground)[1]

    def _image_features(self, images, lidar2img, ground=None):
        """-> (fmap [N, h, w, C] stride 16, centre head output or None)."""
        c = self.cfg
        if c.centre_skip:
            feat, fine, fine4 = self.backbone(normalize_images(images), stride8=True)
        else:
            feat, fine, fine4 = self.backbone(normalize_images(images)), None, None
        fine4 = fine4 if c.centre_skip4 else None
        fmap = self.input_proj(feat)
        if not c.centre_head:
            return fmap, None
        if c.ground_depth and ground is None:
            raise ValueError("model.ground_depth=True needs each frame's ground plane: frame['ground'] [4] (the loader "
                             "writes it from the LiDAR's calibration; SceneData.ground)")
        if not c.ground_depth:
            return fmap, self.centre_head(fmap, lidar2img, fine, fine4)
        return fmap, self.centre_head(fmap, lidar2img, fine, fine4, ground, normalize_images(images))

    def __call__(self, images, lidar2img, track_feat, track_ref, track_queue, track_queue_mask,
                 track_valid, train=False, dn_ref=None, dn_valid=None, prev_keys=None, prev_lidar2img=None,
                 ground=None, track_queue_xyz=None, track_queue_age=None):
        """images uint8 [N, H, W, 3], lidar2img [N, 4, 4]; track_* [K, ...] (sanitised by the
        caller: dead slots hold zeros); training's denoising queries (``train.dn_queries``) dn_ref
        [D, 3] normalised, dn_valid [D]; ``model.prev_frame_keys``: the previous frame's tokens prev_keys [N h w, C]
        and its cameras in this frame's LiDAR coordinates prev_lidar2img [N, 4, 4] (all zeros or None: no previous
        frame); ground [4] this frame's ground plane (``model.ground_depth``); ``model.past_positions``: the queue
        entries' centres track_queue_xyz [K, H, 3] (m) and ages track_queue_age [K, H] (s) -> dict of FrameOutputs
        fields."""
        c = self.cfg
        pc = tuple(c.pc_range)
        M, K, C = c.num_queries, track_feat.shape[0], c.embed_dim
        # Camera tokens with PETR 3-D position embedding (keys only).
        fmap, centre_out = self._image_features(images, lidar2img, ground)   # [N, h, w, C]; [N, h', w', A * F + 1]
        image_logits = None
        if c.aux_2d:   # [N, h, w, 10 + 1]
            image_logits = self.aux_2d_head(fmap)
        if c.centre_head:   # its read-out replaces the aux 2-D head's for point sampling
            image_logits = read_out(centre_out, c.centre_owners)
        keys = fmap    # [N, h, w, C] at key_stride (model.key_stride 32: 2x2 stride-16 cells averaged)
        if c.key_stride != c.stride:
            r = c.key_stride // c.stride
            keys = nn.avg_pool(fmap, (r, r), strides=(r, r))
        n, h, w, _ = keys.shape
        view_pe = self.multiview_embedding(n, h, w) if c.multiview_pe else 0.0    # [N, h, w, C]
        mem_pos = self.position_embedding(lidar2img.astype(jnp.float32), h, w) + view_pe
        memory, mem_pos = keys.reshape(n * h * w, C), mem_pos.reshape(n * h * w, C)
        frame_keys = None
        if c.prev_frame_keys:   # [this frame's N h w ; the previous frame's N h w] tokens
            frame_keys = memory
            if prev_keys is None:
                prev_keys, prev_lidar2img = memory, jnp.zeros_like(lidar2img)
            has_prev = jnp.any(prev_lidar2img != 0)
            prev_keys = jnp.where(has_prev, jax.lax.stop_gradient(prev_keys).astype(memory.dtype), memory)
            prev_l2i = jnp.where(has_prev, prev_lidar2img, lidar2img).astype(jnp.float32)
            prev_pos = (self.position_embedding(prev_l2i, h, w) + view_pe).reshape(n * h * w, C) + self.prev_frame_embedding
            memory, mem_pos = jnp.concatenate([memory, prev_keys], 0), jnp.concatenate([mem_pos, prev_pos], 0)
        # Queries: [M fresh ; K track slots].
        det_x = self.det_feat.astype(fmap.dtype) if c.query_feat == "learned" else jnp.zeros((M, C), fmap.dtype)
        x = jnp.concatenate([det_x, track_feat], 0)
        det_ref, det_valid = self.det_ref, jnp.ones((M,), bool)
        if c.num_proposals:   # fresh queries placed on the centre head's best slots of this frame
            props = lift_proposals(centre_out, lidar2img, k=c.num_proposals, stride=c.centre_stride, owners=c.centre_owners)
            det_ref = jnp.concatenate([det_ref, jnp.clip(normalize_centre(props["centre"], pc), 0.0, 1.0)], 0)
            if c.relocalise_radius:   # live tracks move onto their proposal, which leaves the fresh queries
                xyz, taken = relocalise(denormalize_centre(track_ref, pc), track_valid, props["centre"],
                                        props["logits"].max(-1), c.relocalise_radius)
                track_ref = jnp.clip(normalize_centre(xyz, pc), 0.0, 1.0)
                det_valid = det_valid.at[M - c.num_proposals:].set(~taken)
        ref = jnp.concatenate([det_ref, track_ref], 0)
        valid = jnp.concatenate([det_valid, track_valid], 0)
        self_mask = None
        if dn_ref is not None:   # [M + K matched ; D denoising] queries; the matched ones cannot see the D
            D = dn_ref.shape[0]
            x = jnp.concatenate([x, jnp.zeros((D, C), x.dtype)], 0)
            ref = jnp.concatenate([ref, jax.lax.stop_gradient(dn_ref)], 0)
            valid = jnp.concatenate([valid, dn_valid], 0)
            is_dn = jnp.arange(M + K + D) >= M + K
            self_mask = valid[None, :] & (is_dn[:, None] | ~is_dn[None, :])
        if c.point_sampling:   # features under each query's reference point (and each layer's boxes)
            sample = functools.partial(self.point_sampling, fmap, image_logits, lidar2img)
            x = x + sample(denormalize_centre(ref, pc))
        refs = [ref]   # each layer's reference points ([ref] * L without ref_refinement)
        between = None
        if c.point_sampling_layers or c.ref_refinement:
            def between(i, out):
                box = decode_box(self.reg_head(out), refs[-1], pc)
                add = sample(box[:, CENTRE]) if c.point_sampling and c.point_sampling_layers else None
                if not c.ref_refinement:
                    return add, None
                refs.append(jax.lax.stop_gradient(box_ref(box, pc)))
                return add, self.query_pe(refs[-1])
        dec = self.decoder(x, self.query_pe(ref), memory, mem_pos, valid, train, between, self_mask)   # [L, Q, C]
        layer_refs = jnp.stack(refs) if c.ref_refinement else ref[None]
        logits = self.cls_head(dec)
        boxes = decode_box(self.reg_head(dec), layer_refs, pc)
        dn_logits = dn_boxes = None
        if dn_ref is not None:
            dn_logits, dn_boxes = logits[:, M + K:], boxes[:, M + K:]
            dec, logits, boxes = dec[:, :M + K], logits[:, :M + K], boxes[:, :M + K]
            ref, valid = ref[:M + K], valid[:M + K]
        decoded = dec[-1]
        decoded_ref = jnp.clip(box_ref(boxes[-1], pc), 0.0, 1.0)
        # Query queue: previous H-1 entries + current (fresh queries: padding).
        hl = c.hist_len
        prev = jnp.concatenate([jnp.zeros((M, hl - 1, C), x.dtype), track_queue[:, 1:]], 0)
        prev_mask = jnp.concatenate([jnp.zeros((M, hl - 1), bool), track_queue_mask[:, 1:]], 0)
        prev = jax.lax.stop_gradient(prev)
        past_pe = 0.0
        if c.past_positions:   # [Q, H-1] past centres and ages; their displacements from the decoded centre embedded
            if track_queue_xyz is None:   # (no state: a queue without centres)
                track_queue_xyz, track_queue_age = jnp.zeros((K, hl, 3)), jnp.zeros((K, hl))
            prev_xyz = jnp.concatenate([jnp.zeros((M, hl - 1, 3)), track_queue_xyz[:, 1:]], 0)
            prev_age = jnp.concatenate([jnp.zeros((M, hl - 1)), track_queue_age[:, 1:]], 0)
            now = jax.lax.stop_gradient(boxes[-1][:, CENTRE]).astype(jnp.float32)            # [Q, 3]
            disp = jnp.concatenate([prev_xyz - now[:, None], jnp.zeros((M + K, 1, 3))], 1)    # [Q, H, 3]
            age = jnp.concatenate([prev_age, jnp.zeros((M + K, 1))], 1)
            past_pe = self.past_position_embedding(disp, age).astype(prev.dtype)             # [Q, H, C]
        # Past reasoning: query refinement, then track refinement (§3).
        t_hist = t_all = None
        if c.reasoning_layers == "released" and (c.query_refinement and c.cross_frame or c.prediction):
            t_hist = self.time_pe(jnp.linspace(0.0, 1.0, hl))               # [H, C]
            t_all = self.time_pe(jnp.linspace(0.0, 1.0, hl + c.fut_len))    # [H+F, C]
        f = decoded
        if c.query_refinement and c.cross_frame:
            queue_in = jnp.concatenate([prev, decoded[:, None]], 1) + past_pe
            mask_in = jnp.concatenate([prev_mask, jnp.ones((M + K, 1), bool)], 1)
            f = self.cross_frame_attention(f, queue_in, mask_in, train, t_hist)
        if c.query_refinement and c.cross_object:
            f = self.cross_object_attention(f, self.query_pe(decoded_ref), valid, train)
        if c.track_refinement:
            r_logits, r_boxes = self.track_refinement(f, decoded_ref)
        else:
            r_logits, r_boxes = logits[-1], boxes[-1]
        measured = r_boxes[:, CENTRE].astype(jnp.float32)   # [Q, 3] this frame's own refined centre
        if c.velocity_from_past:
            v, _ = self.past_velocity(measured, r_boxes[:, 8:10].astype(jnp.float32), f, prev_xyz, prev_age, prev_mask)
            r_boxes = r_boxes.at[:, 8:10].set(v.astype(r_boxes.dtype))
        if c.history_smoothing:
            centre, _ = self.history_smoothing(measured, r_boxes[:, 8:10].astype(jnp.float32), f, prev_xyz, prev_age,
                                               prev_mask)
            r_boxes = r_boxes.at[:, CENTRE].set(centre.astype(r_boxes.dtype))
        queue = jnp.concatenate([prev, jax.lax.stop_gradient(f)[:, None]], 1)
        queue_mask = jnp.concatenate([prev_mask, jnp.ones((M + K, 1), bool)], 1)
        # Future reasoning (§4).
        if c.prediction:
            motion = self.motion_head(queue, queue_mask, train, t_all, past_pe)
        else:  # "Velo Prop": constant velocity of the refined box
            step = r_boxes[:, 8:10] * c.frame_dt
            motion = jnp.broadcast_to(step[:, None], (M + K, c.fut_len, 2))
        out = dict(
            cls_logits=logits, boxes=boxes, refined_logits=r_logits, refined_boxes=r_boxes,
            motion=motion, decoded_features=decoded, features=f, query_ref=ref,
            refined_ref=jnp.clip(box_ref(r_boxes, pc), 0.0, 1.0), queue_feat=queue,
            queue_mask=queue_mask, valid=valid,
            image_logits=image_logits, centre_out=centre_out,
            dn_logits=dn_logits, dn_boxes=dn_boxes, keys=frame_keys)
        if c.past_positions:
            out.update(queue_xyz=jnp.concatenate([prev_xyz, jax.lax.stop_gradient(measured)[:, None]], 1), queue_age=age)
        return out if self.dtype is None else to_float32(out)   # losses, matching, tracker state: float32


def dummy_track_inputs(cfg):
    m, K = cfg.model, cfg.tracker.num_slots
    C, H = m.embed_dim, m.hist_len
    return (jnp.zeros((K, C)), jnp.full((K, 3), 0.5), jnp.zeros((K, H, C)),
            jnp.zeros((K, H), bool), jnp.zeros((K,), bool))


def dummy_frame(cfg):
    """A frame of zeros with identity-like cameras (shapes of ``SceneData.frames()[t]``)."""
    m = cfg.model
    w, h = m.image_size
    return dict(images=jnp.zeros((m.num_cameras, h, w, 3), jnp.uint8),
                lidar2img=jnp.broadcast_to(jnp.eye(4, dtype=jnp.float32), (m.num_cameras, 4, 4)),
                prev2cur=jnp.eye(4, dtype=jnp.float32), timestamp=jnp.zeros((), jnp.float32),
                ground=jnp.array([0.0, 0.0, 1.0, -1.8], jnp.float32))


@functools.partial(jax.jit, static_argnums=1)
def init(rng, cfg):
    """Model parameters for ``cfg`` (a ``Config``), jitted. Use ``jax.eval_shape(lambda r: init(r, cfg), rng)``
    for shapes without compute."""
    frame = dummy_frame(cfg)
    variables = PFTrack(cfg.model).init({"params": fast_key(rng)}, frame["images"], frame["lidar2img"],
                                        *dummy_track_inputs(cfg), train=False, ground=frame["ground"])
    return variables["params"]


def image_branch(params, cfg, frame):
    """Backbone + centre head of one frame -> centre head output [N, h', w', A * 20 + 1] (no decoder)."""
    out = PFTrack(cfg.model, compute_dtype(cfg)).apply({"params": params}, frame["images"], frame["lidar2img"],
                                                       frame.get("ground"), method="image_branch")
    return out if compute_dtype(cfg) is None else to_float32(out)


def apply_model(params, cfg, frame, track_feat, track_ref, track_queue, track_queue_mask,
                track_valid, *, train, rng=None, dn_ref=None, dn_valid=None, prev_keys=None, prev_lidar2img=None,
                track_queue_xyz=None, track_queue_age=None):
    """Raw model call on arrays -> (FrameOutputs, aux)."""
    rngs = {"dropout": fast_key(rng)} if (train and rng is not None) else {}
    out = PFTrack(cfg.model, compute_dtype(cfg)).apply({"params": params}, frame["images"], frame["lidar2img"],
                                   track_feat, track_ref, track_queue, track_queue_mask,
                                   track_valid, train=train, rngs=rngs, dn_ref=dn_ref, dn_valid=dn_valid,
                                   prev_keys=prev_keys, prev_lidar2img=prev_lidar2img, ground=frame.get("ground"),
                                   track_queue_xyz=track_queue_xyz, track_queue_age=track_queue_age)
    outputs = FrameOutputs(**out)
    aux = dict(num_valid=jnp.sum(outputs.valid))
    return outputs, aux


def frame_forward(params, cfg, state, frame, *, train, rng=None, dn_ref=None, dn_valid=None):
    """One frame of PF-Track on [M fresh ; K track slots of ``state``] -> (FrameOutputs, aux).

    ``state`` is a ``pfjax.tracker.TrackerState`` (read: feat, ref, queue_feat, queue_mask,
    live; with ``model.prev_frame_keys`` prev_keys, prev_lidar2img). Slots that are not live are replaced by
    zeros before the model sees them and are masked in every attention, so garbage there never reaches a live
    output.
    """
    live = state.live
    feat = jnp.where(live[:, None], state.feat, 0.0)
    ref = jnp.where(live[:, None], state.ref, 0.5)
    queue = jnp.where(live[:, None, None] & state.queue_mask[..., None], state.queue_feat, 0.0)
    qmask = live[:, None] & state.queue_mask
    past = {}
    if state.queue_xyz is not None:   # model.past_positions
        past = dict(track_queue_xyz=jnp.where(qmask[..., None], state.queue_xyz, 0.0),
                    track_queue_age=jnp.where(qmask, state.queue_age, 0.0))
    return apply_model(params, cfg, frame, feat, ref, queue, qmask, live, train=train, rng=rng,
                       dn_ref=dn_ref, dn_valid=dn_valid, prev_keys=state.prev_keys, prev_lidar2img=state.prev_lidar2img,
                       **past)
