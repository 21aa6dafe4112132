"""Read and check a nuScenes results file; every problem is one line of ``DatasetError`` (exit 2).

Checks (beyond what the devkit asserts): the results cover exactly the split's sample tokens,
every box has the task's fields, known class names, finite numbers (velocity included),
translation of 3, size of 3 positive, rotation of 4 with a non-zero norm, velocity of 2, a
score in [0, 1], no tracking id twice in one sample, at most 500 boxes per sample.
"""
from __future__ import annotations

import json
import math

from pfjax.classes import DETECTION_CLASSES
from pfjax.errors import DatasetError
from pfjax.eval.gt import TRACKING_NAMES, Box

MAX_BOXES_PER_SAMPLE = 500
MIN_QUATERNION_NORM = 1e-6  # a rotation quaternion shorter than this has no direction to normalise to
ATTRIBUTE_NAMES = ("pedestrian.moving", "pedestrian.sitting_lying_down", "pedestrian.standing", "cycle.with_rider",
                   "cycle.without_rider", "vehicle.moving", "vehicle.parked", "vehicle.stopped")
COMMON_FIELDS = ("sample_token", "translation", "size", "rotation", "velocity")
TASK_FIELDS = {"tracking": ("tracking_id", "tracking_name", "tracking_score"),
               "detection": ("detection_name", "detection_score", "attribute_name")}


def read_results(path) -> dict:
    """The results JSON as a dict with ``meta`` and ``results``."""
    try:
        with open(path) as f:
            data = json.load(f)
    except OSError as e:
        raise DatasetError(f"cannot read results: {e.strerror}", file=str(path)) from None
    except json.JSONDecodeError as e:
        raise DatasetError(f"results are not valid JSON: {e}", file=str(path)) from None
    if not isinstance(data, dict) or not isinstance(data.get("results"), dict):
        raise DatasetError("results file needs a 'results' object (sample token -> list of boxes)", file=str(path))
    if "meta" not in data:
        raise DatasetError("results file needs a 'meta' object", file=str(path))
    return data


def detect_task(data: dict) -> str:
    """'tracking' or 'detection', from the first box's fields."""
    for boxes in data["results"].values():
        if isinstance(boxes, list) and boxes and isinstance(boxes[0], dict):
            if "tracking_name" in boxes[0] or "tracking_id" in boxes[0]:
                return "tracking"
            if "detection_name" in boxes[0]:
                return "detection"
            raise DatasetError("cannot tell the task: box has neither tracking_name nor detection_name",
                               token=boxes[0].get("sample_token"))
    return "tracking"


def _vector(box, field, n, tok, path):
    v = box[field]
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise DatasetError(f"{field} must be a list of {n} numbers", file=path, token=tok, field=field, value=v)
    try:
        out = tuple(map(float, v))
    except (TypeError, ValueError):
        raise DatasetError(f"{field} must be a list of {n} numbers", file=path, token=tok, field=field, value=v) from None
    if not all(map(math.isfinite, out)) or bool in map(type, v):  # type(x) is bool: isinstance(x, bool)
        raise DatasetError(f"{field} has a non-finite value", file=path, token=tok, field=field, value=v)
    return out


VECTOR_FIELDS = (("translation", 3), ("size", 3), ("rotation", 4), ("velocity", 2))


def _vectors(box, tok, path):
    """translation, size, rotation, velocity as float tuples: the four ``_vector`` calls (which
    report the first bad field), in one pass over the 12 numbers when all four are good lists."""
    t, s, r, v = box["translation"], box["size"], box["rotation"], box["velocity"]
    if (type(t) is list and type(s) is list and type(r) is list and type(v) is list
            and len(t) == 3 and len(s) == 3 and len(r) == 4 and len(v) == 2):
        values = t + s + r + v
        try:
            out = tuple(map(float, values))
        except (TypeError, ValueError, OverflowError):
            out = None
        if out is not None and all(map(math.isfinite, out)) and bool not in map(type, values):
            return out[:3], out[3:6], out[6:10], out[10:]
    return tuple(_vector(box, field, n, tok, path) for field, n in VECTOR_FIELDS)


