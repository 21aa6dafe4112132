"""Optimiser of docs/METHOD.md §6.6: AdamW (lr 2e-4, wd 0.01), 500-step linear warmup + cosine,
global-norm clip 35, backbone lr x0.1 — all optax. With ``train.image_only`` every parameter outside the
image branch (``IMAGE_BRANCH``) is frozen (no update, no weight decay); with ``train.freeze_image`` the image
branch is.

``make_optimizer(tcfg, total_steps)`` -> ``optax.GradientTransformation``. Parameters whose
path contains ``backbone`` (the image backbone + neck) get ``backbone_lr_mult`` of the
learning rate through ``optax.multi_transform``, the track-history parts (``PAST_PARTS``) ``past_lr_mult`` of it.
"""
from __future__ import annotations

import jax
import optax


def schedule(*, lr: float, warmup_steps: int, total_steps: int, final_ratio: float = 1e-3):
    warmup_steps = max(0, min(warmup_steps, total_steps - 1))
    return optax.warmup_cosine_decay_schedule(
        init_value=0.0 if warmup_steps else lr, peak_value=lr, warmup_steps=warmup_steps,
        decay_steps=max(total_steps, warmup_steps + 1), end_value=lr * final_ratio)


# The image branch's top-level parameters (what ``train.image_only`` trains; pfjax.models.pftrack.image_branch).
IMAGE_BRANCH = ("backbone", "input_proj", "centre_head")
# The parts that read a track's past centres (model.past_positions, history_smoothing, velocity_from_past).
PAST_PARTS = ("past_position_embedding", "history_smoothing", "past_velocity")


def param_labels(params, backbone_key: str = "backbone", image_only: bool = False, freeze_image: bool = False):
    """Pytree of 'backbone' | 'past' | 'rest' labels, by whether a path names the backbone or starts at one of
    PAST_PARTS; with ``image_only`` every parameter outside IMAGE_BRANCH is 'frozen', with ``freeze_image`` every
    parameter inside it."""
    def label(path, _):
        names = [str(getattr(k, "key", getattr(k, "name", getattr(k, "idx", k)))) for k in path]
        if (image_only and names[0] not in IMAGE_BRANCH) or (freeze_image and names[0] in IMAGE_BRANCH):
            return "frozen"
        if names[0] in PAST_PARTS:
            return "past"
        return "backbone" if any(backbone_key in n for n in names) else "rest"
    return jax.tree_util.tree_map_with_path(label, params)


def make_optimizer(tcfg, total_steps: int):
    """tcfg: the config's ``train`` section (lr, weight_decay, backbone_lr_mult, warmup_steps, grad_clip)."""
    def adamw(mult):
        return optax.adamw(schedule(lr=tcfg.lr * mult, warmup_steps=tcfg.warmup_steps,
                                    total_steps=total_steps), weight_decay=tcfg.weight_decay)
    transforms = {"backbone": adamw(tcfg.backbone_lr_mult), "rest": adamw(1.0),
                  "past": adamw(getattr(tcfg, "past_lr_mult", 1.0))}
    image_only, freeze_image = getattr(tcfg, "image_only", False), getattr(tcfg, "freeze_image", False)
    if image_only or freeze_image:
        transforms["frozen"] = optax.set_to_zero()
    return optax.chain(
        optax.clip_by_global_norm(tcfg.grad_clip),
        optax.multi_transform(transforms, lambda params: param_labels(params, image_only=image_only,
                                                                      freeze_image=freeze_image)),
    )
