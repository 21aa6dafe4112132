"""Bad results files: each case is a DatasetError and, through the CLI, one line on stderr and exit 2."""
from __future__ import annotations

import copy
import re
import json

import numpy as np
import pytest

from pfjax.cli import main
from pfjax.errors import DatasetError
from pfjax.eval.tracking import evaluate_tracking
from test_eval_helpers import gt_records, make_world, tracking_submission


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root, version = make_world(tmp_path_factory.mktemp("eval_validate"), n_val=2, samples=5, objects=8)
    tb, tokens, recs = gt_records(root, version)
    sub = tracking_submission(tokens, recs, np.random.default_rng(0), noise=0.3)
    return root, version, tokens, sub


def _first_box(sub):
    return next(b for bs in sub["results"].values() for b in bs)


def _break(kind, sub, tokens):
    s = copy.deepcopy(sub)
    res = s["results"]
    tok = next(t for t in tokens if res[t])
    if kind == "missing_token":
        del res[tokens[0]]
    elif kind == "extra_token":
        res["f" * 32] = []
    elif kind == "unknown_class":
        res[tok][0]["tracking_name"] = "spaceship"
    elif kind == "nan_translation":
        res[tok][0]["translation"][0] = float("nan")
    elif kind == "nan_score":
        res[tok][0]["tracking_score"] = float("nan")
    elif kind == "duplicate_id":
        res[tok].append(dict(res[tok][0]))
    elif kind == "too_many_boxes":
        res[tok] = [dict(res[tok][0], tracking_id=f"x{i}") for i in range(501)]
    elif kind == "missing_field":
        del res[tok][0]["velocity"]
    elif kind == "wrong_length":
        res[tok][0]["rotation"] = [1.0, 0.0, 0.0]
    elif kind == "size_negative":
        res[tok][0]["size"] = [1.9, -1.5, 1.7]
    elif kind == "size_zero":
        res[tok][0]["size"] = [0, 0, 0]
    elif kind == "rotation_zero_norm":
        res[tok][0]["rotation"] = [0.0, 0.0, 0.0, 0.0]
    elif kind == "velocity_length":
        res[tok][0]["velocity"] = [0.5, 0.1, 0.0]
    elif kind == "score_above_one":
        res[tok][0]["tracking_score"] = 1.5
    elif kind == "score_below_zero":
        res[tok][0]["tracking_score"] = -0.1
    elif kind == "no_results":
        del s["results"]
    elif kind == "no_meta":
        del s["meta"]
    return s


KINDS = ["missing_token", "extra_token", "unknown_class", "nan_translation", "nan_score", "duplicate_id",
         "too_many_boxes", "missing_field", "wrong_length", "size_negative", "size_zero", "rotation_zero_norm",
         "velocity_length", "score_above_one", "score_below_zero", "no_results", "no_meta"]
MESSAGES = {"missing_token": "missing from the results", "extra_token": "not in the split",
            "unknown_class": "unknown tracking_name", "nan_translation": "non-finite", "nan_score": "finite number",
            "duplicate_id": "used twice", "too_many_boxes": "more than 500", "missing_field": "missing a field",
            "wrong_length": "list of 4", "no_results": "'results'", "no_meta": "'meta'",
            "size_negative": "size must be three positive numbers", "size_zero": "size must be three positive numbers",
            "rotation_zero_norm": "rotation quaternion has zero norm", "velocity_length": "velocity must be a list of 2",
            "score_above_one": "tracking_score must lie in [0, 1]", "score_below_zero": "tracking_score must lie in [0, 1]"}
# the field and value each of these names on its line
FIELD_VALUE = {"size_negative": ("size", "[1.9, -1.5, 1.7]"), "size_zero": ("size", "[0, 0, 0]"),
               "rotation_zero_norm": ("rotation", "[0.0, 0.0, 0.0, 0.0]"),
               "velocity_length": ("velocity", "[0.5, 0.1, 0.0]"), "unknown_class": ("tracking_name", "'spaceship'"),
               "score_above_one": ("tracking_score", "1.5"), "score_below_zero": ("tracking_score", "-0.1")}


