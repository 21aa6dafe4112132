"""Config dataclasses: every PF-Track setting and every ablation of the paper is a field.

Configs are frozen (hashable) dataclasses, so a whole ``Config`` can be a static argument
of ``jax.jit``. Derive variants with ``cfg.replace(...)`` / ``dataclasses.replace``::

    cfg = get_config("tiny")
    cfg = cfg.replace(tracker=cfg.tracker.replace(max_age=3))

Sections: ``model`` (architecture, docs/METHOD.md §2-4), ``tracker`` (life cycle and
propagation, §4-5), ``train`` (owned by the training code, §6: it adds its fields there).
"""
from __future__ import annotations

import dataclasses

from pfjax.classes import PC_RANGE, POSITION_RANGE, TRACKING_LABELS

# model.remat's parts and the jax.checkpoint_policies (those taking no argument) model.remat_policy may name
# (pfjax.models.precision).
REMAT_PARTS = ("backbone", "decoder", "reasoning", "frames")
REMAT_POLICIES = ("nothing_saveable", "dots_saveable", "dots_with_no_batch_dims_saveable", "everything_saveable")


class _Replace:
    def replace(self, **kw):
        return dataclasses.replace(self, **kw)

    def to_dict(self):
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class BackboneConfig(_Replace):
    name: str = "small_cnn"            # small_cnn | resnet50 | vovnet99
    widths: tuple = (32, 64, 128)      # small_cnn stage widths (strides 4, 8, 16)
    blocks: tuple = (0, 1, 1)          # small_cnn residual 3x3 conv blocks per stage
    out_channels: int = 64             # neck output (= model dim C after input projection)
    conv3x3: str = "matmul"            # small_cnn's residual convs: "matmul" (im2col, backbone.Conv3x3) |
                                       # "xla" (nn.Conv; same parameters and outputs, slower gradients on CPU)
    # vovnet99's shape (defaults: VoVNetV2-99 "V-99-eSE" of the released code; smaller values give a
    # scaled-down net with the same layout, e.g. for tests of pfjax.convert): stem widths, per-stage conv /
    # output widths, OSA blocks per stage, conv layers per OSA block.
    vovnet_stem: tuple = (64, 64, 128)
    vovnet_conv: tuple = (128, 160, 192, 224)
    vovnet_out: tuple = (256, 512, 768, 1024)
    vovnet_blocks: tuple = (1, 3, 9, 3)
    vovnet_layers: int = 5