def parse_results(data: dict, sample_tokens: list, task: str, path=None) -> dict:
    """Validated results -> sample token -> list[Box], in the order the devkit would hold them.

    ``sample_tokens`` are the split's samples; the dict follows the results' own order
    (the devkit's ``load_prediction``) with every box in its list order.
    """
    results = data["results"]
    want = set(sample_tokens)
    missing = [t for t in sample_tokens if t not in results]
    if missing:
        raise DatasetError(f"{len(missing)} sample token(s) of the split are missing from the results",
                           file=path, token=missing[0])
    extra = [t for t in results if t not in want]
    if extra:
        raise DatasetError(f"{len(extra)} sample token(s) in the results are not in the split",
                           file=path, token=extra[0])
    names = TRACKING_NAMES if task == "tracking" else DETECTION_CLASSES
    fields = COMMON_FIELDS + TASK_FIELDS[task]
    out, id_type = {}, None
    for tok, boxes in results.items():
        if not isinstance(boxes, list):
            raise DatasetError("results of a sample must be a list of boxes", file=path, token=tok)
        if len(boxes) > MAX_BOXES_PER_SAMPLE:
            raise DatasetError(f"more than {MAX_BOXES_PER_SAMPLE} boxes in one sample", file=path, token=tok,
                               value=len(boxes))
        parsed, seen_ids = [], set()
        for box in boxes:
            if not isinstance(box, dict):
                raise DatasetError("a box must be an object", file=path, token=tok, value=box)
            for f in fields:
                if f not in box:
                    raise DatasetError("box is missing a field", file=path, token=tok, field=f)
            if box["sample_token"] != tok:
                raise DatasetError("box sample_token differs from its results key", file=path, token=tok,
                                   field="sample_token", value=box["sample_token"])
            trans, size, rot, vel = _vectors(box, tok, path)
            if min(size) <= 0:
                raise DatasetError("size must be three positive numbers (w, l, h in metres)", file=path, token=tok,
                                   field="size", value=box["size"])
            if math.sqrt(sum(x * x for x in rot)) < MIN_QUATERNION_NORM:
                raise DatasetError("rotation quaternion has zero norm", file=path, token=tok, field="rotation",
                                   value=box["rotation"])
            name_f, score_f = ("tracking_name", "tracking_score") if task == "tracking" else ("detection_name", "detection_score")
            name = box[name_f]
            if name not in names:
                raise DatasetError(f"unknown {name_f}", file=path, token=tok, field=name_f, value=name)
            score = box[score_f]
            if isinstance(score, bool) or not isinstance(score, (int, float)) or not math.isfinite(score):
                raise DatasetError(f"{score_f} must be a finite number", file=path, token=tok, field=score_f, value=score)
            if not 0.0 <= score <= 1.0:
                raise DatasetError(f"{score_f} must lie in [0, 1]", file=path, token=tok, field=score_f, value=score)
            num_pts = -1
            if "num_pts" in box:
                num_pts = box["num_pts"]
                if isinstance(num_pts, bool) or not isinstance(num_pts, int):
                    raise DatasetError("num_pts must be an integer", file=path, token=tok, field="num_pts", value=num_pts)
            tid, attr = None, ""
            if task == "tracking":
                tid = box["tracking_id"]
                if isinstance(tid, bool) or not isinstance(tid, (str, int)):
                    raise DatasetError("tracking_id must be a string", file=path, token=tok, field="tracking_id", value=tid)
                id_type = id_type or type(tid)
                if type(tid) is not id_type:
                    raise DatasetError("tracking_id types are mixed (use strings throughout)", file=path, token=tok,
                                       field="tracking_id", value=tid)
                if tid in seen_ids:
                    raise DatasetError("tracking_id used twice in one sample", file=path, token=tok,
                                       field="tracking_id", value=tid)
                seen_ids.add(tid)
            else:
                attr = box["attribute_name"]
                if attr != "" and attr not in ATTRIBUTE_NAMES:
                    raise DatasetError("unknown attribute_name", file=path, token=tok, field="attribute_name", value=attr)
            parsed.append(Box(tok, trans, size, rot, vel, num_pts, name, float(score), tracking_id=tid,
                              attribute_name=attr))
        out[tok] = parsed
    return out
