"""What a checkpoint's files must be: a checksum record per step, and failures in one line.

Each complete checkpoint step ``checkpoints/<step>/`` gets ``pfjax_checksums.json``: every file of the
step (relative path -> [size, sha256]), written once the step is complete (orbax has renamed its
temporary). ``corruption(step_dir)`` compares the files with it before anything is read from them, so a
truncated, bit-flipped, half-copied or missing file is called what it is -- corrupt -- instead of reaching
the restore as an unreadable array (which orbax reports like a config mismatch). A step written before
checksums existed has no record: it is read as it is, and a read error still counts as corruption.

``cause(error)`` turns orbax's background-thread errors (tensorstore status strings, OSErrors) into a few
words ("no space left on device"); ``QuietOrbaxLog`` keeps orbax's log lines and tracebacks out of the
terminal and in a file of the workdir.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import sys
import traceback
from pathlib import Path

from pfjax.errors import DatasetError

CHECKSUMS = "pfjax_checksums.json"
CORRUPT_DIR = "corrupt_checkpoints"   # WORKDIR/corrupt_checkpoints/<step>: corrupt steps moved aside, never deleted
LOG_FILE = "checkpoint.log"           # WORKDIR/checkpoint.log: orbax's own log lines (its tracebacks included)


class CheckpointError(DatasetError):
    """A checkpoint cannot be written (disk full, permission, I/O) or read (corrupt). One line; exit 2."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _files(step_dir: Path) -> list[Path]:
    return sorted(p for p in step_dir.rglob("*") if p.is_file() and p.name != CHECKSUMS)


def write_checksums(step_dir) -> dict:
    """Record every file of a complete step (written through a temporary and a rename). -> the record."""
    from pfjax.outputs import write_text_atomic

    step_dir = Path(step_dir)
    record = {str(p.relative_to(step_dir)): [p.stat().st_size, _sha256(p)] for p in _files(step_dir)}
    write_text_atomic(step_dir / CHECKSUMS, json.dumps(record, indent=0) + "\n")
    return record


def has_checksums(step_dir) -> bool:
    return (Path(step_dir) / CHECKSUMS).is_file()


def corruption(step_dir) -> str | None:
    """None if every recorded file of the step is there with its size and checksum (or the step has no
    record); else the first problem, naming the file."""
    step_dir = Path(step_dir)
    path = step_dir / CHECKSUMS
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
        items = sorted(record.items())
        assert all(isinstance(v, list) and len(v) == 2 for _, v in items)
    except (OSError, ValueError, AssertionError, AttributeError):
        return f"{CHECKSUMS} unreadable"
    for rel, (size, digest) in items:
        f = step_dir / rel
        try:
            got = f.stat().st_size
            if got != size:
                return f"{rel}: {got} bytes, {size} when saved"
            if _sha256(f) != digest:
                return f"{rel}: checksum differs from the one saved"
        except FileNotFoundError:
            return f"{rel}: missing"
        except OSError as e:
            return f"{rel}: {e.strerror or e}"
    return None


def move_aside(step_dir) -> Path:
    """``checkpoints/<step>`` -> ``WORKDIR/corrupt_checkpoints/<step>`` (a new name if that is taken)."""
    step_dir = Path(step_dir)
    dest_root = step_dir.parent.parent / CORRUPT_DIR
    dest_root.mkdir(parents=True, exist_ok=True)
    dest, k = dest_root / step_dir.name, 1
    while dest.exists():
        dest, k = dest_root / f"{step_dir.name}.{k}", k + 1
    os.replace(step_dir, dest)
    return dest


def cause(error: BaseException) -> str:
    """The OS's words for what made ``error`` (its chain searched), else its first line."""
    seen, e = set(), error
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno:
            return os.strerror(e.errno).lower()
        e = e.__cause__ or e.__context__
    text = str(error)
    code = re.search(r"os_error_code='?(\d+)", text)
    if code:
        return os.strerror(int(code.group(1))).lower()
    for words in ("No space left on device", "Permission denied", "Read-only file system", "Input/output error"):
        if words in text:
            return words.lower()
    first = (text.strip().splitlines() or [type(error).__name__])[0]
    return first if len(first) <= 160 else first[:160] + "..."


