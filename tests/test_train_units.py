"""Training pieces without the model: losses, clips, optimiser, MOTR-style assignment."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfjax.data.types import SceneData
from pfjax.train import assignment, clips, losses, optim


def _scene(t=5, g=4, f=3, n=2, hw=(24, 40), empty_frames=(), seed=0):
    rng = np.random.default_rng(seed)
    h, w = hw
    mask = np.ones((t, g), bool)
    mask[:, -1] = False
    for e in empty_frames:
        mask[e] = False
    l2g = np.repeat(np.eye(4)[None], t, 0)
    l2g[:, 0, 3] = np.arange(t) * 2.0
    k = np.array([[20.0, 0, w / 2, 0], [0, 20.0, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    return SceneData(
        name="s", token="tok", sample_tokens=[f"t{i}" for i in range(t)], camera_names=("A", "B")[:n],
        images=rng.integers(0, 255, (t, n, h, w, 3), dtype=np.uint8),
        lidar2img=np.broadcast_to(k, (t, n, 4, 4)).astype(np.float32).copy(), l2g=l2g,
        timestamp=np.arange(t) * 0.5 + 100.0,
        gt_boxes=rng.normal(size=(t, g, 10)).astype(np.float32), gt_labels=np.where(mask, 1, -1).astype(np.int32),
        gt_ids=np.where(mask, np.arange(g), -1).astype(np.int32), gt_mask=mask,
        gt_future=rng.normal(size=(t, g, f, 2)).astype(np.float32), gt_future_mask=np.ones((t, g, f), bool),
        gt_visibility=np.zeros((t, g), np.int32), gt_num_lidar_pts=mask.astype(np.int32),
        gt_num_radar_pts=np.zeros((t, g), np.int32), gt_tokens=np.full((t, g), "", object),
        instance_tokens=[str(i) for i in range(g)])


# ------------------------------------------------------------------ losses
def test_focal_loss_matches_formula_and_normalisation():
    logits = jnp.array([[2.0, -1.0], [0.5, 0.3], [-3.0, 1.0]])
    gt_boxes = jnp.zeros((2, 10))
    out = losses.detection_losses(logits=logits, boxes=jnp.ones((3, 10)), gt_index=jnp.array([1, -1, 0]),
                                  gt_boxes=gt_boxes, gt_labels=jnp.array([0, 1]), query_mask=jnp.array([True, True, False]))
    p = jax.nn.sigmoid(logits)
    tgt = np.array([[0, 1], [0, 0], [1, 0]], float)
    ce = -(tgt * np.log(p) + (1 - tgt) * np.log(1 - p))
    pt = p * tgt + (1 - p) * (1 - tgt)
    fl = np.where(tgt, 0.25, 0.75) * (1 - pt) ** 2 * ce
    # query 2 is masked; 1 positive (query 0)
    np.testing.assert_allclose(out["cls"], 2.0 * fl[:2].sum() / 1, rtol=1e-5)
    np.testing.assert_allclose(out["l1"], 0.25 * (8 * 1 + 2 * 0.2), rtol=1e-5)
    assert int(out["num_pos"]) == 1


def test_l1_ignores_nan_targets_and_motion_targets():
    out = losses.detection_losses(logits=jnp.zeros((1, 10)), boxes=jnp.zeros((1, 10)), gt_index=jnp.array([0]),
                                  gt_boxes=jnp.full((1, 10), jnp.nan).at[0, :8].set(1.0),
                                  gt_labels=jnp.array([3]), query_mask=jnp.array([True]))
    np.testing.assert_allclose(out["l1"], 0.25 * 8, rtol=1e-6)
    boxes = jnp.zeros((1, 10)).at[0, :2].set(jnp.array([1.0, 2.0]))
    fut = jnp.array([[[2.0, 2.0], [4.0, 3.0], [9.0, 9.0]]])
    disp, m = losses.motion_targets(gt_boxes=boxes, gt_future=fut, gt_future_mask=jnp.array([[True, True, False]]))
    np.testing.assert_allclose(disp[0, :2], [[1.0, 0.0], [2.0, 1.0]])
    assert m.tolist() == [[True, True, False]]
    l = losses.motion_loss(motion=jnp.zeros((2, 3, 2)), gt_index=jnp.array([0, -1]), gt_boxes=boxes,
                           gt_future=fut, gt_future_mask=jnp.array([[True, True, False]]),
                           query_mask=jnp.array([True, True]))
    np.testing.assert_allclose(l, 0.5 * (1 + 3) / 2, rtol=1e-6)


# ------------------------------------------------------------------ clips
def test_clip_index_repeats_first_frame_and_skips_empty():
    sc = _scene(t=5, empty_frames=(0, 1, 2))
    idx = clips.clip_index([sc], 3)
    # clips ending at frames 0 and 1 hold only empty frames -> skipped; frame 2's clip holds 0,1,2 (empty) -> skipped
    assert idx.tolist() == [[0, 1, 2, 3], [0, 2, 3, 4]]
    idx = clips.clip_index([_scene(t=3)], 3)
    assert idx.tolist() == [[0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 2]]


def test_valid_flag_drops_gt_no_sensor_sees():
    """valid_flag (released code: use_valid_flag=True): GT with 0 LiDAR + 0 radar points are no
    targets; a frame whose GT are all such holds no clip; valid_flag=False keeps every annotation."""
    sc = _scene(t=4, g=3)
    sc.gt_num_lidar_pts[:] = 0
    sc.gt_num_lidar_pts[1, 0] = 5                  # frame 1: object 0 seen by LiDAR
    sc.gt_num_radar_pts[3, 1] = 1                  # frame 3: object 1 seen only by radar
    assert clips.target_mask(sc).tolist() == [[False] * 3, [True, False, False], [False] * 3,
                                              [False, True, False]]
    assert clips.clip_index([sc], 1).tolist() == [[0, 1], [0, 3]]
    assert clips.clip_index([sc], 1, valid_flag=False).tolist() == [[0, f] for f in range(4) if sc.gt_mask[f].any()]
    on = clips.ClipSampler([sc], clip_len=1, image_size=(40, 24))
    off = clips.ClipSampler([sc], clip_len=1, image_size=(40, 24), valid_flag=False)
    c = on.clip(on.index[0], np.random.default_rng(0))
    assert c["targets"]["gt_mask"][0].tolist() == [True, False, False]
    c = off.clip(np.array([0, 1]), np.random.default_rng(0))
    assert c["targets"]["gt_mask"][0].tolist() == sc.gt_mask[1].tolist()


def test_batches_are_a_function_of_step_and_seed():
    sampler = clips.ClipSampler([_scene(), _scene(seed=1)], clip_len=3, image_size=(32, 16), resize_range=(1.0, 1.3))
    a = sampler.batch(7, batch_size=3, seed=0)
    b = sampler.batch(7, batch_size=3, seed=0)
    jax.tree.map(np.testing.assert_array_equal, a, b)
    assert a["frames"]["images"].shape == (3, 3, 2, 16, 32, 3)
    assert a["targets"]["gt_future"].shape == (3, 3, 4, 3, 2)
    # every clip of an epoch appears once
    n = len(sampler)
    pos = np.concatenate([clips.batch_positions(n, 2, s, 0) for s in range(n // 2)])
    assert sorted(pos.tolist()) == list(range(2 * (n // 2))) or len(set(pos.tolist())) == len(pos)


def test_prev2cur_identity_for_repeated_frames():
    sc = _scene(t=3)
    sampler = clips.ClipSampler([sc], clip_len=3, image_size=(40, 24))
    c = sampler.clip(sampler.index[1], np.random.default_rng(0))    # frames 0, 0, 1
    np.testing.assert_allclose(c["frames"]["prev2cur"][1], np.eye(4))
    np.testing.assert_allclose(c["frames"]["prev2cur"][2], sc.prev2cur[1], atol=1e-6)


@pytest.mark.parametrize("scale", [1.0, 1.4])
def test_resize_crop_keeps_projection_consistent(scale):
    rng = np.random.default_rng(3)
    h0, w0 = 30, 50
    img = np.zeros((1, 1, h0, w0, 3), np.uint8)
    k = np.array([[20.0, 0, 25, 0], [0, 20.0, 15, 0], [0, 0, 1, 0], [0, 0, 0, 1]], np.float32)
    p = np.array([0.3, -0.2, 2.0, 1.0])
    u = k @ p
    u0, v0 = int(round(u[0] / u[2])), int(round(u[1] / u[2]))
    img[0, 0, v0 - 1:v0 + 2, u0 - 1:u0 + 2] = 255
    out, l2i = clips.resize_crop(img, k[None, None], out_size=(40, 24), scale=scale, rng=rng)
    q = l2i[0, 0] @ p
    uq, vq = q[0] / q[2], q[1] / q[2]
    ys, xs = np.nonzero(out[0, 0, ..., 0] > 100)
    assert abs(xs.mean() - uq) < 1.0 and abs(ys.mean() - vq) < 1.0


# ------------------------------------------------------------------ optimiser
def test_backbone_gets_a_tenth_of_the_lr():
    from pfjax.configs import get_config
    t = get_config("tiny_f1").train.replace(warmup_steps=0, weight_decay=0.0, grad_clip=1e9)
    tx = optim.make_optimizer(t, 100)
    params = {"backbone": {"w": jnp.ones(3)}, "head": {"w": jnp.ones(3)}}
    grads = jax.tree.map(jnp.ones_like, params)
    upd, _ = tx.update(grads, tx.init(params), params)
    np.testing.assert_allclose(upd["backbone"]["w"] / upd["head"]["w"], 0.1, rtol=1e-5)
    assert optim.param_labels(params) == {"backbone": {"w": "backbone"}, "head": {"w": "rest"}}
    # the track-history parts take train.past_lr_mult of it
    tx = optim.make_optimizer(t.replace(past_lr_mult=20.0), 100)
    params = {"history_smoothing": {"w": jnp.ones(3)}, "head": {"w": jnp.ones(3)}}
    upd, _ = tx.update(jax.tree.map(jnp.ones_like, params), tx.init(params), params)
    np.testing.assert_allclose(upd["history_smoothing"]["w"] / upd["head"]["w"], 20.0, rtol=1e-5)


def test_paper_f_tracker_stage_leaves_the_backbone_fixed():
    """paper_f_f3 (the paper's full-resolution recipe: f3 on a fixed f1 backbone): an AdamW step with weight
    decay moves every parameter but the backbone's."""
    from pfjax.configs import get_config
    cfg = get_config("paper_f_f3")
    assert cfg.model.image_size == (1600, 640) and cfg.train.stage == "f3" and cfg.train.clip_len == 3
    tx = optim.make_optimizer(cfg.train.replace(warmup_steps=0), 100)
    params = {"backbone": {"w": jnp.ones(3)}, "head": {"w": jnp.ones(3)}}
    upd, _ = tx.update(jax.tree.map(jnp.ones_like, params), tx.init(params), params)
    assert np.all(np.asarray(upd["backbone"]["w"]) == 0.0) and np.all(np.asarray(upd["head"]["w"]) < 0.0)


def test_schedule_warmup_then_cosine():
    s = optim.schedule(lr=2e-4, warmup_steps=500, total_steps=5000)
    assert float(s(0)) == 0.0 and abs(float(s(500)) - 2e-4) < 1e-9 and float(s(5000)) < 1e-6


# ------------------------------------------------------------------ assignment
class _Out:
    def __init__(self, m, k, c=4, h=3, f=2, layers=2, seed=0):
        r = np.random.default_rng(seed)
        q = m + k
        self.cls_logits = jnp.asarray(r.normal(size=(layers, q, 10)), jnp.float32)
        self.boxes = jnp.asarray(r.normal(size=(layers, q, 10)), jnp.float32)
        self.features = jnp.asarray(r.normal(size=(q, c)), jnp.float32)
        self.refined_ref = jnp.asarray(r.uniform(size=(q, 3)), jnp.float32)
        self.queue_feat = jnp.zeros((q, h, c))
        self.queue_mask = jnp.ones((q, h), bool)
        self.motion = jnp.zeros((q, f, 2))
        self.valid = jnp.ones((q,), bool)


def test_motr_assignment_keeps_drops_and_births():
    m, k = 5, 3
    live = jnp.array([True, True, False])
    slot_gt = jnp.array([7, 9, -1], jnp.int32)
    out = _Out(m, k)
    out.valid = jnp.concatenate([jnp.ones(m, bool), live])
    targets = dict(gt_boxes=jnp.asarray(np.random.default_rng(1).normal(size=(4, 10)), jnp.float32),
                   gt_labels=jnp.array([0, 1, 2, -1]), gt_ids=jnp.array([3, 7, 5, -1]),
                   gt_mask=jnp.array([True, True, True, False]))
    layer_index, refined_index = assignment.assign(out, live, slot_gt, targets, num_queries=m)
    # slot 0 holds instance 7 (GT column 1); slot 1's instance 9 is absent -> background
    assert refined_index[m:].tolist() == [1, -1, -1]
    assert (layer_index[:, m] == 1).all()
    for row in np.asarray(layer_index[:, :m]):  # fresh queries take exactly the GT no track holds
        assert sorted(row[row >= 0].tolist()) == [0, 2]
    scores = jnp.arange(m + k, dtype=jnp.float32)
    source, new_track, overflow = assignment.track_sources(refined_index, scores, num_queries=m)
    born = np.flatnonzero(np.asarray(refined_index[:m]) >= 0)
    assert int(source[0]) == m + 0                          # kept: its own query
    assert sorted(np.asarray(source[1:]).tolist()) == sorted(born.tolist())   # births into free slots
    assert new_track.tolist() == [False, True, True] and not bool(overflow)
    slot_gt2 = assignment.slot_instances(source, refined_index, targets["gt_ids"])
    assert int(slot_gt2[0]) == 7 and sorted(np.asarray(slot_gt2[1:]).tolist()) == [3, 5]
    # more births than free slots: overflow carried as data
    _, ri = assignment.assign(out, jnp.ones(k, bool), jnp.array([7, 3, 8], jnp.int32),
                              dict(targets, gt_ids=jnp.array([3, 7, 11, 12]), gt_labels=jnp.array([0, 1, 2, 3]),
                                   gt_mask=jnp.ones(4, bool)), num_queries=m)
    src, _, ov = assignment.track_sources(ri, scores, num_queries=m)
    assert bool(ov) and (np.asarray(src) >= 0).sum() == 3


def test_fresh_on_tracked_matches_held_gt_as_positives_that_are_not_born():
    """train.fresh_on_tracked: the fresh queries take every GT column (also the one slot 0 holds) as
    positives; the one on the held GT is neither born nor a false-positive track."""
    m, k = 5, 5
    live = jnp.array([True, False, False, False, False])
    slot_gt = jnp.array([7, -1, -1, -1, -1], jnp.int32)
    out = _Out(m, k)
    out.valid = jnp.concatenate([jnp.ones(m, bool), live])
    targets = dict(gt_boxes=jnp.asarray(np.random.default_rng(1).normal(size=(3, 10)), jnp.float32),
                   gt_labels=jnp.array([0, 1, 2]), gt_ids=jnp.array([3, 7, 5]), gt_mask=jnp.ones(3, bool))
    layer_index, refined_index = assignment.assign(out, live, slot_gt, targets, num_queries=m, fresh_on_tracked=True)
    for row in np.asarray(layer_index[:, :m]):
        assert sorted(row[row >= 0].tolist()) == [0, 1, 2]          # the held column 1 too
    assert int(refined_index[m]) == 1                                # the track keeps its GT
    born = assignment.untracked(refined_index, live, slot_gt, targets, num_queries=m)
    on_held = int(np.flatnonzero(np.asarray(refined_index[:m]) == 1)[0])
    assert int(born[on_held]) == assignment.ON_HELD and int(born[m]) == 1
    scores = jnp.full((m + k,), 0.5).at[on_held].set(0.99)          # the best-scoring fresh query
    source, _, _ = assignment.track_sources(born, scores, num_queries=m, fp_tracks=2)
    assert on_held not in np.asarray(source).tolist()               # not born, not a false-positive track
    slot_gt2 = assignment.slot_instances(source, born, targets["gt_ids"])
    assert sorted(np.asarray(slot_gt2).tolist()) == [-1, -1, 3, 5, 7]   # one slot per instance + 2 false-positive
    # off (the released assignment): the fresh queries never take the held column
    layer_index, _ = assignment.assign(out, live, slot_gt, targets, num_queries=m)
    assert all(1 not in row.tolist() for row in np.asarray(layer_index[:, :m]))


def test_false_positive_tracks_are_born_holding_no_instance_then_background_and_dropped():
    """train.fp_tracks (MOTR's false-positive track insertion): the best unmatched fresh queries
    take the slots the matched ones leave, hold NO_GT, and are background (then dropped) next frame."""
    m, k = 5, 4
    refined_index = jnp.array([-1, -1, 0, -1, -1, 1, -1, -1, -1], jnp.int32)     # fresh 2 matched, slot 0 kept
    scores = jnp.array([0.9, 0.1, 0.2, 0.8, 0.3, 0.5, 0.5, 0.5, 0.5])
    gt_ids = jnp.array([30, 31])
    src0, _, _ = assignment.track_sources(refined_index, scores, num_queries=m)
    assert sorted(np.asarray(src0).tolist()) == [-1, -1, 2, m]                      # off: the matched one only
    src, new_track, overflow = assignment.track_sources(refined_index, scores, num_queries=m, fp_tracks=2)
    assert sorted(np.asarray(src).tolist()) == [0, 2, 3, m] and not bool(overflow)  # + the two best unmatched
    slot_gt = assignment.slot_instances(src, refined_index, gt_ids)
    held = dict(zip(np.asarray(src).tolist(), np.asarray(slot_gt).tolist()))
    assert held == {m: 31, 2: 30, 0: assignment.NO_GT, 3: assignment.NO_GT}
    # one free slot: the matched query (score 0.2) takes it before unmatched ones (0.9, 0.8)
    three_kept = refined_index.at[m + 1:m + 3].set(jnp.array([0, 1]))
    src, _, overflow = assignment.track_sources(three_kept, scores, num_queries=m, fp_tracks=3)
    assert sorted(np.asarray(src).tolist()) == [2, m, m + 1, m + 2] and not bool(overflow)
    # next frame: the NO_GT slots are background and not kept
    slot_index, _ = assignment.track_targets(jnp.ones(k, bool), slot_gt, gt_ids, jnp.ones(2, bool))
    assert [int(slot_index[i]) for i in range(k) if int(slot_gt[i]) == assignment.NO_GT] == [-1, -1]


def test_next_state_writes_matched_queries_with_tracker_pieces():
    from pfjax.configs import get_config
    from pfjax.tracker import init_state
    cfg = get_config("tiny_f3")
    m, k, c = cfg.model.num_queries, cfg.tracker.num_slots, cfg.model.embed_dim
    r = np.random.default_rng(0)

    class O:
        pass
    out = O()
    q = m + k
    for name, shape in dict(features=(q, c), refined_ref=(q, 3), refined_boxes=(q, 10), refined_logits=(q, 10),
                            motion=(q, cfg.model.fut_len, 2), queue_feat=(q, cfg.model.hist_len, c)).items():
        setattr(out, name, jnp.asarray(r.normal(size=shape), jnp.float32))
    out.queue_mask = jnp.ones((q, cfg.model.hist_len), bool)
    out.scores = jax.nn.sigmoid(out.refined_logits.max(-1))
    out.labels = out.refined_logits.argmax(-1)
    refined_index = jnp.full((q,), -1, jnp.int32).at[2].set(0).at[5].set(1)
    state, slot_gt = assignment.next_state(cfg, init_state(cfg), out, refined_index, jnp.array([40, 41] + [-1] * 14))
    assert int(state.live.sum()) == 2 and sorted(np.asarray(slot_gt[state.live]).tolist()) == [40, 41]
    i = int(np.flatnonzero(np.asarray(slot_gt) == 40)[0])
    np.testing.assert_allclose(state.feat[i], out.features[2])
    assert int(state.frame_index) == 1


def test_init_from_a_checkpoint_with_other_modules_reads_the_common_arrays(tmp_path):
    """``pfjax train --init``: a checkpoint without the motion head initialises a model with one
    (head from ``fill``), and one with it initialises a model without (head left out)."""
    import jax
    import numpy as np
    import orbax.checkpoint as ocp
    from flax.traverse_util import flatten_dict

    from pfjax import models
    from pfjax.configs import get_config, override
    from pfjax.errors import DatasetError
    from pfjax.models.load import load_params

    def random_params(cfg, seed):   # shapes of cfg's tree (traced, not compiled), random values
        rng = np.random.default_rng(seed)
        shapes = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
        return jax.tree.map(lambda a: rng.standard_normal(a.shape).astype(a.dtype), shapes)

    full, small = get_config("tiny"), override(get_config("tiny"), prediction=False)
    p_full, p_small = random_params(full, 1), random_params(small, 2)
    ck = ocp.StandardCheckpointer()
    ck.save((tmp_path / "small" / "params").absolute(), p_small)
    ck.wait_until_finished()
    lines = []
    calls = []
    got = flatten_dict(load_params(tmp_path / "small", p_full, fill=lambda: calls.append(1) or p_full, log=lines.append))
    assert calls == [1]                                          # a callable fill is called once, when needed
    want_small, want_full = flatten_dict(jax.device_get(p_small)), flatten_dict(jax.device_get(p_full))
    assert set(got) == set(want_full)
    for k, v in got.items():
        np.testing.assert_array_equal(v, want_small[k] if k in want_small else want_full[k])
    assert any(k[0] == "motion_head" for k in got) and not any(k[0] == "motion_head" for k in want_small)
    assert len(lines) == 1 and "freshly initialised" in lines[0] and "motion_head" in lines[0]
    with pytest.raises(DatasetError, match="motion_head"):        # exact tree asked: refused
        load_params(tmp_path / "small", p_full)
    ck.save((tmp_path / "full" / "params").absolute(), p_full)
    ck.wait_until_finished()
    load_params(tmp_path / "full", p_full, fill=lambda: calls.append(2))  # same tree: fill never called
    assert calls == [1]
    got = flatten_dict(load_params(tmp_path / "full", p_small, fill=p_small, log=lines.append))
    assert set(got) == set(want_small) and "unused" in lines[-1]
    for k, v in got.items():
        np.testing.assert_array_equal(v, want_full[k])


def test_init_from_a_shipped_model_dir_equals_its_params(tmp_path):
    """``--init pfjax/assets/model``-style source (params.msgpack + config.json): the same arrays
    as the exported params, and a sub-tree read with fill like an orbax checkpoint."""
    import jax
    import numpy as np
    from flax.traverse_util import flatten_dict

    from pfjax import models
    from pfjax.configs import get_config, override
    from pfjax.models.export import save_model
    from pfjax.models.load import load_params

    full, small = get_config("tiny"), override(get_config("tiny"), prediction=False)
    shapes = jax.eval_shape(lambda r: models.init(r, full), jax.random.PRNGKey(0))
    rng = np.random.default_rng(3)
    p_full = jax.tree.map(lambda a: rng.standard_normal(a.shape).astype(a.dtype), shapes)
    save_model(p_full, "tiny", tmp_path / "model")
    got = flatten_dict(load_params(tmp_path / "model", shapes))
    want = flatten_dict(p_full)
    assert set(got) == set(want)
    for k, v in want.items():
        np.testing.assert_array_equal(got[k], v)
        assert got[k].dtype == v.dtype
    p_small = jax.eval_shape(lambda r: models.init(r, small), jax.random.PRNGKey(0))
    fill = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), p_small)
    got = flatten_dict(load_params(tmp_path / "model", p_small, fill=fill, log=lambda s: None))
    assert set(got) == set(flatten_dict(p_small)) and not any(k[0] == "motion_head" for k in got)
    for k, v in got.items():
        np.testing.assert_array_equal(v, want[k])


