"""The released PF-Track state_dict <-> pfjax's parameter tree, on plain dicts of NumPy arrays.

``rules(cfg, stage)`` lists, for a config whose model is the released architecture (``paper_s`` /
``paper_f`` or a scaled-down variant with the same layout), every checkpoint key and the pfjax
parameter(s) it fills, with the transform between the two (docs/CONVERT.md lists them):

* ``conv``: Conv2d weight OIHW -> HWIO kernel (+ bias);
* ``dense``: Linear [out, in] (or a 1x1 Conv2d [out, in, 1, 1]) -> Dense kernel [in, out] (+ bias);
* ``ln``: LayerNorm weight / bias -> scale / bias;
* ``bn``: BatchNorm2d (eval: ``norm_eval=True`` in the released configs) folded into FrozenBN's scale / bias:
  ``scale = weight / sqrt(running_var + 1e-5)``, ``bias = bias - running_mean * scale``;
* ``mha``: torch.nn.MultiheadAttention's fused ``in_proj_weight`` [3C, C] split into q / k / v kernels
  [C, heads, C/heads], ``out_proj`` -> out kernel [heads, C/heads, C];
* ``param``: an embedding table copied as is; ``const``: a loss constant read and dropped;
* plus convention fixes that keep the computation identical: the stem conv's input channels BGR -> RGB
  (mmcv loads BGR), the classifier rows from the released class order to nuScenes order, the box
  regressors' (sin, cos) rows from mmdet3d's yaw (-yaw - pi/2) to the nuScenes yaw pfjax regresses, the
  query-embedding MLP's input columns from the released sine order (y, x, z) to pfjax's (x, y, z), and the
  multiview-PE MLP's input columns from the released (sin..., cos...) per axis to pfjax's interleaved sin / cos.

The released heads are one module listed once per decoder layer (``cls_branches.0`` .. ``.5``): every
copy is in the state_dict; copies 1-5 must equal copy 0 and fill nothing more (``ties``).
No torch here: pfjax.convert.checkpoint reads the file.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from pfjax.classes import DETECTION_CLASSES
from pfjax.errors import DatasetError

# The released configs' class_names: the label index its classifiers predict.
RELEASED_CLASSES = ("car", "truck", "bus", "trailer", "motorcycle", "bicycle", "pedestrian",
                    "construction_vehicle", "traffic_cone", "barrier")
CLASS_PERM = np.array([RELEASED_CLASSES.index(c) for c in DETECTION_CLASSES])   # pfjax row i = released row CLASS_PERM[i]
BN_EPS = 1e-5
STAGES = ("f1", "f3")


@dataclasses.dataclass(frozen=True)
class Rule:
    kind: str                  # conv | dense | ln | bn | mha | param | const
    prefix: str                # torch key prefix (module path), or the whole key for param / const
    path: tuple = ()           # pfjax module path (tuple of names); param: the parameter's path
    bias: bool = True          # conv / dense: the module has a bias
    conv1x1: bool = False      # dense: the torch weight is a 1x1 Conv2d [out, in, 1, 1]
    rows: str = ""             # dense output rows: "cls" (class order) | "box" (yaw convention)
    cols: str = ""             # dense input: "yxz" (query sine order), "mv" (multiview sine order); conv input: "bgr"
    ties: tuple = ()           # torch prefixes holding copies of this module

    def keys(self, prefix=None):
        p = self.prefix if prefix is None else prefix
        if self.kind in ("param", "const"):
            return (p,)
        if self.kind == "mha":
            return tuple(f"{p}.{n}" for n in ("in_proj_weight", "in_proj_bias", "out_proj.weight", "out_proj.bias"))
        if self.kind == "bn":
            return tuple(f"{p}.{n}" for n in ("weight", "bias", "running_mean", "running_var", "num_batches_tracked"))
        return (f"{p}.weight", f"{p}.bias") if (self.bias or self.kind == "ln") else (f"{p}.weight",)

    def targets(self):
        """The pfjax parameter paths this rule fills."""
        if self.kind == "const":
            return ()
        if self.kind == "param":
            return (self.path,)
        if self.kind == "mha":
            return tuple(self.path + (m, n) for m in ("query", "key", "value", "out") for n in ("kernel", "bias"))
        names = {"ln": ("scale", "bias"), "bn": ("scale", "bias")}.get(self.kind, ("kernel", "bias") if self.bias else ("kernel",))
        return tuple(self.path + (n,) for n in names)


# ------------------------------------------------------------------------------------- the layout
def _decoder(prefix, path_of_layer, n, final=None):
    """A released PETRTransformerDecoder of ``n`` layers (self_attn, norm, cross_attn, norm, ffn, norm) and its
    post_norm -> pfjax DecoderLayer modules named by ``path_of_layer(i)`` and the LayerNorm at ``final``."""
    out = []
    for i in range(n):
        t, p = f"{prefix}.layers.{i}", path_of_layer(i)
        out += [Rule("mha", f"{t}.attentions.0.attn", p + ("self_attn", "attn")),
                Rule("ln", f"{t}.norms.0", p + ("self_attn", "norm")),
                Rule("mha", f"{t}.attentions.1.attn", p + ("cross_attn", "attn")),
                Rule("ln", f"{t}.norms.1", p + ("cross_attn", "norm")),
                Rule("dense", f"{t}.ffns.0.layers.0.0", p + ("ffn", "fc1")),
                Rule("dense", f"{t}.ffns.0.layers.1", p + ("ffn", "fc2")),
                Rule("ln", f"{t}.norms.2", p + ("ffn", "norm"))]
    return out + [Rule("ln", f"{prefix}.post_norm", final)]


def _mlp_ln(prefix, path, rows="", ties=()):
    """(Linear, LayerNorm, ReLU) x 2 + Linear -> fc0, ln0, fc1, ln1, out."""
    tie = lambda i: tuple(f"{t}.{i}" for t in ties)   # noqa: E731
    return [Rule("dense", f"{prefix}.0", path + ("fc0",), ties=tie(0)), Rule("ln", f"{prefix}.1", path + ("ln0",), ties=tie(1)),
            Rule("dense", f"{prefix}.3", path + ("fc1",), ties=tie(3)), Rule("ln", f"{prefix}.4", path + ("ln1",), ties=tie(4)),
            Rule("dense", f"{prefix}.6", path + ("out",), rows=rows, ties=tie(6))]


def _vovnet(b):
    out, bb = [], ("backbone",)

    def conv_bn(tprefix, name, jname, cols=""):
        return [Rule("conv", f"{tprefix}.{name}/conv", bb + (f"{jname}_conv",), bias=False, cols=cols),
                Rule("bn", f"{tprefix}.{name}/norm", bb + (f"{jname}_bn",))]
    for i in range(3):
        out += conv_bn("img_backbone.stem", f"stem_{i + 1}", f"stem{i + 1}", cols="bgr" if i == 0 else "")
    for s, nb in enumerate(b.vovnet_blocks):
        sn = s + 2
        for j in range(nb):
            m, t = f"OSA{sn}_{j + 1}", f"img_backbone.stage{sn}.OSA{sn}_{j + 1}"
            jb = f"stage{sn}_{j}"
            for i in range(b.vovnet_layers):
                out += [Rule("conv", f"{t}.layers.{i}.{m}_{i}/conv", bb + (jb, f"l{i}_conv"), bias=False),
                        Rule("bn", f"{t}.layers.{i}.{m}_{i}/norm", bb + (jb, f"l{i}_bn"))]
            out += [Rule("conv", f"{t}.concat.{m}_concat/conv", bb + (jb, "concat_conv"), bias=False),
                    Rule("bn", f"{t}.concat.{m}_concat/norm", bb + (jb, "concat_bn")),
                    Rule("conv", f"{t}.ese.fc", bb + (jb, "ese"))]
    return out + [Rule("conv", "img_neck.lateral_convs.0.conv", bb + ("lateral4",)),
                  Rule("conv", "img_neck.lateral_convs.1.conv", bb + ("lateral5",)),
                  Rule("conv", "img_neck.fpn_convs.0.conv", bb + ("fpn_out",))]


def check_layout(cfg, stage: str):
    """DatasetError unless ``cfg``'s model is the released layout for ``stage``."""
    m = cfg.model
    if stage not in STAGES:
        raise DatasetError(f"unknown stage {stage!r} (use f1 or f3)", field="stage", value=stage)
    want = dict(backbone=(m.backbone.name, "vovnet99"), multiview_pe=(m.multiview_pe, True),
                reasoning_layers=(m.reasoning_layers, "released"), aux_2d=(m.aux_2d, False),
                point_sampling=(m.point_sampling, False), num_classes=(m.num_classes, 10))
    if stage == "f3":
        want.update(query_feat=(m.query_feat, "learned"), query_refinement=(m.query_refinement, True),
                    cross_frame=(m.cross_frame, True), cross_object=(m.cross_object, True),
                    track_refinement=(m.track_refinement, True), prediction=(m.prediction, True))
    else:
        want.update(query_feat=(m.query_feat, "zeros"), query_refinement=(m.query_refinement, False),
                    track_refinement=(m.track_refinement, False), prediction=(m.prediction, False))
    for field, (got, need) in want.items():
        if got != need:
            raise DatasetError(f"config {cfg.name} is not the released {stage} architecture (needs {field}={need!r})",
                               field=field, value=got)


