"""Write a pfjax model (shipped-model folder) as a released-layout PyTorch state_dict: ``pfjax convert``'s reverse.

    pfjax export-torch --checkpoint models/pftrack_s --out pftrack_s.pth        # {'meta', 'state_dict'}
    pfjax export-torch --checkpoint models/pftrack_s --out pftrack_s.npz        # the same keys, no torch

The model's config must be the released architecture (paper_s / paper_f, or their f1 form written by
pfjax convert). BatchNorm layers are written folded (running_mean 0, running_var 1 - 1e-5) and the loss's
code_weights as the released default; everything else round-trips exactly (pfjax convert of the output
gives the same parameters). .pth needs PyTorch: pip install -e '.[convert]'.
"""
from __future__ import annotations

from pathlib import Path


def add_arguments(p):
    p.add_argument("--checkpoint", required=True, help="shipped-model folder (config.json + params.msgpack)")
    p.add_argument("--out", required=True, help="file to write: .pth / .pt (PyTorch) or .npz")
    p.add_argument("--stage", choices=["f1", "f3"], default=None,
                   help="released stage layout (default: the folder's recorded stage, else f3)")


def run(args) -> int:
    import jax

    from pfjax import models
    from pfjax.configs import get_config
    from pfjax.convert import export
    from pfjax.convert.checkpoint import write_state_dict
    from pfjax.errors import DatasetError
    from pfjax.models.export import is_model_dir, load_model_dir, read_model_info

    if not is_model_dir(args.checkpoint):
        raise DatasetError("--checkpoint is not a shipped-model folder (config.json + params.msgpack)", file=str(args.checkpoint))
    info = read_model_info(args.checkpoint)
    try:
        cfg = get_config(info["config"])
    except (KeyError, ValueError) as e:
        raise DatasetError(f"the model's config is unknown here: {e}", file=str(Path(args.checkpoint) / "config.json"),
                           field="config", value=info["config"]) from None
    stage = args.stage or info.get("stage", "f3")
    params = load_model_dir(args.checkpoint, jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0)))
    sd = export(params, cfg, stage)
    write_state_dict(sd, args.out, meta=dict(pfjax_config=info["config"], stage=stage))
    print(f"pfjax export-torch: {len(sd)} keys (released {stage} layout, config {info['config']}); wrote {args.out}")
    return 0
