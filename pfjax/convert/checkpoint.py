"""Read / write a released-style checkpoint as a dict of NumPy arrays.

``.pth`` / ``.pt`` / ``.bin`` / ``.ckpt`` go through PyTorch (an optional extra: ``pip install -e '.[convert]'``),
imported here only; ``.npz`` (one array per key) needs nothing. An mmcv / mmdet3d checkpoint holds its
weights under ``state_dict`` (or ``model``); a bare state_dict is accepted too; a ``module.`` prefix on
every key (a DistributedDataParallel save) is dropped.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pfjax.errors import DatasetError

TORCH_SUFFIXES = (".pth", ".pt", ".bin", ".ckpt")
INSTALL = "pip install -e '.[convert]' (or pip install torch)"


def _torch(path):
    try:
        import torch
    except ImportError:
        raise DatasetError(f"reading a PyTorch checkpoint needs PyTorch: {INSTALL}", file=str(path)) from None
    return torch


def read_state_dict(path, trust_pickle: bool = False) -> dict:
    """``path`` -> {key: NumPy array} (floating tensors as float32)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError("checkpoint not found", file=str(path))
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                raw = {k: z[k] for k in z.files}
        except Exception as e:  # noqa: BLE001 - zipfile / numpy raise several types for a bad file
            raise DatasetError(f"not a readable .npz checkpoint ({type(e).__name__})", file=str(path)) from None
        return _unwrap(raw, path)
    if path.suffix not in TORCH_SUFFIXES:
        raise DatasetError(f"unknown checkpoint type {path.suffix!r} (use {', '.join(TORCH_SUFFIXES)} or .npz)", file=str(path))
    torch = _torch(path)
    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=not trust_pickle)
    except Exception as e:  # noqa: BLE001 - torch.load raises many types (pickle, zip, unsafe global)
        first = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
        more = "" if trust_pickle else " (a checkpoint whose metadata holds arbitrary objects needs --trust-pickle, " \
                                       "which runs its pickled code: only for files you trust)"
        raise DatasetError(f"cannot read PyTorch checkpoint: {first}{more}", file=str(path)) from None
    return _unwrap(obj, path, torch)


def _unwrap(obj, path, torch=None) -> dict:
    if isinstance(obj, dict):
        for key in ("state_dict", "model"):
            if isinstance(obj.get(key), dict):
                obj = obj[key]
                break
    if not isinstance(obj, dict) or not obj:
        raise DatasetError("checkpoint holds no state_dict (a dict of tensors under 'state_dict', 'model' or at the top)",
                           file=str(path))
    out = {}
    for k, v in obj.items():
        if torch is not None and isinstance(v, torch.Tensor):
            v = v.detach().cpu()
            v = (v.float() if v.is_floating_point() else v).numpy()
        if not isinstance(v, np.ndarray):
            raise DatasetError(f"checkpoint entry {k} is not a tensor ({type(v).__name__})", file=str(path), field=str(k))
        out[str(k)] = v
    if all(k.startswith("module.") for k in out):
        out = {k[len("module."):]: v for k, v in out.items()}
    return out


def write_state_dict(state_dict: dict, path, meta: dict | None = None):
    """{key: array} -> ``path``: ``.npz``, or a PyTorch file {'meta': meta, 'state_dict': tensors} (mmcv's layout)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        np.savez(path, **state_dict)
        return
    if path.suffix not in TORCH_SUFFIXES:
        raise DatasetError(f"unknown checkpoint type {path.suffix!r} (use {', '.join(TORCH_SUFFIXES)} or .npz)", file=str(path))
    torch = _torch(path)
    sd = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in state_dict.items()}
    torch.save({"meta": dict(meta or {}), "state_dict": sd}, str(path))
