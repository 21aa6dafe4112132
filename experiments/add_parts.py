"""A trained model with options that add parameters switched on, the new parts freshly initialised (inference-only
probes of a zero-initialised option: the model then starts where it was, its new geometry on).

    python experiments/add_parts.py --checkpoint experiments/models/centre_f3 \
        --options past_positions=True,history_smoothing=True --out fA_smooth0
    pfjax track --checkpoint fA_smooth0 --dataroot easy_4247_v16 --split val --out trk.json

The output is a shipped-format folder whose config is the model's recorded one plus ``--options``.
"""
from __future__ import annotations

import argparse

import jax
from flax.traverse_util import flatten_dict, unflatten_dict


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="a shipped-format folder (config.json records a config name)")
    p.add_argument("--options", required=True, help="config overrides, e.g. past_positions=True")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    from pfjax import models
    from pfjax.configs import get_config
    from pfjax.models.export import save_model
    from pfjax.models.load import load_model

    m = load_model(args.checkpoint)
    name = f"{m.info['config']},{args.options}" if ":" in m.info["config"] else f"{m.info['config']}:{args.options}"
    fresh = flatten_dict(jax.device_get(models.init(jax.random.PRNGKey(args.seed), get_config(name))))
    old = flatten_dict(m.params)
    new = sorted("/".join(k) for k in fresh if k not in old)
    save_model(unflatten_dict({k: old.get(k, v) for k, v in fresh.items()}), name, args.out,
               info=dict(source=str(args.checkpoint), fresh_parts=new))
    print(f"{args.out}: config {name}; {len(fresh) - len(new)} arrays from {args.checkpoint}, {len(new)} fresh")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
