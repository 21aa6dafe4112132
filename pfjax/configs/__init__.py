"""Configs as code: ``get_config(name)`` -> frozen ``Config`` (see base.py for every field).

=============  ===========================================================================
name           what it is for
=============  ===========================================================================
tiny           tests: 2 cameras at 64x32, C=32, 16 queries, 12 slots; traces/runs in seconds
tiny_released  tests of pfjax convert: tiny in the released architecture, scaled-down VoVNet
cpu_default    the model trainable on this 2-core CPU in a few hours (see its docstring)
paper_s        PF-Track-S: 800x320, VoVNetV2-99, 500 queries, 256-d, 6 decoder layers
paper_f        PF-Track-F: 1600x640, otherwise paper_s (max_age 6, docs/METHOD.md §4.3)
shipped        the model in pfjax/assets/model: centre_f3 + SHIPPED_MODEL + SHIPPED_TRACKER (704x256)
=============  ===========================================================================

Training stages: ``f1`` / ``f3`` / ``f5`` (cpu_default), ``shipped_f1`` / ``shipped_f3`` (the shipped
model's recipe), ``point_f1`` / ``point_f3`` (cpu_default with point sampling, the stages the others build on),
``gpu_f1`` / ``gpu_f3`` (point_* on one GPU), ``paper_s_f1`` / ``paper_s_f3``,
``paper_f_f1`` / ``paper_f_f3`` (frozen backbone), ``speedrun_f1`` / ``speedrun_f3`` (from nothing in a
wall-clock budget on the CPU box), ``centre_f1`` / ``centre_f3`` (the speedrun stages with the centre head and
image proposals), ``tiny_f1`` / ``tiny_f3`` (tests).

``get_config("cpu_default:max_age=3,extension=False")`` applies overrides to the config's own
fields (``name``, ``seed``) or to whichever section has the field (tracker, model, train,
backbone; ``backbone.name=...`` names the section); values are parsed as Python literals.
"""
from __future__ import annotations

import ast
import dataclasses

from pfjax.configs.base import BackboneConfig, Config, ModelConfig, TrackerConfig, TrainConfig


def tiny() -> Config:
    """Test shapes: every code path, seconds to trace; not meant to learn anything."""
    return Config(
        name="tiny",
        model=ModelConfig(
            num_cameras=2, image_size=(64, 32), embed_dim=32, num_heads=4, ffn_dim=64,
            dropout=0.1, num_decoder_layers=2, num_queries=16, depth_bins=8, hist_len=3,
            fut_len=4, num_cross_frame_layers=1, num_cross_object_layers=1, num_motion_layers=1,
            motion_dim=16, motion_ffn_dim=32,
            backbone=BackboneConfig(name="small_cnn", widths=(8, 16, 16), blocks=(0, 0, 0),
                                    out_channels=32),
        ),
        tracker=TrackerConfig(num_slots=12, max_age=3, max_outputs=150),
    )


def tiny_released() -> Config:
    """Tests of pfjax.convert: the tiny model in the released architecture (RELEASED_OPTIONS, defined below) with
    a scaled-down VoVNet (2 conv layers per OSA block, widths 8-32), so a checkpoint of the released key layout
    converts and tracks in seconds."""
    cfg = tiny()
    return cfg.replace(name="tiny_released", model=cfg.model.replace(
        **RELEASED_OPTIONS, motion_dim=0, backbone=BackboneConfig(name="vovnet99", out_channels=32, vovnet_stem=(8, 8, 16),
                                                    vovnet_conv=(8, 8, 8, 8), vovnet_out=(16, 16, 24, 32),
                                                    vovnet_blocks=(1, 1, 2, 1), vovnet_layers=2)))


