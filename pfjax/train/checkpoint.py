"""Orbax checkpoints of the training state: ``params``, ``train`` (optimiser state, step,
rng) and ``meta`` (JSON) items per step under ``WORKDIR/checkpoints/<step>``.

Saves are asynchronous and atomic: ``save`` copies the state to host memory (the training step
donates its buffers, so orbax must not read them later) and returns; orbax writes a temporary
directory in a background thread and renames it when complete (``wait=True`` and ``close`` wait for
it; a save due while the previous one is still being written is skipped, so saving never holds the loop). A run killed at any moment -- also in the middle of a save -- leaves the
last complete checkpoint as ``latest_step()``; incomplete temporaries are cleaned up on the next
start. The last ``keep`` checkpoints are kept. ``asynchronous=False`` writes before returning.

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

    def save(self, state, meta: dict, *, wait: bool = False) -> int | None:
        """Save ``state`` as its step; returns the step. Asynchronous unless ``wait`` (then complete on return).
        A save asked for while the previous one is still being written is skipped (returns None) unless
        ``wait``: saving never holds the step loop (the next due save is taken instead)."""
        step = int(jax.device_get(state.step))
        if step in set(self.manager.all_steps()):
            if wait:
                self.manager.wait_until_finished()
            return step
        kill = os.environ.get("PFJAX_TEST_SIGKILL_IN_SAVE") == str(step)
        if self.asynchronous and not (wait or kill) and self.manager.is_saving_in_progress():
            return None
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
        self.manager.wait_until_finished()
        self.manager.close()
