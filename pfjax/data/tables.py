"""Reading the nuScenes JSON tables of DATAROOT/VERSION into token-indexed dicts.

Every failure is one :class:`~pfjax.errors.DatasetError` naming the file, record token,
field and value. Only the tables the loader uses are required; the others (attribute,
visibility, log, map, lidarseg, ...) are read when present.
"""
from __future__ import annotations

import json
from pathlib import Path

from pfjax.data import validate as V
from pfjax.errors import DatasetError

# The tables the loader reads; a dataset without one of them is unusable.
REQUIRED_TABLES = (
    "scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor",
    "sample_annotation", "instance", "category",
)
# The rest of the 13 devkit tables: read (and checked) when present, never required.
OPTIONAL_TABLES = ("attribute", "visibility", "log", "map")

# Fields each record of a required table must carry (what the loader reads).
REQUIRED_FIELDS = {
    "scene": ("name", "first_sample_token", "last_sample_token"),
    "sample": ("timestamp", "scene_token", "prev", "next"),
    "sample_data": ("sample_token", "ego_pose_token", "calibrated_sensor_token", "filename",
                    "timestamp", "is_key_frame"),
    "ego_pose": ("translation", "rotation"),
    "calibrated_sensor": ("sensor_token", "translation", "rotation", "camera_intrinsic"),
    "sensor": ("channel",),
    "sample_annotation": ("sample_token", "instance_token", "translation", "size", "rotation",
                          "prev", "next"),
    "instance": ("category_token",),
    "category": ("name",),
}


def version_dir(dataroot, version: str) -> Path:
    """DATAROOT/VERSION, or one DatasetError saying which of the two is missing: a dataroot that
    does not exist (or is a file), or a dataroot without that version folder (naming the ``v1.0-*``
    folders it does hold, or what it holds when there is none)."""
    root = Path(dataroot)
    if not root.exists():
        raise DatasetError("dataroot does not exist", file=str(root), field="dataroot", value=str(dataroot))
    if not root.is_dir():
        raise DatasetError("dataroot is a file, not a folder", file=str(root), field="dataroot",
                           value=str(dataroot))
    table_dir = root / version
    if table_dir.is_dir():
        return table_dir
    try:
        entries = sorted(p.name for p in root.iterdir())
    except OSError as e:
        raise DatasetError(f"cannot list the dataroot: {e.strerror or e}", file=str(root), field="dataroot",
                           value=str(dataroot)) from None
    versions = [n for n in entries if n.startswith("v1.0-") and (root / n).is_dir()]
    if versions:
        raise DatasetError(f"dataroot has no {version} folder; it holds {', '.join(versions)} "
                           f"(pass --version {versions[0]})", file=str(table_dir), field="version", value=version)
    shown = ", ".join(entries[:8]) + (f", ... ({len(entries)} entries)" if len(entries) > 8 else "")
    held = f"it holds {shown}" if entries else "it is empty"
    raise DatasetError(f"dataroot holds no v1.0-* folder ({held}); point --dataroot at the folder holding "
                       f"{version}/ and samples/", file=str(root), field="dataroot", value=str(dataroot))


