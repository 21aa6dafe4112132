"""Orbax checkpoints of the training state: ``params``, ``train`` (optimiser state, step,
rng) and ``meta`` (JSON) items per step under ``WORKDIR/checkpoints/<step>``.

Saves are asynchronous and atomic: ``save`` copies the state to host memory (the training step
donates its buffers, so orbax must not read them later) and returns; orbax writes a temporary
directory in a background thread and renames it when complete (``wait=True`` and ``close`` wait for
it; a save asked for while the previous one is still being written waits for it). A run killed at
any moment -- also in the middle of a save -- leaves the last complete checkpoint as
``latest_step()``; incomplete temporaries are cleaned up on the next start. The last ``keep``
checkpoints are kept. ``asynchronous=False`` writes before returning.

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
import signal
import threading
import time
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from pfjax.errors import DatasetError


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
        self.manager = ocp.CheckpointManager(
            self.directory, item_names=("params", "train", "meta"),
            options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                                 enable_async_checkpointing=self.asynchronous,
                                                 cleanup_tmp_directories=True))
        # orbax cleans old temporaries in a background thread that close() does not join; a run
        # that exits at once (a bad --init) then races interpreter shutdown and prints a traceback.
        # Wait for it here (private in orbax 0.11; absent elsewhere: nothing to wait for).
        getattr(self.manager, "_maybe_await_cleanup_tmp_directory", lambda: None)()

    def latest_step(self):
        return self.manager.latest_step()

    def save(self, state, meta: dict, *, wait: bool = False) -> int:
        """Save ``state`` as its step; returns the step. Asynchronous unless ``wait`` (then complete on return)."""
        step = int(jax.device_get(state.step))
        if step in set(self.manager.all_steps()):
            if wait:
                self.manager.wait_until_finished()
            return step
        kill = os.environ.get("PFJAX_TEST_SIGKILL_IN_SAVE") == str(step)
        items = _state_items(state)
        if self.asynchronous:   # a copy the next (donating) step cannot overwrite while orbax writes it
            items = jax.tree.map(lambda x: np.array(x, copy=True), jax.device_get(items))
        if kill:
            self.manager.wait_until_finished()   # (the test's kill lands in this save, not in an earlier one)
            _kill_when_temporary_appears(self.directory)
        self.manager.save(step, args=ocp.args.Composite(
            params=ocp.args.StandardSave(items["params"]), train=ocp.args.StandardSave(items["train"]),
            meta=ocp.args.JsonSave(dict(meta, step=step))), force=True)
        if wait or not self.asynchronous:
            self.manager.wait_until_finished()
        return step

    def restore(self, abstract_state, step=None):
        """-> TrainState with the structure/shardings of ``abstract_state`` (from eval_shape)."""
        step = self.latest_step() if step is None else step
        error = None
        for packed in (True, False):   # (False: a checkpoint written before packing)
            items = _state_items(abstract_state, packed)
            try:
                out = self.manager.restore(step, args=ocp.args.Composite(
                    params=ocp.args.StandardRestore(items["params"]), train=ocp.args.StandardRestore(items["train"])))
                break
            except ValueError as e:  # structure / shape mismatch: another model or optimiser config
                error = error or e
        else:
            first = str(error).split(".")[0][:200]
            raise DatasetError(f"checkpoint {step} does not match this config's model/optimiser ({first}); "
                               f"use a fresh --workdir", file=str(self.directory)) from None
        t = out["train"]
        opt = _unpack(t["opt_state"], abstract_state.opt_state) if packed else t["opt_state"]
        return abstract_state.replace(params=out["params"], step=t["step"], opt_state=opt, rng=t["rng"])

    def close(self):
        self.manager.wait_until_finished()
        self.manager.close()
