"""pfjax convert: the released PF-Track checkpoint layout <-> pfjax params (docs/CONVERT.md).

The full-size layout is checked against tests/data/pftrack_s_f3_keys.json (the released PF-Track-S f3
state_dict keys and shapes, written from the released source; its "how" field says how) at shape level;
conversion, strictness and tracking run on tiny_released (the same layout, scaled down)."""
import functools
import json
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pfjax.classes import DETECTION_CLASSES
from pfjax.cli import main
from pfjax.configs import get_config
from pfjax.convert import convert, counts, detect_stage, expected_keys, export
from pfjax.models.load import abstract_params
from pfjax.convert.mapping import CLASS_PERM, RELEASED_CLASSES
from pfjax.errors import DatasetError

TABLE = Path(__file__).parent / "data" / "pftrack_s_f3_keys.json"
BUFFERS = ("running_mean", "running_var", "num_batches_tracked")


@functools.lru_cache(maxsize=None)
def abstract(name):
    return abstract_params(get_config(name))


def released_table():
    return {k: tuple(s) for k, s in json.loads(TABLE.read_text())["keys"]}


def released_param_count(table, loss_constant=False):
    """model.parameters() of the released model: unique Parameters (the shared heads' copies 1-5 are the same
    tensors), no BatchNorm buffers; the loss's code_weights only when asked."""
    n = 0
    for k, s in table.items():
        if k.endswith(BUFFERS) or (("cls_branches." in k or "reg_branches." in k) and "branches.0." not in k):
            continue
        if k == "criterion.code_weights" and not loss_constant:
            continue
        n += math.prod(s)
    return n


def count(tree):
    return sum(math.prod(x.shape) for x in jax.tree_util.tree_leaves(tree))


@functools.lru_cache(maxsize=None)
def random_checkpoint(name="tiny_released", stage="f3", seed=0):
    """A checkpoint with the released key names and shapes for config ``name``, random values (shared heads as
    equal copies, positive BatchNorm variances)."""
    rng = np.random.default_rng(seed)
    sd = {}
    for k, s in expected_keys(get_config(name if stage == "f3" else f"{name}:query_feat=zeros,query_refinement=False,"
                                         "track_refinement=False,prediction=False"), stage).items():
        if k.endswith("num_batches_tracked"):
            sd[k] = np.array(1234, np.int64)
        elif k.endswith("running_var"):
            sd[k] = rng.uniform(0.5, 2.0, s).astype(np.float32)
        else:
            sd[k] = (rng.standard_normal(s) * 0.2).astype(np.float32)
    for k in sd:
        for br in ("cls_branches.", "reg_branches."):
            if br in k and f"{br}0." not in k:
                i = k.index(br) + len(br)
                sd[k] = sd[k[:i] + "0" + k[k.index(".", i):]]
    return sd


# ------------------------------------------------------------------------------ full-size layout
@pytest.mark.parametrize("name", ["paper_s", "paper_f"])
def test_paper_configs_are_the_released_model_key_for_key_and_shape_for_shape(name):
    table = released_table()
    assert len(table) == 1003
    want = expected_keys(get_config(name), "f3", abstract(name))
    assert want == table
    # parameter counts: pfjax's tree holds exactly the released model's parameters
    assert count(abstract(name)) == released_param_count(table) == 91_800_903
    assert released_param_count(table, loss_constant=True) == 91_800_913
    released = counts(get_config(name), "f3", abstract(name))
    assert all(t == j for b, (t, j) in released.items() if not b.startswith("loss"))


def test_f1_layout_is_the_f3_table_without_the_tracker_modules():
    cfg = get_config("paper_s:query_feat=zeros,query_refinement=False,track_refinement=False,prediction=False")
    want = expected_keys(cfg, "f1")
    table = released_table()
    assert want == {k: s for k, s in table.items() if not k.startswith("STReasoner.") and k != "query_feat_embedding.weight"}
    assert detect_stage(want) == "f1" and detect_stage(table) == "f3"


def test_a_non_released_config_is_refused_with_the_field():
    with pytest.raises(DatasetError, match="needs reasoning_layers='released'"):
        expected_keys(get_config("tiny_released:reasoning_layers=pfjax"), "f3")
    with pytest.raises(DatasetError, match="needs backbone='vovnet99'"):
        expected_keys(get_config("cpu_default"), "f3")


