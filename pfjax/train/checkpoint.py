"""Orbax checkpoints of the training state: ``params``, ``train`` (optimiser state, step,
rng) and ``meta`` (JSON) items per step under ``WORKDIR/checkpoints/<step>``.

Saves are asynchronous and atomic: ``save`` copies the state to host memory (the training step
donates its buffers, so orbax must not read them later) and returns; orbax writes a temporary
directory in a background thread and renames it when complete (``wait=True`` and ``close`` wait for
it; a save asked for while the previous one is still being written waits for it). A run killed at
any moment -- also in the middle of a save -- leaves the last complete checkpoint as
``latest_step()``; incomplete temporaries are cleaned up on the next start. The last ``keep``
checkpoints are kept. ``asynchronous=False`` writes before returning.

A completed step gets its files' checksums (pfjax.integrity); a save that fails (full disk, permission,
I/O) raises one CheckpointError line, at the next step at the latest, with its partial files removed.
``restore`` starts from the newest step whose files match their checksums and reads whole, moving corrupt
ones to WORKDIR/corrupt_checkpoints/ with a warning; orbax's log goes to WORKDIR/checkpoint.log.

The optimiser state is stored *packed*: one flat vector per dtype instead of its ~400 leaves
(AdamW's two moments of every parameter). Orbax's cost is per leaf (tensorstore files, metadata,
Python under the GIL beside the running step): packing cuts what 39 saves cost a 400-step tiny_f1
run from +40.5 s to +4.4 s (BENCHMARKS.md "Checkpoint saves"). ``params`` stay a tree: ``--init``, ``pfjax.models.load`` and
anyone else read them leaf by leaf. Checkpoints written before packing restore too.

Multi-process (``jax.distributed``): every process makes the same calls; orbax writes each
checkpoint once for all of them (process 0 the metadata and the final rename, each process
its own array shards; the replicated training state is written once) into a directory they
all see, and ``restore`` reads it onto the target's shardings, so a run resumes with any
process and device count.
"""
from __future__ import annotations

import os
import shutil
import signal
import threading
import time
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from pfjax.errors import DatasetError
from pfjax.models.export import param_shapes, tree_mismatch
from pfjax import integrity as I


def _state_items(state, packed: bool = True):
    opt = _pack(state.opt_state) if packed else state.opt_state
    return dict(params=state.params, train=dict(step=state.step, opt_state=opt, rng=state.rng))


def _pack(tree) -> dict:
    """{dtype name: all leaves of that dtype raveled and concatenated, in leaf order}."""
    groups = {}
    for x in jax.tree.leaves(tree):
        groups.setdefault(x.dtype.name, []).append(x)
    if all(isinstance(x, jax.ShapeDtypeStruct) for v in groups.values() for x in v):   # abstract: the vectors' shapes
        return {k: jax.ShapeDtypeStruct((sum(int(np.prod(x.shape)) for x in v),), v[0].dtype, sharding=v[0].sharding)
                for k, v in groups.items()}
    return _concatenate(groups)


@jax.jit   # (one trace per tree structure: every save of a run reuses it)
def _concatenate(groups):
    return {k: jax.numpy.concatenate([x.ravel() for x in v]) for k, v in groups.items()}


