"""PF-Track model (Flax Linen, confined to this package) behind pure functions.

* ``init(rng, cfg) -> params``
* ``frame_forward(params, cfg, state, frame, *, train, rng=None) -> (FrameOutputs, aux)``
* ``image_branch(params, cfg, frame) -> centre head output`` (backbone + centre head alone)
* ``apply_model(params, cfg, frame, track_feat, track_ref, track_queue, track_queue_mask,
  track_valid, *, train, rng=None) -> (FrameOutputs, aux)`` (the same on raw arrays)
* ``FrameOutputs``: see pftrack.py (per-layer logits/boxes [L, M+K, 10], refined [M+K, 10],
  motion [M+K, F, 2], features, refs, queue, valid).

One file per paper component: backbone.py, petr.py, decoder.py, heads.py,
past_reasoning.py, future_reasoning.py, pftrack.py (composer); point_sampling.py is a pfjax
option (DETR3D-style feature sampling, ``model.point_sampling``), not in the paper; load.py finds
a model and reads its parameters, export.py writes the shipped format. M above is
``cfg.model.num_queries``. See pfjax/tracker/__init__.py for the tracker API built on it.
"""
from pfjax.models.heads import box_ref, decode_box, denormalize_centre, normalize_centre
from pfjax.models.pftrack import FrameOutputs, PFTrack, apply_model, dummy_frame, frame_forward, image_branch, init

__all__ = ["init", "frame_forward", "image_branch", "apply_model", "FrameOutputs", "PFTrack", "dummy_frame",
           "decode_box", "box_ref", "normalize_centre", "denormalize_centre"]
