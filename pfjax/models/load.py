"""Find a model and read its parameters: the one place pfjax loads a model.

    from pfjax.models.load import load_model
    model = load_model()                          # the shipped model (or $PFJAX_MODEL_DIR)
    model = load_model("runs/f3")                 # an orbax training workdir / checkpoint
    model = load_model("models/m", "f3:max_age=3")
    model.cfg, model.params

Where the model comes from: ``checkpoint`` when given (a shipped-format folder with
config.json + params.msgpack, or an orbax training workdir, its checkpoints/ or one step
directory), else ``$PFJAX_MODEL_DIR`` when set, else the model shipped in the package
(``pfjax/assets/model``). The config is ``config`` when given (a ``Config`` or a name), else the one
the model records (shipped config.json ``config``; a training workdir's config.json records the
whole config, which is used as is, overrides included); a ``config`` starting with ``:``
(``":max_age=3"``) applies overrides to the recorded one. ``load_params`` reads the parameters of
any of these into a given tree (``pfjax train --init`` too).
"""
from __future__ import annotations

import dataclasses
import json
import os
import warnings
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from pfjax.errors import DatasetError
from pfjax.models.export import tree_mismatch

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


def resolve_config(config, recorded=None, where="--config"):
    """The config to run: ``config`` (a ``Config``, a name with overrides, or ``":field=value"``: overrides of
    ``recorded``; None: ``recorded`` itself). ``recorded`` is a Config, a name (overrides allowed) or None
    (cpu_default). An unknown name or field is a DatasetError naming ``where``."""
    from pfjax.configs import Config, apply_overrides, get_config

    if isinstance(config, Config):
        return config
    try:
        if config is not None and not config.startswith(":"):
            return get_config(config)
        base = recorded if isinstance(recorded, Config) else get_config(recorded or "cpu_default")
        return apply_overrides(base, (config or ":")[1:].strip(","))
    except (KeyError, TypeError, ValueError) as e:
        shown = config if config and not config.startswith(":") else f"{getattr(recorded, 'name', recorded)}{config or ''}"
        raise DatasetError(f"unusable config {shown!r}: {e.args[0] if e.args else e}", file=str(where),
                           field="config", value=shown) from None


def abstract_params(cfg):
    """The parameter tree of ``cfg`` as shapes (no compute)."""
    from pfjax import models

    return jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))


def load_shipped(path, config=None) -> Model:
    """A shipped-format folder (config.json + params.msgpack) -> Model."""
    from pfjax.models.export import load_model_dir, read_model_info

    path = Path(path)
    info = read_model_info(path)
    cfg = resolve_config(config, info["config"], path / "config.json")
    return Model(cfg, load_model_dir(path, abstract_params(cfg), extra_ok=True), f"shipped model {path} (config {cfg.name})",
                 info)


def load_model(checkpoint=None, config=None, *, init: str | None = None, seed: int = 0) -> Model:
    """The model to track with; see the module docstring. ``init="random"``: random parameters of
    ``config`` (default cpu_default). A training checkpoint or shipped model may hold more than ``config``
    needs (e.g. a motion head that ``prediction=False`` does not run): those arrays are left out. Raises NoModelError
    when nothing is shipped and nothing named, DatasetError for a missing / incompatible checkpoint."""
    from pfjax.models.export import is_model_dir

    if init == "random" and checkpoint is not None:
        raise DatasetError("--init random and --checkpoint exclude each other", field="checkpoint", value=str(checkpoint))
    if init == "random":
        from pfjax import models

        cfg = resolve_config(config)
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
    cfg = resolve_config(config, recorded_config(path), path)
    return Model(cfg, load_params(path, abstract_params(cfg), extra_ok=True), f"checkpoint {path} (config {cfg.name})", {})