def test_f5_stage_is_f3_with_five_frame_clips_and_queue_and_inits_from_f3():
    """The released code's f5 stage: 5-frame clips and a 5-frame query queue at lr 1e-4; the queue
    length changes no parameter shape, so an f3 checkpoint initialises it."""
    from pfjax import models
    from pfjax.configs import get_config

    f3, f5 = get_config("f3"), get_config("f5")
    assert (f5.train.clip_len, f5.model.hist_len, f5.train.lr) == (5, 5, 1e-4)
    assert (f3.train.clip_len, f3.model.hist_len) == (3, 3) and f5.train.stage == "f5"
    assert f5.model.replace(hist_len=3) == f3.model
    shapes = [jax.tree.map(lambda x: x.shape, jax.eval_shape(lambda r: models.init(r, c), jax.random.key(0)))
              for c in (f3, f5)]
    assert shapes[0] == shapes[1]
    # a 5-frame clip with a 5-frame queue traces through the training loss (shapes only)
    import train_synthetic as syn
    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler
    tiny = get_config("tiny_f3:hist_len=5,clip_len=5")
    clip = jax.tree.map(lambda x: x[0], make_sampler(tiny, [syn.scene(0)]).batch(0, batch_size=1, seed=0))
    assert clip["frames"]["images"].shape[0] == 5
    params = jax.eval_shape(lambda r: models.init(r, tiny), jax.random.key(0))
    loss, _ = jax.eval_shape(lambda p, c: S.clip_loss(p, tiny, c, jax.random.key(0)), params, clip)
    assert loss.shape == ()


