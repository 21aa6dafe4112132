"""Auxiliary 2-D supervision (pfjax.train.aux2d): targets against a float64 NumPy loop, the loss."""
import jax.numpy as jnp
import numpy as np

import train_synthetic as syn
from pfjax.geometry import box_corners, encode_boxes
from pfjax.train.aux2d import MIN_DEPTH, aux_2d_loss, aux_2d_targets


def reference_targets(boxes, labels, mask, lidar2img, h, w, stride):
    """Token by token, box by box, in float64."""
    n_cam = lidar2img.shape[0]
    out_l = np.full((n_cam, h, w), -1)
    out_d = np.zeros((n_cam, h, w))
    for n in range(n_cam):
        rects = []
        for g in range(len(boxes)):
            c = box_corners(boxes[g]["center"], boxes[g]["size"], boxes[g]["yaw"])
            p = np.c_[c, np.ones(8)] @ lidar2img[n].T.astype(np.float64)
            if not mask[g] or labels[g] < 0 or p[:, 2].min() <= MIN_DEPTH:
                continue
            uv = p[:, :2] / p[:, 2:3]
            rects.append((p[:, 2].mean(), uv.min(0), uv.max(0), labels[g]))
        for i in range(h):
            for j in range(w):
                u, v = (j + 0.5) * stride, (i + 0.5) * stride
                hits = [r for r in rects if r[1][0] <= u <= r[2][0] and r[1][1] <= v <= r[2][1]]
                if hits:
                    d, _, _, lab = min(hits, key=lambda r: r[0])
                    out_l[n, i, j], out_d[n, i, j] = lab, d
    return out_l, out_d


def test_targets_match_float64_reference():
    rng = np.random.default_rng(3)
    w_img, h_img, stride = 64, 32, 4
    l2i = syn.cameras(w_img, h_img, f=24.0)                    # front (+x) and back (-x) cameras
    g = 12
    centre = np.c_[rng.uniform(-15, 15, g), rng.uniform(-6, 6, g), rng.uniform(-1.5, 0.5, g)]
    centre[0] = [0.2, 0.0, 0.0]                                 # straddles both image planes: dropped
    centre[1] = centre[2] + [3.0, 0.3, 0.0]                     # overlapping pair: the front-most wins
    size = np.c_[rng.uniform(0.6, 2.5, g), rng.uniform(0.6, 5, g), rng.uniform(1, 2, g)]
    yaw = rng.uniform(-np.pi, np.pi, g)
    labels = rng.integers(0, 10, g)
    mask = rng.uniform(size=g) > 0.15
    mask[:3] = True
    code = encode_boxes(centre, size, yaw, np.zeros((g, 2)))
    got_l, got_d = aux_2d_targets(gt_boxes=jnp.asarray(code, jnp.float32), gt_labels=jnp.asarray(labels),
                                  gt_mask=jnp.asarray(mask), lidar2img=jnp.asarray(l2i), h=h_img // stride,
                                  w=w_img // stride, stride=stride)
    want_l, want_d = reference_targets([dict(center=centre[i], size=size[i], yaw=yaw[i]) for i in range(g)],
                                       labels, mask, l2i, h_img // stride, w_img // stride, stride)
    got_l, got_d = np.asarray(got_l), np.asarray(got_d)
    assert (want_l >= 0).mean() > 0.1                           # the scene really covers tokens
    # Float32 vs float64 may flip a token exactly on a rectangle edge; nothing else may differ.
    assert (got_l != want_l).mean() < 0.01
    same = (got_l == want_l) & (want_l >= 0)
    np.testing.assert_allclose(got_d[same], want_d[same], rtol=1e-4)


def test_loss_is_small_for_the_right_answer_and_large_for_a_wrong_one():
    labels = jnp.array([[[-1, 2], [0, -1]]])                   # [N=1, h=2, w=2]
    depth = jnp.array([[[0.0, 12.0], [30.0, 0.0]]])
    right = jnp.full((1, 2, 2, 11), -12.0)
    right = right.at[0, 0, 1, 2].set(12.0).at[0, 1, 0, 0].set(12.0)
    right = right.at[..., 10].set(jnp.log(jnp.maximum(depth, 1.0)))
    assert float(aux_2d_loss(right, labels, depth)) < 1e-4
    wrong = right.at[0, 0, 1, 2].set(-12.0).at[0, 0, 1, 5].set(12.0)          # wrong class on one token
    assert float(aux_2d_loss(wrong, labels, depth)) > 1.0
    far = right.at[0, 1, 0, 10].add(1.0)                                      # depth off by e on one token
    np.testing.assert_allclose(float(aux_2d_loss(far, labels, depth)), 0.5, atol=1e-3)