def cpu_default() -> Config:
    """The CPU default: 6 cameras at 352x128 (stride 16 -> 22x8 tokens each, 1056 keys),
    C=128 (4 heads of 32), FFN 512, 3 decoder layers, 500 detection queries (the paper's count),
    96 track slots, 32 depth bins, 1 cross-frame / cross-object / motion layer (motion head 64-d),
    hist_len 3, fut_len 8, max_age 7, auxiliary 2-D head on.

    Why: on 2 CPU cores (~60-85 GFLOP/s fp32 matmul measured) a few GFLOP per frame keep
    training to hours. 352x128 keeps the nuScenes aspect after PF-Track's bottom crop (a car at
    20 m is ~15 px wide). The backbone is a space-to-depth patch CNN (strided patch convs as
    matmuls, two residual 3x3 blocks; ~0.8 GFLOP for six images) because XLA:CPU runs matmuls far
    closer to peak than small convolutions; the decoder over 1056 keys is the rest. 96 slots are
    >1.5x the tracked objects a synthetic (or nuScenes) frame holds in range.
    History of the choices (docs/RESEARCH_LOG.md): with 150 queries the learned
    reference points lie ~8 m apart over the 102 m square, and an f1 run stalled at a ~4 m
    matched-centre error (about half that spacing) with a classifier that ignored the images
    (same scores on grey frames). The backbone starts from random weights (none pretrained exist
    here), so f1 gives it the full learning rate, and the auxiliary 2-D head (``aux_2d``,
    pfjax.train.aux2d) supervises its features directly.
    """
    return Config(
        name="cpu_default",
        model=ModelConfig(
            num_cameras=6, image_size=(352, 128), embed_dim=128, num_heads=4, ffn_dim=512,
            dropout=0.1, num_decoder_layers=3, num_queries=500, depth_bins=32, hist_len=3,
            fut_len=8, num_cross_frame_layers=1, num_cross_object_layers=1, num_motion_layers=1,
            motion_dim=64, motion_ffn_dim=256, aux_2d=True,
            backbone=BackboneConfig(name="small_cnn", widths=(32, 64, 128), blocks=(0, 1, 1),
                                    out_channels=128),
        ),
        tracker=TrackerConfig(num_slots=96, max_age=7),
    )


# The released architecture, weight for weight (docs/CONVERT.md: `pfjax convert` loads the released
# checkpoints into paper_s / paper_f): learned detection query features, PE pixel grid at column * stride,
# the released layout of the past / future reasoning transformers, torch's LayerNorm epsilon.
RELEASED_OPTIONS = dict(query_feat="learned", pe_pixel_offset=0.0, reasoning_layers="released", layer_norm_eps=1e-5)


def paper_s() -> Config:
    """PF-Track-S (paper Tab. 1 small-res): 800x320, VoVNetV2-99 + C4/C5 FPN, 500 queries; the released
    model's architecture (RELEASED_OPTIONS), so its checkpoints convert parameter for parameter."""
    return Config(
        name="paper_s",
        model=ModelConfig(
            num_cameras=6, image_size=(800, 320), embed_dim=256, num_heads=8, ffn_dim=2048,
            num_decoder_layers=6, num_queries=500, depth_bins=64, hist_len=3, fut_len=8,
            backbone=BackboneConfig(name="vovnet99", out_channels=256), **RELEASED_OPTIONS,
        ),
        tracker=TrackerConfig(num_slots=300, max_age=7),
    )


def paper_f() -> Config:
    """PF-Track-F (full-res): 1600x640, otherwise paper_s; max_age 6 (docs/METHOD.md §4.3)."""
    cfg = paper_s()
    return cfg.replace(name="paper_f", model=cfg.model.replace(image_size=(1600, 640)),
                       tracker=cfg.tracker.replace(max_age=6))


def paper_s_r50() -> Config:
    """paper_s with the ResNet-50 backbone (PETR's R50 variant)."""
    cfg = paper_s()
    return cfg.replace(name="paper_s_r50", model=cfg.model.replace(
        backbone=BackboneConfig(name="resnet50", out_channels=256)))


CONFIGS = {"tiny": tiny, "tiny_released": tiny_released, "cpu_default": cpu_default, "paper_s": paper_s,
           "paper_f": paper_f, "paper_s_r50": paper_s_r50}


