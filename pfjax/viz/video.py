"""Frames -> mp4 (OpenCV VideoWriter, 'mp4v'), checked by reading the file back."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def write_video(path, frames, fps: float = 2.0, num_frames: int | None = None) -> Path:
    """Write RGB uint8 frames (an iterable, all one size) to ``path``; return the path.

    After writing, the file is opened with ``cv2.VideoCapture``; a file that does not open, or
    holds a different number of frames than were written, raises RuntimeError.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer, size, n = None, None, 0
    try:
        for frame in frames:
            frame = np.asarray(frame, dtype=np.uint8)
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
                if not writer.isOpened():
                    raise RuntimeError(f"cannot open an mp4v video writer for {path}")
            if (frame.shape[1], frame.shape[0]) != size:
                raise ValueError(f"frame {n} is {frame.shape[1]}x{frame.shape[0]}, expected {size[0]}x{size[1]}")
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            n += 1
    finally:
        if writer is not None:
            writer.release()
    if n == 0:
        raise ValueError("no frames to write")
    if num_frames is not None and n != num_frames:
        raise RuntimeError(f"wrote {n} frames, expected {num_frames}")
    got, wh = video_info(path)
    if got != n or wh != size:
        raise RuntimeError(f"{path}: reads back as {got} frames of {wh}, wrote {n} of {size}")
    return path


def video_info(path) -> tuple:
    """(frame count by decoding every frame, (width, height)) of a video file; (0, None) if it does not open."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        return 0, None
    n, wh = 0, None
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        n, wh = n + 1, (frame.shape[1], frame.shape[0])
    cap.release()
    return n, wh
