"""Backbone + neck: images of all cameras -> one stride-16 feature map each (docs/METHOD.md §2.1).

* ``SmallCNN``: the CPU default, space-to-depth patch stages at strides 4, 8, 16 (GroupNorm,
  ReLU, optional residual 3x3 blocks) and a 1x1 projection to C.
* ``ResNet50``: bottleneck stages [3, 4, 6, 3]; neck fuses C4 (1024) with upsampled C5 (2048).
* ``VoVNet99``: VoVNetV2-99 shapes (OSA modules, 5 layers each, stage channels
  [128, 160, 192, 224] -> [256, 512, 768, 1024], blocks [1, 3, 9, 3], eSE, identity
  residuals); neck fuses C4 (768) with upsampled C5 (1024), as the paper's FPN.

The pretrained nets use frozen batch norm, here a per-channel affine (``FrozenBN``).

``dtype`` (every module): the compute dtype (None: float32, flax's inference; bfloat16 with
``train.precision``); ``remat``: ``jax.checkpoint`` around each block (small_cnn: each stage, ResNet:
each bottleneck, VoVNet: each OSA block), ``policy`` a ``jax.checkpoint_policies`` name
(pfjax.models.precision).
"""
from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from pfjax.models.precision import policy as remat_policy, remat as remat_cls

IMAGE_MEAN = jnp.array([123.675, 116.28, 103.53], jnp.float32)
IMAGE_STD = jnp.array([58.395, 57.12, 57.375], jnp.float32)


def normalize_images(images):
    """uint8 [..., H, W, 3] -> float32 standardised."""
    return (images.astype(jnp.float32) - IMAGE_MEAN) / IMAGE_STD


class FrozenBN(nn.Module):
    """Inference-mode batch norm: per-channel scale and bias."""
    dtype: Any = None

    @nn.compact
    def __call__(self, x):
        c = x.shape[-1]
        scale = self.param("scale", nn.initializers.ones, (c,))
        bias = self.param("bias", nn.initializers.zeros, (c,))
        x, scale, bias = nn.dtypes.promote_dtype(x, scale, bias, dtype=self.dtype)
        return x * scale + bias


def conv_bn(x, ch, k=3, s=1, relu=True, name=None, groups=1, dtype=None):
    x = nn.Conv(ch, (k, k), strides=(s, s), padding=k // 2, use_bias=False, dtype=dtype,
                feature_group_count=groups, name=None if name is None else name + "_conv")(x)
    x = FrozenBN(dtype, name=None if name is None else name + "_bn")(x)
    return nn.relu(x) if relu else x


def max_pool(x, k=3, s=2):
    return nn.max_pool(x, (k, k), strides=(s, s), padding="SAME")


def fpn_fuse(c4, c5, out_ch, dtype=None):
    """C5 upsampled x2 and fused with C4 -> stride-16 map of ``out_ch`` channels."""
    l4 = nn.Conv(out_ch, (1, 1), dtype=dtype, name="lateral4")(c4)
    l5 = nn.Conv(out_ch, (1, 1), dtype=dtype, name="lateral5")(c5)
    n, h, w, c = l5.shape
    up = jax.image.resize(l5, (n, h * 2, w * 2, c), "nearest")[:, : l4.shape[1], : l4.shape[2]]
    return nn.Conv(out_ch, (3, 3), padding=1, dtype=dtype, name="fpn_out")(l4 + up)


