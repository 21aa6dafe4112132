"""`pfjax` command line: one subcommand per job, each in the module that owns it.

Each command module exposes ``add_arguments(parser)`` and ``run(args) -> int`` and keeps
heavy imports (JAX) inside ``run`` so ``pfjax --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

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
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported (the others are listed by name), so
    ``pfjax --help`` and light commands do not pay for importing JAX."""
    parser = argparse.ArgumentParser(
        prog="pfjax",
        description="PF-Track in JAX: end-to-end multi-camera 3-D multi-object tracking on nuScenes-format data.",
    )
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


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except DatasetError as e:
        print(f"pfjax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pfjax {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
