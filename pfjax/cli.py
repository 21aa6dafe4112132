"""`pfjax` command line: one subcommand per job, each in the module that owns it.

Each command module exposes ``add_arguments(parser)`` and ``run(args) -> int`` and keeps
heavy imports (JAX) inside ``run`` so ``pfjax --help`` stays fast.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import warnings

from pfjax.errors import DatasetError

# name -> (module, one-line help)
COMMANDS = {
    "demo": ("pfjax.demo", "track, evaluate and draw a small unseen synthetic world with the shipped model"),
    "world": ("pfjax.world.cli", "write the synthetic nuScenes-format world (tables + camera JPEGs)"),
    "data": ("pfjax.data.cli", "inspect a nuScenes-format dataset ('pfjax data check')"),
    "track": ("pfjax.tracker.cli", "run the tracker over a split and write a nuScenes tracking submission"),
    "train": ("pfjax.train.cli", "train PF-Track (stage f1 detector, then f3 tracker)"),
    "eval": ("pfjax.eval.cli", "nuScenes tracking / detection / forecasting metrics of a results file"),
    "bench": ("pfjax.bench", "measure tracker throughput, compile time, memory and FLOPs"),
    "viz": ("pfjax.viz.cli", "draw camera views and a bird's-eye view of a results file (mp4 + png)"),
    "convert": ("pfjax.convert.cli", "load a released PF-Track PyTorch checkpoint into a pfjax shipped-model folder"),
    "export-torch": ("pfjax.convert.export_torch", "write a pfjax model as a released-layout PyTorch state_dict (convert's reverse)"),
}

EXAMPLES = """examples:
  pfjax demo                                   # world -> shipped model -> track -> eval -> video, ./pfjax-demo
  pfjax world --out worlds/w --scenes 4 --val-scenes 2
  pfjax data check --dataroot worlds/w --version v1.0-trainval --split val
  pfjax track --dataroot worlds/w --split val --out results.json
  pfjax eval --dataroot worlds/w --split val --results results.json --out metrics/
  pfjax viz --dataroot worlds/w --results results.json --scene scene-0003 --out viz/
  pfjax convert --torch f3_q500_800x320.pth --config paper_s --out models/pftrack_s   # a released checkpoint

