"""The memory a training step needs per device, from XLA's analysis of the compiled step (issue 48): nothing runs.

    pfjax bench --memory [--json] [--config NAME ...]     # default: MEMORY_CONFIGS x MEMORY_VARIANTS

For each config and variant (``train.precision`` float32 / bfloat16, ``model.remat`` off / every part) the
jitted ``train_step`` (state donated, as ``pfjax train`` runs it) is lowered on abstract arguments
(``jax.eval_shape`` of the train state, ``abstract_batch``: no array is allocated) for ONE clip on one
device, compiled, and ``Compiled.memory_analysis()`` gives its arguments (parameters, optimiser state, the
clip), outputs, the donated part of them (alias) and its temporaries; ``peak = arguments + outputs - alias +
temporaries`` is what the device holds at once. ``Compiled.cost_analysis()`` gives its FLOPs. The buffer
assignment is the backend's: figures are labelled by it (``backend``) and differ on a GPU.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from pfjax.models.precision import REMAT_PARTS

GIB = 2 ** 30
# (label, config): the paper's stages at one clip per device, PF-Track-F with its backbone trained and frozen,
# and the shipped model's two stages
MEMORY_CONFIGS = (
    ("paper_s_f1", "paper_s_f1"),
    ("paper_s_f3", "paper_s_f3"),
    ("paper_f_f3 backbone trained", "paper_f_f3:backbone_lr_mult=0.1"),
    ("paper_f_f3 backbone frozen", "paper_f_f3:freeze_image=True"),
    ("shipped_f1", "shipped_f1"),
    ("shipped (f3 stage)", "shipped"),
)
# (label, overrides) appended to each config
MEMORY_VARIANTS = (
    ("fp32", ""),
    ("fp32 + remat", f"remat={REMAT_PARTS}"),
    ("bf16", "precision=bfloat16"),
    ("bf16 + remat", f"precision=bfloat16,remat={REMAT_PARTS}"),
)


def abstract_batch(cfg, batch_size: int = 1) -> dict:
    """ShapeDtypeStructs of a training batch of ``batch_size`` clips (pfjax.train.clips layout)."""
    m, t = cfg.model, cfg.train
    B, L, N, G, F = batch_size, t.clip_len, m.num_cameras, t.gt_capacity, m.fut_len
    w, h = m.image_size
    s = jax.ShapeDtypeStruct
    f32, i32 = jnp.float32, jnp.int32
    frames = dict(images=s((B, L, N, h, w, 3), jnp.uint8), lidar2img=s((B, L, N, 4, 4), f32),
                  prev2cur=s((B, L, 4, 4), f32), timestamp=s((B, L), f32))
    if m.ground_depth:   # the frame's ground plane (model.ground_depth; nothing else reads it)
        frames["ground"] = s((B, L, 4), f32)
    targets = dict(gt_boxes=s((B, L, G, 10), f32), gt_labels=s((B, L, G), i32), gt_ids=s((B, L, G), i32),
                   gt_mask=s((B, L, G), bool), gt_future=s((B, L, G, F, 2), f32),
                   gt_future_mask=s((B, L, G, F), bool), gt_num_lidar_pts=s((B, L, G), i32))
    if m.centre_head and t.depth_weight > 0:   # the loader reads LiDAR points for the centre head's depth term
        targets["lidar_points"] = s((B, L, t.lidar_points, 3), f32)
    return dict(frames=frames, targets=targets)


def step_memory(cfg, batch_size: int = 1) -> dict:
    """Compile ``cfg``'s training step for ``batch_size`` clips on one device (nothing runs) -> dict of
    GiB (arguments, outputs, alias, temporaries, peak), FLOPs and compile_s."""
    from pfjax.train import optim, step as S

    tx = optim.make_optimizer(cfg.train, cfg.train.total_steps)
    state = jax.eval_shape(lambda r: S.init_train_state(cfg, r, tx), jax.random.key(0))
    batch = abstract_batch(cfg, batch_size)
    t0 = time.perf_counter()
    compiled = S.make_train_step(cfg, tx).lower(state, batch).compile()
    compile_s = time.perf_counter() - t0
    ma = compiled.memory_analysis()
    ca = compiled.cost_analysis()
    ca = ca[0] if isinstance(ca, (list, tuple)) else ca
    args, out, alias, temp = (ma.argument_size_in_bytes, ma.output_size_in_bytes, ma.alias_size_in_bytes,
                              ma.temp_size_in_bytes)
    params = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state.params))
    return dict(arguments_gib=args / GIB, outputs_gib=out / GIB, alias_gib=alias / GIB, temp_gib=temp / GIB,
                peak_gib=(args + out - alias + temp) / GIB, params_gib=params / GIB,
                flops=float(ca.get("flops", float("nan"))) if ca else float("nan"), compile_s=compile_s,
                backend=jax.default_backend())


def report(configs=MEMORY_CONFIGS, variants=MEMORY_VARIANTS, log=print) -> list:
    """One row (dict) per config x variant; ``log`` gets a line as each is compiled."""
    from pfjax.configs import get_config

    rows = []
    for label, name in configs:
        for vlabel, over in variants:
            full = name + ((":" if ":" not in name else ",") + over if over else "")
            row = dict(config=label, variant=vlabel, config_string=full, **step_memory(get_config(full)))
            rows.append(row)
            log(format_row(row))
    return rows


def format_row(r: dict) -> str:
    return (f"| {r['config']} | {r['variant']} | {r['arguments_gib']:.2f} | {r['temp_gib']:.2f} | "
            f"{r['peak_gib']:.2f} | {r['flops'] / 1e12:.2f} | {r['compile_s']:.0f} |")


TABLE_HEADER = ("| config (one clip per device) | variant | arguments GiB | temporaries GiB | peak GiB | TFLOP/step | "
                "compile s |\n|---|---|---|---|---|---|---|")
