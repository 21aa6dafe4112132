"""pfjax with converted weights vs the released PyTorch computation, block by block (docs/CONVERT.md).

The released modules need mmcv / mmdet3d (CUDA ops; not installable here), so this script rebuilds the
released PF-Track-S f3 model in plain PyTorch: the same module tree as the released constructors (so its
``state_dict()`` keys and shapes are checked against tests/data/pftrack_s_f3_keys.json first), built from
torch.nn.MultiheadAttention / Conv2d / BatchNorm2d (eval) / MaxPool2d(ceil_mode=True) / LayerNorm /
F.interpolate as the released code calls them, with each block's forward following the released source
(VoVNetCP, CPFPN, PETRCamTrackingHead.position_embeding + SinePositionalEncoding3D + adapt_pos3d, the
mmcv post-norm PETRTransformerDecoderLayer, SpatialTemporalReasoner's history / future reasoning, the
heads). Random weights (BatchNorm statistics too) are loaded with strict=True, converted by
``pfjax.convert``, and each block is run by both on the same inputs in fp32. Prints the max abs
difference per block; the suite's tests/test_convert.py keeps the key / shape table and NumPy checks.

    pip install torch        # CPU is enough (or: pip install -e '.[convert]')
    python experiments/released_agreement.py [--image 128x320]

Results: BENCHMARKS.md "Converting the released checkpoints".
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

E, FF, HEADS = 256, 2048, 8


def build_released(torch, nn):
    """The released Cam3DTracker (f3) module tree: names and shapes as the released constructors make them."""

    def conv_norm(name, cin, cout, k, stride=1):
        return [(f"{name}/conv", nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)),
                (f"{name}/norm", nn.BatchNorm2d(cout)), (f"{name}/relu", nn.ReLU())]

    class ESE(nn.Module):
        def __init__(self, c):
            super().__init__()
            self.fc = nn.Conv2d(c, c, 1)

        def forward(self, x):
            return x * torch.nn.functional.relu6(self.fc(x.mean((2, 3), keepdim=True)) + 3.0) / 6.0

    class OSA(nn.Module):
        def __init__(self, cin, ch, cout, name, identity):
            super().__init__()
            self.identity = identity
            self.layers = nn.ModuleList()
            c = cin
            for i in range(5):
                self.layers.append(nn.Sequential(OrderedDict(conv_norm(f"{name}_{i}", c, ch, 3))))
                c = ch
            self.concat = nn.Sequential(OrderedDict(conv_norm(f"{name}_concat", cin + 5 * ch, cout, 1)))
            self.ese = ESE(cout)

        def forward(self, x):
            outs, y = [x], x
            for layer in self.layers:
                y = layer(y)
                outs.append(y)
            y = self.ese(self.concat(torch.cat(outs, 1)))
            return y + x if self.identity else y

    class VoVNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.stem = nn.Sequential(OrderedDict(conv_norm("stem_1", 3, 64, 3, 2) + conv_norm("stem_2", 64, 64, 3, 1)
                                                  + conv_norm("stem_3", 64, 128, 3, 2)))
            cin = 128
            for s, (ch, cout, nb) in enumerate(zip((128, 160, 192, 224), (256, 512, 768, 1024), (1, 3, 9, 3))):
                mods = [] if s == 0 else [("Pooling", nn.MaxPool2d(3, 2, ceil_mode=True))]
                for j in range(nb):
                    mods.append((f"OSA{s + 2}_{j + 1}", OSA(cin if j == 0 else cout, ch, cout, f"OSA{s + 2}_{j + 1}", j > 0)))
                setattr(self, f"stage{s + 2}", nn.Sequential(OrderedDict(mods)))
                cin = cout

        def forward(self, x):
            x = self.stem(x)
            outs = []
            for s in range(2, 6):
                x = getattr(self, f"stage{s}")(x)
                if s >= 4:
                    outs.append(x)
            return outs

    class ConvModule(nn.Module):
        def __init__(self, cin, cout, k):
            super().__init__()
            self.conv = nn.Conv2d(cin, cout, k, padding=k // 2)

        def forward(self, x):
            return self.conv(x)

    class CPFPN(nn.Module):
        def __init__(self):
            super().__init__()
            self.lateral_convs = nn.ModuleList([ConvModule(768, E, 1), ConvModule(1024, E, 1)])
            self.fpn_convs = nn.ModuleList([ConvModule(E, E, 3)])

        def forward(self, feats):
            lat = [c(f) for c, f in zip(self.lateral_convs, feats)]
            lat[0] = lat[0] + torch.nn.functional.interpolate(lat[1], size=lat[0].shape[2:], mode="nearest")
            return [self.fpn_convs[0](lat[0]), lat[1]]

    class Attn(nn.Module):   # mmcv MultiheadAttention / PETRMultiheadAttention: .attn = torch.nn.MultiheadAttention
        def __init__(self):
            super().__init__()
            self.attn = nn.MultiheadAttention(E, HEADS, 0.1)

    class FFN(nn.Module):    # mmcv FFN: layers = [Sequential(Linear, ReLU, Dropout), Linear, Dropout]
        def __init__(self):
            super().__init__()
            self.layers = nn.Sequential(nn.Sequential(nn.Linear(E, FF), nn.ReLU(), nn.Dropout(0.1)), nn.Linear(FF, E), nn.Dropout(0.1))

    class Layer(nn.Module):  # PETRTransformerDecoderLayer: self_attn, norm, cross_attn, norm, ffn, norm
        def __init__(self):
            super().__init__()
            self.attentions = nn.ModuleList([Attn(), Attn()])
            self.ffns = nn.ModuleList([FFN()])
            self.norms = nn.ModuleList([nn.LayerNorm(E) for _ in range(3)])

        def forward(self, q, k, qpos, kpos, q_pad=None, k_pad=None):   # seq-first [L, B, E]
            x = q
            qk = x + qpos
            x = self.norms[0](x + self.attentions[0].attn(qk, qk, x, key_padding_mask=q_pad)[0])
            x = self.norms[1](x + self.attentions[1].attn(x + qpos, k + kpos, k, key_padding_mask=k_pad)[0])
            return self.norms[2](x + self.ffns[0].layers(x))

    class Decoder(nn.Module):   # PETRTransformerDecoder(return_intermediate=True) + post_norm
        def __init__(self, n):
            super().__init__()
            self.layers = nn.ModuleList([Layer() for _ in range(n)])
            self.post_norm = nn.LayerNorm(E)

        def forward(self, q, *a, **kw):
            out = []
            for layer in self.layers:
                q = layer(q, *a, **kw)
                out.append(self.post_norm(q))
            return torch.stack(out)

    class Holder(nn.Module):
        def __init__(self, **mods):
            super().__init__()
            for k, v in mods.items():
                setattr(self, k, v)

    def mlp_ln(out):
        return nn.Sequential(nn.Linear(E, E), nn.LayerNorm(E), nn.ReLU(), nn.Linear(E, E), nn.LayerNorm(E), nn.ReLU(), nn.Linear(E, out))

    cls = mlp_ln(10)
    reg = nn.Sequential(nn.Linear(E, E), nn.ReLU(), nn.Linear(E, E), nn.ReLU(), nn.Linear(E, 10))
    head = Holder(input_proj=nn.Conv2d(E, E, 1), cls_branches=nn.ModuleList([cls] * 6), reg_branches=nn.ModuleList([reg] * 6),
                  adapt_pos3d=nn.Sequential(nn.Conv2d(3 * E // 2, 4 * E, 1), nn.ReLU(), nn.Conv2d(4 * E, E, 1)),
                  position_encoder=nn.Sequential(nn.Conv2d(3 * 64, 4 * E, 1), nn.ReLU(), nn.Conv2d(4 * E, E, 1)),
                  transformer=Holder(decoder=Decoder(6)))
    crit = Holder()
    crit.code_weights = nn.Parameter(torch.tensor([1.0] * 8 + [0.2, 0.2]), requires_grad=False)
    st = Holder(hist_temporal_transformer=Holder(decoder=Decoder(2)), spatial_transformer=Holder(decoder=Decoder(2)),
                track_cls=mlp_ln(10), track_reg=mlp_ln(10), fut_temporal_transformer=Holder(decoder=Decoder(2)),
                future_reg=mlp_ln(3), ts_query_embed=nn.Sequential(nn.Linear(E, E), nn.ReLU(), nn.Linear(E, E)))
    return Holder(img_backbone=VoVNet(), img_neck=CPFPN(), pts_bbox_head=head, criterion=crit, STReasoner=st,
                  reference_points=nn.Embedding(500, 3),
                  query_embedding=nn.Sequential(nn.Linear(3 * E // 2, E), nn.ReLU(), nn.Linear(E, E)),
                  query_feat_embedding=nn.Embedding(500, E))


def sine(torch, x, f):   # the released pos2posemb3d / ts2tsemb1d per axis: [..., 1] -> [..., f]
    t = 10000 ** (2 * (torch.arange(f, dtype=torch.float32) // 2) / f)
    p = x * 2 * math.pi / t
    return torch.stack((p[..., 0::2].sin(), p[..., 1::2].cos()), -1).flatten(-2)


def pos2posemb3d(torch, p, f=128):
    return torch.cat([sine(torch, p[..., i:i + 1], f) for i in (1, 0, 2)], -1)   # (y, x, z)


def inverse_sigmoid(torch, x, eps=1e-5):   # mmdet.models.utils.transformer.inverse_sigmoid
    x = x.clamp(0, 1)
    return torch.log(x.clamp(min=eps) / (1 - x).clamp(min=eps))


def cameras(n, w, h):
    """n cameras around the ego (yaw 60 degrees apart), 1.5 m up: lidar2img [n, 4, 4]."""
    K = np.array([[0.6 * w, 0, w / 2, 0], [0, 0.6 * w, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n
        fwd, left = np.array([np.cos(a), np.sin(a), 0]), np.array([-np.sin(a), np.cos(a), 0])
        R = np.stack([-left, [0, 0, -1], fwd])               # lidar -> camera (x right, y down, z forward)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, -R @ np.array([0.0, 0.0, 1.5])
        out.append(K @ T)
    return np.asarray(out, np.float32)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image", default="128x320", help="HxW of the test images (divisible by 32; default 128x320)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    try:
        import torch
        import torch.nn as nn
    except ImportError:
        sys.exit("released_agreement.py needs PyTorch: pip install torch")
    import jax
    import jax.numpy as jnp

    from pfjax.configs import get_config
    from pfjax.convert import convert
    from pfjax.models.load import abstract_params
    from pfjax.models.backbone import make_backbone, normalize_images
    from pfjax.models.decoder import DecoderLayer
    from pfjax.models.future_reasoning import MotionHead
    from pfjax.models.heads import ClsHead, RegHead, decode_box
    from pfjax.models.past_reasoning import CrossFrameAttention, CrossObjectAttention, TrackRefinement
    from pfjax.models.petr import MultiviewEmbedding, PositionEmbedding3D, QueryPositionEmbedding, TimeEmbedding
    from pfjax.convert.mapping import CLASS_PERM

    torch.manual_seed(args.seed)
    torch.set_grad_enabled(False)
    H, W = (int(v) for v in args.image.split("x"))
    cfg = get_config("paper_s")
    m = cfg.model
    eps = m.layer_norm_eps
    model = build_released(torch, nn).eval()
    table = {k: tuple(s) for k, s in json.loads((ROOT / "tests/data/pftrack_s_f3_keys.json").read_text())["keys"]}
    sd_t = model.state_dict()
    got = {k: tuple(v.shape) for k, v in sd_t.items()}
    assert got == table, "the PyTorch module tree's state_dict differs from the key table"
    # random weights, BatchNorm statistics included (shared heads stay shared)
    g = torch.Generator().manual_seed(args.seed)
    for k, v in sd_t.items():
        if k.endswith("running_var"):
            v.copy_(torch.rand(v.shape, generator=g) * 1.5 + 0.5)
        elif v.is_floating_point():
            fan = v.shape[1] * (v[0, 0].numel() if v.dim() > 2 else 1) if v.dim() > 1 else 64
            v.copy_(torch.randn(v.shape, generator=g) / math.sqrt(fan) * (1.0 if v.dim() > 1 else 0.2))
    with torch.no_grad():
        model.reference_points.weight.uniform_(0.05, 0.95, generator=g)
    model.load_state_dict(sd_t, strict=True)
    sd = {k: v.numpy() for k, v in model.state_dict().items()}
    params, _ = convert(sd, cfg, "f3", abstract_params(cfg))
    rows = []

    def report(block, ours, ref):
        ours, ref = np.asarray(ours, np.float64), np.asarray(ref, np.float64)
        assert ours.shape == ref.shape, (block, ours.shape, ref.shape)
        d = float(np.abs(ours - ref).max())
        rows.append((block, d, float(np.abs(ref).max())))
        print(f"{block:48s} max |pfjax - released| = {d:.2e}   (max |released| {np.abs(ref).max():.2e}, shape {ref.shape})", flush=True)

    rng = np.random.default_rng(args.seed)
    # 1. backbone + neck on 2 images (RGB uint8; the released net reads BGR normalised by the BGR mean / std)
    img = rng.integers(0, 256, (2, H, W, 3)).astype(np.uint8)
    bgr = (img[..., ::-1].astype(np.float32) - np.array([103.53, 116.28, 123.675], np.float32)) / np.array([57.375, 57.12, 58.395], np.float32)
    x_t = torch.from_numpy(np.ascontiguousarray(bgr.transpose(0, 3, 1, 2)))
    c4, c5 = model.img_backbone(x_t)
    p4 = model.img_neck([c4, c5])[0]
    net = make_backbone(m.backbone)
    fmap, state = jax.jit(lambda p, x: net.apply({"params": p}, normalize_images(x), capture_intermediates=True,
                                                 mutable=["intermediates"]))(params["backbone"], img)
    inter = state["intermediates"]
    last4 = sorted(k for k in inter if k.startswith("stage4_"))[-1]
    last5 = sorted(k for k in inter if k.startswith("stage5_"))[-1]
    report("backbone stage 4 (C4, 768 ch)", inter[last4]["__call__"][0], c4.numpy().transpose(0, 2, 3, 1))
    report("backbone stage 5 (C5, 1024 ch)", inter[last5]["__call__"][0], c5.numpy().transpose(0, 2, 3, 1))
    report("neck (CPFPN level 0)", fmap, p4.numpy().transpose(0, 2, 3, 1))

    # 2. position embedding of 6 cameras' stride-16 tokens (3-D PE + multiview sine PE)
    h, w = H // 16, W // 16
    l2i = cameras(6, W, H)
    head = model.pts_bbox_head
    ch, cw = torch.arange(h).float() * H / h, torch.arange(w).float() * W / w
    i = torch.arange(64).float()
    cd = 1.0 + (61.2 - 1.0) / (64 * 65) * i * (i + 1)
    co = torch.stack(torch.meshgrid([cw, ch, cd], indexing="ij")).permute(1, 2, 3, 0)
    co = torch.cat((co, torch.ones_like(co[..., :1])), -1)
    co[..., :2] = co[..., :2] * torch.maximum(co[..., 2:3], torch.ones_like(co[..., 2:3]) * 1e-5)
    img2lidar = torch.from_numpy(np.linalg.inv(l2i.astype(np.float64)).astype(np.float32)).view(6, 1, 1, 1, 4, 4)
    p3 = torch.matmul(img2lidar, co.view(1, w, h, 64, 4, 1)).squeeze(-1)[..., :3]
    pr = m.position_range
    for a in range(3):
        p3[..., a] = (p3[..., a] - pr[a]) / (pr[a + 3] - pr[a])
    p3 = inverse_sigmoid(torch, p3.permute(0, 3, 4, 2, 1).reshape(6, 64 * 3, h, w))
    pe3d = head.position_encoder(p3)
    ones = torch.ones(1, 6, h, w)
    n_e, y_e, x_e = ones.cumsum(1), ones.cumsum(2), ones.cumsum(3)
    n_e, y_e, x_e = (v / (v[sl] + 1e-6) * 2 * math.pi for v, sl in ((n_e, np.s_[:, -1:]), (y_e, np.s_[:, :, -1:]), (x_e, np.s_[:, :, :, -1:])))
    tt = 10000 ** (2 * (torch.arange(128) // 2) / 128)
    # SinePositionalEncoding3D: sin / cos stacked on dim 4 of the 5-D tensor, then .view(B, N, H, W, -1)
    sin_pe = torch.cat([torch.stack(((v[..., None] / tt)[..., 0::2].sin(), (v[..., None] / tt)[..., 1::2].cos()), 4).view(1, 6, h, w, -1)
                        for v in (n_e, y_e, x_e)], 4).permute(0, 1, 4, 2, 3)[0]
    pe_ref = (pe3d + head.adapt_pos3d(sin_pe)).numpy().transpose(0, 2, 3, 1)
    pe3 = PositionEmbedding3D(E, 64, m.depth_start, m.depth_max, tuple(pr), 16, m.pe_pixel_offset)
    mv = MultiviewEmbedding(E)
    ours = pe3.apply({"params": params["position_embedding"]}, jnp.asarray(l2i), h, w) + mv.apply({"params": params["multiview_embedding"]}, 6, h, w)
    report("position embedding (3-D PE + multiview PE)", ours, pe_ref)

    # 3. one PETR decoder layer (layer 2): 40 queries over the 6 cameras' tokens
    Q, S = 40, 6 * h * w
    x, pos = rng.standard_normal((Q, E)).astype(np.float32), rng.standard_normal((Q, E)).astype(np.float32)
    mem, mpos = rng.standard_normal((S, E)).astype(np.float32), rng.standard_normal((S, E)).astype(np.float32)
    T = lambda a: torch.from_numpy(a)[:, None]   # noqa: E731  seq-first, batch 1
    ref = head.transformer.decoder.layers[2](T(x), T(mem), T(pos), T(mpos))[:, 0].numpy()
    layer = DecoderLayer(E, HEADS, FF, 0.0, eps=eps)
    report("PETR decoder layer 2", layer.apply({"params": params["decoder"]["layer2"]}, x, pos, mem, mpos, None, None, False), ref)

    # 4. heads on the decoder output: class scores and box codes (pfjax conventions from the released ones)
    refp = rng.uniform(0.05, 0.95, (Q, 3)).astype(np.float32)
    logits_t = head.cls_branches[0](torch.from_numpy(x)).numpy()
    box_t = head.reg_branches[0](torch.from_numpy(x))
    rr = inverse_sigmoid(torch, torch.from_numpy(refp))
    box_t[..., 0:2] = (box_t[..., 0:2] + rr[..., 0:2]).sigmoid()
    box_t[..., 4:5] = (box_t[..., 4:5] + rr[..., 2:3]).sigmoid()
    pc = m.pc_range
    for a, c in ((0, 0), (1, 1), (4, 2)):
        box_t[..., a] = box_t[..., a] * (pc[c + 3] - pc[c]) + pc[c]
    box_t = box_t.numpy()
    box_t = np.concatenate([box_t[:, :6], -box_t[:, 7:8], -box_t[:, 6:7], box_t[:, 8:]], 1)   # mmdet3d yaw -> nuScenes yaw
    logits = ClsHead(E, 10, eps).apply({"params": params["cls_head"]}, x)
    boxes = decode_box(RegHead(E, eps=eps).apply({"params": params["reg_head"]}, x), refp, pc)
    report("heads: class logits (nuScenes order)", logits, logits_t[:, CLASS_PERM])
    report("heads: box code (centre m, nuScenes yaw)", boxes, box_t)

    # 5. query embedding of reference points
    qe_t = model.query_embedding(pos2posemb3d(torch, torch.from_numpy(refp))).numpy()
    report("query embedding MLP(sine3d(ref))", QueryPositionEmbedding(E).apply({"params": params["query_pe"]}, refp), qe_t)

    # 6. past reasoning: cross-frame over a 3-frame queue (first 10 queries with 2 padded entries), cross-object, refinement
    st = model.STReasoner
    Hh, F = m.hist_len, m.fut_len
    queue = rng.standard_normal((Q, Hh, E)).astype(np.float32)
    queue[:, -1] = x
    pad = np.zeros((Q, Hh), bool)
    pad[:10, :-1] = True
    ts = lambda n: torch.arange(0, 1 + 1e-5, 1 / (n - 1)).float()   # noqa: E731  time_position_embedding
    tpe_h = st.ts_query_embed(sine(torch, ts(Hh)[:, None], E))      # [H, E]
    q_in = torch.from_numpy(x)[:, None].transpose(0, 1)             # TemporalTransformer: target [Q, 1, E] -> [1, Q, E]
    mem_in = torch.from_numpy(queue).transpose(0, 1)                # [H, Q, E]
    temporal = st.hist_temporal_transformer.decoder(q_in, mem_in, tpe_h[-1:, None].expand(1, Q, E), tpe_h[:, None].expand(Hh, Q, E),
                                                     q_pad=torch.from_numpy(pad[:, -1:]), k_pad=torch.from_numpy(pad))[-1].transpose(0, 1)[:, 0]
    qpe = model.query_embedding(pos2posemb3d(torch, torch.from_numpy(refp)))
    spatial = st.spatial_transformer.decoder(temporal[:, None], temporal[:, None], qpe[:, None], qpe[:, None],
                                             q_pad=torch.zeros(1, Q, dtype=torch.bool), k_pad=torch.zeros(1, Q, dtype=torch.bool))[-1][:, 0]
    tp = TimeEmbedding(E).apply({"params": params["time_pe"]}, jnp.linspace(0.0, 1.0, Hh))
    cf = CrossFrameAttention(E, HEADS, FF, 0.0, 2, "released", eps).apply({"params": params["cross_frame_attention"]}, x, queue, ~pad, False, tp)
    report("past reasoning: cross-frame attention", cf, temporal.numpy())
    co_ = CrossObjectAttention(E, HEADS, FF, 0.0, 2, "released", eps).apply(
        {"params": params["cross_object_attention"]}, np.asarray(temporal.numpy()),
        QueryPositionEmbedding(E).apply({"params": params["query_pe"]}, refp), np.ones(Q, bool), False)
    report("past reasoning: cross-object attention", co_, spatial.numpy())
    r_logits_t = st.track_cls(spatial).numpy()[:, CLASS_PERM]
    d = st.track_reg(spatial)
    idx = [0, 1, 4]
    d[..., idx] = (d[..., idx] + inverse_sigmoid(torch, torch.from_numpy(refp))).sigmoid()
    for a, c in zip(idx, range(3)):
        d[..., a] = d[..., a] * (pc[c + 3] - pc[c]) + pc[c]
    d = d.numpy()
    d = np.concatenate([d[:, :6], -d[:, 7:8], -d[:, 6:7], d[:, 8:]], 1)
    rl, rb = TrackRefinement(E, 10, tuple(pc), eps).apply({"params": params["track_refinement"]}, spatial.numpy(), refp)
    report("past reasoning: track refinement logits", rl, r_logits_t)
    report("past reasoning: track refinement boxes", rb, d)

    # 7. future reasoning: motion head on the (refined) queue
    fq = queue.copy()
    fq[:, -1] = spatial.numpy()
    tpe_all = st.ts_query_embed(sine(torch, ts(Hh + F)[:, None], E))
    fut = st.fut_temporal_transformer.decoder(torch.zeros(F, Q, E), torch.from_numpy(fq).transpose(0, 1), tpe_all[Hh:, None].expand(F, Q, E),
                                              tpe_all[:Hh, None].expand(Hh, Q, E), k_pad=torch.from_numpy(pad))[-1].transpose(0, 1)
    motion_t = st.future_reg(fut)[..., :2].numpy()
    ta = TimeEmbedding(E).apply({"params": params["time_pe"]}, jnp.linspace(0.0, 1.0, Hh + F))
    motion = MotionHead(E, HEADS, FF, 0.0, 2, F, "released", eps).apply({"params": params["motion_head"]}, fq, ~pad, False, ta)
    report("future reasoning: motion head (dx, dy)", motion, motion_t)

    worst = max(r[1] for r in rows)
    print(f"\nworst block: {worst:.2e} (target <= 1e-4); torch {torch.__version__}, jax {jax.__version__}, numpy {np.__version__}")
    return 0 if worst <= 1e-4 else 1


if __name__ == "__main__":
    sys.exit(main())
