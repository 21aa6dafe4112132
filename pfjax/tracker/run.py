"""Find a model and run it over scenes: shared by ``pfjax track`` and ``pfjax demo``.

    from pfjax.tracker.run import load_model, run_scene
    model = load_model()                          # the shipped model (or $PFJAX_MODEL_DIR)
    model = load_model("runs/f3")                 # an orbax training workdir / checkpoint
    model = load_model("/tmp/shipped", "f3:max_age=3")
    outputs, overflow = run_scene(model.params, model.cfg, scene.frames())

Where the model comes from: ``checkpoint`` when given (a shipped-format folder with
config.json + params.msgpack, or an orbax training workdir, its checkpoints/ or one step
directory), else ``$PFJAX_MODEL_DIR`` when set, else the model shipped in the package
(``pfjax/assets/model``). The config is ``config`` when given, else the name the model records
(shipped config.json ``config``; a training workdir's config.json records the whole config, which
is used as is, overrides included); a ``config`` starting with ``:`` (``":max_age=3"``) applies
overrides to the recorded one.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from pfjax.errors import DatasetError

SHIPPED = Path(__file__).resolve().parent.parent / "assets" / "model"
ENV = "PFJAX_MODEL_DIR"


class NoModelError(DatasetError):
    """No model is shipped and none was named (exit 2, like every DatasetError)."""


@dataclasses.dataclass
class Model:
    cfg: object            # pfjax.configs.Config
    params: object         # params pytree (NumPy leaves)
    source: str            # where it came from, for messages
    info: dict             # shipped config.json (provenance), or {} for orbax / random


def model_dir() -> Path:
    """The default shipped-format folder: ``$PFJAX_MODEL_DIR`` or the package's ``assets/model``."""
    env = os.environ.get(ENV)
    return Path(env) if env else SHIPPED


def recorded_config(path: Path):
    """What an orbax checkpoint records of its config: the full Config when the workdir's
    config.json holds one (exactly what trained, overrides included), else a name, else None."""
    from pfjax.configs import config_from_dict

    path = Path(path)
    for cand in [path / "config.json", path.parent / "config.json", path.parent.parent / "config.json"]:
        if cand.is_file():
            try:
                d = json.loads(cand.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if not isinstance(d, dict):
                continue
            if isinstance(d.get("config"), dict) and {"model", "tracker", "train"} <= d["config"].keys():
                try:
                    return config_from_dict(d["config"])
                except (KeyError, TypeError) as e:
                    raise DatasetError(f"unreadable recorded config: {e.args[0] if e.args else e}",
                                       file=str(cand), field="config") from None
            for key in ("config_name", "name", "config"):
                if isinstance(d.get(key), str):
                    return d[key]
    for meta in sorted(path.glob("**/meta/*")):
        try:
            d = json.loads(meta.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue
        if isinstance(d, dict) and isinstance(d.get("config") or d.get("config_name"), str):
            return d.get("config") or d.get("config_name")
    return None


def _config(name: str, recorded, where):
    """``name`` (None: the recorded config; ``":field=value"``: overrides on the recorded one).
    ``recorded`` is a Config, a config name (possibly with overrides) or None (cpu_default)."""
    from pfjax.configs import Config, apply_overrides, get_config

    try:
        if name is not None and not name.startswith(":"):
            return get_config(name)
        base = recorded if isinstance(recorded, Config) else get_config(recorded or "cpu_default")
        return apply_overrides(base, (name or ":")[1:].strip(","))
    except (KeyError, TypeError, ValueError) as e:
        shown = name if name and not name.startswith(":") else f"{getattr(recorded, 'name', recorded)}{name or ''}"
        raise DatasetError(f"unusable config {shown!r}: {e.args[0] if e.args else e}", file=str(where),
                           field="config", value=shown) from None


def _abstract(cfg):
    import jax

    from pfjax import models

    return jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))


def load_shipped(path, config: str | None = None) -> Model:
    """A shipped-format folder (config.json + params.msgpack) -> Model."""
    from pfjax.models.export import load_model_dir, read_model_info

    path = Path(path)
    info = read_model_info(path)
    cfg = _config(config, info["config"], path / "config.json")
    return Model(cfg, load_model_dir(path, _abstract(cfg)), f"shipped model {path} (config {cfg.name})", info)


def load_model(checkpoint=None, config: str | None = None, *, init: str | None = None, seed: int = 0) -> Model:
    """The model to track with; see the module docstring. ``init="random"``: random parameters of
    ``config`` (default cpu_default). Raises NoModelError when nothing is shipped and nothing named,
    DatasetError for a missing / incompatible checkpoint."""
    from pfjax.models.export import is_model_dir

    if init == "random" and checkpoint is not None:
        raise DatasetError("--init random and --checkpoint exclude each other", field="checkpoint", value=str(checkpoint))
    if init == "random":
        import jax

        from pfjax import models
        cfg = _config(config, None, "--config")
        return Model(cfg, models.init(jax.random.PRNGKey(seed), cfg), f"random init (config {cfg.name}, seed {seed})", {})
    if checkpoint is None:
        path = model_dir()
        if not is_model_dir(path):
            if os.environ.get(ENV):
                raise NoModelError(f"no shipped model in ${ENV} (needs config.json and params.msgpack)", file=str(path))
            raise NoModelError(f"no shipped model (nothing in {path}); pass --checkpoint WORKDIR, "
                               "set $PFJAX_MODEL_DIR, or use --config NAME --init random")
        return load_shipped(path, config)
    path = Path(checkpoint)
    if not path.exists():
        raise DatasetError("checkpoint not found", file=str(path))
    if is_model_dir(path):
        return load_shipped(path, config)
    from pfjax.train.checkpoint import load_params

    cfg = _config(config, recorded_config(path), path)
    return Model(cfg, load_params(path, _abstract(cfg)), f"checkpoint {path} (config {cfg.name})", {})


def loader_config(cfg, **kw):
    """The loader settings the tracker expects for ``cfg`` (its cameras and image size)."""
    from pfjax.classes import CAMERAS
    from pfjax.data import LoaderConfig

    return LoaderConfig(final_size=tuple(cfg.model.image_size), cameras=tuple(CAMERAS[: cfg.model.num_cameras]), **kw)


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


def detect_scene(params, cfg, frames, bucket=8, on_frames=None):
    """One scene through the f1 detector alone (``tracker.detect_sequence``) -> detections dict of
    NumPy [T, K_det, ...], in chunks of ``bucket`` frames (frames are independent; one compile for
    all scenes), ``on_frames(n)`` after each chunk."""
    import jax
    import numpy as np

    from pfjax import tracker

    T = int(frames["images"].shape[0])
    parts = []
    for n, chunk in _chunks({k: frames[k] for k in ("images", "lidar2img")}, bucket):
        parts.append({k: np.asarray(v) for k, v in jax.device_get(tracker.detect_sequence(params, cfg, chunk)).items()})
        if on_frames is not None:
            on_frames(n)
    return {k: np.concatenate([p[k] for p in parts], 0)[:T] for k in parts[0]}
