"""Training clips (docs/METHOD.md §6.1): frames [i-L+1, ..., i] of one scene, the first frame
repeated at a scene start, clips without any GT skipped; one image augmentation per clip
(random resize + crop to the model's image size, ``lidar2img`` updated); B clips stacked.
With ``valid_flag`` (the default, as the released code's ``use_valid_flag=True``) a GT box that
no sensor sees (``num_lidar_pts + num_radar_pts == 0``) is not a training target: ``gt_mask`` is
False for it, and a clip whose frames hold no valid GT is skipped.

Host side (NumPy). The order of clips is a pure function of ``(seed, step)``, so a resumed
run sees exactly the batches an uninterrupted run would::

    sampler = ClipSampler(scenes, clip_len=3, image_size=(W, H), num_gt=G, fut_len=F)
    batch = sampler.batch(step, batch_size=B, seed=0)    # dict of [B, L, ...] arrays

A clip (one element of the batch) is the dict ``{"frames": {images [L,N,H,W,3] uint8,
lidar2img [L,N,4,4], prev2cur [L,4,4], timestamp [L]}, "targets": {gt_boxes [L,G,10],
gt_labels [L,G], gt_ids [L,G], gt_mask [L,G], gt_future [L,G,F,2], gt_future_mask [L,G,F], gt_num_lidar_pts [L,G]
(, lidar_points [L,P,3] when the scenes were loaded with LiDAR points)}}``.
"""
from __future__ import annotations

import dataclasses

import numpy as np

TARGET_KEYS = ("gt_boxes", "gt_labels", "gt_ids", "gt_mask", "gt_future", "gt_future_mask", "gt_num_lidar_pts")


def target_mask(sc, valid_flag: bool = True):
    """[T, G] bool: the GT boxes of scene ``sc`` that are training targets (``gt_mask``, and with
    ``valid_flag`` only those with at least one LiDAR or radar point)."""
    mask = np.asarray(sc.gt_mask, bool)
    if valid_flag:
        mask = mask & ((np.asarray(sc.gt_num_lidar_pts) + np.asarray(sc.gt_num_radar_pts)) > 0)
    return mask


def clip_index(scenes, clip_len: int, valid_flag: bool = True):
    """-> int array [num_clips, 1 + clip_len]: (scene, frame_0, ..., frame_{L-1}); clips
    whose frames hold no target GT at all are skipped."""
    rows = []
    for s, sc in enumerate(scenes):
        has_gt = target_mask(sc, valid_flag).any(-1)
        for i in range(sc.num_frames):
            frames = [max(0, i - clip_len + 1 + j) for j in range(clip_len)]
            if has_gt[frames].any():
                rows.append([s] + frames)
    return np.asarray(rows, dtype=np.int64).reshape(-1, 1 + clip_len)


def batch_positions(num_clips: int, batch_size: int, step: int, seed: int):
    """Clip rows of step ``step``: consecutive positions of per-epoch permutations
    (epoch e shuffled by ``default_rng([seed, e])``) -> int array [batch_size]."""
    if num_clips == 0:
        raise ValueError("no training clips (no frame with GT)")
    out = []
    for pos in range(step * batch_size, (step + 1) * batch_size):
        epoch, k = divmod(pos, num_clips)
        out.append(np.random.default_rng([seed, epoch]).permutation(num_clips)[k])
    return np.asarray(out)


def augment_matrix(scale_xy, offset_xy):
    """4x4 transform applied on the left of lidar2img (rows give (u*d, v*d, d, 1)): resize by
    (sx, sy) then crop at (x0, y0), i.e. u' = sx * u - x0 (pixel-corner convention)."""
    (sx, sy), (x0, y0) = scale_xy, offset_xy
    a = np.eye(4, dtype=np.float64)
    a[0, 0], a[1, 1], a[0, 2], a[1, 2] = sx, sy, -x0, -y0
    return a


def resize_crop(images, lidar2img, *, out_size, scale: float, rng):
    """images [T, N, H0, W0, 3] uint8, lidar2img [T, N, 4, 4] -> the same resized by ``scale``
    times the scale that covers ``out_size`` (W, H), cropped at a random offset (one per clip)."""
    import cv2

    w, h = out_size
    h0, w0 = images.shape[-3:-1]
    s = max(w / w0, h / h0) * scale
    wr, hr = max(w, int(round(w0 * s))), max(h, int(round(h0 * s)))
    x0 = int(rng.integers(0, wr - w + 1))
    y0 = int(rng.integers(0, hr - h + 1))
    flat = images.reshape(-1, h0, w0, 3)
    if (wr, hr) != (w0, h0):
        flat = np.stack([cv2.resize(im, (wr, hr), interpolation=cv2.INTER_LINEAR) for im in flat])
    out = flat[:, y0:y0 + h, x0:x0 + w].reshape(images.shape[:-3] + (h, w, 3))
    a = augment_matrix((wr / w0, hr / h0), (x0, y0))
    return np.ascontiguousarray(out), (a @ lidar2img.astype(np.float64)).astype(np.float32)