def _unpack(packed: dict, like):
    """Inverse of ``_pack``: the tree of ``like`` (arrays or ShapeDtypeStructs) from its packed vectors."""
    leaves, treedef = jax.tree.flatten(like)

    def split(p):
        offset, out = {k: 0 for k in p}, []
        for x in leaves:
            k, n = x.dtype.name, int(np.prod(x.shape))
            out.append(p[k][offset[k]:offset[k] + n].reshape(x.shape))
            offset[k] += n
        return jax.tree.unflatten(treedef, out)
    return jax.jit(split)(packed)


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
    def __init__(self, directory, *, keep: int = 3, asynchronous: bool = True):
        self.directory = Path(directory).absolute()
        self.asynchronous = asynchronous and jax.process_count() == 1   # host copies are whole arrays: one process
        self.log = I.QuietOrbaxLog(self.directory.parent / I.LOG_FILE).install()
        self._pending = None   # the step whose save was started and whose checksums are not yet written
        self._failed = False
        try:
            self.manager = ocp.CheckpointManager(
                self.directory, item_names=("params", "train", "meta"),
                options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                                     enable_async_checkpointing=self.asynchronous,
                                                     cleanup_tmp_directories=True))
            # orbax cleans old temporaries in a background thread that close() does not join; a run
            # that exits at once (a bad --init) then races interpreter shutdown and prints a traceback.
            # Wait for it here (private in orbax 0.11; absent elsewhere: nothing to wait for).
            getattr(self.manager, "_maybe_await_cleanup_tmp_directory", lambda: None)()
        except Exception as e:  # noqa: BLE001 - orbax raises many types for a directory it cannot use
            self.log.remove()
            raise I.CheckpointError(f"cannot use the checkpoint directory: {I.cause(e)}",
                                    file=str(self.directory)) from None

    def latest_step(self):
        return self.manager.latest_step()

    # ---------------------------------------------------------------- saving
    def save(self, state, meta: dict, *, wait: bool = False) -> int:
        """Save ``state`` as its step; returns the step. Asynchronous unless ``wait`` (then complete, its
        checksums written, on return). A failed write raises CheckpointError (see ``_fail``)."""
        step = int(jax.device_get(state.step))
        self._finish_pending()   # (orbax would wait for the previous save anyway)
        if step in set(self.manager.all_steps()):
            return step
        kill = os.environ.get("PFJAX_TEST_SIGKILL_IN_SAVE") == str(step)
        items = _state_items(state)
        if self.asynchronous:   # a copy the next (donating) step cannot overwrite while orbax writes it
            items = jax.tree.map(lambda x: np.array(x, copy=True), jax.device_get(items))
        if kill:
            _kill_when_temporary_appears(self.directory)
        self._pending = step
        try:
            self.manager.save(step, args=ocp.args.Composite(
                params=ocp.args.StandardSave(items["params"]), train=ocp.args.StandardSave(items["train"]),
                meta=ocp.args.JsonSave(dict(meta, step=step))), force=True)
        except Exception as e:  # noqa: BLE001 - orbax / tensorstore raise many types for one I/O failure
            self._fail(step, e)
        if wait or not self.asynchronous:
            self._finish_pending()
        return step

    def poll(self) -> None:
        """Between steps: a background save that failed raises its CheckpointError now (not at the next
        save); one that completed gets its checksums."""
        if self._pending is not None and not self.manager.is_saving_in_progress():
            self._finish_pending()

    def _finish_pending(self) -> None:
        if self._pending is None or self._failed:
            return
        step = self._pending
        try:
            self.manager.wait_until_finished()
            if jax.process_index() == 0:
                I.write_checksums(self.directory / str(step))
        except Exception as e:  # noqa: BLE001
            self._fail(step, e)
        self._pending = None

    def _fail(self, step: int, error: BaseException):
        """One line for a save that could not be written: the step, the directory, the OS's words and the
        free space; the partial temporary removed (orbax's tracebacks are in WORKDIR/checkpoint.log)."""
        self._failed = True
        try:
            self.manager.wait_until_finished()
        except Exception:  # noqa: BLE001 - the same failure, already in hand
            pass
        for tmp in self.directory.glob("*.orbax-checkpoint-tmp*"):
            shutil.rmtree(tmp, ignore_errors=True)
        self.log.retry()
        kept = sorted(s for s in self.manager.all_steps() if s != step)
        raise I.CheckpointError(
            f"saving checkpoint {step} to {self.directory} failed: {I.cause(error)}; its partial files were removed "
            f"({I.free_space(self.directory)} now); "
            + (f"checkpoints {', '.join(map(str, kept))} are intact (a rerun resumes from step {kept[-1]})"
               if kept else "no earlier checkpoint") + f"; orbax's log: {self.log.path}") from None

    # ---------------------------------------------------------------- restoring
    def restore(self, abstract_state, *, warn=print):
        """-> (TrainState with the structure/shardings of ``abstract_state``, its step) from the newest
        intact checkpoint, or (None, None) when there is none. Every kept step's checksums are checked; a
        corrupt step (checksum, missing file, unreadable array) is moved to WORKDIR/corrupt_checkpoints/
        with a ``warn``ing. Raises DatasetError when the checkpoint is of another model / optimiser config,
        CheckpointError when no kept step is intact."""
        steps = sorted(self.manager.all_steps(), reverse=True)
        state, corrupt = None, []
        for step in steps:
            reason = I.corruption(self.directory / str(step))
            if reason is None and state is None:
                try:
                    state = self._read(step, abstract_state)
                    found = step
                except _Unreadable as e:
                    reason = str(e)
            if reason is not None:
                corrupt.append((step, reason))
        if not steps:
            return None, None
        listed = "; ".join(f"checkpoint {s} is corrupt ({r})" for s, r in corrupt)
        if state is None:
            raise I.CheckpointError(f"no intact checkpoint: {listed}; move them away or use a fresh --workdir",
                                    file=str(self.directory))
        for step, reason in corrupt:   # (multi-process: process 0 moves them, every process waits for it)
            dest = I.move_aside(self.directory / str(step)) if jax.process_index() == 0 else \
                self.directory.parent / I.CORRUPT_DIR / str(step)
            warn(f"warning: checkpoint {step} is corrupt ({reason}); moved to {dest}"
                 + (f"; resuming from step {found}" if step > found else ""))
        if corrupt:
            if jax.process_count() > 1:
                from jax.experimental import multihost_utils
                multihost_utils.sync_global_devices("pfjax_corrupt_checkpoints_moved")
            self.manager.reload()
        return state, found

    def _read(self, step: int, abstract_state):
        """One step -> TrainState. A tree of other shapes: DatasetError (config mismatch); a tree that matches
        but whose arrays cannot be read: _Unreadable."""
        stored = {}
        for item in ("params", "train"):
            try:
                stored[item] = _shapes(ocp.StandardCheckpointer().metadata(self.directory / str(step) / item))
            except Exception as e:  # noqa: BLE001
                raise _Unreadable(f"{item} metadata unreadable: {I.cause(e)}") from None
            if "" in stored[item] or not stored[item]:   # (orbax returns None for metadata it cannot parse)
                raise _Unreadable(f"{item} metadata unreadable")
        packed = _shapes(_state_items(abstract_state, True)["train"]) == stored["train"]
        items = _state_items(abstract_state, packed)   # (not packed: a checkpoint written before packing)
        for item in ("params", "train"):
            what = tree_mismatch(_shapes(items[item]), stored[item])
            if what is not None:
                raise DatasetError(f"checkpoint {step} does not match this config's model/optimiser ({item}: "
                                   f"{what}); use a fresh --workdir", file=str(self.directory))
        try:
            out = self.manager.restore(step, args=ocp.args.Composite(
                params=ocp.args.StandardRestore(items["params"]), train=ocp.args.StandardRestore(items["train"])))
        except Exception as e:  # noqa: BLE001 - a matching tree that cannot be read: damaged files
            raise _Unreadable(f"arrays unreadable: {I.cause(e)}") from None
        t = out["train"]
        opt = _unpack(t["opt_state"], abstract_state.opt_state) if packed else t["opt_state"]
        return abstract_state.replace(params=out["params"], step=t["step"], opt_state=opt, rng=t["rng"])

    def close(self):
        try:
            if not self._failed:
                self._finish_pending()
        finally:
            try:
                self.manager.close()
            except Exception:  # noqa: BLE001 - a failed save was already reported
                if not self._failed:
                    raise
            finally:
                self.log.remove()


class _Unreadable(Exception):
    """A checkpoint whose tree matches but whose files cannot be read."""


def _shapes(tree) -> dict:
    """{key path: shape} of a tree of arrays, ShapeDtypeStructs or orbax metadata."""
    return param_shapes(getattr(getattr(tree, "item_metadata", tree), "tree", tree))
