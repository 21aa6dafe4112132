"""What a command undoes when it is interrupted (Ctrl-C), in one place for both ways an interrupt ends it.

    with on_interrupt(lambda: shutil.rmtree(out)):   # the half-written thing
        ...work...

A Ctrl-C normally arrives as a KeyboardInterrupt: the callback runs and the interrupt goes on up to the
command line (exit 130). Where Python cannot deliver one safely -- inside an import (JAX's native modules
abort when an exception meets their initialisation), a garbage-collector callback, or a command that has
not ended ``INTERRUPT_GRACE_S`` after the signal -- ``pfjax.cli`` leaves at once instead, after
``run_cleanups()`` has run every callback still registered. Callbacks must be quick and must not raise.
"""
from __future__ import annotations

import contextlib

_cleanups = []


@contextlib.contextmanager
def on_interrupt(callback):
    _cleanups.append(callback)
    try:
        yield
    except KeyboardInterrupt:
        _cleanups.remove(callback)
        callback()
        raise
    finally:
        if callback in _cleanups:
            _cleanups.remove(callback)


def run_cleanups() -> None:
    """Every registered callback, innermost first (each at most once)."""
    while _cleanups:
        callback = _cleanups.pop()
        try:
            callback()
        except Exception:  # pragma: no cover - a failing cleanup must not keep the others from running
            pass
