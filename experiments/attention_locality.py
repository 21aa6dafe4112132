"""Is the decoder's cross-attention local? Where each fresh query looks, against where it is.

PETR needs no projection: a query finds its object because its 3-D position embedding matches
the keys of the camera tokens whose rays pass near its reference point. This measures whether
training has produced that. For K frames of a split (stage f1: empty tracker state) and every
decoder layer, the cross-attention weights of the fresh queries (mean over heads) are split into

* **on-ray mass**: the attention on tokens whose frustum (the token's ray at the model's depth
  bins) passes within ``--radius`` m (BEV) of the query's reference point;
* the **uniform share**: the fraction of tokens that are on-ray, i.e. the on-ray mass of
  uniform attention.

Their ratio is the locality (1 = attention ignores where the query is; PETR-like attention is
many times more). Queries whose reference point no camera ray passes near are left out.

    python experiments/attention_locality.py --checkpoint /work/runs/f1_q500
    python experiments/attention_locality.py --checkpoint /work/runs/f1_mv --radius 3

Result (2026-12-13, 2-vCPU CPU box, ~1.5 min each), ``--checkpoint /work/runs/f1_q500/checkpoints/1491``:
locality x0.79 / x0.97 / x0.95 (layers 0-2; uniform share 2.2%, 475 of 500 queries near a ray):
the cross-attention has not become geometric. More: BENCHMARKS.md "First results".
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

from image_dependence import add_model_frame_args, frame_positions


def frame_locality(att, on):
    """att [L, M, S] attention weights, on [M, S] on-ray tokens -> (on-ray mass [L, q], uniform
    share [q]) over the q queries with at least one on-ray token."""
    seen = on.any(1)
    return (att * on[None]).sum(-1)[:, seen], on.mean(1)[seen]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_frame_args(p, frames=4)
    p.add_argument("--radius", type=float, default=2.0, help="BEV distance (m) of an on-ray token (default 2)")
    args = p.parse_args(argv)

    import flax.linen as nn
    import jax
    import jax.numpy as jnp

    from pfjax.data import load_scenes
    from pfjax.models.pftrack import PFTrack, dummy_track_inputs
    from pfjax.models.heads import denormalize_centre
    from pfjax.models.petr import frustum_points, lid_depths
    from pfjax.tracker.run import load_model, loader_config
    from pfjax.train.pe_align import on_ray_mask

    model = load_model(args.checkpoint, args.config)
    cfg, m = model.cfg, model.cfg.model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenes = load_scenes(args.dataroot, args.version, args.split, loader_config(cfg), progress=False)

    def sow(next_fun, a, kw, context):
        if isinstance(context.module, nn.MultiHeadDotProductAttention) and context.method_name == "__call__" \
                and "cross_attn" in context.module.scope.path:
            kw = dict(kw, sow_weights=True)
        return next_fun(*a, **kw)

    @jax.jit
    def weights(params, images, lidar2img):
        with nn.intercept_methods(sow):
            _, inter = PFTrack(m).apply({"params": params}, images, lidar2img, *dummy_track_inputs(cfg),
                                        train=False, mutable=["intermediates"])
        dec = inter["intermediates"]["decoder"]
        return jnp.stack([dec[f"layer{i}"]["cross_attn"]["attn"]["attention_weights"][0].mean(0)
                          for i in range(m.num_decoder_layers)])                 # [L, Q, S]

    w_img, h_img = m.image_size
    h, w = h_img // m.stride, w_img // m.stride
    ref = np.asarray(denormalize_centre(jnp.clip(jnp.asarray(model.params["det_ref"]), 0, 1), m.pc_range))[:, :2]
    mass, share = [], []
    for sc, t in frame_positions(scenes, args.frames):
        att = np.asarray(weights(model.params, sc.images[t], sc.lidar2img[t]))[:, :m.num_queries]   # [L, M, S]
        fr = frustum_points(jnp.asarray(sc.lidar2img[t], jnp.float32), h, w, m.stride,
                            lid_depths(m.depth_bins, m.depth_start, m.depth_max))
        on = np.asarray(on_ray_mask(fr.reshape(-1, m.depth_bins, 3), jnp.asarray(ref), args.radius))  # [M, S]
        a, b = frame_locality(att, on)
        mass.append(a)
        share.append(np.broadcast_to(b, a.shape))
    mass, share = np.concatenate(mass, 1), np.concatenate(share, 1)
    if mass.shape[1] == 0:
        print(f"no reference point lies within {args.radius} m of a camera ray: try a larger --radius")
        return 1
    print(f"{model.source}, {args.frames} frames of {args.dataroot} {args.split}, radius {args.radius} m, "
          f"{mass.shape[1] // args.frames} of {m.num_queries} queries near a ray per frame:")
    for layer in range(mass.shape[0]):
        print(f"  layer {layer}: on-ray attention mass {mass[layer].mean():.3f}, uniform share "
              f"{share[layer].mean():.3f}, locality x{mass[layer].mean() / share[layer].mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
