"""TensorBoard event files of a training run, beside ``metrics.jsonl`` (optional extra: ``pip install -e
".[tensorboard]"``, tensorboardX's writer; without it only the JSON lines are written).

    events = ScalarEvents(workdir)            # WORKDIR/tensorboard/events.out.tfevents.*
    events.write(step, {"loss": 1.2, ...})    # every logged step: the loss terms, lr, grad_norm, s_per_step
    events.close()

``tensorboard --logdir WORKDIR/tensorboard`` shows the curves.
"""
from __future__ import annotations

import math
from pathlib import Path

EXTRA = 'pip install -e ".[tensorboard]"'


class ScalarEvents:
    def __init__(self, workdir, enabled: bool = True):
        self.writer = None
        self.folder = Path(workdir) / "tensorboard"
        if not enabled:
            return
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            return
        self.writer = SummaryWriter(logdir=str(self.folder), flush_secs=10)

    @property
    def active(self) -> bool:
        return self.writer is not None

    def write(self, step: int, scalars: dict):
        if self.writer is None:
            return
        for name, value in scalars.items():
            if isinstance(value, (int, float)) and math.isfinite(value):
                self.writer.add_scalar(name, float(value), global_step=int(step))

    def close(self):
        if self.writer is not None:
            self.writer.close()
            self.writer = None
