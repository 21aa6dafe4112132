"""Probe (not yet a test): can the pipeline learn to READ images? One box per frame at a random
position (tests/train_synthetic.scene, 1 object), drawn as a red rectangle on grey in 2 cameras at
128x64; 64 different frames; the tiny f1 config for STEPS steps; then, on 16 new frames, the centre
error of the top-scoring box and of the nearest query, real vs grey images, and the scores.

    python experiments/read_images_probe.py 300

Result (2026-12-13, 2-vCPU CPU box under host steal, ~5 min): training matched-centre error 15.5 ->
2.55 m; held-out: nearest query 3.49 m real vs 5.83 m grey (the boxes use the image somewhat), but
every score is 0.195 +- 0.001 (top box 51.7 m off): even here the classifier does not learn which
query holds the object. A working DETR-style pipeline should; next session: find out why.
"""
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import train_synthetic as syn  # noqa: E402
from pfjax.configs import get_config, override
from pfjax.geometry import box_corners, project_points
from pfjax.train.loop import train
from pfjax.tracker.run import load_model
from pfjax import tracker
W, H, F = 128, 64, 64.0
def scene(seed):
    s = syn.scene(seed=seed, t=1, n_obj=1, w=W, h=H, g=16, f=4, name=f"r{seed}")
    l2i = syn.cameras(W, H, F)
    s.lidar2img[:] = l2i
    img = np.full((1, 2, H, W, 3), 90, np.uint8)
    b = s.gt_boxes[0, 0]
    c = box_corners(np.array([b[0], b[1], b[4]]), np.exp(b[[2, 3, 5]]), np.arctan2(b[6], b[7]))
    for n in range(2):
        uv, d = project_points(l2i[n], c)
        if d.min() > 0.5:
            u0, v0 = np.clip(uv.min(0), 0, [W, H]).astype(int); u1, v1 = np.clip(uv.max(0), 0, [W, H]).astype(int)
            img[0, n, v0:v1 + 1, u0:u1 + 1] = (230, 60, 40)
    s.images[:] = img
    s.gt_labels[:] = np.where(s.gt_mask, 0, -1)
    return s
steps = int(sys.argv[1]) if len(sys.argv) > 1 else 300
cfg = override(get_config("tiny_f1"), image_size=(W, H), total_steps=steps)
wd = tempfile.mkdtemp()
train(cfg, workdir=wd, scenes=[scene(i) for i in range(64)], steps=steps, progress=False)
rows = [json.loads(l) for l in open(wd + "/metrics.jsonl")]
print("train centre_err first/last 20:", np.mean([r["centre_err"] for r in rows[:20]]), np.mean([r["centre_err"] for r in rows[-20:]]))
m = load_model(wd, None)
for name in ("real", "grey"):
    errs = []
    for i in range(1000, 1016):
        s = scene(i); fr = s.frames()
        if name == "grey": fr = dict(fr, images=np.full_like(fr["images"], 90))
        o = tracker.detect_sequence(m.params, cfg, fr, k_det=16)
        bx = np.asarray(o["boxes"][0][:, :2]); sc = np.asarray(o["scores"][0])
        d = np.linalg.norm(bx - s.gt_boxes[0, 0, :2], axis=-1)
        errs.append((d[0], d.min(), sc[0], sc[np.argmin(d)], np.sort(sc)[-2]))
    e = np.array(errs)
    print(name, "held-out: top box err median %.2f m; nearest query err median %.2f m; top score %.3f, nearest's score %.3f, 2nd score %.3f" % tuple(np.median(e, 0)))
