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
