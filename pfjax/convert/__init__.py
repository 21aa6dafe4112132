"""Load the released PF-Track PyTorch checkpoints into pfjax (docs/CONVERT.md).

    from pfjax.convert import convert, export, expected_keys
    params, table = convert(state_dict, get_config("paper_s"), "f3")    # dict of NumPy arrays -> params
    state_dict = export(params, get_config("paper_s"), "f3")            # the reverse

Strict: every checkpoint key is used exactly once (the released heads' per-layer copies must be equal
copies), every pfjax parameter is filled, every shape is equal; otherwise a one-line DatasetError names
the first key or shape that does not fit. Only pfjax.convert.checkpoint imports torch (to read / write
``.pth``); the mapping works on plain dicts of NumPy arrays.
"""
from __future__ import annotations

import numpy as np

from pfjax.convert.mapping import STAGES, Rule, rules, to_pfjax, to_torch, torch_shapes
from pfjax.errors import DatasetError

# pfjax top-level module -> the block of the report (the paper's components).
BLOCKS = {"backbone": "backbone (VoVNetV2-99)", "input_proj": "PETR head: input projection",
          "position_embedding": "PETR head: 3-D position embedding", "multiview_embedding": "PETR head: 3-D position embedding",
          "decoder": "PETR decoder", "cls_head": "heads (cls + reg, shared by all layers)",
          "reg_head": "heads (cls + reg, shared by all layers)", "query_pe": "queries (reference points, features, embedding MLP)",
          "det_ref": "queries (reference points, features, embedding MLP)", "det_feat": "queries (reference points, features, embedding MLP)",
          "cross_frame_attention": "past reasoning: cross-frame", "cross_object_attention": "past reasoning: cross-object",
          "track_refinement": "past reasoning: track refinement", "time_pe": "time embedding (past + future)",
          "motion_head": "future reasoning: motion head"}
NECK = ("lateral4", "lateral5", "fpn_out")


def _flat_shapes(tree) -> dict:
    from flax.traverse_util import flatten_dict
    return {k: tuple(v.shape) for k, v in flatten_dict(_plain(tree)).items()}


def _plain(tree):
    from flax.core import unfreeze
    return unfreeze(tree) if hasattr(tree, "unfreeze") else tree


def block_of(path: tuple) -> str:
    if path[0] == "backbone":
        return "neck (FPN C4 + C5)" if path[1] in NECK else "backbone (VoVNetV2-99)"
    return BLOCKS.get(path[0], path[0])


def layout(cfg, stage: str, abstract=None):
    """[(rule, [(torch key, expected shape), ...including tied copies])] for ``cfg`` and ``stage``."""
    if abstract is None:
        from pfjax.models.load import abstract_params
        abstract = abstract_params(cfg)
    shapes = _flat_shapes(abstract)
    out = []
    for r in rules(cfg, stage):
        want = torch_shapes(r, shapes)
        keys = [(k, s) for k, s in zip(r.keys(), want)]
        for t in r.ties:
            keys += [(k, s) for k, s in zip(r.keys(t), want)]
        out.append((r, keys))
    return out, shapes


def expected_keys(cfg, stage: str = "f3", abstract=None) -> dict:
    """{torch key: shape} of the released ``stage`` checkpoint with ``cfg``'s sizes."""
    rows, _ = layout(cfg, stage, abstract)
    return {k: tuple(s) for _, keys in rows for k, s in keys}


def detect_stage(state_dict) -> str:
    """f3 when the checkpoint has the tracker's modules (STReasoner.*, query_feat_embedding), else f1."""
    return "f3" if any(k.startswith("STReasoner.") or k == "query_feat_embedding.weight" for k in state_dict) else "f1"


