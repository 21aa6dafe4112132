"""The shipped model format: a folder with ``config.json`` and ``params.msgpack``.

    from pfjax.models.export import save_model, load_model_dir, read_model_info
    save_model(params, "f3", "pfjax/assets/model", info={"steps": 500, ...})
    info = read_model_info("pfjax/assets/model")            # config.json as a dict
    cfg = get_config(info["config"])
    params = load_model_dir("pfjax/assets/model", jax.eval_shape(lambda r: models.init(r, cfg), key))

``params.msgpack`` is ``flax.serialization.to_bytes`` of the params pytree with every floating
leaf cast to float32 (no orbax, no optimiser state). ``config.json`` holds ``format``
(``pfjax-model-1``), ``config`` (a ``pfjax.configs.get_config`` name, overrides allowed, e.g.
``"f3"``), ``param_count``, ``params_bytes``, ``params_sha256``, ``created`` and whatever
provenance the caller passes in ``info`` (training commands, steps, world, note).
"""
from __future__ import annotations

import datetime
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from pfjax.errors import DatasetError

FORMAT = "pfjax-model-1"
CONFIG_FILE = "config.json"
PARAMS_FILE = "params.msgpack"


def tree_mismatch(want: dict, got: dict):
    """{param path: shape} of the model vs of a file -> the first difference in words, or None."""
    if want == got:
        return None
    missing = sorted(set(want) - set(got))
    bad = sorted(k for k in set(want) & set(got) if want[k] != got[k])
    return (f"parameter {missing[0]} missing" if missing else
            f"parameter {bad[0]} has shape {got[bad[0]]}, model needs {want[bad[0]]}" if bad else
            f"unexpected parameter {sorted(set(got) - set(want))[0]}")


def is_model_dir(path) -> bool:
    """True when ``path`` is a folder holding the shipped format (both files)."""
    path = Path(path)
    return (path / CONFIG_FILE).is_file() and (path / PARAMS_FILE).is_file()


def _float32(tree):
    import jax

    def cast(x):
        x = np.asarray(x)
        return x.astype(np.float32) if np.issubdtype(x.dtype, np.floating) else x
    return jax.tree.map(cast, tree)


def _write_atomic(path: Path, data: bytes):
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_model(params, cfg_name: str, out_dir, info: dict | None = None) -> dict:
    """Write ``out_dir/params.msgpack`` and ``out_dir/config.json``; returns the config.json dict."""
    import jax
    from flax import serialization

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params = _float32(jax.device_get(params))
    data = serialization.to_bytes(params)
    meta = dict(format=FORMAT, config=str(cfg_name),
                param_count=int(sum(np.size(x) for x in jax.tree.leaves(params))),
                params_bytes=len(data), params_sha256=hashlib.sha256(data).hexdigest(), dtype="float32",
                created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
    meta.update(info or {})
    _write_atomic(out_dir / PARAMS_FILE, data)
    _write_atomic(out_dir / CONFIG_FILE, (json.dumps(meta, indent=1) + "\n").encode())
    return meta


def read_model_info(path) -> dict:
    """The shipped model's ``config.json`` (DatasetError when missing or unreadable)."""
    f = Path(path) / CONFIG_FILE
    try:
        meta = json.loads(f.read_text())
    except OSError as e:
        raise DatasetError(f"cannot read shipped model config: {e.strerror}", file=str(f)) from None
    except json.JSONDecodeError as e:
        raise DatasetError(f"shipped model config is not valid JSON: {e}", file=str(f)) from None
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), str):
        raise DatasetError("shipped model config needs a 'config' name (e.g. \"f3\")", file=str(f), field="config",
                           value=meta.get("config") if isinstance(meta, dict) else meta)
    return meta


def param_shapes(tree) -> dict:
    import jax

    return {jax.tree_util.keystr(k): tuple(np.shape(v)) for k, v in jax.tree_util.tree_leaves_with_path(tree)}


def read_params_tree(path) -> dict:
    """``path/params.msgpack`` -> its nested dict of NumPy arrays, as stored (one-line DatasetError
    naming the file when it is missing or not a msgpack params tree)."""
    from flax import serialization

    f = Path(path) / PARAMS_FILE
    try:
        return serialization.msgpack_restore(f.read_bytes())
    except OSError as e:
        raise DatasetError(f"cannot read shipped model params: {e.strerror}", file=str(f)) from None
    except Exception as e:  # noqa: BLE001 - msgpack raises several types for a corrupt file
        raise DatasetError(f"shipped model params are not a msgpack params tree ({type(e).__name__})",
                           file=str(f)) from None


def load_model_dir(path, abstract_params, *, extra_ok=False):
    """``path/params.msgpack`` -> NumPy params pytree with the structure of ``abstract_params``
    (e.g. ``jax.eval_shape`` of ``models.init``). A missing, unexpected or differently shaped
    parameter raises a one-line DatasetError naming the file and the parameter; with ``extra_ok``
    arrays only the file has are left out (a module the config switches off, e.g. the motion head
    under ``prediction=False``)."""
    import jax
    from flax import serialization
    from flax.traverse_util import flatten_dict, unflatten_dict

    f = Path(path) / PARAMS_FILE
    raw = read_params_tree(path)
    want_tree = serialization.to_state_dict(abstract_params)
    if extra_ok:
        wanted = flatten_dict(want_tree).keys()
        raw = unflatten_dict({k: v for k, v in flatten_dict(raw).items() if k in wanted})
    want, got = param_shapes(want_tree), param_shapes(raw)
    what = tree_mismatch(want, got)
    if what:
        raise DatasetError(f"shipped model incompatible with this model config ({what})", file=str(f))
    dtypes = {jax.tree_util.keystr(k): np.dtype(v.dtype) for k, v in jax.tree_util.tree_leaves_with_path(want_tree)}
    raw = jax.tree_util.tree_map_with_path(
        lambda k, v: np.asarray(v, dtype=dtypes[jax.tree_util.keystr(k)]), raw)
    return serialization.from_state_dict(abstract_params, raw)