def params_dir(path: Path) -> Path:
    """A workdir, a checkpoints directory or one step directory -> its ``params`` item. From a workdir the
    newest step whose files match their checksums (pfjax.integrity) is taken, a warning naming each
    newer corrupt one; a corrupt step named itself raises CheckpointError."""
    from pfjax.integrity import CheckpointError, corruption

    path = Path(path)
    for root in (path / "checkpoints", path):
        if root.is_dir():
            steps = sorted((int(p.name) for p in root.iterdir() if p.is_dir() and p.name.isdigit()), reverse=True)
            for step in steps:
                reason = corruption(root / str(step))
                if reason is None:
                    return root / str(step) / "params"
                warnings.warn(f"checkpoint {root / str(step)} is corrupt ({reason}); skipped")
            if steps:
                raise CheckpointError("no intact checkpoint (every step is corrupt)", file=str(root))
    if (path / "params").is_dir():
        reason = corruption(path)
        if reason is not None:
            raise CheckpointError(f"checkpoint corrupt ({reason})", file=str(path))
        return path / "params"
    raise DatasetError("no checkpoint found", file=str(path))


def _stored_params(path):
    """A parameter source -> (its leaves' shapes by key path, a function reading it as a nested dict).
    The source is an orbax run (workdir, checkpoints directory or step) or a shipped model
    directory (``params.msgpack`` + ``config.json``, e.g. ``pfjax/assets/model``)."""
    from pfjax.models.export import PARAMS_FILE, is_model_dir, param_shapes, read_params_tree

    if is_model_dir(path):
        raw = read_params_tree(path)
        return param_shapes(raw), lambda: raw, Path(path) / PARAMS_FILE
    pdir = params_dir(Path(path).absolute())   # (orbax reads a relative path as an empty checkpoint)
    try:
        meta = ocp.StandardCheckpointer().metadata(pdir)
        meta = getattr(meta, "item_metadata", meta)
        meta = getattr(meta, "tree", meta)
    except Exception as e:  # noqa: BLE001 - orbax raises many types for a non-checkpoint
        raise DatasetError(f"unreadable checkpoint ({type(e).__name__})", file=str(pdir)) from None
    shapes = {jax.tree_util.keystr(k): tuple(getattr(v, "shape", ()) or ()) for k, v in
              jax.tree_util.tree_leaves_with_path(meta)}
    # read as host NumPy whatever process count / devices wrote it (each process reads it all)
    target = jax.tree.map(lambda v: np.zeros(v.shape, v.dtype), meta)

    def read():
        try:
            return ocp.StandardCheckpointer().restore(pdir, target)
        except Exception as e:  # noqa: BLE001 - the tree matched its metadata: its files are damaged
            from pfjax.integrity import CheckpointError, cause
            raise CheckpointError(f"checkpoint corrupt (arrays unreadable: {cause(e)})", file=str(pdir)) from None
    return shapes, read, pdir


def load_params(path, abstract, *, fill=None, log=None, extra_ok=False):
    """Params of a run or a shipped model (e.g. the f1 detector for f3) -> pytree like ``abstract``.

    By default the source must hold exactly this tree. With ``extra_ok`` it may hold more: arrays only
    the source has are left out (a module this config switches off). With ``fill`` (freshly initialised
    params of this model, or a function returning them, called only when the trees differ) it may hold a
    sub- or super-set: arrays both have are read, arrays only this model has come from ``fill`` (e.g. a
    head the f1 run did not have), arrays only the source has are left out; ``log`` gets one line saying
    which. A shape that differs raises DatasetError (one line) either way."""
    from flax.traverse_util import flatten_dict, unflatten_dict

    from pfjax.models.export import param_shapes

    got, read, where = _stored_params(path)
    want = param_shapes(abstract)
    what = tree_mismatch(want, got)
    common = want.keys() & got.keys()
    differ = any(want[k] != got[k] for k in common)
    superset = what is not None and extra_ok and not differ and want.keys() <= got.keys()
    if what is not None and not superset and (fill is None or differ or not common):
        raise DatasetError(f"checkpoint incompatible with this model config ({what})", file=str(where))
    stored = flatten_dict(read())
    base = flatten_dict(abstract if what is None or superset else jax.device_get(fill() if callable(fill) else fill))
    out = {k: np.asarray(stored[k] if k in stored else v, dtype=v.dtype) for k, v in base.items()}
    if what is not None and log is not None:
        new, unused = sorted(want.keys() - got.keys()), sorted(got.keys() - want.keys())
        log(f"{where}: {len(common)} arrays read"
            + (f", {len(new)} freshly initialised (e.g. {new[0]})" if new else "")
            + (f", {len(unused)} of the checkpoint unused (e.g. {unused[0]})" if unused else ""))
    return unflatten_dict(out)
