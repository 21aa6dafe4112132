"""The stage-f1 detector alone: every frame decoded from an EMPTY tracker state (docs/METHOD.md §6.8 f1).

    from pfjax import tracker
    outputs = tracker.detect_sequence(params, cfg, frames)        # [T, K_det, ...] (jit(lax.scan))
    sub = pfjax.eval.export.detection_submission([scene], [outputs])

Each frame runs ``models.frame_forward(params, cfg, init_state(cfg), frame, train=False)``: no
track queries (every slot dead and masked), so only the M fresh detection queries carry
anything, exactly as stage f1 trains. Their refined outputs, top ``k_det`` by score over all 10
detection classes, come out in the tracker's fixed-shape output format (INTERFACES.md "Tracker
outputs"): ``boxes [K,10]`` box code, ``scores``, ``labels`` (argmax class), ``ids`` (all -1),
``forecast [K, fut_len, 2]`` (the motion head's future centres, as ``emit``), ``valid`` (False too for
a box ``circle_nms`` drops, with ``tracker.nms_radius``). With
``k_det > M`` the tail is padding (``valid`` False). Frames are independent: ``prev2cur`` and
``timestamp`` are not read (an empty state has nothing to propagate), so the order of the frames
does not matter and any batch of frames (one scene or several) can go in one call.

``lax.scan`` over the frames (default: one frame's activations live at a time) and ``vmap`` (one
batched forward, ``mode="vmap"``) ran within noise of each other on ``cpu_default`` (2-core CPU
shared with a training run; T=4: 0.23 vs 0.25 s/frame, T=8: 0.11-0.20 vs 0.09-0.14 s/frame over
two runs); scan keeps memory flat in T.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from pfjax.models.pftrack import frame_forward
from pfjax.tracker.life_cycle import _fill
from pfjax.tracker.nms import circle_nms
from pfjax.tracker.state import init_state

K_DET = 300


def select(cfg, out, k_det: int = K_DET) -> dict:
    """FrameOutputs of one frame -> the fresh queries' top ``k_det`` detections (fixed shape)."""
    M = cfg.model.num_queries
    scores = out.scores[:M]
    n = min(k_det, M)
    top, idx = jax.lax.top_k(scores, n)
    boxes = out.refined_boxes[:M][idx]
    forecast = boxes[:, None, 0:2] + jnp.cumsum(out.motion[:M][idx], axis=1)
    valid = jnp.isfinite(top) & jnp.all(jnp.isfinite(boxes), axis=-1)
    labels = out.labels[:M][idx]
    if cfg.tracker.nms_radius:
        valid = circle_nms(boxes[:, :2], labels, valid, cfg.tracker.nms_radius)
    det = dict(boxes=boxes, scores=top, labels=labels,
               ids=jnp.full((n,), -1, jnp.int32), forecast=forecast, valid=valid)
    if n < k_det:
        pad = k_det - n
        det = {k: jnp.concatenate([v, jnp.broadcast_to(_fill(v), (pad,) + v.shape[1:])], 0) for k, v in det.items()}
    return det


def detect_frame(params, cfg, frame, k_det: int = K_DET) -> dict:
    """One frame (``SceneData.frames()[t]``) -> detections dict [k_det, ...]."""
    out, _ = frame_forward(params, cfg, init_state(cfg), frame, train=False)
    return select(cfg, out, k_det)


def _detect(params, cfg, frames, k_det, mode):
    f = functools.partial(detect_frame, params, cfg, k_det=k_det)
    if mode == "vmap":
        return jax.vmap(f)(frames)
    return jax.lax.scan(lambda c, fr: (c, f(fr)), None, frames)[1]


@functools.partial(jax.jit, static_argnums=(1, 3, 4))
def _detect_jit(params, cfg, frames, k_det, mode):
    return _detect(params, cfg, frames, k_det, mode)


def detect_sequence(params, cfg, frames, k_det: int = K_DET, mode: str = "scan") -> dict:
    """Frames [T, ...] (``SceneData.frames()``, any T) -> detections dict of [T, k_det, ...].

    ``mode``: ``"scan"`` (jit of a ``lax.scan``, default) or ``"vmap"`` (all frames batched).
    Compiles once per (T, k_det, mode): pad T to a bucket to share compiles across scenes.
    """
    if mode not in ("scan", "vmap"):
        raise ValueError(f"mode must be 'scan' or 'vmap', not {mode!r}")
    frames = {k: frames[k] for k in ("images", "lidar2img", "ground") if k in frames}   # nothing else is read
    return _detect_jit(params, cfg, frames, k_det, mode)
