"""Split name -> scene names: the one reader, used by the loader (`pfjax track`, `train`, `demo`,
`viz`), `pfjax data check` and `pfjax eval`, so they all agree on what a split holds.

A split other than ``all`` is looked up in this order; the first source naming it wins:

1. ``DATAROOT/VERSION/splits.json`` -- where the nuScenes devkit (1.2.0) reads custom splits;
2. ``DATAROOT/splits.json`` -- where ``pfjax world`` writes its train / val lists;
3. the official nuScenes lists (``train``, ``val``, ``test``, ``mini_train``, ``mini_val``:
   ``pfjax/world/nuscenes_splits.json``, the devkit's ``create_splits_scenes``).

A splits file is a JSON object mapping split names to lists of scene names. The devkit itself
takes the official names from its own lists whatever a splits file says; redefine ``train`` or
``val`` in a splits file only where the devkit is not the judge.
"""
from __future__ import annotations

import json
from pathlib import Path

from pfjax.errors import DatasetError

OFFICIAL_SPLITS_FILE = Path(__file__).resolve().parent.parent / "world" / "nuscenes_splits.json"
OFFICIAL_NAMES = ("train", "val", "test", "mini_train", "mini_val")


def add_dataset_arguments(parser, *, split: str | None = "val", split_help: str | None = None):
    """--dataroot, --version and (unless ``split`` is None) --split, the way every pfjax command takes them."""
    parser.add_argument("--dataroot", required=True,
                        help="nuScenes-format data root (the folder holding VERSION/ and samples/)")
    parser.add_argument("--version", default="v1.0-trainval", help="table folder under DATAROOT (default v1.0-trainval)")
    if split is not None:
        parser.add_argument("--split", default=split, help=split_help or (
            f"official split ({', '.join(OFFICIAL_NAMES)}), a key of DATAROOT/VERSION/splits.json or "
            f"DATAROOT/splits.json, or all (default {split})"))


def splits_files(dataroot, version: str) -> list[Path]:
    """The custom splits files looked at, first to last (present or not)."""
    root = Path(dataroot)
    return [root / version / "splits.json", root / "splits.json"]


def _read(path: Path) -> dict:
    try:
        lists = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError("invalid splits file", file=str(path), field="json", value=str(e)) from None
    if not isinstance(lists, dict):
        raise DatasetError("splits file must be a JSON object of split name -> list of scene names",
                           file=str(path), field="json", value=type(lists).__name__)
    return lists


def official_splits() -> dict:
    return _read(OFFICIAL_SPLITS_FILE)


def split_source(dataroot, version: str, split: str) -> tuple[list[str], str, bool]:
    """(scene names of ``split``, the file they came from, whether that is the official list).

    Raises DatasetError for an unknown split (naming the files looked at and the splits they hold)
    or a split entry that is not a list of scene names."""
    known, read = [], []
    for path in splits_files(dataroot, version):
        if not path.is_file():
            continue
        lists = _read(path)
        read.append(str(path))
        if split in lists:
            names = lists[split]
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise DatasetError("a split must be a list of scene names", file=str(path), field=split,
                                   value=names)
            return list(names), str(path), False
        known += [k for k in lists if k not in known]
    official = official_splits()
    if split in OFFICIAL_NAMES and split in official:
        return list(official[split]), str(OFFICIAL_SPLITS_FILE), True
    looked = [str(p) for p in splits_files(dataroot, version)]
    if read:
        custom = f"custom: {', '.join(known) or 'none'} in {' and '.join(read)}"
    else:
        custom = f"no custom splits file at {' or '.join(looked)}"
    raise DatasetError(f"unknown split (official: {', '.join(OFFICIAL_NAMES)} or all; {custom})",
                       file=(read or looked)[0], field="split", value=split)
