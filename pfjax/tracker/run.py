"""Run a model over scenes: shared by ``pfjax track``, ``pfjax demo`` and the experiments.

    from pfjax.models.load import load_model
    from pfjax.tracker.run import run_scene
    model = load_model()                          # pfjax.models.load: where models come from
    outputs, overflow = run_scene(model.params, model.cfg, scene.frames())
"""
from __future__ import annotations


def overflow_warning(scenes: int, num_slots: int) -> str:
    """What the slot-overflow flag of ``run_scene`` means, for the user who sees it."""
    return (f"{scenes} scene(s) had more births than free track slots (num_slots={num_slots}): in some frame the model "
            f"wanted to start more new tracks than there were free slots, and the lowest-scoring candidates were not "
            f"started (living tracks are unaffected). A detector that fires on much of the background does this; "
            f"to keep them, give more slots (--config NAME:num_slots=N) or start fewer (a higher record_threshold)")


def _chunks(frames, bucket: int):
    """(number of real frames, frames) per chunk of ``bucket`` frames; the last chunk is padded by
    repeating the scene's last frame, so every chunk has one shape (one compile for all scenes)."""
    import numpy as np

    T = int(frames["images"].shape[0])
    for s in range(0, T, bucket):
        n = min(bucket, T - s)
        chunk = {k: np.asarray(v[s:s + n]) for k, v in frames.items()}
        if n < bucket:
            chunk = {k: np.concatenate([v, np.repeat(v[-1:], bucket - n, 0)], 0) for k, v in chunk.items()}
        yield n, chunk


def run_scene(params, cfg, frames, mode="scan", bucket=8, on_frames=None):
    """One scene -> (outputs dict of NumPy [T, K_out, ...], overflow flag).

    ``scan``: jitted ``lax.scan`` over chunks of ``bucket`` frames, the tracker state carried from
    chunk to chunk (the same frames in the same order as one scan over the scene; the last chunk
    padded by repeating the last frame, which is causal, so earlier outputs are unchanged): every
    scene shares one compiled scan, and ``on_frames(n)`` is called after each chunk with the
    number of the scene's frames it tracked (progress). ``loop``: the per-frame Python loop,
    ``on_frames(1)`` after each frame."""
    import jax
    import numpy as np

    from pfjax import tracker

    T = int(frames["images"].shape[0])
    report = on_frames or (lambda n: None)
    state, parts = tracker.init_state(cfg), []
    if mode == "loop":
        for t in range(T):
            state, out = tracker.track_loop(params, cfg, {k: v[t:t + 1] for k, v in frames.items()}, state=state)
            parts.append(out)
            report(1)
    else:
        for n, chunk in _chunks(frames, bucket):
            state, out = tracker.track_sequence(params, cfg, chunk, state=state)
            parts.append({k: np.asarray(v) for k, v in jax.device_get(out).items()})
            report(n)
    return {k: np.concatenate([p[k] for p in parts], 0)[:T] for k in parts[0]}, bool(state.overflow)


def detect_scene(params, cfg, frames, bucket=8, on_frames=None, k_det=None):
    """One scene through the f1 detector alone (``tracker.detect_sequence``) -> detections dict of
    NumPy [T, K_det, ...], in chunks of ``bucket`` frames (frames are independent; one compile for
    all scenes), ``on_frames(n)`` after each chunk; ``k_det`` boxes per frame (None: detect's K_DET)."""
    import jax
    import numpy as np

    from pfjax import tracker
    from pfjax.tracker.detect import K_DET

    T = int(frames["images"].shape[0])
    parts = []
    for n, chunk in _chunks({k: frames[k] for k in ("images", "lidar2img", "ground") if k in frames}, bucket):
        det = tracker.detect_sequence(params, cfg, chunk, k_det=K_DET if k_det is None else k_det)
        parts.append({k: np.asarray(v) for k, v in jax.device_get(det).items()})
        if on_frames is not None:
            on_frames(n)
    return {k: np.concatenate([p[k] for p in parts], 0)[:T] for k in parts[0]}