'pfjax COMMAND --help' explains each command. Bad input stops with one line naming the file,
field and value, and exit status 2."""


def package_version() -> str:
    """The installed distribution's version (importlib.metadata), else the package's own."""
    try:
        from importlib.metadata import PackageNotFoundError, version
        try:
            return version("pfjax")
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover
        pass
    from pfjax import __version__
    return __version__


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported (the others are listed by name), so
    ``pfjax --help`` and light commands do not pay for importing JAX."""
    parser = argparse.ArgumentParser(
        prog="pfjax",
        description="PF-Track in JAX: end-to-end multi-camera 3-D multi-object tracking on nuScenes-format data.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"pfjax {package_version()}",
                        help="print the installed pfjax version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        if name != command:
            sub.add_parser(name, help=help_text, add_help=False)
            continue
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text, description=(module.__doc__ or help_text).strip(),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def use_compilation_cache() -> None:
    """JAX's persistent compilation cache for every command (compile once per machine, not once per
    run): ``$PFJAX_COMPILE_CACHE`` or ``~/.cache/pfjax/jax-compile``; ``PFJAX_COMPILE_CACHE=0`` turns it
    off. Set through JAX's environment variables, before any command imports JAX; a
    ``JAX_COMPILATION_CACHE_DIR`` the user set wins."""
    folder = os.environ.get("PFJAX_COMPILE_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "pfjax", "jax-compile"))
    if folder in ("0", "", "off"):
        return
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", folder)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    use_compilation_cache()
    command = next((a for a in argv if not a.startswith("-")), None)
    prog = f"pfjax {command}" if command in COMMANDS else "pfjax"
    try:   # importing the command's module (and JAX) takes seconds: an interrupt there, or in parsing, is a clean exit too
        parser = build_parser(command if command in COMMANDS else None)
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    with _warnings_as_lines(prog):
        try:
            return int(args._run(args) or 0)
        except DatasetError as e:
            _close_bars()
            print(f"{prog}: error: {e}", file=sys.stderr)
            return 2
        except OSError as e:
            if e.filename is None:  # not about a file the user named: a bug, keep the traceback
                raise
            _close_bars()
            print(f"{prog}: error: {e.strerror or e}; file={e.filename}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            _close_bars()
            print(f"{prog}: interrupted", file=sys.stderr)
            return 130


# Seconds between a Ctrl-C and a forced exit when the command has not ended by itself (an interrupt that
# Python could not deliver, or cleanup that hangs). Training's step loop takes SIGINT itself (it stops after
# the step in flight and saves it), so no timer runs there.
INTERRUPT_GRACE_S = 4.0


def _leave(prog: str) -> None:
    from pfjax.interrupt import run_cleanups
    run_cleanups()
    _close_bars()
    print(f"{prog}: interrupted", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(130)


def _on_sigint(prog: str):
    """The SIGINT handler of every command: a KeyboardInterrupt where the command is (its own handling
    cleans up and ``main`` returns 130), a forced exit ``INTERRUPT_GRACE_S`` later if it has not ended by
    then, and a forced exit at once on a second Ctrl-C or inside an import (forced exits run the
    ``pfjax.interrupt`` cleanups first)."""
    state = {"count": 0}

    def handler(signum, frame):
        state["count"] += 1
        if state["count"] > 1 or _importing(frame):
            _leave(prog)
        timer = threading.Timer(INTERRUPT_GRACE_S, _leave, args=(prog,))
        timer.daemon = True
        timer.start()
        raise KeyboardInterrupt
    return handler


def _importing(frame) -> bool:
    """Whether the interrupted code runs inside an import: a KeyboardInterrupt raised there can meet a native
    module's initialisation (jaxlib's aborts the process), so the interrupt leaves at once instead."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _unraisable(prog: str, default):
    """A KeyboardInterrupt raised where Python cannot propagate it (inside a garbage-collector callback, such
    as XLA's, or a destructor) is printed and dropped by default, and the command ran on to its end: leave
    at once instead."""
    def hook(info):
        if isinstance(info.exc_value, KeyboardInterrupt):
            _leave(prog)
        default(info)
    return hook


def entry() -> None:
    """The ``pfjax`` console script: ``main`` under the command's SIGINT handler (``_on_sigint``), and on an
    interrupt (exit 130) leave at once with ``os._exit``, once the output is flushed. A Ctrl-C during
    loading, initialisation or compilation leaves XLA's and the loader's threads mid-work, and the
    interpreter's normal teardown under them crashed natively (SIGSEGV, "pure virtual method called")
    after the message; nothing is left half-written by then (checkpoints and results files are written
    whole or not at all)."""
    command = next((a for a in sys.argv[1:] if not a.startswith("-")), None)
    prog = f"pfjax {command}" if command in COMMANDS else "pfjax"
    signal.signal(signal.SIGINT, _on_sigint(prog))
    sys.unraisablehook = _unraisable(prog, sys.unraisablehook)
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    # The work is done: a Ctrl-C during the interpreter's teardown (which restores the default handler, so the
    # signal would kill the process with no message) changes nothing now.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(code)


def _close_bars() -> None:
    """Finish every open progress bar (each ends its line), so a message printed next has a line of
    its own and no bar is redrawn under it later."""
    tqdm_class = getattr(sys.modules.get("tqdm"), "tqdm", None)   # None too while tqdm is still being imported
    if tqdm_class is None:
        return
    for bar in list(getattr(tqdm_class, "_instances", ())):
        try:
            bar.close()
        except Exception:  # pragma: no cover - a bar that cannot draw must not hide the message
            pass


def _one_line(text) -> str:
    return " ".join(str(text).split())


@contextlib.contextmanager
def _warnings_as_lines(prog: str):
    """Python warnings raised while a command runs reach the user as ``PROG: warning: MESSAGE``,
    one line (no source file and line under it), written above any progress bar."""

    def show(message, category, filename, lineno, file=None, line=None):
        text = f"{prog}: warning: {_one_line(message)}"
        tqdm_module = sys.modules.get("tqdm")
        if tqdm_module is not None and getattr(tqdm_module.tqdm, "_instances", None):
            tqdm_module.tqdm.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


if __name__ == "__main__":
    entry()