# ---------------------------------------------------------------------------------------
# Training stages (docs/METHOD.md §6.8; owned by pfjax/train). f1: single-frame detector, all
# queries fresh; f3: 3-frame clips (the tracker), initialised from an f1 checkpoint:
#   pfjax train --config f1 --dataroot D --workdir runs/f1
#   pfjax train --config f3 --dataroot D --workdir runs/f3 --init runs/f1
# (The released code's optional f5 after f3: 5-frame clips and queue, --init runs/f3.)
# ---------------------------------------------------------------------------------------
def _stage(base, stage: str, **train) -> Config:
    cfg = base()
    clip_len = {"f1": 1, "f5": 5}.get(stage, 3)
    return cfg.replace(name=f"{cfg.name}_{stage}" if cfg.name != "cpu_default" else stage,
                       train=cfg.train.replace(stage=stage, clip_len=clip_len, **train))


def f1() -> Config:
    """CPU default detector stage: cpu_default model, 1-frame clips, B=2, 4000 steps at lr 4e-4
    (warmup 200), backbone at the full lr (it is trained from scratch), 128 GT slots (synthetic
    frames hold up to ~100 boxes in range). ~2.4-3.3 s/step on the 2-core box: ~3 h, so it is
    trained over several runs (rerunning ``pfjax train`` resumes; f3 can start from any checkpoint)."""
    return _stage(cpu_default, "f1", batch_size=2, total_steps=4000, lr=4e-4, warmup_steps=200, backbone_lr_mult=1.0,
                  resize_range=(1.0, 1.1), gt_capacity=128, checkpoint_every=100)


def f3() -> Config:
    """CPU default tracker stage: cpu_default model, 3-frame clips, B=2, 150 steps at lr 2e-4
    (warmup 15), 128 GT slots, --init f1."""
    return _stage(cpu_default, "f3", batch_size=2, total_steps=150, lr=2e-4, warmup_steps=15,
                  resize_range=(1.0, 1.1), gt_capacity=128, checkpoint_every=25)


def f5() -> Config:
    """The released code's optional last stage (its configs/tracking/petr/f5_q500_800x320.py: 5-frame
    clips, a 5-frame query queue, lr 1e-4 with load_from an f3 checkpoint; not in the paper's text):
    the cpu_default tracker with ``clip_len=5`` and ``hist_len=5``, B=2, 150 steps at lr 1e-4
    (warmup 15), --init f3 (the queue length changes no parameter shape)."""
    cfg = _stage(cpu_default, "f5", batch_size=2, total_steps=150, lr=1e-4, warmup_steps=15,
                 resize_range=(1.0, 1.1), gt_capacity=128, checkpoint_every=25)
    return cfg.replace(model=cfg.model.replace(hist_len=5))


# The point-sampling stages (the shipped model of 2026-12-17, and what the speedrun, centre and gpu stages build
# on): the cpu_default model with two pfjax options beyond the paper (off in paper_s / paper_f; measured in
# BENCHMARKS.md and docs/RESEARCH_LOG.md): the 3-D position embedding alone on the keys, and DETR3D-style point
# sampling under every query's reference point and under every decoder layer's boxes.
POINT_OPTIONS = dict(multiview_pe=False, point_sampling=True, point_sampling_layers=True)


def _point_stage(stage_fn, name: str, **train) -> Config:
    cfg = stage_fn()
    return cfg.replace(name=name, model=cfg.model.replace(**POINT_OPTIONS),
                       tracker=cfg.tracker.replace(record_threshold=0.3), train=cfg.train.replace(**train))


def point_f1() -> Config:
    """The point-sampling detector stage: f1 (B=2, lr 4e-4, backbone at the full lr) with POINT_OPTIONS,
    4000 steps (~1.1 s/step on the 2-core CPU box alone: ~75 min)."""
    return _point_stage(f1, "point_f1")


def point_f3() -> Config:
    """The point-sampling tracker stage, --init a point_f1 run: f3 with POINT_OPTIONS, B=2 3-frame clips at
    lr 5e-5 (warmup 20), 450 steps, 8 false-positive tracks per frame (``fp_tracks``), record threshold 0.3
    (at the released 0.4 such a detector starts almost no track)."""
    return _point_stage(f3, "point_f3", lr=5e-5, warmup_steps=20, total_steps=450, fp_tracks=8)