def rules(cfg, stage: str = "f3") -> list:
    """Every checkpoint key of the released ``stage`` model with ``cfg``'s sizes, as Rules."""
    check_layout(cfg, stage)
    m = cfg.model
    L = m.num_decoder_layers
    h = "pts_bbox_head"
    out = _vovnet(m.backbone)
    out += [Rule("dense", f"{h}.input_proj", ("input_proj",), conv1x1=True),
            *_mlp_ln(f"{h}.cls_branches.0", ("cls_head",), rows="cls", ties=tuple(f"{h}.cls_branches.{k}" for k in range(1, L))),
            Rule("dense", f"{h}.reg_branches.0.0", ("reg_head", "fc0"), ties=tuple(f"{h}.reg_branches.{k}.0" for k in range(1, L))),
            Rule("dense", f"{h}.reg_branches.0.2", ("reg_head", "fc1"), ties=tuple(f"{h}.reg_branches.{k}.2" for k in range(1, L))),
            Rule("dense", f"{h}.reg_branches.0.4", ("reg_head", "out"), rows="box",
                 ties=tuple(f"{h}.reg_branches.{k}.4" for k in range(1, L))),
            Rule("dense", f"{h}.adapt_pos3d.0", ("multiview_embedding", "fc1"), conv1x1=True, cols="mv"),
            Rule("dense", f"{h}.adapt_pos3d.2", ("multiview_embedding", "fc2"), conv1x1=True),
            Rule("dense", f"{h}.position_encoder.0", ("position_embedding", "fc1"), conv1x1=True),
            Rule("dense", f"{h}.position_encoder.2", ("position_embedding", "fc2"), conv1x1=True),
            *_decoder(f"{h}.transformer.decoder", lambda i: ("decoder", f"layer{i}"), L, ("decoder", "final_norm")),
            Rule("const", "criterion.code_weights")]
    if stage == "f3":
        r = "STReasoner"
        out += [*_decoder(f"{r}.hist_temporal_transformer.decoder", lambda i: ("cross_frame_attention", f"layer{i}"),
                          m.num_cross_frame_layers, ("cross_frame_attention", "final_norm")),
                *_decoder(f"{r}.spatial_transformer.decoder", lambda i: ("cross_object_attention", f"layer{i}"),
                          m.num_cross_object_layers, ("cross_object_attention", "final_norm")),
                *_mlp_ln(f"{r}.track_cls", ("track_refinement", "cls"), rows="cls"),
                *_mlp_ln(f"{r}.track_reg", ("track_refinement", "reg"), rows="box"),
                *_decoder(f"{r}.fut_temporal_transformer.decoder", lambda i: ("motion_head", f"layer{i}"),
                          m.num_motion_layers, ("motion_head", "final_norm")),
                *_mlp_ln(f"{r}.future_reg", ("motion_head",)),
                Rule("dense", f"{r}.ts_query_embed.0", ("time_pe", "fc1")),
                Rule("dense", f"{r}.ts_query_embed.2", ("time_pe", "fc2"))]
    out += [Rule("param", "reference_points.weight", ("det_ref",)),
            Rule("dense", "query_embedding.0", ("query_pe", "fc1"), cols="yxz"),
            Rule("dense", "query_embedding.2", ("query_pe", "fc2"))]
    if stage == "f3":
        out.append(Rule("param", "query_feat_embedding.weight", ("det_feat",)))
    return out