@pytest.mark.parametrize("kind", KINDS)
def test_bad_results_raise(world, kind, tmp_path, capsys):
    root, version, tokens, sub = world
    bad = _break(kind, sub, tokens)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(DatasetError, match=re.escape(MESSAGES[kind])):
        from pfjax.eval.validate import read_results

        evaluate_tracking(root, version, "val", read_results(path), source=str(path))
    rc = main(["eval", "--dataroot", str(root), "--version", version, "--split", "val", "--results", str(path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("pfjax eval: error:") and MESSAGES[kind] in err
    if kind in FIELD_VALUE:
        field, value = FIELD_VALUE[kind]
        assert f"file={path}" in err and f"field={field};" in err and f"value={value}" in err, err


@pytest.mark.parametrize("kind,message", [("size", "size must be three positive"), ("score", "must lie in [0, 1]"),
                                          ("rotation", "zero norm")])
def test_bad_detection_values_exit_2(world, tmp_path, capsys, kind, message):
    """The same value checks hold for detection results."""
    from test_eval_helpers import detection_submission
    from pfjax.eval.gt import Tables

    root, version, tokens, _ = world
    tb, tokens, recs = gt_records(root, version)
    sub = detection_submission(tokens, recs, Tables(root, version), np.random.default_rng(1))
    box = next(b for bs in sub["results"].values() for b in bs)
    box.update(size=[1.0, 0.0, 1.0]) if kind == "size" else box.update(rotation=[0, 0, 0, 0]) if kind == "rotation" \
        else box.update(detection_score=1.01)
    path = tmp_path / "det.json"
    path.write_text(json.dumps(sub))
    rc = main(["eval", "--dataroot", str(root), "--version", version, "--split", "val", "--results", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("pfjax eval: error:") and message in err, err


def test_valid_edge_values_pass(world, tmp_path, capsys):
    """Scores of exactly 0 and 1 and a rotation that is not of unit norm (but not zero) are accepted."""
    root, version, tokens, sub = world
    s = copy.deepcopy(sub)
    boxes = [b for bs in s["results"].values() for b in bs]
    boxes[0]["tracking_score"], boxes[1]["tracking_score"] = 0.0, 1.0
    boxes[2]["rotation"] = [2.0 * x for x in boxes[2]["rotation"]]
    path = tmp_path / "ok.json"
    path.write_text(json.dumps(s))
    assert main(["eval", "--dataroot", str(root), "--version", version, "--split", "val", "--results", str(path)]) == 0


def test_not_json_and_missing_file(world, tmp_path, capsys):
    root, version, _, _ = world
    (tmp_path / "x.json").write_text("{not json")
    for p in (tmp_path / "x.json", tmp_path / "absent.json"):
        assert main(["eval", "--dataroot", str(root), "--split", "val", "--results", str(p)]) == 2
        assert capsys.readouterr().err.count("\n") == 1


def test_wrong_split_or_version(world, tmp_path, capsys):
    root, version, _, sub = world
    path = tmp_path / "ok.json"
    path.write_text(json.dumps(sub))
    assert main(["eval", "--dataroot", str(root), "--split", "mini_val", "--results", str(path)]) == 2
    assert main(["eval", "--dataroot", str(root), "--split", "nosuch", "--results", str(path)]) == 2
    assert main(["eval", "--dataroot", str(tmp_path), "--split", "val", "--results", str(path)]) == 2
    assert all(line.startswith("pfjax eval: error:") for line in capsys.readouterr().err.splitlines())


def test_cli_outputs(world, tmp_path, capsys):
    """Table by default, one JSON object with the devkit's keys with --json, files with --out."""
    root, version, _, sub = world
    path = tmp_path / "ok.json"
    path.write_text(json.dumps(sub))
    args = ["eval", "--dataroot", str(root), "--split", "val", "--results", str(path)]
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "AMOTA" in table and "overall" in table and "pedestrian" in table
    assert main(args + ["--json", "--out", str(tmp_path / "m")]) == 0
    summary = json.loads(capsys.readouterr().out)
    keys = {"label_metrics", "eval_time", "cfg", "meta", "amota", "amotp", "recall", "motar", "gt", "mota", "motp",
            "mt", "ml", "faf", "tp", "fp", "fn", "ids", "frag", "tid", "lgd"}
    assert set(summary) == keys
    assert json.loads((tmp_path / "m" / "metrics_summary.json").read_text())["amota"] == summary["amota"]
    assert list((tmp_path / "m" / "plots").glob("*.png"))