# The speedrun recipe (experiments/train_pftrack.py --profile cpu: from nothing to a tracker in a fixed wall-clock
# budget on the 2-core CPU box; BENCHMARKS.md "Time to track" keeps or drops each option by its effect at equal
# wall time): the point-sampling stages plus the learning-speed options below (pfjax options, off in paper_s / paper_f).
SPEEDRUN_MODEL = dict(zero_box_init=True, ref_refinement=True, num_queries=300)
SPEEDRUN_TRAIN = dict(dn_queries=True)


def _speedrun_stage(stage_fn, name: str) -> Config:
    cfg = stage_fn()
    return cfg.replace(name=name, model=cfg.model.replace(**SPEEDRUN_MODEL),
                       train=cfg.train.replace(keep_checkpoints=8, **SPEEDRUN_TRAIN))


def speedrun_f1() -> Config:
    """point_f1 + SPEEDRUN_MODEL / SPEEDRUN_TRAIN; experiments/train_pftrack.py --profile cpu sets total_steps
    from the step time it measures."""
    return _speedrun_stage(point_f1, "speedrun_f1")


def speedrun_f3() -> Config:
    """point_f3 + SPEEDRUN_MODEL / SPEEDRUN_TRAIN, --init a speedrun_f1 run."""
    return _speedrun_stage(point_f3, "speedrun_f3")


# Depth first (docs/METHOD.md §9): the centre head replaces the aux 2-D head (targets every visible object owns,
# dense LiDAR depth) and places most fresh queries (image proposals); speedrun_f1 otherwise.
CENTRE_MODEL = dict(aux_2d=False, centre_head=True, num_proposals=250)
# circle-NMS radii of the detector's output (tracker.nms_radius), m: vehicles 3, the rest 2; tuned on an easy
# world of seed 4244 (not the scored 4243), BENCHMARKS.md "Depth first"
CENTRE_NMS_RADIUS = (3.0,) * 5 + (2.0,) * 5


def centre_f1() -> Config:
    """speedrun_f1 + CENTRE_MODEL: 300 fresh queries, 250 of them placed by the centre head each frame."""
    cfg = speedrun_f1()
    return cfg.replace(name="centre_f1", model=cfg.model.replace(**CENTRE_MODEL),
                       tracker=cfg.tracker.replace(nms_radius=CENTRE_NMS_RADIUS))


def centre_f0() -> Config:
    """The image branch of centre_f1 alone (``train.image_only``; --init a centre_f1 run or from nothing): backbone
    + centre head on their own terms, B=4 single frames (0.51 s/step alone against centre_f1's 1.00 s at B=2: ~4x the frames per second), the decoder's
    parameters untouched. BENCHMARKS.md "Depth first" measures it at equal wall time."""
    cfg = centre_f1()
    return cfg.replace(name="centre_f0", train=cfg.train.replace(image_only=True, batch_size=4))


def centre_f3() -> Config:
    """speedrun_f3 + CENTRE_MODEL (and centre_f1's NMS radii), --init a centre_f1 run."""
    cfg = speedrun_f3()
    return cfg.replace(name="centre_f3", model=cfg.model.replace(**CENTRE_MODEL),
                       tracker=cfg.tracker.replace(nms_radius=CENTRE_NMS_RADIUS))


# The shipped model (pfjax/assets/model; `pfjax track` and `pfjax demo` use it by default): the centre stages at
# 704x256 with the stride-8 stage in the centre head and a 32-pixel key grid (experiments/models/centre_f1, the
# legs of BENCHMARKS.md "Depth first"), then a tracker stage whose tracks move onto the image proposals and whose
# births do not duplicate a live track, trained with the image branch frozen (experiments/models/centre_f3,
# BENCHMARKS.md "A PF-Track that tracks").
SHIPPED_MODEL = dict(centre_skip=True, image_size=(704, 256), key_stride=32)
SHIPPED_TRACKER = dict(relocalise_radius=2.0, birth_nms=True, freeze_image=True)


