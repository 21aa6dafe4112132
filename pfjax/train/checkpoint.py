"""Orbax checkpoints of the training state: ``params``, ``train`` (optimiser state, step,
rng) and ``meta`` (JSON) items per step under ``WORKDIR/checkpoints/<step>``.

Saves are synchronous and atomic (orbax writes a temporary directory and renames it when
complete), so a run killed at any moment -- also in the middle of a save -- leaves the
last complete checkpoint as ``latest_step()``; incomplete temporaries are cleaned up on
the next start. The last ``keep`` checkpoints are kept.

Multi-process (``jax.distributed``): every process makes the same calls; orbax writes each
checkpoint once for all of them (process 0 the metadata and the final rename, each process
its own array shards; the replicated training state is written once) into a directory they
all see, and ``restore`` reads it onto the target's shardings, so a run resumes with any
process and device count.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from pfjax.errors import DatasetError
from pfjax.models.export import tree_mismatch


def _state_items(state):
    return dict(params=state.params, train=dict(step=state.step, opt_state=state.opt_state, rng=state.rng))


def _kill_when_temporary_appears(directory: Path):
    """Test hook (env PFJAX_TEST_SIGKILL_IN_SAVE=<step>): SIGKILL this process as soon as the
    save of that step has started writing (its temporary directory exists), not yet complete."""
    def watch():
        while True:
            if any("tmp" in p.name for p in directory.iterdir()):
                os.kill(os.getpid(), signal.SIGKILL)
            time.sleep(0.0005)
    threading.Thread(target=watch, daemon=True).start()


class Checkpoints:
    def __init__(self, directory, *, keep: int = 3):
        self.directory = Path(directory).absolute()
        self.manager = ocp.CheckpointManager(
            self.directory, item_names=("params", "train", "meta"),
            options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False,
                                                 cleanup_tmp_directories=True))
        # orbax cleans old temporaries in a background thread that close() does not join; a run
        # that exits at once (a bad --init) then races interpreter shutdown and prints a traceback.
        # Wait for it here (private in orbax 0.11; absent elsewhere: nothing to wait for).
        getattr(self.manager, "_maybe_await_cleanup_tmp_directory", lambda: None)()

    def latest_step(self):
        return self.manager.latest_step()

    def save(self, state, meta: dict) -> int:
        step = int(jax.device_get(state.step))
        if step in set(self.manager.all_steps()):
            return step
        items = _state_items(state)
        if os.environ.get("PFJAX_TEST_SIGKILL_IN_SAVE") == str(step):
            _kill_when_temporary_appears(self.directory)
        self.manager.save(step, args=ocp.args.Composite(
            params=ocp.args.StandardSave(items["params"]), train=ocp.args.StandardSave(items["train"]),
            meta=ocp.args.JsonSave(dict(meta, step=step))), force=True)
        self.manager.wait_until_finished()
        return step

    def restore(self, abstract_state, step=None):
        """-> TrainState with the structure/shardings of ``abstract_state`` (from eval_shape)."""
        step = self.latest_step() if step is None else step
        items = _state_items(abstract_state)
        try:
            out = self.manager.restore(step, args=ocp.args.Composite(
                params=ocp.args.StandardRestore(items["params"]), train=ocp.args.StandardRestore(items["train"])))
        except ValueError as e:  # structure / shape mismatch: another model or optimiser config
            first = str(e).split(".")[0][:200]
            raise DatasetError(f"checkpoint {step} does not match this config's model/optimiser ({first}); "
                               f"use a fresh --workdir", file=str(self.directory)) from None
        t = out["train"]
        return abstract_state.replace(params=out["params"], step=t["step"], opt_state=t["opt_state"], rng=t["rng"])

    def close(self):
        self.manager.close()


def _params_dir(path: Path) -> Path:
    """A workdir, a checkpoints directory or one step directory -> its ``params`` item."""
    path = Path(path)
    for root in (path / "checkpoints", path):
        if root.is_dir():
            steps = sorted(int(p.name) for p in root.iterdir() if p.is_dir() and p.name.isdigit())
            if steps:
                return root / str(steps[-1]) / "params"
    if (path / "params").is_dir():
        return path / "params"
    raise DatasetError("--init: no checkpoint found", file=str(path))


def _stored_params(path):
    """--init source -> (its leaves' shapes by key path, a function reading it as a nested dict).
    The source is an orbax run (workdir, checkpoints directory or step) or a shipped model
    directory (``params.msgpack`` + ``config.json``, e.g. ``pfjax/assets/model``)."""
    from pfjax.models.export import PARAMS_FILE, is_model_dir, param_shapes, read_params_tree

    if is_model_dir(path):
        raw = read_params_tree(path)
        return param_shapes(raw), lambda: raw, Path(path) / PARAMS_FILE
    pdir = _params_dir(Path(path).absolute())   # (orbax reads a relative path as an empty checkpoint)
    try:
        meta = ocp.StandardCheckpointer().metadata(pdir)
        meta = getattr(meta, "item_metadata", meta)
        meta = getattr(meta, "tree", meta)
    except Exception as e:  # noqa: BLE001 - orbax raises many types for a non-checkpoint
        raise DatasetError(f"--init: unreadable checkpoint ({type(e).__name__})", file=str(pdir)) from None
    shapes = {jax.tree_util.keystr(k): tuple(getattr(v, "shape", ()) or ()) for k, v in
              jax.tree_util.tree_leaves_with_path(meta)}
    # read as host NumPy whatever process count / devices wrote it (each process reads it all)
    target = jax.tree.map(lambda v: np.zeros(v.shape, v.dtype), meta)
    return shapes, lambda: ocp.StandardCheckpointer().restore(pdir, target), pdir


def load_params(path, abstract_params, *, fill=None, log=None):
    """Params of another run (e.g. the f1 detector for f3, or a shipped model) -> pytree like
    ``abstract_params``.

    Without ``fill`` the source must hold exactly this tree. With ``fill`` (freshly initialised
    params of this model, or a function returning them, called only when the trees differ) it may
    hold a sub- or super-set: arrays both have are read, arrays only this model has come from
    ``fill`` (e.g. a head the f1 run did not have), arrays only the source has are left out (e.g. a
    module this variant switches off); ``log`` gets one line saying which.
    A shape that differs raises DatasetError (one line) either way."""
    from flax.traverse_util import flatten_dict, unflatten_dict

    from pfjax.models.export import param_shapes

    got, read, where = _stored_params(path)
    want = param_shapes(abstract_params)
    what = tree_mismatch(want, got)
    common = want.keys() & got.keys()
    if what is not None and (fill is None or any(want[k] != got[k] for k in common) or not common):
        raise DatasetError(f"--init: checkpoint incompatible with this model config ({what})", file=str(where))
    stored = flatten_dict(read())
    base = flatten_dict(abstract_params if what is None else jax.device_get(fill() if callable(fill) else fill))
    out = {k: np.asarray(stored[k] if k in stored else v, dtype=v.dtype) for k, v in base.items()}
    if what is not None and log is not None:
        new, unused = sorted(want.keys() - got.keys()), sorted(got.keys() - want.keys())
        log(f"pfjax train: --init {where}: {len(common)} arrays read"
            + (f", {len(new)} freshly initialised (e.g. {new[0]})" if new else "")
            + (f", {len(unused)} of the checkpoint unused (e.g. {unused[0]})" if unused else ""))
    return unflatten_dict(out)
