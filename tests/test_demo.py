"""The shipped model format (pfjax.models.export, experiments/ship_model.py), model resolution
(pfjax.models.load.load_model) and `pfjax demo` end to end with a tiny random shipped model."""
import argparse
import importlib.util
import json
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pfjax import cli, demo

ROOT = Path(__file__).resolve().parent.parent
# Thresholds 0: the random tiny model then emits boxes, so tracking, export, eval and drawing all see some.
TINY = "tiny:record_threshold=0.0,output_threshold=0.0"


def _tiny_params(seed=0):
    import jax

    from pfjax import models
    from pfjax.configs import get_config

    return models.init(jax.random.PRNGKey(seed), get_config("tiny"))


def _abstract(name="tiny"):
    import jax

    from pfjax import models
    from pfjax.configs import get_config

    cfg = get_config(name)
    return jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    from pfjax.models.export import save_model

    d = tmp_path_factory.mktemp("shipped_tiny")
    save_model(_tiny_params(), TINY, d, {"note": "random tiny model for tests"})
    return d


def test_save_load_round_trip_is_exact(tmp_path):
    import jax

    from pfjax.models.export import load_model_dir, read_model_info, save_model

    params = _tiny_params(seed=3)
    meta = save_model(params, "tiny", tmp_path, {"steps": 7, "note": "x"})
    info = read_model_info(tmp_path)
    assert info == json.loads((tmp_path / "config.json").read_text()) == meta
    assert info["config"] == "tiny" and info["steps"] == 7 and info["format"] == "pfjax-model-1"
    assert info["params_bytes"] == (tmp_path / "params.msgpack").stat().st_size
    assert info["param_count"] == sum(np.size(x) for x in jax.tree.leaves(params))
    back = load_model_dir(tmp_path, _abstract())
    a, b = jax.tree_util.tree_leaves_with_path(params), jax.tree_util.tree_leaves_with_path(back)
    assert [k for k, _ in a] == [k for k, _ in b]
    for (_, x), (_, y) in zip(a, b):
        assert y.dtype == np.float32 and np.array_equal(np.asarray(x), y)
    assert not list(tmp_path.glob("*.tmp"))


def test_shipped_model_loads_under_a_config_that_runs_less(tmp_path):
    """A shipped model trained with the motion head loads under ``prediction=False`` (as a training checkpoint
    does): its motion-head arrays are left out, every other array is read exactly; the strict reader refuses."""
    import jax

    from pfjax.errors import DatasetError
    from pfjax.models.export import load_model_dir, save_model
    from pfjax.models.load import load_model

    params = _tiny_params(seed=4)
    assert "motion_head" in params
    save_model(params, "tiny", tmp_path, {})
    model = load_model(tmp_path, ":prediction=False")
    assert model.cfg.model.prediction is False
    assert "motion_head" not in model.params and model.params.keys() == params.keys() - {"motion_head"}
    kept = {k: v for k, v in params.items() if k != "motion_head"}
    for (ka, x), (kb, y) in zip(jax.tree_util.tree_leaves_with_path(kept), jax.tree_util.tree_leaves_with_path(model.params)):
        assert ka == kb and np.array_equal(np.asarray(x), y)
    with pytest.raises(DatasetError, match=r"unexpected parameter \['motion_head'\]"):
        load_model_dir(tmp_path, _abstract("tiny:prediction=False"))


def _bad_model(tmp_path, how):
    from pfjax.models.export import save_model

    import jax

    params = dict(_tiny_params())
    if how == "shape":  # the first cls_head leaf one wider
        first = [True]

        def widen(path, x):
            if first[0] and jax.tree_util.keystr(path).startswith("['cls_head']"):
                first[0] = False
                return np.zeros(np.shape(x)[:-1] + (np.shape(x)[-1] + 1,), np.float32)
            return x
        params = jax.tree_util.tree_map_with_path(widen, params)
    else:
        del params["cls_head"]
    save_model(params, "tiny", tmp_path / how, {})
    return tmp_path / how


