"""Track re-localisation (pfjax.models.relocalisation, model.relocalise_radius): the rule against a float64
loop, permutation equivariance over tracks, and in the model: a live track starts on its proposal, which
leaves the fresh queries and is never born again."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train_synthetic as syn
from pfjax import models, tracker
from pfjax.configs import get_config, override
from pfjax.models.centre_head import lift_proposals
from pfjax.models.heads import normalize_centre
from pfjax.models.relocalisation import relocalise
from pftrack_helpers import jitted_forward


def reference(track, valid, prop, score, radius):
    """Proposal by proposal in float64: its owner is the nearest live track within the radius; each track
    then moves onto the best-scoring proposal it owns."""
    track, prop = track.astype(np.float64), prop.astype(np.float64)
    owner = np.full(len(prop), -1)
    for p in range(len(prop)):
        d = [np.hypot(*(track[k, :2] - prop[p, :2])) if valid[k] else np.inf for k in range(len(track))]
        if min(d) <= radius:
            owner[p] = int(np.argmin(d))
    out, taken = track.copy(), np.zeros(len(prop), bool)
    for k in range(len(track)):
        mine = [p for p in range(len(prop)) if owner[p] == k]
        if mine:
            best = max(mine, key=lambda p: score[p])
            out[k], taken[best] = prop[best], True
    return out, taken


def _case(seed, k=9, p=14):
    rng = np.random.default_rng(seed)
    track = rng.uniform(-10, 10, (k, 3)).astype(np.float32)
    prop = np.concatenate([track[:5] + rng.normal(0, 1.2, (5, 3)), rng.uniform(-10, 10, (p - 5, 3))]).astype(np.float32)
    valid = rng.random(k) < 0.8
    return track, valid, prop, rng.normal(size=p).astype(np.float32)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_relocalise_matches_float64_loop(seed):
    track, valid, prop, score = _case(seed)
    got, taken = jax.jit(relocalise, static_argnums=4)(track, valid, prop, score, 2.0)
    want, want_taken = reference(track, valid, prop, score, 2.0)
    np.testing.assert_allclose(np.asarray(got), want, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(taken), want_taken)
    assert want_taken.any() and not want_taken.all()                  # the case exercises both
    assert np.all(np.asarray(got)[~valid] == track[~valid])           # a dead slot never moves
    assert np.asarray(taken).sum() == (np.abs(np.asarray(got) - track).sum(1) > 0).sum()   # one proposal per move


def test_relocalise_is_permutation_equivariant_over_tracks():
    track, valid, prop, score = _case(4)
    perm = np.random.default_rng(5).permutation(len(track))
    got, taken = relocalise(track, valid, prop, score, 2.0)
    got_p, taken_p = relocalise(track[perm], valid[perm], prop, score, 2.0)
    np.testing.assert_allclose(np.asarray(got_p), np.asarray(got)[perm], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(taken_p), np.asarray(taken))


def _forward(cfg, state):
    params = jax.jit(lambda r: models.init(r, cfg))(jax.random.PRNGKey(0))
    frame = models.dummy_frame(cfg)
    frame = dict(frame, lidar2img=jnp.asarray(syn.cameras(64, 32)),
                 images=jax.random.randint(jax.random.PRNGKey(1), frame["images"].shape, 0, 255).astype(jnp.uint8))
    out, _ = jitted_forward(cfg)(params, state, frame)
    return out, frame


def test_a_live_track_starts_on_its_proposal_which_leaves_the_fresh_queries():
    # 24 slots > 16 fresh queries, every fresh query a birth candidate: births count the valid ones
    base = override(get_config("tiny"), centre_head=True, point_sampling=True, num_proposals=5, dropout=0.0,
                    num_slots=24, record_threshold=-1.0, class_filter=False)
    cfg = override(base, relocalise_radius=500.0)                    # every proposal is near the one track
    state = tracker.init_state(cfg)
    state = state.replace(live=state.live.at[2].set(True), ref=state.ref.at[2].set(jnp.asarray([0.6, 0.4, 0.5])))
    out, frame = _forward(cfg, state)
    m, k = cfg.model.num_queries, cfg.model.num_proposals
    props = lift_proposals(out.centre_out, frame["lidar2img"], k=k, stride=cfg.model.centre_stride,
                           owners=cfg.model.centre_owners)
    best = int(jnp.argmax(props["logits"].max(-1)))
    want = np.clip(np.asarray(normalize_centre(props["centre"][best], cfg.model.pc_range)), 0, 1)
    np.testing.assert_allclose(np.asarray(out.query_ref[m + 2]), want, atol=1e-6)
    valid = np.asarray(out.valid)
    assert not valid[m - k + best] and valid[:m].sum() == m - 1
    assert valid[m:].tolist() == np.asarray(state.live).tolist()
    # the withdrawn query is never born, whatever its score
    _, aux = tracker.life_cycle(cfg, state, out)
    assert int(aux["births"]) == m - 1
    # off: the same model leaves the track where it was and every fresh query in
    off, _ = _forward(base, state)
    np.testing.assert_allclose(np.asarray(off.query_ref[m + 2]), [0.6, 0.4, 0.5], atol=1e-6)
    assert np.asarray(off.valid)[:m].all() and int(tracker.life_cycle(base, state, off)[1]["births"]) == m


def test_relocalise_radius_needs_proposals():
    with pytest.raises(ValueError, match="relocalise_radius"):
        override(get_config("tiny"), relocalise_radius=2.0)
    with pytest.raises(ValueError, match="relocalise_radius"):
        override(get_config("tiny"), centre_head=True, num_proposals=4, relocalise_radius=-1.0)
