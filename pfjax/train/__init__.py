"""Training (docs/METHOD.md §6): stage f1 (single-frame detector) and f3 (3-frame tracker).

Modules, each a plain-JAX piece (Flax stays in pfjax.models):

* ``matching``   -- focal + L1 matching cost, named matchers (``MATCHERS``: hungarian_host via
  scipy on the host, hungarian via ``optax.assignment.hungarian_algorithm``, greedy); ``match``, ``match_layers``, ``match_cost``.
* ``losses``     -- ``sigmoid_focal_loss``, ``detection_losses`` (focal + weighted L1),
  ``motion_targets`` / ``motion_loss``.
* ``assignment`` -- MOTR-style assignment on the tracker's ``TrackerState``: ``assign``,
  ``track_sources``, ``slot_instances``, ``next_state``.
* ``clips``      -- ``ClipSampler`` (clip index, deterministic batches by (seed, step), one
  resize/crop + optional GridMask per clip with ``lidar2img`` updated).
* ``step``       -- ``TrainState``, ``init_train_state``, ``clip_loss`` (lax.scan over
  frames), ``batch_loss`` (vmap over clips), ``make_train_step`` (jit, donated state, data
  parallel over a ``Mesh`` through ``shard_map``), ``make_mesh``, ``local_rows`` (a process's
  rows of the global batch), ``put_batch``, ``put_replicated``.
* ``optim``      -- ``make_optimizer`` (AdamW, warmup + cosine, clip, backbone lr x0.1).
* ``checkpoint`` -- ``Checkpoints`` (orbax, atomic, keep last k); --init reads through
  ``pfjax.models.load.load_params``.
* ``loop``       -- ``train(cfg, workdir=..., ...)``, the loop behind ``pfjax train``.
* ``cli``        -- ``pfjax train`` (its docstring: the command, the workdir layout, the
  multi-device / multi-host launch).
"""
