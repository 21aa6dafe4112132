"""Probe: does the pipeline learn to READ images, and when? One box per frame at a random position
(tests/train_synthetic.scene, 1 object), drawn as a red rectangle on grey in 2 cameras at 128x64;
64 different frames; the tiny f1 config (16 queries) for STEPS steps; then, on 16 new frames, with
real and with grey images: the centre error of the top-scoring box and of the nearest query, the
nearest query's score and the best other score. Also the refined focal loss per 50-step window.

    python experiments/read_images_probe.py 400 --seed 0 --config ":multiview_pe=False"
    python experiments/read_images_probe.py 400 --seed 0 --config ":multiview_pe=False,aux_2d=True,image_queries=4"
    python experiments/read_images_probe.py 400 --seed 0 --config ":multiview_pe=False,point_sampling=True,point_sampling_layers=True"

A detector that reads the image puts its top box on the object (top error ~ nearest error, a score
margin) and loses that on grey frames. One that does not gives every query the same score (the
focal optimum for 1 object in 16 queries, ~0.195) and its top box lands anywhere (~50 m off).

Results: BENCHMARKS.md "First results" (the plateau: refined focal ~0.715 until a sudden drop
whose step varies from run to run; with image queries, model.image_queries, no plateau: 3 of 3
seeds detect; with point sampling under every layer's boxes, model.point_sampling_layers, 3 of 3
seeds detect with the widest margins: "Session 6").
"""
import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import train_synthetic as syn  # noqa: E402

W, H, F = 128, 64, 64.0


def scene(seed):
    from pfjax.geometry import box_corners, project_points

    s = syn.scene(seed=seed, t=1, n_obj=1, w=W, h=H, g=16, f=4, name=f"r{seed}")
    l2i = syn.cameras(W, H, F)
    s.lidar2img[:] = l2i
    img = np.full((1, 2, H, W, 3), 90, np.uint8)
    b = s.gt_boxes[0, 0]
    c = box_corners(np.array([b[0], b[1], b[4]]), np.exp(b[[2, 3, 5]]), np.arctan2(b[6], b[7]))
    for n in range(2):
        uv, d = project_points(l2i[n], c)
        if d.min() > 0.5:
            u0, v0 = np.clip(uv.min(0), 0, [W, H]).astype(int)
            u1, v1 = np.clip(uv.max(0), 0, [W, H]).astype(int)
            img[0, n, v0:v1 + 1, u0:u1 + 1] = (230, 60, 40)
    s.images[:] = img
    s.gt_labels[:] = np.where(s.gt_mask, 0, -1)
    return s


def held_out(params, cfg, grey: bool):
    """-> [16, 4]: top-box error, nearest-query error (m), nearest's score, best other score."""
    import jax

    from pfjax.models.pftrack import frame_forward
    from pfjax.tracker.state import init_state

    fwd = jax.jit(lambda p, fr: frame_forward(p, cfg, init_state(cfg), fr, train=False)[0])
    m = cfg.model.num_fresh
    rows = []
    for i in range(1000, 1016):
        s = scene(i)
        fr = jax.tree.map(lambda x: x[0], s.frames())
        if grey:
            fr = dict(fr, images=np.full_like(fr["images"], 90))
        o = fwd(params, fr)
        sc = np.asarray(o.scores[:m])
        d = np.linalg.norm(np.asarray(o.refined_boxes[:m, :2]) - s.gt_boxes[0, 0, :2], axis=-1)
        j = int(np.argmin(d))
        rows.append((d[int(np.argmax(sc))], d[j], sc[j], np.delete(sc, j).max()))
    return np.array(rows)


def probe(steps: int, seed: int = 0, config: str = ""):
    """Train tiny_f1+config on the 64 toy frames -> (refined focal per 50 steps, held-out rows
    on real images [16, 4], on grey images [16, 4]) (rows: see ``held_out``)."""
    from pfjax.configs import get_config, override
    from pfjax.tracker.run import load_model
    from pfjax.train.loop import train

    cfg = override(get_config("tiny_f1" + config), image_size=(W, H), total_steps=steps,
                   checkpoint_every=steps, seed=seed)
    wd = tempfile.mkdtemp()
    train(cfg, workdir=wd, scenes=[scene(i) for i in range(64)], steps=steps, progress=False)
    rows = [json.loads(ln) for ln in open(wd + "/metrics.jsonl")]
    curve = [float(np.mean([r["refined_cls"] for r in rows[i:i + 50]])) for i in range(0, len(rows), 50)]
    params = load_model(wd).params
    return curve, held_out(params, cfg, grey=False), held_out(params, cfg, grey=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("steps", type=int, nargs="?", default=400, help="training steps (default 400)")
    ap.add_argument("--seed", type=int, default=0, help="config seed (initialisation and clip order)")
    ap.add_argument("--config", default="", help='overrides on tiny_f1, e.g. ":multiview_pe=False"')
    args = ap.parse_args(argv)

    curve, real, grey = probe(args.steps, args.seed, args.config)
    print(f"config tiny_f1{args.config} seed {args.seed}, {args.steps} steps; refined focal per 50 steps:",
          " ".join(f"{c:.3f}" for c in curve))
    for name, e in (("real", real), ("grey", grey)):
        print(f"  {name}: top box err median {np.median(e[:, 0]):.2f} m (within 3 m: {np.mean(e[:, 0] < 3):.2f}); "
              f"nearest query err {np.median(e[:, 1]):.2f} m; nearest's score {np.median(e[:, 2]):.3f}, "
              f"best other {np.median(e[:, 3]):.3f}")


if __name__ == "__main__":
    main()