def grid_mask(images, rng, *, ratio: float = 0.5):
    """GridMask (PETR's defaults, no rotation): zero a random grid of squares, one per clip."""
    h, w = images.shape[-3:-1]
    d = int(rng.integers(max(2, min(h, w) // 8), max(3, min(h, w) // 2)))
    keep = int(d * ratio)
    ox, oy = int(rng.integers(0, d)), int(rng.integers(0, d))
    ys, xs = (np.arange(h) + oy) % d, (np.arange(w) + ox) % d
    mask = ~((ys[:, None] < keep) & (xs[None, :] < keep))
    return images * mask[..., None].astype(images.dtype)


def _pad(x, size, axis, fill):
    n = x.shape[axis]
    if n >= size:
        return np.take(x, np.arange(size), axis=axis)
    widths = [(0, 0)] * x.ndim
    widths[axis] = (0, size - n)
    return np.pad(x, widths, constant_values=fill)


@dataclasses.dataclass
class ClipSampler:
    scenes: list
    clip_len: int
    image_size: tuple              # (W, H) the model expects
    num_gt: int | None = None      # G of the batch (default: the largest scene's)
    fut_len: int | None = None     # F of the motion targets (default: the scenes')
    resize_range: tuple = (1.0, 1.0)
    gridmask_prob: float = 0.0
    valid_flag: bool = True        # only GT seen by a sensor are targets (see the module docstring)

    def __post_init__(self):
        self.index = clip_index(self.scenes, self.clip_len, self.valid_flag)
        self._mask = [target_mask(sc, self.valid_flag) for sc in self.scenes]
        if self.num_gt is None:
            self.num_gt = max(int(sc.gt_mask.shape[1]) for sc in self.scenes)
        if self.fut_len is None:
            self.fut_len = max(int(sc.gt_future.shape[2]) for sc in self.scenes)
        self._prev2cur = [sc.prev2cur for sc in self.scenes]

    def __len__(self):
        return len(self.index)

    def clip(self, row, rng) -> dict:
        s, frames = int(row[0]), [int(f) for f in row[1:]]
        sc = self.scenes[s]
        prev2cur = np.stack([self._prev2cur[s][f] if j > 0 and f != frames[j - 1] else np.eye(4, dtype=np.float32)
                             for j, f in enumerate(frames)])
        scale = float(rng.uniform(*self.resize_range))
        images, lidar2img = resize_crop(sc.images[frames], sc.lidar2img[frames], out_size=self.image_size,
                                        scale=scale, rng=rng)
        if self.gridmask_prob > 0 and rng.uniform() < self.gridmask_prob:
            images = grid_mask(images, rng)
        ts = (sc.timestamp[frames] - sc.timestamp[0]).astype(np.float32)
        g, f = self.num_gt, self.fut_len
        fill = {"gt_boxes": 0.0, "gt_labels": -1, "gt_ids": -1, "gt_mask": False, "gt_future": 0.0,
                "gt_future_mask": False, "gt_num_lidar_pts": 0}
        targets = {}
        for k in TARGET_KEYS:
            x = _pad(np.asarray(self._mask[s] if k == "gt_mask" else getattr(sc, k))[frames], g, 1, fill[k])
            if k in ("gt_future", "gt_future_mask"):
                x = _pad(x, f, 2, fill[k])
            targets[k] = x
        # gt_boxes keep NaN (e.g. unknown velocity): the loss leaves those entries unsupervised.
        targets["gt_future"] = np.nan_to_num(targets["gt_future"]).astype(np.float32)
        if getattr(sc, "lidar_points", None) is not None:   # dense depth targets (model.centre_head)
            targets["lidar_points"] = sc.lidar_points[frames]
        frames_out = {"images": images, "lidar2img": lidar2img, "prev2cur": prev2cur, "timestamp": ts}
        if getattr(sc, "ground", None) is not None:   # the ground plane (model.ground_depth)
            frames_out["ground"] = sc.ground[frames]
        return {"frames": frames_out, "targets": targets}

    def batch(self, step: int, *, batch_size: int, seed: int, rows=None) -> dict:
        """The ``step``-th batch: dict of [B, L, ...] arrays (deterministic in (seed, step)).
        ``rows=(lo, hi)``: only rows lo..hi-1 of that global batch ([hi - lo, L, ...]), each the
        same as in the whole batch (a process of a multi-process run builds only its own rows)."""
        lo, hi = (0, batch_size) if rows is None else rows
        index = self.index[batch_positions(len(self.index), batch_size, step, seed)]
        clips = [self.clip(index[b], np.random.default_rng([seed, step, b, 7])) for b in range(lo, hi)]
        import jax
        return jax.tree.map(lambda *xs: np.stack(xs), *clips)