def shipped_f1() -> Config:
    """The shipped model's detector stage: centre_f1 + SHIPPED_MODEL (its legs --init each other, the last
    from experiments/models/centre_f1)."""
    return override(centre_f1(), name="shipped_f1", **SHIPPED_MODEL)


def shipped_f3() -> Config:
    """The shipped model's tracker stage, --init a shipped_f1 run: centre_f3 + SHIPPED_MODEL + SHIPPED_TRACKER,
    403 steps (25 minutes at 2.92 s/step on the 2-core CPU box alone)."""
    return override(centre_f3(), name="shipped_f3", total_steps=403, **SHIPPED_MODEL, **SHIPPED_TRACKER)


def shipped() -> Config:
    """The shipped model as it tracks: shipped_f3 (its model and tracker settings)."""
    return shipped_f3().replace(name="shipped")


def _gpu_stage(stage_fn, name: str, **train) -> Config:
    cfg = stage_fn()
    return cfg.replace(name=name, train=cfg.train.replace(keep_checkpoints=2, **train))


def gpu_f1() -> Config:
    """point_f1 on one GPU (experiments/train_pftrack.py --profile gpu): B=16, lr 4e-4 (warmup 100);
    train_pftrack.py sets total_steps from the step time it measures."""
    return _gpu_stage(point_f1, "gpu_f1", batch_size=16, total_steps=3000, warmup_steps=100,
                      checkpoint_every=500, log_every=10)


def gpu_f3() -> Config:
    """point_f3 on one GPU, --init a gpu_f1 run: B=8 3-frame clips, lr 2e-4 (point_f3's 5e-5 at B=2,
    scaled with the batch; warmup 50), backbone lr x0.1; total_steps set by experiments/train_pftrack.py."""
    return _gpu_stage(point_f3, "gpu_f3", batch_size=8, total_steps=1000, lr=2e-4, warmup_steps=50,
                      checkpoint_every=250, log_every=10)


def _tiny_train(stage: str) -> Config:
    # optax's jitted Hungarian: on 16 x 16 costs it is ~2x faster than the host callbacks of
    # "hungarian_host" (the default, for the CPU default's 500 x 128 costs; BENCHMARKS.md "Training step time").
    cfg = _stage(tiny, stage, batch_size=4, total_steps=450, warmup_steps=0, lr=2e-3, gt_capacity=16,
                 checkpoint_every=10, matcher="hungarian")
    # No dropout: the training tests overfit a few clips (and compare runs to float tolerance).
    return cfg.replace(model=cfg.model.replace(dropout=0.0))


def tiny_f1() -> Config:
    """Test stage: the tiny model (dropout 0), 1-frame clips, B=4, lr 2e-3 no warmup, 450 steps."""
    return _tiny_train("f1")


def tiny_f3() -> Config:
    """Test stage: the tiny model (dropout 0), 3-frame clips, B=4, lr 2e-3 no warmup, 450 steps;
    ~0.05 s/step on 2 CPU cores. tests/test_train_loop.py overfits it on one synthetic scene."""
    return _tiny_train("f3")


def paper_s_f1() -> Config:
    """PF-Track-S detector stage (8 GPUs x 1 clip in the paper; here B=8 global), GridMask 0.7; 12 epochs of
    nuScenes train (28,130 keyframes: ~3,500 steps at B=8), the small-resolution recipe (docs/METHOD.md §6.8;
    24 epochs is the full-resolution one)."""
    return _stage(paper_s, "f1", batch_size=8, total_steps=12 * 3500, resize_range=(1.0, 1.15),
                  gridmask_prob=0.7, gt_capacity=128, checkpoint_every=1000)


def paper_s_f3() -> Config:
    """PF-Track-S tracker stage, --init paper_s_f1."""
    return _stage(paper_s, "f3", batch_size=8, total_steps=12 * 3500, resize_range=(1.0, 1.15),
                  gridmask_prob=0.7, gt_capacity=128, checkpoint_every=1000)


