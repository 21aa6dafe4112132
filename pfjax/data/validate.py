"""Record-level checks shared by the loader and ``pfjax data check``.

Each check raises one DatasetError naming file, record token, field and value.
"""
from __future__ import annotations

import math
from pathlib import Path, PurePosixPath, PureWindowsPath

from pfjax.errors import DatasetError

QUAT_TOL = 1e-3  # |norm(q) - 1| allowed; nuScenes quaternions are unit to ~1e-8


def vector(rec: dict, field: str, n: int, file: str, *, positive: bool = False) -> list:
    """``rec[field]`` as a list of ``n`` finite floats (strictly positive if asked)."""
    v = rec.get(field)
    tok = rec.get("token")
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise DatasetError(f"expected a list of {n} numbers", file=file, token=tok, field=field, value=v)
    try:
        out = [float(x) for x in v]
    except (TypeError, ValueError):
        raise DatasetError("non-numeric value", file=file, token=tok, field=field, value=v) from None
    if not all(math.isfinite(x) for x in out):
        raise DatasetError("NaN or inf value", file=file, token=tok, field=field, value=v)
    if positive and not all(x > 0 for x in out):
        raise DatasetError("non-positive size", file=file, token=tok, field=field, value=v)
    return out


def quaternion(rec: dict, field: str, file: str) -> list:
    """``rec[field]`` as a finite unit quaternion (w, x, y, z)."""
    q = vector(rec, field, 4, file)
    norm = math.sqrt(sum(x * x for x in q))
    if norm < QUAT_TOL:
        raise DatasetError("zero quaternion", file=file, token=rec.get("token"), field=field, value=rec[field])
    if abs(norm - 1.0) > QUAT_TOL:
        raise DatasetError(f"non-unit quaternion (norm {norm:.6f}, tolerance {QUAT_TOL})", file=file,
                           token=rec.get("token"), field=field, value=rec[field])
    return q


def pose(rec: dict, file: str) -> tuple[list, list]:
    """ego_pose / calibrated_sensor record -> (translation, rotation), both checked."""
    return vector(rec, "translation", 3, file), quaternion(rec, "rotation", file)


def intrinsic(rec: dict, file: str) -> list:
    """calibrated_sensor.camera_intrinsic as a finite 3x3 with positive focal lengths."""
    k = rec.get("camera_intrinsic")
    tok = rec.get("token")
    ok = isinstance(k, (list, tuple)) and len(k) == 3 and all(isinstance(r, (list, tuple)) and len(r) == 3 for r in k)
    if not ok:
        raise DatasetError("camera_intrinsic is not 3x3", file=file, token=tok, field="camera_intrinsic", value=k)
    flat = vector({"token": tok, "k": [x for r in k for x in r]}, "k", 9, file)
    if not (flat[0] > 0 and flat[4] > 0):
        raise DatasetError("camera_intrinsic focal length not positive", file=file, token=tok,
                           field="camera_intrinsic", value=k)
    return [flat[0:3], flat[3:6], flat[6:9]]


def annotation(rec: dict, file: str) -> tuple[list, list, list]:
    """sample_annotation -> (translation, size wlh, rotation), all checked."""
    return (vector(rec, "translation", 3, file), vector(rec, "size", 3, file, positive=True),
            quaternion(rec, "rotation", file))


def safe_path(root: Path, filename, file: str, token: str, field: str = "filename") -> Path:
    """DATAROOT-relative ``filename`` -> path; absolute names and '..' escapes are errors.

    The test is lexical so that DATAROOT may hold symlinks (e.g. samples/ on another disk).
    """
    if not isinstance(filename, str) or not filename:
        raise DatasetError("empty or non-string filename", file=file, token=token, field=field, value=filename)
    p = PurePosixPath(filename.replace("\\", "/"))
    if p.is_absolute() or PureWindowsPath(filename).drive or ".." in p.parts:
        raise DatasetError("filename escapes DATAROOT", file=file, token=token, field=field, value=filename)
    return Path(root) / p


def name_in_paths(value: str, file: str, token, field: str) -> str:
    """A token or name that may become part of a file name (the image cache's, a video's): no path separator,
    no '..', no control character. nuScenes tokens are 32 hex digits and its scene names ``scene-0001``."""
    if "/" in value or "\\" in value or ".." in value or any(ord(c) < 32 for c in value):
        raise DatasetError("token or name unsafe in a file name ('/', '\\', '..' or a control character)",
                           file=file, token=token, field=field, value=value)
    return value


def record_names(rec: dict, table: str, file: str, index: int) -> None:
    """A record's token, and a scene's name, checked by ``name_in_paths`` (the token named by its index)."""
    name_in_paths(str(rec.get("token", "")), file, f"#{index}", "token")
    if table == "scene":
        name_in_paths(str(rec.get("name", "")), file, rec.get("token"), "name")


def integer(rec: dict, field: str, file: str, default=None) -> int:
    v = rec.get(field, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DatasetError("expected an integer", file=file, token=rec.get("token"), field=field, value=v)
    return int(v)
