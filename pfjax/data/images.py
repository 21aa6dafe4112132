"""Camera image decoding and PF-Track's resize + bottom crop (Pillow + OpenCV, thread-parallel)."""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from pfjax.data.calib import resize_crop
from pfjax.errors import DatasetError


def image_size(path: Path, file: str, token: str, filename: str) -> tuple[int, int]:
    """(W, H) from the image header, without decoding."""
    try:
        with Image.open(path) as im:
            return im.size
    except FileNotFoundError:
        raise DatasetError("camera image missing", file=file, token=token, field="filename", value=filename) from None
    except (OSError, ValueError) as e:
        raise DatasetError(f"camera image unreadable ({e})", file=str(path), token=token, field="filename",
                           value=filename) from None


def verify(path: Path, *, file: str, token: str, filename: str, expect_wh=None) -> tuple[int, int]:
    """Decode one image completely (JPEGs at 1/8 DCT scale: every byte is still read) -> (W, H);
    missing, truncated or corrupt -> DatasetError."""
    w, h = image_size(path, file, token, filename)
    decode_resized(path, (max(1, w // 8), max(1, h // 8)), 0.125, file=file, token=token, filename=filename,
                   expect_wh=expect_wh)
    return w, h


def decode_resized(path: Path, final_size, resize_scale, *, file: str, token: str, filename: str,
                   expect_wh=None) -> np.ndarray:
    """Decode, resize and crop one image -> [fH, fW, 3] uint8 RGB (``final_size=None``: no resize).

    Pillow decodes (it reports truncated files; JPEGs are decoded at a reduced DCT scale when
    the resize shrinks them by 2x or more, ``draft``), OpenCV resizes to the exact size (area
    averaging when shrinking, bilinear when enlarging); the crop pads with zeros where the
    window leaves the resized image.
    """
    try:
        with Image.open(path) as im:
            w, h = im.size
            if expect_wh is not None and tuple(expect_wh) != (w, h):
                raise DatasetError("camera image size differs from its sample_data record", file=file,
                                   token=token, field="width/height", value=f"record {tuple(expect_wh)}, image {(w, h)}")
            if final_size is None:
                return np.asarray(im.convert("RGB"))
            (nw, nh), (x0, y0), _ = resize_crop(w, h, final_size, resize_scale)
            if im.format == "JPEG" and nw * 2 <= w and nh * 2 <= h:
                im.draft("RGB", (nw, nh))
            arr = np.asarray(im.convert("RGB"))
            if arr.shape[1::-1] != (nw, nh):
                shrink = nw < arr.shape[1]
                arr = cv2.resize(arr, (nw, nh), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
            fw, fh = int(final_size[0]), int(final_size[1])
    except FileNotFoundError:
        raise DatasetError("camera image missing", file=file, token=token, field="filename", value=filename) from None
    except DatasetError:
        raise
    except (OSError, ValueError, SyntaxError) as e:
        raise DatasetError(f"camera image corrupt ({e})", file=str(path), token=token, field="filename",
                           value=filename) from None
    out = np.zeros((fh, fw, 3), np.uint8)
    ys, xs = max(0, y0), max(0, x0)
    ye, xe = min(nh, y0 + fh), min(nw, x0 + fw)
    if ye > ys and xe > xs:
        out[ys - y0:ye - y0, xs - x0:xe - x0] = arr[ys:ye, xs:xe]
    return out


def decode_all(jobs: list, final_size, resize_scale, num_workers: int | None = None, out=None) -> np.ndarray:
    """``jobs``: list of dicts(path, file, token, filename, expect_wh) -> [len(jobs), fH, fW, 3] uint8,
    written into ``out`` when given (e.g. a memory-mapped cache file). Threads: Pillow releases
    the GIL while decoding and resampling."""
    fw, fh = int(final_size[0]), int(final_size[1])
    if out is None:
        out = np.empty((len(jobs), fh, fw, 3), np.uint8)
    workers = num_workers or min(8, os.cpu_count() or 1)

    def one(i):
        j = jobs[i]
        out[i] = decode_resized(j["path"], final_size, resize_scale, file=j["file"], token=j["token"],
                                filename=j["filename"], expect_wh=j.get("expect_wh"))

    if workers <= 1 or len(jobs) <= 1:
        for i in range(len(jobs)):
            one(i)
    else:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(one, range(len(jobs))))
    return out