# ------------------------------------------------------------------------- array transforms
def _yxz(n):
    """pfjax query-sine index -> released index: pfjax (x, y, z) blocks of n // 3, released (y, x, z)."""
    f = n // 3
    return np.concatenate([np.arange(f, 2 * f), np.arange(0, f), np.arange(2 * f, n)])


def _mv(n):
    """pfjax multiview-sine index -> released index. Per axis (camera, row, column) block of f = n // 3 features
    pfjax interleaves (sin_0, cos_0, sin_1, cos_1, ...); the released SinePositionalEncoding3D stacks sin and cos
    on dim 4 of a 5-D tensor, which lays them out as (sin_0 .. sin_{f/2-1}, cos_0 .. cos_{f/2-1})."""
    f = n // 3
    j = np.arange(f)
    within = (j % 2) * (f // 2) + j // 2
    return np.concatenate([a * f + within for a in range(3)])


def _box_rows(w):
    """Released box-code rows (..., sin(-yaw-pi/2), cos(-yaw-pi/2), ...) <-> pfjax (..., sin yaw, cos yaw, ...):
    sin yaw = -cos(-yaw-pi/2), cos yaw = -sin(-yaw-pi/2) (its own inverse)."""
    w = w.copy()
    w[6], w[7] = -w[7].copy(), -w[6].copy()
    return w


def torch_shapes(rule: Rule, shapes: dict) -> tuple:
    """The torch arrays' shapes this rule expects, from the pfjax parameter shapes ``shapes`` {path: shape}."""
    k = rule.kind
    if k == "param":
        return (shapes[rule.path],)
    if k == "const":
        return ((10,),)
    if k in ("ln", "bn"):
        c = shapes[rule.path + ("scale",)]
        return (c, c) if k == "ln" else (c, c, c, c, ())
    if k == "mha":
        ein, heads, d = shapes[rule.path + ("query", "kernel")]
        e = heads * d
        return ((3 * e, ein), (3 * e,), (shapes[rule.path + ("out", "kernel")][-1], e), (shapes[rule.path + ("out", "bias")][0],))
    kern = shapes[rule.path + ("kernel",)]
    if k == "conv":
        w = (kern[3], kern[2], kern[0], kern[1])
    else:
        w = (kern[1], kern[0], 1, 1) if rule.conv1x1 else (kern[1], kern[0])
    return (w, (kern[-1],)) if rule.bias else (w,)


def to_pfjax(rule: Rule, arrays: list, shapes: dict) -> list:
    """The rule's torch arrays (in ``rule.keys()`` order) -> pfjax arrays (in ``rule.targets()`` order);
    ``shapes`` {pfjax path: shape} gives the attention heads."""
    k = rule.kind
    if k == "const":
        return []
    if k == "bn":
        w, b, mean, var = (np.asarray(a, np.float64) for a in arrays[:4])
        scale = w / np.sqrt(var + BN_EPS)
        return [scale.astype(np.float32), (b - mean * scale).astype(np.float32)]
    a = [np.asarray(x, np.float32) for x in arrays]
    if k in ("param", "ln"):
        return a
    if k == "mha":
        wi, bi, wo, bo = a
        e, heads_d = wi.shape[0] // 3, shapes[rule.path + ("query", "kernel")][1:]
        out = []
        for i in range(3):
            out += [np.ascontiguousarray(wi[i * e:(i + 1) * e].T.reshape(-1, *heads_d)), bi[i * e:(i + 1) * e].reshape(heads_d)]
        return out + [np.ascontiguousarray(wo.T.reshape(*heads_d, -1)), bo]
    w, b = a[0], (a[1] if rule.bias else None)
    if k == "conv":
        if rule.cols == "bgr":
            w = w[:, ::-1]
        kern = np.ascontiguousarray(w.transpose(2, 3, 1, 0))
    else:
        w = w[:, :, 0, 0] if rule.conv1x1 else w
        if rule.rows == "cls":
            w, b = w[CLASS_PERM], b[CLASS_PERM]
        elif rule.rows == "box":
            w, b = _box_rows(w), _box_rows(b)
        if rule.cols in ("yxz", "mv"):
            w = w[:, (_yxz if rule.cols == "yxz" else _mv)(w.shape[1])]
        kern = np.ascontiguousarray(w.T)
    return [kern] if b is None else [kern, np.ascontiguousarray(b)]


def to_torch(rule: Rule, arrays: list) -> list:
    """The inverse of ``to_pfjax`` (BatchNorm as weight = scale, bias, running_mean 0, running_var 1 - eps)."""
    k = rule.kind
    a = [np.asarray(x, np.float32) for x in arrays]
    if k == "param":
        return [a[0]]
    if k == "const":
        return [np.array([1.0] * 8 + [0.2, 0.2], np.float32)]
    if k == "ln":
        return a
    if k == "bn":
        c = a[0].shape
        return [a[0], a[1], np.zeros(c, np.float32), np.full(c, 1.0 - BN_EPS, np.float32), np.array(0, np.int64)]
    if k == "mha":
        qk, qb, kk, kb, vk, vb, ok, ob = a
        e = qk.shape[1] * qk.shape[2]
        wi = np.concatenate([x.reshape(x.shape[0], e).T for x in (qk, kk, vk)], 0)
        bi = np.concatenate([x.reshape(e) for x in (qb, kb, vb)], 0)
        return [wi, bi, np.ascontiguousarray(ok.reshape(e, -1).T), ob]
    kern = a[0]
    b = a[1] if rule.bias else None
    if k == "conv":
        w = kern.transpose(3, 2, 0, 1)
        if rule.cols == "bgr":
            w = w[:, ::-1]
        w = np.ascontiguousarray(w)
    else:
        w = kern.T
        if rule.cols in ("yxz", "mv"):
            w = w[:, np.argsort((_yxz if rule.cols == "yxz" else _mv)(w.shape[1]))]
        if rule.rows == "cls":
            inv = np.argsort(CLASS_PERM)
            w, b = w[inv], b[inv]
        elif rule.rows == "box":
            w, b = _box_rows(w), _box_rows(b)
        w = np.ascontiguousarray(w[:, :, None, None] if rule.conv1x1 else w)
    return [w] if b is None else [w, np.ascontiguousarray(b)]