def free_space(directory) -> str:
    """'24.0 KiB free' on the filesystem holding ``directory``."""
    try:
        n = shutil.disk_usage(directory).free
    except OSError:
        return "free space unknown"
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit} free" if unit == "bytes" else f"{n:.1f} {unit} free"
        n /= 1024


class QuietOrbaxLog(logging.Handler):
    """Orbax logs through absl's logger, with whole tracebacks of its background threads, at ERROR. While a
    ``Checkpoints`` is open this handler takes those records instead of the terminal: appended to
    ``WORKDIR/checkpoint.log`` (records a full disk refused are kept, up to 1000, and written by
    ``retry`` once a failed save's partial files are gone; the handler never raises).

    A failed tensorstore write also completes futures of orbax's event loop after that loop has closed;
    tensorstore reports each as a bare ``RuntimeError: Event loop is closed`` traceback through
    ``sys.unraisablehook``, hundreds of them, even after the run has ended; and the write futures nobody
    awaited are garbage-collected later still, each logged by asyncio as 'Future exception was never
    retrieved' with its traceback. ``install`` routes exactly those two to the log for the rest of the
    process."""

    NAMES = ("absl", "asyncio")

    def __init__(self, path):
        super().__init__(logging.WARNING)
        self.path = Path(path)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        self._saved, self._unwritten = [], []

    def _write(self, lines: list[str]) -> bool:
        try:
            with open(self.path, "a") as f:
                f.write("".join(t + "\n" for t in lines))
            return True
        except Exception:  # noqa: BLE001 - a log that cannot be written must not add a traceback
            return False

    def emit(self, record):
        try:
            text = self.format(record)
        except Exception:  # noqa: BLE001
            return
        if not self._write([text]) and len(self._unwritten) < 1000:
            self._unwritten.append(text)

    def retry(self):
        if self._unwritten and self._write(self._unwritten):
            self._unwritten = []

    def handleError(self, record):  # noqa: N802 - logging's name
        pass

    def install(self):
        for name in self.NAMES:
            logger = logging.getLogger(name)
            self._saved.append((logger, logger.propagate))
            logger.addHandler(self)
            logger.propagate = False
        _LATE_LOOP_ERRORS["log"] = self
        if not _LATE_LOOP_ERRORS.get("hooked"):
            _LATE_LOOP_ERRORS["hooked"] = True
            default_hook, default_unraisable = sys.excepthook, sys.unraisablehook

            def late(value, tb) -> bool:
                if not (isinstance(value, RuntimeError) and str(value) == "Event loop is closed"):
                    return False
                text = "".join(traceback.format_exception(type(value), value, tb)).rstrip()
                _LATE_LOOP_ERRORS["log"].emit(logging.makeLogRecord(
                    dict(name="asyncio", levelno=logging.ERROR, levelname="ERROR", msg=text)))
                return True

            sys.excepthook = lambda kind, value, tb: late(value, tb) or default_hook(kind, value, tb)
            sys.unraisablehook = lambda u: late(u.exc_value, u.exc_traceback) or default_unraisable(u)
            logging.getLogger("asyncio").addFilter(_never_retrieved)
        return self

    def remove(self):
        for logger, propagate in self._saved:
            logger.removeHandler(self)
            logger.propagate = propagate
        self._saved = []


_LATE_LOOP_ERRORS: dict = {}


def _never_retrieved(record) -> bool:
    """asyncio's logger filter: an exception of a future nobody awaited goes to the newest checkpoint log."""
    if "exception was never retrieved" not in str(record.msg):
        return True
    _LATE_LOOP_ERRORS["log"].emit(record)
    return False