@dataclasses.dataclass(frozen=True)
class ModelConfig(_Replace):
    # Inputs.
    num_cameras: int = 6
    image_size: tuple = (352, 128)     # (W, H) per camera, after the loader's resize/crop
    stride: int = 16
    # Transformer sizes.
    embed_dim: int = 256               # C
    num_heads: int = 8
    ffn_dim: int = 2048
    dropout: float = 0.1
    num_decoder_layers: int = 6
    num_queries: int = 500             # M fresh detection queries per frame
    num_classes: int = 10
    # PETR 3-D position embedding (§2).
    depth_bins: int = 64
    depth_start: float = 1.0
    depth_max: float = 61.2
    pc_range: tuple = PC_RANGE
    position_range: tuple = POSITION_RANGE
    multiview_pe: bool = True          # + adapt_pos3d(sine(camera, row, column)) on the keys (released
                                       # code's with_multiview=True; False: the 3-D PE alone, as the first f1 recipes)
    pe_pixel_offset: float = 0.5       # frustum pixel u = (column + offset) * stride (pixel centres); the released
                                       # code's position_embeding uses column * stride (0.0; paper_s / paper_f)
    # Detection query content (§2): "zeros" (PETR) | "learned" (the released tracker's query_feat_embedding, a
    # [M, C] parameter, zero-initialised; paper_s / paper_f).
    query_feat: str = "zeros"
    # Layout of the past / future reasoning transformers (§3-4). "pfjax": cross-frame = cross-attn + FFN per layer,
    # cross-object = self-attn + FFN, motion head = input projection + decoder layers + Linear-ReLU-Linear(2), each
    # with its own time-PE MLP. "released" (paper_s / paper_f; the released TemporalTransformer =
    # PETRTransformerDecoder): every layer self-attn -> cross-attn -> FFN (post-norm) and a final LayerNorm;
    # cross-frame self-attends over its one query token, cross-object cross-attends to the cross-frame outputs;
    # one time-PE MLP shared by past and future; motion head on the queue directly (needs motion_dim 0 or C),
    # MLP (Linear-LN-ReLU) x 2 + Linear(3), of which (dx, dy) are used.
    reasoning_layers: str = "pfjax"
    layer_norm_eps: float = 1e-6       # epsilon of the transformer / head LayerNorms (Flax's default); the released
                                       # code's torch.nn.LayerNorm uses 1e-5 (paper_s / paper_f)
    # Past reasoning (§3).
    hist_len: int = 3
    query_refinement: bool = True      # QR: cross-frame + cross-object attention
    cross_frame: bool = True
    cross_object: bool = True
    num_cross_frame_layers: int = 2
    num_cross_object_layers: int = 2
    track_refinement: bool = True      # TR: refined cls/reg heads (off: decoder last layer)
    # Future reasoning (§4).
    prediction: bool = True            # motion head; off = velocity propagation ("Velo Prop")
    fut_len: int = 8
    num_motion_layers: int = 2
    motion_dim: int = 0                # width of the motion head (0 = embed_dim)
    motion_ffn_dim: int = 0            # its FFN width (0 = ffn_dim)
    frame_dt: float = 0.5              # s between keyframes (2 Hz), for velocity propagation
    # pfjax option, not in the paper: a per-token 2-D head on the camera features (class of the
    # front-most GT box whose projection covers the token + log depth of its centre), trained by
    # pfjax.train.aux2d, as Focal-PETR / StreamPETR supervise image features. For backbones trained
    # from scratch (no pretrained weights exist here); at inference read by point_sampling.
    aux_2d: bool = False
    # pfjax option, not in the paper (pfjax.models.point_sampling, DETR3D's feature sampling): each
    # query's content starts from the camera features (and aux 2-D outputs) under its reference point.
    point_sampling: bool = False
    point_sampling_layers: bool = False   # ... and again after every decoder layer, under its boxes (DETR3D)
    # pfjax option, not in PETR / PF-Track (DETR3D's and Deformable DETR's iterative box refinement): each
    # decoder layer decodes its box around the previous layer's (detached) box centre, and the query position
    # embedding is re-embedded there; off: every layer decodes around the same input reference point.
    ref_refinement: bool = False
    # pfjax option (Deformable DETR's init): the last Linear of the box-regression heads starts at zero, so
    # every box starts on its reference point (Flax's default init puts it ~10 m away at the CPU default's sizes).
    zero_box_init: bool = False
    # pfjax option, not in PF-Track (pfjax.models.centre_head; CenterNet / FCOS3D centre targets, BEVDepth's
    # LiDAR-trained camera-aware depth): a dense image head at stride centre_stride with centre_owners slots per
    # location, each owned by an object whose projected centre falls there (class, centre depth, offset, size,
    # yaw, velocity), plus the surface depth of every location; replaces aux_2d's head as point sampling's read-out.
    centre_head: bool = False
    centre_stride: int = 8             # 8 or 16
    centre_owners: int = 2             # A slots per location (nearest owner first)
    centre_skip: bool = False          # the centre head also reads the backbone's stride-8 stage (an FPN lateral,
                                       # zero-initialised; small_cnn only): without it it sees stride-16 features
    centre_skip4: bool = False         # ... and its stride-4 stage, space-to-depth to stride 8 (zero-initialised;
                                       # needs centre_skip): sub-cell detail for the ground contact
    # pfjax option, not in PF-Track (issue 45; MonoGround's ground-plane prior, SMOKE / RTM3D's projected keypoints,
    # MonoFlex / GUPNet's uncertainty-weighted depths): per slot the centre head also regresses the pixel of its
    # object's ground contact (the box's bottom centre), lifts it onto the frame's ground plane (frame["ground"],
    # from the LiDAR's calibration, plus a learned per-camera height) and fuses the depth this gives with its direct
    # depth by learned Laplace uncertainties (pfjax.models.centre_head, docs/METHOD.md §9.9).
    ground_depth: bool = False
    ground_b_gain: float = 50.0        # its log b = gain x the head's output: Adam moves an output ~lr a step, too slow
                                       # from the ground depth's initial b = e^5 at 1 (BENCHMARKS.md "Vehicles", g3 / g4)
    # pfjax option (MV2D / Far3D image proposals, DINO's query selection): the last num_proposals of the
    # num_queries fresh queries take their reference points from the centre head's top-scoring slots of the
    # frame, lifted to 3-D by its depth and offset (needs centre_head); the rest stay learned.
    num_proposals: int = 0
    # pfjax option (issue 31 item 5: a larger image keeping the decoder's key grid): the decoder's keys and their
    # 3-D position embedding on the stride-16 map average-pooled to key_stride (16: the map itself; 32: 2x2 cells
    # per key); the centre head and point sampling keep the stride-16 / stride-8 maps.
    key_stride: int = 16
    # pfjax option (issue 32; pfjax.models.relocalisation): each live track's reference point moves, before the
    # decoder, onto the best proposal within relocalise_radius metres (xy), which then leaves the fresh queries
    # (needs num_proposals); 0 = off (PF-Track: the decoder refines around the propagated point).
    relocalise_radius: float = 0.0
    # pfjax option (issue 32's "a velocity target the images can answer: two frames"; PETRv2's temporal memory, not
    # in PF-Track): the previous frame's camera tokens join the decoder's memory (detached), their 3-D position
    # embedding from that frame's cameras expressed in this frame's LiDAR coordinates, plus a learned embedding that
    # marks them; a scene's or clip's first frame sees its own tokens there (docs/METHOD.md §9.8).
    prev_frame_keys: bool = False
    # pfjax options beyond the released code (issue 44, docs/METHOD.md §9.10; the released code keeps hist_xyz up to
    # date with the ego motion but no transformer reads it): the tracker state keeps each query-queue entry's refined
    # centre, moved by the ego motion at every propagation, and its age (s). past_positions: cross-frame attention and
    # the motion head read each entry with an embedding of its displacement from the decoded centre and its age
    # (zero-initialised). history_smoothing: the refined centre becomes a weighted mean of this frame's and the past
    # centres carried forward by the refined velocity, the weights learned from each one's residual and age (they
    # start equal: the mean of the track's history; StreamPETR / Sparse4D propagate instances, AB3DMOT smooths them).
    # velocity_from_past: the refined velocity moves towards the least-squares slope of those centres by a learned
    # gain (zero-initialised), before the smoothing carries the past centres by it.
    past_positions: bool = False
    history_smoothing: bool = False
    velocity_from_past: bool = False
    # pfjax option (issue 48; pfjax.models.precision): jax.checkpoint around the named parts, any of "backbone"
    # (each backbone block), "decoder" (each decoder layer), "reasoning" (the past / future reasoning blocks),
    # "frames" (the training clip's scan body); () = off. remat_policy: a jax.checkpoint_policies name.
    remat: tuple = ()
    remat_policy: str = "nothing_saveable"
    backbone: BackboneConfig = BackboneConfig()

    @property
    def num_keys(self) -> int:
        """Camera tokens of one frame in the decoder's memory: N x h x w at key_stride."""
        w, h = self.image_size
        r = self.key_stride // self.stride
        return self.num_cameras * (h // self.stride // r) * (w // self.stride // r)

    def __post_init__(self):
        if self.query_feat not in ("zeros", "learned"):
            raise ValueError(f"config field query_feat={self.query_feat!r}: use 'zeros' or 'learned'")
        if self.reasoning_layers not in ("pfjax", "released"):
            raise ValueError(f"config field reasoning_layers={self.reasoning_layers!r}: use 'pfjax' or 'released'")
        if self.reasoning_layers == "released" and self.motion_dim not in (0, self.embed_dim):
            raise ValueError(f"config field motion_dim={self.motion_dim!r}: reasoning_layers='released' has no "
                             f"motion input projection (use 0 or embed_dim={self.embed_dim})")
        if self.centre_head and self.aux_2d:
            raise ValueError("config fields centre_head=True and aux_2d=True: the centre head replaces the aux 2-D head")
        if self.centre_head and self.centre_stride not in (4, 8, 16):
            raise ValueError(f"config field centre_stride={self.centre_stride!r}: use 4, 8 or 16")
        if self.centre_skip and not (self.centre_head and self.centre_stride == 8 and self.backbone.name == "small_cnn"):
            raise ValueError("config field centre_skip=True: needs centre_head=True, centre_stride=8 and the "
                             f"small_cnn backbone (got centre_head={self.centre_head}, centre_stride="
                             f"{self.centre_stride}, backbone {self.backbone.name!r})")
        if self.centre_skip4 and not self.centre_skip:
            raise ValueError("config field centre_skip4=True: needs centre_skip=True (the stride-8 skip it joins)")
        if self.ground_b_gain <= 0:
            raise ValueError(f"config field ground_b_gain={self.ground_b_gain!r}: give a gain > 0")
        for name in ("history_smoothing", "velocity_from_past"):
            if getattr(self, name) and not self.past_positions:
                raise ValueError(f"config field {name}=True: needs past_positions=True (the queue's past centres)")
        if self.ground_depth and not self.centre_head:
            raise ValueError("config field ground_depth=True: needs centre_head=True (its slots regress the contact)")
        if self.num_proposals and not (self.centre_head and 0 < self.num_proposals <= self.num_queries):
            raise ValueError(f"config field num_proposals={self.num_proposals!r}: needs centre_head=True and at most "
                             f"num_queries={self.num_queries}")
        if self.relocalise_radius < 0 or (self.relocalise_radius and not self.num_proposals):
            raise ValueError(f"config field relocalise_radius={self.relocalise_radius!r}: give metres >= 0, and "
                             "num_proposals > 0 (tracks move onto proposals)")
        if self.key_stride not in (16, 32):
            raise ValueError(f"config field key_stride={self.key_stride!r}: use 16 or 32")
        if isinstance(self.remat, str) or not set(self.remat) <= set(REMAT_PARTS):
            raise ValueError(f"config field remat={self.remat!r}: give a tuple of {REMAT_PARTS} (or ())")
        if self.remat_policy not in REMAT_POLICIES:
            raise ValueError(f"config field remat_policy={self.remat_policy!r}: use one of {REMAT_POLICIES}")
        if self.stride != 16:   # every backbone here ends at C4 / stride 16; another value would misplace the PE grid
            raise ValueError(f"config field stride={self.stride!r}: the backbones output stride-16 maps only")


@dataclasses.dataclass(frozen=True)
class TrackerConfig(_Replace):
    num_slots: int = 300               # K track slots (static capacity)
    record_threshold: float = 0.4      # birth / confident-frame threshold (§4-5)
    # pfjax option, not in PF-Track (one threshold for both there): a fresh query is born above birth_threshold
    # instead; None = record_threshold (measured lower: BENCHMARKS.md "Scoring on 16-scene worlds")
    birth_threshold: float | None = None
    extension: bool = True             # track extension (paper Alg. B)
    max_age: int = 7                   # consecutive misses until death (< fut_len)
    emit_extended: bool = True         # output extended (low-score) tracks too
    output_threshold: float = 0.2      # min score of an emitted box
    max_outputs: int = 150             # K_out boxes per frame
    output_range: float = 61.2         # |cx|, |cy| limit of emitted boxes, metres
    class_filter: bool = True          # only the 7 tracking classes live and are emitted
    tracking_labels: tuple = TRACKING_LABELS
    ego_rotate: bool = True            # rotate yaw/velocity/stored motion by ego motion (§4 option)
    drop_outside: bool = True          # a track whose propagated ref point leaves pc_range (x, y) dies
                                       # (pfjax: PETR clips such refs; the slot would leak otherwise)
    # pfjax option, not in PF-Track (whose decoder output goes out without NMS): CenterPoint's circle NMS of the
    # f1 detector's output (``pfjax track --task detection``): greedy by score, a box is dropped when a kept box of
    # its class lies within nms_radius[label] metres (xy). One radius per detection class; () = off.
    nms_radius: tuple = ()
    # pfjax option, not in PF-Track: a fresh query is not born within nms_radius[label] metres (xy) of a track
    # that lives on this frame or of a better-scoring birth of its class (docs/METHOD.md §9.6; needs nms_radius).
    birth_nms: bool = False

    def __post_init__(self):
        if self.nms_radius and (len(self.nms_radius) != 10 or not all(r >= 0 for r in self.nms_radius)):
            raise ValueError(f"config field nms_radius={self.nms_radius!r}: give 10 radii >= 0 (metres, one per "
                             "detection class) or () for no NMS")
        if self.birth_threshold is not None and not 0.0 <= self.birth_threshold <= 1.0:
            raise ValueError(f"config field birth_threshold={self.birth_threshold!r}: give a score in [0, 1] or None "
                             "(= record_threshold)")
        if self.birth_nms and not self.nms_radius:
            raise ValueError("config field birth_nms=True needs nms_radius (10 radii, metres): give both")


@dataclasses.dataclass(frozen=True)
class TrainConfig(_Replace):
    """Training-stage settings; the training code (pfjax/train) owns and extends this section."""
    stage: str = "f3"                  # f1 (single-frame detector) | f3 (3-frame clips) | f5 (5-frame clips, released code)
    clip_len: int = 3                  # frames per clip (f1: 1)
    # pfjax option (not in PF-Track, whose backbone comes pretrained on monocular 3-D detection, FCOS3D): train
    # the image branch alone (backbone + centre head on their centre and LiDAR depth terms; needs
    # model.centre_head); every other parameter stays as it is, no decoder runs (an image-only step is ~10x cheaper).
    image_only: bool = False
    # pfjax option, the mirror of image_only (PF-Track-F fixes its backbone in f3; this fixes the whole image branch:
    # backbone, input_proj, centre head): those parameters enter the loss under stop_gradient (their backward is
    # never computed) and are not updated, so the tracker stage keeps the detector's image features and proposals.
    freeze_image: bool = False
    batch_size: int = 2                # B clips per step (global, over all devices)
    total_steps: int = 2000            # schedule length; `pfjax train --steps` overrides
    split: str = "train"
    gt_capacity: int = 64              # G GT slots per frame asked of the loader (matching is Q x G)
    valid_flag: bool = True            # only GT with LiDAR/radar points are targets (released code's
                                       # use_valid_flag=True; False: every annotation, as the first f1 recipes)
    # Optimiser (§6).
    lr: float = 2e-4
    weight_decay: float = 0.01
    backbone_lr_mult: float = 0.1
    # the learning rate of the issue-44 parts (model.past_positions / history_smoothing / velocity_from_past:
    # pfjax.train.optim.PAST_PARTS) x this: zero-initialised layers move ~lr a step under Adam, too slow at f3's 5e-5
    past_lr_mult: float = 1.0
    warmup_steps: int = 500
    grad_clip: float = 35.0
    # Matching and losses (§6).
    # pfjax option (DN-DETR / StreamPETR's query denoising; not in PF-Track): per frame every GT box also enters
    # the decoder as a query at its centre moved by uniform noise of +-(dn_noise * size / 2 + dn_noise_m) in x, y
    # (z: the relative part), supervised to decode that box (no matching); matched queries cannot see them.
    dn_queries: bool = False
    dn_noise: float = 0.4
    dn_noise_m: float = 1.0
    dn_weight: float = 1.0             # its loss weight
    fp_tracks: int = 0                 # pfjax option (MOTR's false-positive track insertion, not in the
                                       # released code): per frame the n best-scoring unmatched fresh queries
                                       # become tracks holding no GT, background next frame (pfjax.train.assignment)
    # pfjax option (not in the released code; CO-MOT's point that MOTR's exclusive assignment starves the fresh
    # queries): fresh queries are matched against every GT of the frame, also those a track holds, so they stay
    # the f1 detector; one on a held GT is a positive but is never born (tracker.birth_nms drops such births at
    # inference). docs/METHOD.md §9.7.
    fresh_on_tracked: bool = False
    matcher: str = "hungarian_host"    # pfjax.train.matching.MATCHERS (scipy on the host, as the released
                                       # code's HungarianAssigner3D; "hungarian": optax's jitted solver)
    cls_weight: float = 2.0            # focal, in the cost and the loss
    l1_weight: float = 0.25
    code_weights: tuple = (1.0,) * 8 + (0.2, 0.2)
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    motion_weight: float = 0.5         # lambda_f
    aux_2d_weight: float = 1.0         # auxiliary 2-D loss (only with model.aux_2d)
    centre_weight: float = 1.0         # centre head's class + box loss (only with model.centre_head)
    depth_weight: float = 1.0          # its dense LiDAR depth loss (only with model.centre_head)
    lidar_points: int = 12288          # LIDAR_TOP points per frame the loader reads for it (evenly subsampled)
    # Augmentation, one per clip (§6).
    resize_range: tuple = (1.0, 1.0)   # random scale of the loader's image before the crop
    gridmask_prob: float = 0.0         # GridMask probability (paper 0.7)
    # Bookkeeping.
    checkpoint_every: int = 100
    keep_checkpoints: int = 3
    log_every: int = 1
    # pfjax option (issue 48; pfjax.models.precision): "float32" | "bfloat16" (parameters and optimiser state
    # float32, the backbone / neck / attention / FFNs computed in bfloat16); tracking reads it too.
    precision: str = "float32"

    def __post_init__(self):
        if self.precision not in ("float32", "bfloat16"):
            raise ValueError(f"config field precision={self.precision!r}: use 'float32' or 'bfloat16'")


@dataclasses.dataclass(frozen=True)
class Config(_Replace):
    name: str = "base"
    model: ModelConfig = ModelConfig()
    tracker: TrackerConfig = TrackerConfig()
    train: TrainConfig = TrainConfig()
    seed: int = 0

    def __post_init__(self):
        if self.train.image_only and self.train.freeze_image:
            raise ValueError("config fields image_only=True and freeze_image=True: the first trains only the image "
                             "branch, the second freezes it; give one")
        if self.train.fresh_on_tracked and not self.tracker.birth_nms:
            raise ValueError("config field fresh_on_tracked=True: its fresh queries also fire on tracked objects, so "
                             "the tracker needs birth_nms=True (and nms_radius) to start no second track on them")
        if self.train.image_only and not self.model.centre_head:
            raise ValueError("config field image_only=True: trains the image branch on the centre head's terms, "
                             "needs centre_head=True")
