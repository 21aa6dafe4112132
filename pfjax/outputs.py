"""Where a command will write, checked before it starts work (one line, exit 2, via DatasetError).

    check_output_dir(args.out)        # a folder the command creates or fills
    check_output_file(args.out)       # a file the command (re)writes
    write_text_atomic(path, text)     # the file appears whole or not at all

The checks create nothing: a folder that does not exist yet is judged by the nearest existing
folder above it, and writability is a real probe (a temporary file made and removed there), so
access control lists, read-only mounts and a root user without CAP_DAC_OVERRIDE are judged by
what the kernel allows, not by the mode bits.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from pfjax.errors import DatasetError


def _nearest_existing(path: Path) -> Path:
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        if p.is_symlink():  # a dangling link: creating through it fails
            return p
        p = p.parent
    return p


def _probe(folder: Path, path: Path, option: str, what: str) -> None:
    """Make and remove a temporary file in ``folder`` (where ``path`` will be written or created)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".pfjax-write-check-", dir=folder)
    except OSError as e:
        reason = e.strerror or str(e)
        if folder == Path(os.path.abspath(path)):
            message = f"cannot write in the {what}: {reason}"
        else:
            message = f"cannot create the {what} in {folder}: {reason}"
        raise DatasetError(message, file=str(path), field=option) from None
    os.close(fd)
    os.unlink(name)


def check_output_dir(path, option: str = "--out", what: str = "output folder") -> Path:
    """``path`` is, or can be made, a folder this process may write in; else DatasetError."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DatasetError(f"the {what} is a file, not a folder", file=str(path), field=option)
    base = _nearest_existing(path)
    if not base.is_dir():
        raise DatasetError(f"cannot create the {what}: {base} is not a folder", file=str(path), field=option)
    _probe(base, path, option, what)
    return path


def check_output_file(path, option: str = "--out", what: str = "output file") -> Path:
    """``path`` can be written as a file (its folder made if needed); else DatasetError."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"the {what} is a folder; give a file name", file=str(path), field=option)
    if path.name in ("", ".", ".."):
        raise DatasetError(f"the {what} needs a file name", file=str(path), field=option)
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise DatasetError(f"cannot write the {what}: {parent} is a file, not a folder", file=str(path),
                           field=option)
    base = _nearest_existing(parent)
    if not base.is_dir():
        raise DatasetError(f"cannot write the {what}: {base} is not a folder", file=str(path), field=option)
    _probe(base, path, option, what)
    if path.exists():
        try:
            with open(path, "ab"):  # opens for writing without changing it
                pass
        except OSError as e:
            raise DatasetError(f"cannot overwrite the {what}: {e.strerror or e}", file=str(path),
                               field=option) from None
    return path


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from pfjax.interrupt import on_interrupt

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with on_interrupt(lambda: Path(tmp).unlink(missing_ok=True)):   # (also when the interrupt forces an exit)
            with os.fdopen(fd, "w") as f:
                f.write(text)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # as open() would make it (mkstemp makes 0600)
            os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path