def test_released_options_are_off_by_default():
    for name in ("tiny", "cpu_default", "f1", "f3"):
        m = get_config(name).model
        assert (m.query_feat, m.pe_pixel_offset, m.reasoning_layers) == ("zeros", 0.5, "pfjax"), name
    with pytest.raises(ValueError, match="reasoning_layers='x'"):
        get_config("tiny:reasoning_layers=x")
    with pytest.raises(ValueError, match="query_feat='x'"):
        get_config("tiny:query_feat=x")


# ------------------------------------------------------------------------------ strictness
def test_convert_is_strict_and_names_the_first_bad_key_or_shape():
    cfg, ab = get_config("tiny_released"), abstract("tiny_released")
    sd = dict(random_checkpoint())
    params, table = convert(sd, cfg, "f3", ab)
    assert count(params) == count(ab) and len(table) == len(sd)
    assert jax.tree.map(np.shape, params) == jax.tree.map(lambda x: x.shape, dict(ab))

    missing = {k: v for k, v in sd.items() if k != "STReasoner.track_reg.4.weight"}
    with pytest.raises(DatasetError, match=r"no key STReasoner\.track_reg\.4\.weight"):
        convert(missing, cfg, "f3", ab)
    with pytest.raises(DatasetError, match=r"key extra\.weight is not part of the released f3 model"):
        convert({**sd, "extra.weight": np.zeros(3)}, cfg, "f3", ab)
    bad = dict(sd, **{"pts_bbox_head.input_proj.weight": np.zeros((32, 31, 1, 1), np.float32)})
    with pytest.raises(DatasetError, match=r"input_proj\.weight has shape \(32, 31, 1, 1\), config tiny_released needs "
                                           r"\(32, 32, 1, 1\)"):
        convert(bad, cfg, "f3", ab)
    untied = dict(sd, **{"pts_bbox_head.cls_branches.1.6.bias": sd["pts_bbox_head.cls_branches.0.6.bias"] + 1})
    with pytest.raises(DatasetError, match=r"cls_branches\.1\.6\.bias differs from .*cls_branches\.0\.6\.bias"):
        convert(untied, cfg, "f3", ab)
    f1 = {k: v for k, v in sd.items() if not k.startswith("STReasoner.") and k != "query_feat_embedding.weight"}
    with pytest.raises(DatasetError, match="use --stage f1"):
        convert(f1, cfg, "f3", ab)