def paper_f_f1() -> Config:
    """PF-Track-F detector stage (the paper's full-resolution recipe, docs/METHOD.md §6.9): 1600x640, 24 epochs
    of single-frame detection (~3,500 steps per epoch at B=8), GridMask 0.7."""
    return _stage(paper_f, "f1", batch_size=8, total_steps=24 * 3500, resize_range=(1.0, 1.15),
                  gridmask_prob=0.7, gt_capacity=128, checkpoint_every=1000)


def paper_f_f3() -> Config:
    """PF-Track-F tracker stage, --init paper_f_f1: the backbone fixed (``backbone_lr_mult=0``: no update, no
    weight decay reaches it), the tracker trained on 3-frame clips for another 24 epochs."""
    return _stage(paper_f, "f3", batch_size=8, total_steps=24 * 3500, resize_range=(1.0, 1.15), backbone_lr_mult=0.0,
                  gridmask_prob=0.7, gt_capacity=128, checkpoint_every=1000)


CONFIGS.update(f1=f1, f3=f3, f5=f5, shipped=shipped, shipped_f1=shipped_f1, shipped_f3=shipped_f3,
               point_f1=point_f1, point_f3=point_f3, gpu_f1=gpu_f1,
               gpu_f3=gpu_f3, speedrun_f1=speedrun_f1, speedrun_f3=speedrun_f3, centre_f0=centre_f0, centre_f1=centre_f1, centre_f3=centre_f3, tiny_f1=tiny_f1, tiny_f3=tiny_f3, paper_s_f1=paper_s_f1, paper_s_f3=paper_s_f3,
               paper_f_f1=paper_f_f1, paper_f_f3=paper_f_f3)

def override(cfg: Config, **kw) -> Config:
    """Set fields by name: the config's own (``name``, ``seed``) first, then whichever section (tracker,
    model, train, backbone) has the field; ``section.field`` names the section (``backbone.name="resnet50"``)."""
    sections = dict(tracker=cfg.tracker, model=cfg.model, train=cfg.train, backbone=cfg.model.backbone)
    own = {f.name for f in dataclasses.fields(cfg)} - set(sections)
    top, changes = {}, {name: {} for name in sections}
    for key, value in kw.items():
        sec_name, _, field = key.rpartition(".")
        if not sec_name and field in own:
            top[field] = value
            continue
        sec_name = sec_name or next((n for n, sec in sections.items() if _has(sec, field)), None)
        if sec_name not in sections or not _has(sections[sec_name], field):
            raise KeyError(f"unknown config field {key!r}")
        changes[sec_name][field] = value
    model = cfg.model.replace(**changes["model"])
    model = model.replace(backbone=model.backbone.replace(**changes["backbone"]))
    return cfg.replace(tracker=cfg.tracker.replace(**changes["tracker"]), model=model,
                       train=cfg.train.replace(**changes["train"]), **top)


def _has(section, key: str) -> bool:
    return key in {f.name for f in dataclasses.fields(section)}


# Fields added after training runs began recording their config, with the value every run recorded
# before the field existed had (a recorded dict without the field gets this, not today's default).
LEGACY_VALUES = {ModelConfig: {"multiview_pe": False}, TrainConfig: {"valid_flag": False}}

# Fields that were removed (options that did not earn their place, dead fields), with the one value that
# gives today's behaviour: a record holding that value reads as today's config; any other value is a KeyError
# (that model needs code pfjax no longer has).
REMOVED_FIELDS = {
    BackboneConfig: {"dtype": "float32"},
    ModelConfig: {"aux_2d_pe": False, "image_queries": 0, "image_query_peaks": False},
    TrackerConfig: {"extended_score": "current", "birth_suppression": 0.0, "reanchor": 0.0, "history_velocity": 0.0},
    TrainConfig: {"track_ref_noise": 0.0, "pe_align_weight": 0.0, "extra": ()},
    Config: {"note": None},
}