def space_to_depth(x, r):
    """[N, H, W, C] -> [N, H/r, W/r, r*r*C] (H, W divisible by r)."""
    n, h, w, c = x.shape
    x = x.reshape(n, h // r, r, w // r, r, c).transpose(0, 1, 3, 2, 4, 5)
    return x.reshape(n, h // r, w // r, r * r * c)


class Conv3x3(nn.Module):
    """A 3x3, stride-1, 'SAME' convolution written as im2col + one matmul: the parameters and the
    output of ``nn.Conv(features, (3, 3), padding=1)`` (kernel [3, 3, Cin, Cout], bias [Cout]), but
    its gradients are matmuls too. Inside the jitted training step XLA:CPU emitted the kernel
    gradient of ``nn.Conv`` as a slow loop (0.84 of a 3.3 s f1 step; BENCHMARKS.md "Training step time")."""
    features: int
    dtype: Any = None

    @nn.compact
    def __call__(self, x):                                           # [N, H, W, Cin]
        n, h, w, c = x.shape
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (3, 3, c, self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        x, kernel, bias = nn.dtypes.promote_dtype(x, kernel, bias, dtype=self.dtype)
        p = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
        cols = jnp.concatenate([p[:, dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)], -1)
        return cols @ kernel.reshape(9 * c, self.features) + bias   # [N, H, W, Cout]


class SmallCNN(nn.Module):
    """CPU default: three stages at strides 4, 8, 16. Each stage is a space-to-depth
    (x4, then x2) + Dense (a strided patch conv written as a matmul, which XLA:CPU runs near
    matmul speed) + GroupNorm + ReLU, then ``blocks[i]`` residual 3x3 conv blocks."""
    widths: tuple = (32, 64, 128)
    blocks: tuple = (0, 1, 1)
    out_channels: int = 128
    conv3x3: str = "matmul"            # "matmul": Conv3x3 | "xla": nn.Conv (same parameters)
    dtype: Any = None
    remat: bool = False
    policy: str = "nothing_saveable"

    @nn.compact
    def __call__(self, x, stride8: bool = False):
        """-> [N, H/16, W/16, out_channels]; with ``stride8`` also the earlier stages' outputs: (out, stride-8
        [N, H/8, W/8, widths[1]], stride-4 [N, H/4, W/4, widths[0]])."""
        dt = self.dtype
        conv = {"matmul": lambda w, name: Conv3x3(w, dt, name=name),
                "xla": lambda w, name: nn.Conv(w, (3, 3), padding=1, dtype=dt, name=name)}[self.conv3x3]

        def stage(mdl, x, i):   # [N, H', W', C'] -> [N, H'/r, W'/r, widths[i]]
            w = self.widths[i]
            x = nn.Dense(w, dtype=dt, name=f"patch{i}")(space_to_depth(x, 4 if i == 0 else 2))
            x = nn.relu(nn.GroupNorm(num_groups=min(8, w), dtype=dt, name=f"gn{i}")(x))
            for j in range(self.blocks[i]):
                y = conv(w, name=f"res{i}_{j}")(x)
                x = nn.relu(x + nn.GroupNorm(num_groups=min(8, w), dtype=dt, name=f"gn{i}_{j}")(y))
            return x
        if self.remat:
            stage = nn.remat(stage, static_argnums=(2,), policy=remat_policy(self.policy))
        stages = []
        for i in range(len(self.widths)):
            x = stage(self, x, i)
            stages.append(x)
        out = nn.Dense(self.out_channels, dtype=dt, name="proj")(x)
        return (out, stages[1], stages[0]) if stride8 else out


class Bottleneck(nn.Module):
    width: int
    stride: int
    dtype: Any = None

    @nn.compact
    def __call__(self, x):
        out, dt = self.width * 4, self.dtype
        y = conv_bn(x, self.width, 1, name="a", dtype=dt)
        y = conv_bn(y, self.width, 3, self.stride, name="b", dtype=dt)
        y = conv_bn(y, out, 1, relu=False, name="c", dtype=dt)
        if x.shape[-1] != out or self.stride != 1:
            x = conv_bn(x, out, 1, self.stride, relu=False, name="down", dtype=dt)
        return nn.relu(x + y)


class ResNet50(nn.Module):
    out_channels: int = 256
    dtype: Any = None
    remat: bool = False
    policy: str = "nothing_saveable"

    @nn.compact
    def __call__(self, x):
        dt = self.dtype
        block = remat_cls(Bottleneck, self.remat, self.policy, ())
        x = max_pool(conv_bn(x, 64, 7, 2, name="stem", dtype=dt))
        feats = []
        for i, (n, w) in enumerate(zip((3, 4, 6, 3), (64, 128, 256, 512))):
            for j in range(n):
                x = block(w, 2 if (j == 0 and i > 0) else 1, dt, name=f"layer{i + 1}_{j}")(x)
            feats.append(x)
        return fpn_fuse(feats[2], feats[3], self.out_channels, dt)


class OSABlock(nn.Module):
    """One-shot aggregation: 5 sequential 3x3 convs, concat, 1x1, eSE, identity residual."""
    conv_ch: int
    concat_ch: int
    residual: bool
    layers: int = 5
    dtype: Any = None

    @nn.compact
    def __call__(self, x):
        outs = [x]
        y = x
        for i in range(self.layers):
            y = conv_bn(y, self.conv_ch, 3, name=f"l{i}", dtype=self.dtype)
            outs.append(y)
        y = conv_bn(jnp.concatenate(outs, -1), self.concat_ch, 1, name="concat", dtype=self.dtype)
        se = nn.Conv(self.concat_ch, (1, 1), dtype=self.dtype, name="ese")(jnp.mean(y, axis=(1, 2), keepdims=True))
        y = y * nn.hard_sigmoid(se)
        return y + x if self.residual else y


class VoVNet99(nn.Module):
    """VoVNetV2-99 by default; ``stem`` / ``conv`` / ``out`` / ``blocks`` / ``layers`` (BackboneConfig.vovnet_*)
    give a scaled-down net of the same layout. Max pools are 'SAME' (= the released ceil_mode pools on the
    even-sized maps of 800x320 and 1600x640 inputs)."""
    out_channels: int = 256
    stem: tuple = (64, 64, 128)
    conv: tuple = (128, 160, 192, 224)
    out: tuple = (256, 512, 768, 1024)
    blocks: tuple = (1, 3, 9, 3)
    layers: int = 5
    dtype: Any = None
    remat: bool = False
    policy: str = "nothing_saveable"

    @nn.compact
    def __call__(self, x):
        dt = self.dtype
        block = remat_cls(OSABlock, self.remat, self.policy, ())
        x = conv_bn(x, self.stem[0], 3, 2, name="stem1", dtype=dt)
        x = conv_bn(x, self.stem[1], 3, 1, name="stem2", dtype=dt)
        x = conv_bn(x, self.stem[2], 3, 2, name="stem3", dtype=dt)
        feats = []
        for i, (cc, oc, nb) in enumerate(zip(self.conv, self.out, self.blocks)):
            if i > 0:
                x = max_pool(x)
            for j in range(nb):
                x = block(cc, oc, residual=j > 0, layers=self.layers, dtype=dt, name=f"stage{i + 2}_{j}")(x)
            feats.append(x)
        return fpn_fuse(feats[2], feats[3], self.out_channels, dt)


def make_backbone(bcfg, name="backbone", dtype=None, remat=False, policy="nothing_saveable"):
    """The backbone + neck of ``bcfg`` (a BackboneConfig); ``dtype`` / ``remat`` / ``policy`` as in the module doc."""
    kw = dict(dtype=dtype, remat=remat, policy=policy, name=name)
    if bcfg.name == "small_cnn":
        return SmallCNN(tuple(bcfg.widths), tuple(bcfg.blocks), bcfg.out_channels, bcfg.conv3x3, **kw)
    if bcfg.name == "resnet50":
        return ResNet50(bcfg.out_channels, **kw)
    if bcfg.name == "vovnet99":
        return VoVNet99(bcfg.out_channels, tuple(bcfg.vovnet_stem), tuple(bcfg.vovnet_conv), tuple(bcfg.vovnet_out),
                        tuple(bcfg.vovnet_blocks), bcfg.vovnet_layers, **kw)
    raise ValueError(f"unknown backbone {bcfg.name!r}")