def test_export_inverts_convert():
    cfg, ab = get_config("tiny_released"), abstract("tiny_released")
    sd = random_checkpoint()
    params, _ = convert(sd, cfg, "f3", ab)
    back = export(params, cfg, "f3")
    assert set(back) == set(sd)
    for k, v in sd.items():
        if not (k.endswith(BUFFERS) or "/norm." in k or k == "criterion.code_weights"):
            np.testing.assert_array_equal(back[k], v, err_msg=k)   # everything but BatchNorm is a permutation / reshape
    again, _ = convert(back, cfg, "f3", ab)                        # BatchNorm is exported folded: same params
    for a, b in zip(jax.tree.leaves(again), jax.tree.leaves(params)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------------------ blocks vs the released computation
# NumPy / lax transcriptions of the released modules' forward on the checkpoint's own (torch-layout) arrays:
# torch.nn.MultiheadAttention, mmcv's post-norm layer order, BatchNorm2d in eval, pos2posemb3d's (y, x, z) order,
# the released class order and mmdet3d yaw. tests the mapping's transforms one by one.
def _ln(x, w, b, eps=1e-5):
    m, v = x.mean(-1, keepdims=True), x.var(-1, keepdims=True)
    return (x - m) / np.sqrt(v + eps) * w + b


def _torch_mha(sd, p, q, k, v, heads):
    """torch.nn.MultiheadAttention (no masks), one batch: q [Lq, E], k / v [Lk, E]."""
    W, B = sd[f"{p}.in_proj_weight"], sd[f"{p}.in_proj_bias"]
    e = W.shape[1]
    qh, kh, vh = (x @ W[i * e:(i + 1) * e].T + B[i * e:(i + 1) * e] for i, x in enumerate((q, k, v)))
    d = e // heads
    qh, kh, vh = (x.reshape(x.shape[0], heads, d).transpose(1, 0, 2) for x in (qh, kh, vh))
    a = qh @ kh.transpose(0, 2, 1) / np.sqrt(d)
    a = np.exp(a - a.max(-1, keepdims=True))
    o = (a / a.sum(-1, keepdims=True)) @ vh                              # [H, Lq, d]
    return o.transpose(1, 0, 2).reshape(-1, e) @ sd[f"{p}.out_proj.weight"].T + sd[f"{p}.out_proj.bias"]


def _released_layer(sd, p, x, pos, mem, mem_pos, heads):
    """PETRTransformerDecoderLayer ('self_attn', 'norm', 'cross_attn', 'norm', 'ffn', 'norm'), eval."""
    n = lambda i, y: _ln(y, sd[f"{p}.norms.{i}.weight"], sd[f"{p}.norms.{i}.bias"])   # noqa: E731
    x = n(0, x + _torch_mha(sd, f"{p}.attentions.0.attn", x + pos, x + pos, x, heads))
    x = n(1, x + _torch_mha(sd, f"{p}.attentions.1.attn", x + pos, mem + mem_pos, mem, heads))
    f = sd[f"{p}.ffns.0.layers.0.0.weight"], sd[f"{p}.ffns.0.layers.0.0.bias"], sd[f"{p}.ffns.0.layers.1.weight"], sd[f"{p}.ffns.0.layers.1.bias"]
    return n(2, x + np.maximum(x @ f[0].T + f[1], 0) @ f[2].T + f[3])


def test_decoder_layer_matches_the_released_computation():
    from pfjax.models.decoder import DecoderLayer
    cfg, sd = get_config("tiny_released"), random_checkpoint()
    params, _ = convert(sd, cfg, "f3", abstract("tiny_released"))
    m, rng = cfg.model, np.random.default_rng(1)
    x, pos = rng.standard_normal((2, 7, 32)).astype(np.float32), rng.standard_normal((2, 7, 32)).astype(np.float32)
    mem, mpos = rng.standard_normal((2, 11, 32)).astype(np.float32), rng.standard_normal((2, 11, 32)).astype(np.float32)
    layer = DecoderLayer(m.embed_dim, m.num_heads, m.ffn_dim, 0.0, eps=m.layer_norm_eps)
    ours = layer.apply({"params": params["decoder"]["layer1"]}, x, pos, mem, mpos, None, None, False)
    ref = np.stack([_released_layer(sd, "pts_bbox_head.transformer.decoder.layers.1", *(a[b] for a in (x, pos, mem, mpos)),
                                    m.num_heads) for b in range(2)])
    np.testing.assert_allclose(ours, ref, atol=2e-5)


def test_backbone_stem_conv_bn_matches_the_released_computation_on_bgr_input():
    from pfjax.models.backbone import conv_bn
    import flax.linen as nn

    class Stem(nn.Module):
        @nn.compact
        def __call__(self, x):
            return conv_bn(x, 8, 3, 2, name="stem1")

    sd = random_checkpoint()
    params, _ = convert(sd, get_config("tiny_released"), "f3", abstract("tiny_released"))
    rgb = np.random.default_rng(2).standard_normal((1, 12, 16, 3)).astype(np.float32)
    ours = Stem().apply({"params": {k: params["backbone"][k] for k in ("stem1_conv", "stem1_bn")}}, rgb)
    p = "img_backbone.stem.stem_1"
    bgr = jnp.asarray(rgb[..., ::-1].transpose(0, 3, 1, 2))                            # NCHW, BGR as mmcv loads it
    y = jax.lax.conv_general_dilated(bgr, sd[f"{p}/conv.weight"], (2, 2), ((1, 1), (1, 1)),
                                     dimension_numbers=("NCHW", "OIHW", "NCHW"))
    c = lambda n: sd[f"{p}/norm.{n}"][None, :, None, None]   # noqa: E731
    ref = np.maximum((y - c("running_mean")) / np.sqrt(c("running_var") + 1e-5) * c("weight") + c("bias"), 0)
    np.testing.assert_allclose(ours, np.asarray(ref).transpose(0, 2, 3, 1), atol=1e-5)


def _pos2posemb3d(p, f):
    t = 10000 ** (2 * (np.arange(f) // 2) / f)
    e = [np.stack([np.sin(a[..., 0::2]), np.cos(a[..., 1::2])], -1).reshape(a.shape) for a in
         (p[..., i, None] * 2 * np.pi / t for i in range(3))]
    return np.concatenate([e[1], e[0], e[2]], -1)                                       # released order (y, x, z)


def test_query_embedding_and_heads_match_the_released_computation_in_pfjax_conventions():
    from pfjax.models.heads import ClsHead, RegHead
    from pfjax.models.petr import QueryPositionEmbedding
    cfg, sd = get_config("tiny_released"), random_checkpoint()
    params, _ = convert(sd, cfg, "f3", abstract("tiny_released"))
    ref = np.random.default_rng(3).uniform(size=(5, 3)).astype(np.float32)
    ours = QueryPositionEmbedding(32).apply({"params": params["query_pe"]}, ref)
    lin = lambda x, p: x @ sd[f"{p}.weight"].T + sd[f"{p}.bias"]   # noqa: E731
    want = lin(np.maximum(lin(_pos2posemb3d(ref, 16), "query_embedding.0"), 0), "query_embedding.2")
    np.testing.assert_allclose(ours, want, atol=1e-5)
    # heads: released logits in the released class order, box code in mmdet3d's yaw
    x = np.random.default_rng(4).standard_normal((5, 32)).astype(np.float32)
    h = "pts_bbox_head"
    y = x
    for i in (0, 3):
        y = np.maximum(_ln(lin(y, f"{h}.cls_branches.0.{i}"), sd[f"{h}.cls_branches.0.{i + 1}.weight"], sd[f"{h}.cls_branches.0.{i + 1}.bias"]), 0)
    logits_released = lin(y, f"{h}.cls_branches.0.6")
    logits = ClsHead(32, 10, 1e-5).apply({"params": params["cls_head"]}, x)
    for c in ("car", "pedestrian", "barrier", "construction_vehicle"):
        np.testing.assert_allclose(logits[:, DETECTION_CLASSES.index(c)], logits_released[:, RELEASED_CLASSES.index(c)], atol=1e-5)
    assert sorted(CLASS_PERM) == list(range(10))
    r = np.maximum(lin(np.maximum(lin(x, f"{h}.reg_branches.0.0"), 0), f"{h}.reg_branches.0.2"), 0)
    box_released = lin(r, f"{h}.reg_branches.0.4")
    box = RegHead(32, eps=1e-5).apply({"params": params["reg_head"]}, x)
    keep = [0, 1, 2, 3, 4, 5, 8, 9]
    np.testing.assert_allclose(box[:, keep], box_released[:, keep], atol=1e-5)
    # sin / cos of the nuScenes yaw y from those of mmdet3d's -y - pi/2
    np.testing.assert_allclose(box[:, 6], -box_released[:, 7], atol=1e-5)
    np.testing.assert_allclose(box[:, 7], -box_released[:, 6], atol=1e-5)


# ------------------------------------------------------------------------------ the command, end to end
def test_convert_command_and_track_a_synthetic_world(tmp_path, tiny_world, capsys):
    dataroot, version = tiny_world
    sd = dict(random_checkpoint())
    for k in list(sd):   # confident "car" classifiers (released label 0), so tracks are born and emitted
        if k.endswith(".6.bias") and ("cls_branches." in k or "track_cls" in k):
            sd[k] = sd[k] + 6.0 * (np.arange(10) == RELEASED_CLASSES.index("car"))
    ckpt = tmp_path / "f3_random.npz"
    np.savez(ckpt, **sd)
    out = tmp_path / "model"
    assert main(["convert", "--torch", str(ckpt), "--config", "tiny_released", "--out", str(out), "--report"]) == 0
    text = capsys.readouterr().out
    assert "pts_bbox_head.transformer.decoder.layers.0.attentions.0.attn.in_proj_weight" in text
    assert "decoder/layer0/self_attn/attn  [in_proj split q/k/v]" in text
    assert "(shared copy)" in text and "(BN statistics, folded)" in text and "stage f3" in text
    total = [line for line in text.splitlines() if line.startswith("total")][0].split()
    assert total[1] == f"{count(abstract('tiny_released')) + 10:,}" and total[2] == f"{count(abstract('tiny_released')):,}"
    info = json.loads((out / "config.json").read_text())
    assert info["config"] == "tiny_released" and info["stage"] == "f3" and info["converted_from"] == "f3_random.npz"
    res = tmp_path / "results.json"
    assert main(["track", "--checkpoint", str(out), "--dataroot", str(dataroot), "--version", version, "--split", "val",
                 "--out", str(res), "--no-progress"]) == 0
    results = json.loads(res.read_text())["results"]
    boxes = [b for v in results.values() for b in v]
    assert len(results) == 20 and boxes, "the converted model emits tracks"
    assert all(np.isfinite(b["translation"]).all() and b["tracking_name"] == "car" for b in boxes)
    # and back: export-torch writes the same keys (npz without torch)
    back = tmp_path / "back.npz"
    assert main(["export-torch", "--checkpoint", str(out), "--out", str(back)]) == 0
    with np.load(back) as z:
        assert set(z.files) == set(sd)
        np.testing.assert_array_equal(z["STReasoner.future_reg.6.weight"], sd["STReasoner.future_reg.6.weight"])


def test_convert_f1_checkpoint_writes_the_detector_config(tmp_path, capsys):
    ckpt = tmp_path / "f1.npz"
    np.savez(ckpt, **random_checkpoint(stage="f1"))
    assert main(["convert", "--torch", str(ckpt), "--config", "tiny_released", "--out", str(tmp_path / "m")]) == 0
    info = json.loads((tmp_path / "m" / "config.json").read_text())
    assert info["stage"] == "f1" and info["config"].startswith("tiny_released:query_feat=zeros,query_refinement=False")
    assert "stage f1" in capsys.readouterr().out
    # pfjax train --init of the f1 folder into the f3 tracker: the detector is read, the tracker's modules are fresh
    from pfjax.models.load import load_params
    ab = abstract("tiny_released")
    fresh = jax.tree.map(lambda x: np.full(x.shape, 7.0, x.dtype), dict(ab))
    params = load_params(tmp_path / "m", ab, fill=fresh)
    sd = random_checkpoint(stage="f1")
    np.testing.assert_allclose(params["decoder"]["layer0"]["ffn"]["fc1"]["kernel"],
                               sd["pts_bbox_head.transformer.decoder.layers.0.ffns.0.layers.0.0.weight"].T)
    assert (params["det_feat"] == 7.0).all() and (params["motion_head"]["out"]["kernel"] == 7.0).all()


def test_convert_errors_are_one_line_exit_2(tmp_path, capsys, monkeypatch):
    def err(argv):
        assert main(argv) == 2
        e = capsys.readouterr().err.strip()
        assert e.startswith("pfjax convert: error: ") and "\n" not in e, e
        return e
    sd = dict(random_checkpoint())
    sd["pts_bbox_head.reg_branches.0.4.bias"] = np.zeros(9, np.float32)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **sd)
    assert "reg_branches.0.4.bias has shape (9,)" in err(["convert", "--torch", str(bad), "--config", "tiny_released",
                                                           "--out", str(tmp_path / "o")])
    assert "checkpoint not found" in err(["convert", "--torch", str(tmp_path / "no.pth"), "--out", str(tmp_path / "o")])
    pth = tmp_path / "x.pth"
    pth.write_bytes(b"not a checkpoint")
    monkeypatch.setitem(sys.modules, "torch", None)            # as if PyTorch were not installed
    assert "needs PyTorch: pip install -e '.[convert]'" in err(["convert", "--torch", str(pth), "--out", str(tmp_path / "o")])
    assert not (tmp_path / "o").exists()


def test_pth_round_trip_through_torch(tmp_path):
    torch = pytest.importorskip("torch")
    from pfjax.convert.checkpoint import read_state_dict
    sd = random_checkpoint()
    f = tmp_path / "c.pth"
    torch.save({"meta": {"epoch": 12}, "state_dict": {"module." + k: torch.from_numpy(v) for k, v in sd.items()}}, f)
    got = read_state_dict(f)
    assert set(got) == set(sd)
    params, _ = convert(got, get_config("tiny_released"), "f3", abstract("tiny_released"))
    assert count(params) == count(abstract("tiny_released"))
