"""On-disk cache of decoded, resized camera images: one ``.npy`` per (scene, config, sources).

Key = hash of the preprocessing config + every source image's DATAROOT-relative name, size
and mtime (so editing, replacing or touching an image invalidates it, and moving DATAROOT
does not). Files are written to a temporary name and ``os.replace``d, so an error or an
interrupt never leaves a half-written entry; older entries of the same scene and config are
removed when a new one is written.
"""
from __future__ import annotations

import hashlib
import json
import os
import threading
from pathlib import Path

import numpy as np

from pfjax.data.validate import name_in_paths

CACHE_FORMAT = 1  # bump when the preprocessing code changes what it writes


def default_cache_dir() -> Path:
    """``$PFJAX_CACHE_DIR`` or ``~/.cache/pfjax/images`` (independent of DATAROOT)."""
    env = os.environ.get("PFJAX_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "pfjax" / "images"


def config_hash(preprocess: dict) -> str:
    blob = json.dumps({"format": CACHE_FORMAT, **preprocess}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def sources_hash(root: Path, filenames: list[str]) -> str:
    """Hash of (name, size, mtime_ns) of each source; a missing file hashes as missing."""
    h = hashlib.sha256()
    for name in filenames:
        try:
            st = os.stat(Path(root) / name)
            h.update(f"{name}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
        except OSError:
            h.update(f"{name}\0missing\n".encode())
    return h.hexdigest()[:16]


class ImageCache:
    def __init__(self, cache_dir):
        self.dir = Path(cache_dir).expanduser()

    def path(self, scene_token: str, cfg_key: str, src_key: str) -> Path:
        """The entry's file, always directly in the cache folder (the token is checked: the tables'
        reader refuses unsafe tokens first, this keeps any other caller inside too)."""
        name_in_paths(scene_token, "scene.json", scene_token, "token")
        return self.dir / f"{scene_token}-{cfg_key}-{src_key}.npy"

    def load(self, path: Path, mmap: bool):
        if not path.exists():
            return None
        try:
            return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
        except (OSError, ValueError):
            return None  # unreadable entry: rebuild it

    def save(self, path: Path, array: np.ndarray) -> None:
        """Atomic write: np.save to a temporary file in the same folder, then ``os.replace``;
        on any error or interrupt the temporary is deleted. (Not a memory map: a full disk
        must raise OSError, not SIGBUS.) Older entries of the same scene and config go."""
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.save(f, np.ascontiguousarray(array), allow_pickle=False)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        self._remove_stale(path)

    def _remove_stale(self, path: Path) -> None:
        """Older entries of this scene + config, and temporaries left by killed processes."""
        scene_token, cfg_key, _ = path.stem.rsplit("-", 2)
        stale = [p for p in self.dir.glob(f"{scene_token}-{cfg_key}-*.npy") if p != path]
        for tmp in self.dir.glob(f".{scene_token}-{cfg_key}-*.tmp"):
            try:
                os.kill(int(tmp.name.split(".")[-3]), 0)  # its writer is still running
            except (ProcessLookupError, ValueError, IndexError):
                stale.append(tmp)
            except OSError:
                pass
        for old in stale:
            try:
                old.unlink()
            except OSError:
                pass
