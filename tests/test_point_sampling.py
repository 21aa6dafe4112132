"""model.point_sampling (pfjax.models.point_sampling): bilinear sampling against scipy, locality,
visibility and query permutation equivariance, and the model wiring."""
import jax
import jax.numpy as jnp
import numpy as np
from scipy.ndimage import map_coordinates

import train_synthetic as syn
from pfjax.configs import get_config, override
from pfjax.models.point_sampling import PointSampling, bilinear

N, H, W, C, STRIDE = 2, 4, 8, 3, 8


def test_bilinear_matches_scipy_map_coordinates():
    rng = np.random.default_rng(0)
    fmap = rng.normal(size=(N, H, W, C)).astype(np.float32)
    uv = rng.uniform([-12, -12], [W * STRIDE + 12, H * STRIDE + 12], size=(N, 50, 2)).astype(np.float32)
    got, inside = bilinear(jnp.asarray(fmap), jnp.asarray(uv), STRIDE)
    x, y = uv[..., 0] / STRIDE - 0.5, uv[..., 1] / STRIDE - 0.5     # token-centre coordinates
    for n in range(N):
        for c in range(C):   # zero outside the map, like the 4 taps of a zero-padded image
            ref = map_coordinates(np.pad(fmap[n, ..., c], 1), [y[n] + 1, x[n] + 1], order=1, mode="constant")
            np.testing.assert_allclose(np.asarray(got[n, :, c]), ref, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(inside), (x > -1) & (x < W) & (y > -1) & (y < H))


def _sampler(image_logits=False):
    l2i = jnp.asarray(syn.cameras(W * STRIDE, H * STRIDE, 20.0), jnp.float32)
    fmap = jax.random.normal(jax.random.PRNGKey(1), (N, H, W, 16))
    aux = jax.random.normal(jax.random.PRNGKey(2), (N, H, W, 11)) if image_logits else None
    mod = PointSampling(16, STRIDE)
    ref = jax.random.uniform(jax.random.PRNGKey(3), (12, 3), minval=-30.0, maxval=30.0)
    params = mod.init(jax.random.PRNGKey(0), fmap, aux, l2i, ref)
    return (lambda f, r: mod.apply(params, f, aux, l2i, r)), fmap, l2i, ref


def test_point_sampling_reads_only_the_features_under_the_projection():
    from pfjax.geometry import project_points

    f, fmap, l2i, ref = _sampler(image_logits=True)
    out = np.asarray(f(fmap, ref))
    uv, d = project_points(np.asarray(l2i, np.float64), np.asarray(ref, np.float64))      # [N, Q, 2], [N, Q]
    x, y = uv[..., 0] / STRIDE - 0.5, uv[..., 1] / STRIDE - 0.5
    seen = ((x > -1) & (x < W) & (y > -1) & (y < H) & (d > 0.5)).any(0)
    assert seen.any() and (~seen).any()
    np.testing.assert_array_equal(out[~seen], 0.0)            # no camera sees it: nothing added
    assert (np.abs(out[seen]).sum(-1) > 0).all()
    # Changing the map where no query projects changes nothing; under query 0's projection, query 0 only.
    q = int(np.flatnonzero(seen)[0])
    n = int(np.flatnonzero((x[:, q] > -1) & (x[:, q] < W) & (y[:, q] > -1) & (y[:, q] < H) & (d[:, q] > 0.5))[0])
    taps = {(n, int(np.clip(np.floor(y[n, q]) + dy, 0, H - 1)), int(np.clip(np.floor(x[n, q]) + dx, 0, W - 1)))
            for dx in (0, 1) for dy in (0, 1)}
    others = [i for i in range(len(ref)) if i != q and not any(
        abs(y[m, i] - r) < 1 and abs(x[m, i] - c) < 1 and d[m, i] > 0.5 for (m, r, c) in taps)]
    bumped = fmap
    for (m, r, c) in taps:
        bumped = bumped.at[m, r, c].add(5.0)
    out2 = np.asarray(f(bumped, ref))
    assert np.abs(out2[q] - out[q]).max() > 1e-3
    np.testing.assert_allclose(out2[others], out[others], atol=1e-5)


def test_point_sampling_is_permutation_equivariant_over_queries():
    f, fmap, _, ref = _sampler()
    perm = np.random.default_rng(0).permutation(len(ref))
    np.testing.assert_allclose(np.asarray(f(fmap, ref[perm])), np.asarray(f(fmap, ref))[perm], atol=1e-5)


def test_model_with_point_sampling_builds_and_steps():
    from pfjax import models, tracker

    for extra in (dict(), dict(aux_2d=True, point_sampling_layers=True)):
        cfg = override(get_config("tiny"), point_sampling=True, **extra)
        p = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
        assert "point_sampling" in p
        out, _ = jax.eval_shape(lambda p: models.frame_forward(p, cfg, tracker.init_state(cfg),
                                                                models.dummy_frame(cfg), train=False), p)
        assert out.refined_logits.shape == (cfg.model.num_queries + cfg.tracker.num_slots, 10)