def config_from_dict(d: dict) -> Config:
    """The inverse of ``Config.to_dict()`` (e.g. a training workdir's config.json ``config``):
    lists become tuples, a field added since the record was written takes its ``LEGACY_VALUES``
    value, a removed field holding its ``REMOVED_FIELDS`` value is dropped, other unknown keys (or a
    removed option switched on) are a KeyError naming them."""
    def build(cls, data):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        removed = REMOVED_FIELDS.get(cls, {})
        gone = {k for k in set(data) - set(fields) if k in removed and _tuples(data[k]) == removed[k]}
        data = {k: v for k, v in data.items() if k not in gone}
        unknown = set(data) - set(fields)
        if unknown:
            raise KeyError(f"unknown {cls.__name__} field(s) {sorted(unknown)}"
                           + (" (removed options, set here to a value pfjax no longer runs: "
                              f"{ {k: data[k] for k in sorted(unknown & set(removed))} })" if unknown & set(removed) else ""))
        kw = {k: v for k, v in LEGACY_VALUES.get(cls, {}).items() if k not in data}
        for k, v in data.items():
            sub = getattr(cls, k, None)
            if dataclasses.is_dataclass(sub) and isinstance(v, dict):
                kw[k] = build(type(sub), v)
            else:
                kw[k] = _tuples(v)
        return cls(**kw)
    return build(Config, d)


def _tuples(v):
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def _field_default(cfg: Config, key: str):
    """The value ``key`` (``field`` or ``section.field``) has in ``cfg`` now, where ``override`` would set it."""
    sec_name, _, key = key.rpartition(".")
    sections = dict(tracker=cfg.tracker, model=cfg.model, train=cfg.train, backbone=cfg.model.backbone)
    for sec in [sections[sec_name]] if sec_name in sections else [cfg, *sections.values()]:
        if _has(sec, key) and not dataclasses.is_dataclass(getattr(sec, key)):
            return getattr(sec, key)
    return None


def get_config(name: str) -> Config:
    """``name`` or ``name:field=value,field=value``."""
    base, _, rest = name.partition(":")
    if base not in CONFIGS:
        raise KeyError(f"unknown config {base!r}; known: {', '.join(CONFIGS)}")
    return apply_overrides(CONFIGS[base](), rest)


def _split_top_level(s: str) -> list:
    """Split ``s`` at the commas outside brackets: "a=1,b=(2, 3)" -> ["a=1", "b=(2, 3)"]."""
    items, depth, start = [], 0, 0
    for i, ch in enumerate(s):
        depth += (ch in "([{") - (ch in ")]}")
        if ch == "," and depth == 0:
            items.append(s[start:i])
            start = i + 1
    return items + [s[start:]]


def parse_overrides(overrides: str) -> dict:
    """``"field=value,field=value"`` -> {field: value}, values parsed as Python literals (tuples too:
    ``image_size=(640,224)``; a comma inside brackets does not split), a word that is no literal kept
    as a string."""
    kw = {}
    for item in _split_top_level(overrides or ""):
        if not item.strip():
            continue
        k, _, v = item.partition("=")
        try:
            kw[k.strip()] = ast.literal_eval(v.strip())
        except (ValueError, SyntaxError):
            kw[k.strip()] = v.strip()
    return kw


def apply_overrides(cfg: Config, overrides: str) -> Config:
    """``parse_overrides(overrides)`` applied to ``cfg``; a word where a number / bool / tuple belongs is
    a ValueError naming field and value."""
    kw = parse_overrides(overrides)
    for k, v in kw.items():   # a word where a number / bool / tuple belongs is a typo, not a value
        now = _field_default(cfg, k)
        if isinstance(v, str) and now is not None and not isinstance(now, str):
            raise ValueError(f"config field {k}={v!r}: expected a {type(now).__name__} like {now!r}")
    return override(cfg, **kw) if kw else cfg


__all__ = ["Config", "ModelConfig", "TrackerConfig", "TrainConfig", "BackboneConfig",
           "get_config", "override", "apply_overrides", "parse_overrides", "config_from_dict", "CONFIGS"]