def convert(state_dict: dict, cfg, stage: str = "f3", abstract=None, source=None):
    """Released ``state_dict`` {key: array} -> (pfjax params (nested dict of float32 NumPy), report rows
    [(torch key, shape, pfjax path(s) or note)]). ``source`` names the file in errors."""
    from flax.traverse_util import unflatten_dict

    rows, shapes = layout(cfg, stage, abstract)
    need = [(k, s) for _, keys in rows for k, s in keys]
    names = {k for k, _ in need}
    hint = " (a stage f1 checkpoint? use --stage f1)" if stage == "f3" and detect_stage(state_dict) == "f1" else ""
    for k, _ in need:
        if k not in state_dict:
            raise DatasetError(f"checkpoint has no key {k} (the released {stage} model with config {cfg.name} has it){hint}",
                               file=source, field=k)
    for k in state_dict:
        if k not in names:
            raise DatasetError(f"checkpoint key {k} is not part of the released {stage} model with config {cfg.name}",
                               file=source, field=k, value=tuple(np.shape(state_dict[k])))
    for k, s in need:
        got = tuple(np.shape(state_dict[k]))
        if got != tuple(s):
            raise DatasetError(f"checkpoint key {k} has shape {got}, config {cfg.name} needs {tuple(s)}", file=source, field=k)
    flat, table = {}, []
    for r, keys in rows:
        arrays = [state_dict[k] for k in r.keys()]
        for t in r.ties:
            for k0, k in zip(r.keys(), r.keys(t)):
                if not np.array_equal(np.asarray(state_dict[k]), np.asarray(state_dict[k0])):
                    raise DatasetError(f"checkpoint key {k} differs from {k0} (the released heads are one module "
                                       "shared by every decoder layer)", file=source, field=k)
        for p, v in zip(r.targets(), to_pfjax(r, arrays, shapes)):
            if p in flat:
                raise DatasetError(f"pfjax parameter {'/'.join(p)} filled twice (mapping bug)", field="/".join(p))
            if tuple(v.shape) != shapes[p]:
                raise DatasetError(f"pfjax parameter {'/'.join(p)} would get shape {v.shape}, needs {shapes[p]}",
                                   file=source, field="/".join(p))
            flat[p] = v
        table += _table_rows(r, keys)
    missing = sorted(set(shapes) - set(flat))
    if missing:
        raise DatasetError(f"pfjax parameter {'/'.join(missing[0])} has no checkpoint key (config {cfg.name}, stage {stage})",
                           field="/".join(missing[0]))
    return unflatten_dict(flat), table


def _table_rows(r: Rule, keys):
    what = {"const": "(loss constant, not a model parameter: dropped)"}.get(r.kind)
    note = {"conv": "OIHW->HWIO", "dense": "transpose", "ln": "", "bn": "folded into scale/bias", "mha": "in_proj split q/k/v",
            "param": "", "const": ""}[r.kind]
    note += {"cls": ", rows: released class order -> nuScenes", "box": ", rows: mmdet3d yaw -> nuScenes yaw (sin, cos)"}.get(r.rows, "")
    note += {"bgr": ", input BGR -> RGB", "yxz": ", input sine (y, x, z) -> (x, y, z)",
             "mv": ", input sine (sin..., cos...) -> interleaved"}.get(r.cols, "")
    target = what or ("/".join(r.path) if r.path else "")
    out = []
    n = len(r.keys())
    for i, (k, s) in enumerate(keys):
        if i >= n:
            out.append((k, tuple(s), f"= {keys[i % n][0]} (shared copy)"))
        elif r.kind == "bn" and i >= 2:
            out.append((k, tuple(s), f"{target} (BN statistics, folded)"))
        else:
            out.append((k, tuple(s), f"{target}  [{note.strip(', ')}]" if note else target))
    return out


def counts(cfg, stage: str = "f3", abstract=None) -> dict:
    """{block: (released parameter count, pfjax parameter count)}. Released: unique nn.Parameters (the shared
    heads once; BatchNorm statistics are buffers; the loss's code_weights Parameter under "loss constant")."""
    rows, shapes = layout(cfg, stage, abstract)
    out = {}
    for r, keys in rows:
        n = len(r.keys())
        own = keys[:n] if r.kind != "bn" else keys[:2]
        b = "loss constant (criterion.code_weights)" if r.kind == "const" else block_of(r.path)
        t, j = out.get(b, (0, 0))
        out[b] = (t + sum(int(np.prod(s)) for _, s in own), j + sum(int(np.prod(shapes[p])) for p in r.targets()))
    return out


def export(params, cfg, stage: str = "f3") -> dict:
    """pfjax params -> the released ``stage`` state_dict {key: NumPy array} (``convert``'s inverse; BatchNorm
    written as running_mean 0, running_var 1 - eps, so that it folds back to the same scale / bias)."""
    from flax.traverse_util import flatten_dict

    flat = {k: np.asarray(v) for k, v in flatten_dict(_plain(params)).items()}
    rows, _ = layout(cfg, stage, params)
    out = {}
    for r, keys in rows:
        arrays = to_torch(r, [flat[p] for p in r.targets()])
        for t in (None,) + r.ties:
            out.update(zip(r.keys(t), arrays))
    return out


__all__ = ["convert", "export", "expected_keys", "counts", "detect_stage", "layout", "STAGES"]