def test_fresh_on_tracked_clip_adds_positives_but_no_tracks():
    """train.fresh_on_tracked in a whole f3 clip: the same births (tracks per frame) as the released assignment,
    more positives (the fresh queries on the held GT); refused without tracker.birth_nms."""
    import train_synthetic as syn
    from pfjax import models
    from pfjax.configs import get_config, override
    from pfjax.train import step as S
    from pfjax.train.loop import make_sampler

    off = get_config("tiny_f3:birth_nms=True,nms_radius=(2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0)")
    on = override(off, fresh_on_tracked=True)
    with pytest.raises(ValueError, match="fresh_on_tracked"):
        get_config("tiny_f3:fresh_on_tracked=True")
    batch = make_sampler(on, [syn.scene(0)]).batch(0, batch_size=1, seed=0)
    params = jax.jit(lambda r: models.init(r, on))(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    _, a = jax.jit(lambda p, b: S.batch_loss(p, off, b, key))(params, batch)
    _, b = jax.jit(lambda p, b: S.batch_loss(p, on, b, key))(params, batch)
    assert int(a["num_tracks"]) > 0 and int(b["num_tracks"]) == int(a["num_tracks"])
    # every track's object stays in view in this clip: one more positive per track and frame
    assert int(b["num_pos"]) == int(a["num_pos"]) + int(a["num_tracks"])