class Tables:
    """The tables of one dataset: ``tables[name][token] -> record`` plus reverse indexes.

    Attributes: ``root`` (DATAROOT), ``table_dir`` (DATAROOT/VERSION), ``present`` (names read),
    ``channel_of_calib`` (calibrated_sensor token -> sensor channel),
    ``sample_data_of_sample`` (sample token -> list of sample_data records, keyframes and sweeps),
    ``anns_of_sample`` (sample token -> list of sample_annotation records, table order).
    """

    def __init__(self, dataroot, version: str):
        self.root = Path(dataroot)
        self.version = version
        self.table_dir = version_dir(self.root, version)
        self.tables: dict[str, dict] = {}
        self._files: dict[str, str] = {}
        for name in REQUIRED_TABLES:
            self.tables[name] = self._read(name, required=True)
        for name in OPTIONAL_TABLES:
            if (self.table_dir / f"{name}.json").exists():
                self.tables[name] = self._read(name, required=False)
        self.present = tuple(self.tables)
        self._index()

    # -- reading ---------------------------------------------------------------------------
    def file(self, name: str) -> str:
        path = self._files.get(name)
        if path is None:
            path = self._files[name] = str(self.table_dir / f"{name}.json")
        return path

    def _read(self, name: str, required: bool) -> dict:
        path = self.table_dir / f"{name}.json"
        if not path.exists():
            raise DatasetError("required table missing", file=str(path), field="table", value=name)
        try:
            with open(path, "rb") as f:
                data = json.loads(f.read())
        except json.JSONDecodeError as e:
            raise DatasetError("invalid or truncated JSON", file=str(path), field=f"line {e.lineno} col {e.colno}",
                               value=e.msg) from None
        except (OSError, UnicodeDecodeError) as e:
            raise DatasetError("cannot read table", file=str(path), field="table", value=str(e)) from None
        if not isinstance(data, list):
            raise DatasetError("table is not a JSON list of records", file=str(path), field="table",
                               value=type(data).__name__)
        fields = REQUIRED_FIELDS.get(name, ())
        out = {}
        for i, rec in enumerate(data):
            if not isinstance(rec, dict) or not isinstance(rec.get("token"), str) or not rec["token"]:
                raise DatasetError("record without a token", file=str(path), token=f"#{i}", field="token",
                                   value=rec.get("token") if isinstance(rec, dict) else rec)
            tok = rec["token"]
            V.record_names(rec, name, str(path), i)
            if tok in out:
                raise DatasetError("duplicate token", file=str(path), token=tok, field="token", value=tok)
            for fld in fields:
                if fld not in rec:
                    raise DatasetError("record lacks a field", file=str(path), token=tok, field=fld,
                                       value="<missing>")
            out[tok] = rec
        return out

    # -- lookups ---------------------------------------------------------------------------
    def get(self, table: str, token: str, *, referrer: str = "", ref_token: str = "", ref_field: str = ""):
        """Record ``token`` of ``table``; a dangling reference names the referring record."""
        rec = self.tables[table].get(token)
        if rec is None:
            raise DatasetError(f"reference to a missing {table} record",
                               file=self.file(referrer or table), token=ref_token or None,
                               field=ref_field or "token", value=token)
        return rec

    def _index(self):
        t = self.tables
        self.channel_of_calib = {}
        for tok, cs in t["calibrated_sensor"].items():
            sensor = self.get("sensor", cs["sensor_token"], referrer="calibrated_sensor", ref_token=tok,
                              ref_field="sensor_token")
            self.channel_of_calib[tok] = sensor["channel"]
        self.sample_data_of_sample = {}
        for tok, sd in t["sample_data"].items():
            self.sample_data_of_sample.setdefault(sd["sample_token"], []).append(sd)
        self.anns_of_sample = {}
        for tok, ann in t["sample_annotation"].items():
            self.anns_of_sample.setdefault(ann["sample_token"], []).append(ann)

    def channel(self, sd: dict) -> str:
        ch = self.channel_of_calib.get(sd["calibrated_sensor_token"])
        if ch is None:
            raise DatasetError("reference to a missing calibrated_sensor record", file=self.file("sample_data"),
                               token=sd["token"], field="calibrated_sensor_token",
                               value=sd["calibrated_sensor_token"])
        return ch

    def scenes_by_name(self) -> dict:
        return {rec["name"]: rec for rec in self.tables["scene"].values()}

    def category_name(self, ann: dict) -> str:
        inst = self.get("instance", ann["instance_token"], referrer="sample_annotation", ref_token=ann["token"],
                        ref_field="instance_token")
        cat = self.get("category", inst["category_token"], referrer="instance", ref_token=inst["token"],
                       ref_field="category_token")
        return cat["name"]
