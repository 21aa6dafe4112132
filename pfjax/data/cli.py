"""Inspect a nuScenes-format dataset.

  pfjax data check --dataroot D --version V [--split S] [--json]

validates every table, every record the loader uses and every keyframe camera image of the
split (default: all scenes), then prints a summary: scenes, samples, cameras, annotations per
class, boxes with zero points. Exit status 0 when the dataset is usable, 2 (with a one-line
message naming file, token, field and value) when it is not.
"""
from __future__ import annotations


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    p = sub.add_parser("check", help="validate a dataset and print its summary",
                       description="Validate a nuScenes-format dataset and summarise it (exit 0 when usable).")
    p.add_argument("--dataroot", required=True, help="folder holding VERSION/*.json and samples/")
    p.add_argument("--version", default="v1.0-trainval", help="table folder under DATAROOT, e.g. v1.0-mini (default v1.0-trainval)")
    p.add_argument("--split", default=None,
                   help="train, val, test, mini_train, mini_val, a key of DATAROOT/VERSION/splits.json or "
                        "DATAROOT/splits.json, or all (default: all scenes); a splits file takes precedence "
                        "over the official lists")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(_data_parser=parser)


def run(args) -> int:
    if getattr(args, "data_command", None) != "check":
        args._data_parser.print_help()
        return 2
    import json

    from pfjax.data.check import check_dataset, format_summary

    summary = check_dataset(args.dataroot, args.version, args.split, progress=not args.no_progress)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0