@pytest.mark.parametrize("how,words", [("shape", "has shape"), ("missing", "missing")])
def test_incompatible_shipped_model_one_line_error_exit_2(tiny_world, tmp_path, monkeypatch, capsys, how, words):
    bad = _bad_model(tmp_path, how)
    monkeypatch.setenv("PFJAX_MODEL_DIR", str(bad))
    data = str(tiny_world[0])  # the data is checked first: it must be usable for the model's error to show
    rc = cli.main(["track", "--dataroot", data, "--split", "val", "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "shipped model incompatible" in err[0] and words in err[0] and "['cls_head']" in err[0]
    assert f"file={bad / 'params.msgpack'}" in err[0]
    rc = cli.main(["track", "--checkpoint", str(bad), "--dataroot", data, "--out", str(tmp_path / "r.json")])
    assert rc == 2 and "shipped model incompatible" in capsys.readouterr().err


def test_load_model_resolution(tmp_path, shipped, monkeypatch):
    """Shipped default via $PFJAX_MODEL_DIR, --config overrides (full and ':field=value'), orbax
    params directories, and experiments/ship_model.py from such a checkpoint."""
    import jax
    import orbax.checkpoint as ocp

    from pfjax.errors import DatasetError
    from pfjax.models.load import NoModelError, load_model

    monkeypatch.setenv("PFJAX_MODEL_DIR", str(shipped))
    m = load_model()
    assert m.cfg.tracker.record_threshold == 0.0 and m.info["note"].startswith("random")
    assert load_model(config=":max_age=2").cfg.tracker.max_age == 2
    assert load_model(config=":max_age=2").cfg.tracker.record_threshold == 0.0
    assert load_model(config="tiny:max_age=1").cfg.tracker.record_threshold == 0.4
    assert load_model(shipped).cfg.tracker.max_age == 3
    with pytest.raises(DatasetError, match="unusable config"):
        load_model(config="no_such_config")
    monkeypatch.setenv("PFJAX_MODEL_DIR", str(tmp_path / "nothing"))
    with pytest.raises(NoModelError, match="PFJAX_MODEL_DIR"):
        load_model()

    params = _tiny_params(seed=5)
    ckptr = ocp.StandardCheckpointer()
    ckptr.save((tmp_path / "run" / "params").absolute(), params)
    ckptr.wait_until_finished()  # the save is asynchronous
    m = load_model(tmp_path / "run", "tiny")
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(m.params)))
    # A training workdir records its whole config: overrides made in code (not in the name) survive.
    import json
    import shutil
    from pfjax.configs import get_config
    shutil.copytree(tmp_path / "run", tmp_path / "run2")
    trained = get_config("tiny:record_threshold=0.3")
    (tmp_path / "run2" / "config.json").write_text(json.dumps(
        dict(config=json.loads(json.dumps(trained.to_dict(), default=list)), config_name="tiny")))
    assert load_model(tmp_path / "run2").cfg == trained
    m = load_model(tmp_path / "run2", ":max_age=2")
    assert m.cfg.tracker.record_threshold == 0.3 and m.cfg.tracker.max_age == 2
    assert load_model(tmp_path / "run2", "tiny").cfg.tracker.record_threshold == 0.4

    spec = importlib.util.spec_from_file_location("ship_model", ROOT / "experiments" / "ship_model.py")
    ship = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship)
    assert ship.main(["--checkpoint", str(tmp_path / "run"), "--config", "tiny", "--out", str(tmp_path / "ship"),
                      "--note", "test"]) == 0
    m2 = load_model(tmp_path / "ship")
    assert m2.info["note"] == "test" and m2.cfg.name == "tiny"
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(m2.params)))
    # a run initialised from a shipped folder keeps that folder's recorded lineage
    assert ship.provenance(tmp_path / "ship") == dict(m2.info["training"], shipped_as=str(tmp_path / "ship"),
                                                     params_sha256=m2.info["params_sha256"])
    assert ship.main(["--checkpoint", str(tmp_path / "run"), "--config", "cpu_default", "--out",
                      str(tmp_path / "ship2")]) == 2
    # --legs: each table's rows go into config.json; an unreadable table stops it, naming the file
    (tmp_path / "legs.jsonl").write_text('{"leg": "a", "minutes": 25}\n{"leg": "b", "minutes": 30}\n')
    assert ship.main(["--checkpoint", str(tmp_path / "run"), "--config", "tiny", "--out", str(tmp_path / "ship3"),
                      "--legs", str(tmp_path / "legs.jsonl")]) == 0
    (legs,) = load_model(tmp_path / "ship3").info["legs"]
    assert [r["minutes"] for r in legs["legs"]] == [25, 30] and legs["file"].endswith("legs.jsonl")
    (tmp_path / "bad.jsonl").write_text("{not json\n")
    assert ship.main(["--checkpoint", str(tmp_path / "run"), "--config", "tiny", "--out", str(tmp_path / "ship4"),
                      "--legs", str(tmp_path / "bad.jsonl")]) == 2 and not (tmp_path / "ship4").exists()


def test_demo_without_model_exits_2(tmp_path, monkeypatch, capsys):
    from pfjax.models import load as model_load

    monkeypatch.delenv("PFJAX_MODEL_DIR", raising=False)
    monkeypatch.setattr(model_load, "SHIPPED", tmp_path / "no_model")
    rc = cli.main(["demo", "--out", str(tmp_path / "demo")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no trained model is shipped" in err[0]
    assert not (tmp_path / "demo").exists()


def test_demo_output_folder_rules(tmp_path):
    from pfjax.demo import MARKER, prepare_out
    from pfjax.errors import DatasetError

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("mine")
    with pytest.raises(DatasetError, match="not written by pfjax demo"):
        prepare_out(foreign)
    assert (foreign / "thesis.tex").read_text() == "mine"

    old = tmp_path / "old"
    (old / "world" / "samples").mkdir(parents=True)
    (old / "world" / "samples" / "stale.jpg").write_bytes(b"x")
    (old / "viz").mkdir()
    (old / "viz" / "scene-9999.mp4").write_bytes(b"x")
    (old / "results.json").write_text("{}")
    (old / "notes.txt").write_text("keep")
    (old / MARKER).write_text("{}")
    prepare_out(old)
    assert sorted(p.name for p in old.iterdir()) == sorted([MARKER, "notes.txt"])
    assert json.loads((old / MARKER).read_text())["status"] == "running"


def test_attach_forecasts_global_coordinates():
    from pfjax.demo import attach_forecasts

    l2g = np.eye(4)
    l2g[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 degrees about z
    l2g[:3, 3] = [100.0, 50.0, 2.0]
    scene = SimpleNamespace(sample_tokens=["s0"], l2g=l2g[None])
    boxes = np.zeros((1, 3, 10), np.float32)
    boxes[..., 7] = 1.0  # cos(yaw)
    out = dict(ids=np.array([[4, 4, 7]]), valid=np.array([[True, True, False]]), scores=np.array([[0.2, 0.9, 0.99]]),
               boxes=boxes, forecast=np.array([[[[1.0, 0.0], [2.0, 0.0]], [[0.0, 1.0], [0.0, 2.0]], [[9, 9], [9, 9]]]]))
    sub = {"meta": {}, "results": {"s0": [{"tracking_id": "4", "sample_token": "s0"},
                                          {"tracking_id": "7", "sample_token": "s0"}]}}
    res = attach_forecasts(sub, [scene], [out])
    assert np.allclose(res["results"]["s0"][0]["forecast"], [[99.0, 50.0], [98.0, 50.0]])  # slot 1: best score
    assert "forecast" not in res["results"]["s0"][1]  # id 7 is not valid: nothing to attach
    assert "forecast" not in sub["results"]["s0"][0]  # the submission itself is left alone


def test_demo_end_to_end(tmp_path, shipped, monkeypatch, capsys):
    from pfjax.demo import overall_line
    from pfjax.eval.gt import Tables
    from pfjax.eval.tracking import evaluate_tracking
    from pfjax.eval.validate import parse_results, read_results
    from pfjax.viz.video import video_info

    import cv2

    monkeypatch.setenv("PFJAX_MODEL_DIR", str(shipped))
    out = tmp_path / "demo"
    # The demo's world is the easy tier unless told (the tier the shipped model trained on); this random tiny model
    # calls every easy-tier object a barrier, which never tracks, so it runs on the default tier.
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    assert parser.parse_args([]).difficulty == "easy"
    rc = cli.main(["demo", "--out", str(out), "--samples", "6", "--resolution", "160x90", "--tile-width", "160",
                   "--difficulty", "default", "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 0, text
    world = out / "world"
    assert json.loads((world / "splits.json").read_text())["train"] == []
    record = json.loads((world / "pfjax_world.json").read_text())
    assert record["seed"] == 9001 and record["difficulty"] == "default" and "1 default val scene(s)" in text

    data = read_results(out / "results.json")
    tables = Tables(world, "v1.0-trainval")
    tokens = tables.split_sample_tokens("val")
    parse_results(data, tokens, "tracking", path=str(out / "results.json"))  # raises on any invalid box
    assert set(data["results"]) == set(tokens) and len(tokens) == 6
    assert sum(len(v) for v in data["results"].values()) > 0

    summary = evaluate_tracking(world, "v1.0-trainval", "val", out / "results.json")
    assert overall_line(summary) in text.splitlines()
    printed = dict(re.findall(r"(AMOTA|AMOTP|RECALL|MOTA|IDS) (\S+)", overall_line(summary)))
    assert float(printed["AMOTA"]) == pytest.approx(summary["amota"], abs=5e-5)
    saved = json.loads((out / "metrics_summary.json").read_text())
    assert saved["amota"] == pytest.approx(summary["amota"]) and saved["ids"] == summary["ids"]
    for c in ("car", "pedestrian", "overall"):
        assert re.search(rf"^{c}\s", text, re.M)
    # one line of overall metrics (the table's own AMOTA/eval-time footer is left out), one eval time
    assert [line for line in text.splitlines() if line.startswith("AMOTA")] == [overall_line(summary)]
    assert len(re.findall(r"\beval \d", text)) == 1
    for stage in ("world", "load", "track", "eval", "draw"):
        assert re.search(rf"{stage} \d+\.\d s", text)

    (scene,) = json.loads((world / "splits.json").read_text())["val"]
    mp4, png = out / "viz" / f"{scene}.mp4", out / "viz" / f"{scene}.png"
    n, wh = video_info(mp4)
    assert n == 6 and wh[0] > 160 and mp4.stat().st_size > 10_000
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 400 and img.std() > 5
    assert str(mp4) in text and str(png) in text
    marker = json.loads((out / "pfjax-demo.json").read_text())
    assert marker["status"] == "done" and marker["metrics"]["amota"] == pytest.approx(summary["amota"])


def test_the_shipped_model_in_the_repository_loads_with_this_code(monkeypatch):
    """pfjax/assets/model (what `pfjax demo` and `pfjax track` use by default) matches this code's
    parameter tree (load_model_dir checks every shape) and its recorded checksum and size."""
    import hashlib

    import jax

    from pfjax.models.load import load_model, model_dir

    monkeypatch.delenv("PFJAX_MODEL_DIR", raising=False)
    m = load_model()
    data = (model_dir() / "params.msgpack").read_bytes()
    assert m.info["params_sha256"] == hashlib.sha256(data).hexdigest() and m.info["params_bytes"] == len(data)
    assert m.cfg.train.stage == "f3" and m.cfg.model.prediction and m.cfg.tracker.extension
    count = sum(int(np.prod(np.shape(x))) for x in jax.tree.leaves(m.params))
    assert count == m.info["param_count"]


def test_the_shipped_config_is_the_recipe_the_shipped_model_records():
    """Config "shipped" (what the shipped model's config.json names) has the model, the training stage and
    the schedule of the f3 run the model records, and tracks at record threshold 0.3; its f1 stage is that
    run's f1 model."""
    from pfjax.configs import get_config
    from pfjax.models.load import SHIPPED

    info = json.loads((SHIPPED / "config.json").read_text())
    assert info["config"] == "shipped"
    trained, shipped = get_config(info["training"]["config_name"]), get_config("shipped")
    assert shipped.model == trained.model and shipped.tracker == trained.tracker.replace(record_threshold=0.3)
    differ = {k for k in trained.train.__dataclass_fields__ if getattr(trained.train, k) != getattr(shipped.train, k)}
    assert not differ - {"keep_checkpoints"}, differ
    f1 = get_config(info["training"]["init_run"]["config_name"])
    assert get_config("shipped_f1").model == f1.model and get_config("shipped_f1").train.stage == "f1"
