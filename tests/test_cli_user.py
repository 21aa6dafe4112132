"""The command line as a user meets it: outputs checked before any work, a missing dataroot named
as such, one reader of custom splits, progress bars that finish before a message, warnings as one
line, --version, examples and a help text for every option."""
from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pfjax import cli

VERSION = "v1.0-trainval"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """2 val scenes x 3 keyframes at 64x36 (about a second). Returns (root, scene names, results file)."""
    from pfjax.world import generate

    root = tmp_path_factory.mktemp("cli_user") / "world"
    generate(root, scenes=0, val_scenes=2, samples=3, seed=0, resolution=(64, 36), progress=False)
    names = json.loads((root / "splits.json").read_text())["val"]
    results = root.parent / "empty_results.json"
    results.write_text(json.dumps({"meta": {"use_camera": True}, "results": {t: [] for t in _tokens(root, names)}}))
    return root, names, results


@pytest.fixture(scope="module")
def zero_model(tmp_path_factory):
    """A shipped-format tiny model of zeros (made from the parameter shapes: nothing compiled)."""
    import jax
    import numpy as np

    from pfjax import models
    from pfjax.configs import get_config
    from pfjax.models.export import save_model

    cfg = get_config("tiny")
    shapes = jax.eval_shape(lambda r: models.init(r, cfg), jax.random.PRNGKey(0))
    path = tmp_path_factory.mktemp("zero_model")
    save_model(jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes), "tiny", path, {"note": "zeros, for tests"})
    return path


@pytest.fixture
def fresh_world(world, tmp_path):
    """A copy of ``world`` a test may change."""
    root = tmp_path / "world"
    shutil.copytree(world[0], root)
    return root, world[1]


def _tokens(root, scene_names) -> list:
    """Sample tokens of the named scenes, read straight from the tables (independent of pfjax's readers)."""
    scenes = {s["token"]: s["name"] for s in json.loads((root / VERSION / "scene.json").read_text())}
    return [s["token"] for s in json.loads((root / VERSION / "sample.json").read_text())
            if scenes[s["scene_token"]] in set(scene_names)]


def _one_error_line(capsys, command) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"pfjax {command}: error: "), err
    return lines[0]


# ----------------------------------------------------------------------------------- outputs
@pytest.fixture
def no_work(monkeypatch):
    """Every command's first piece of real work fails the test if it is reached."""
    import pfjax.world
    from pfjax.data import loader
    from pfjax.eval import validate
    from pfjax.models import load as model_load
    from pfjax.viz import cli as viz_cli

    def tripwire(*a, **k):
        raise AssertionError("work started before the output was checked")

    monkeypatch.setattr(sys.modules["pfjax.world.generate"], "generate", tripwire)  # `pfjax world`'s import
    monkeypatch.setattr(pfjax.world, "generate", tripwire)  # `pfjax demo`'s import
    monkeypatch.setattr(loader, "load_scenes", tripwire)
    monkeypatch.setattr(validate, "read_results", tripwire)
    monkeypatch.setattr(model_load, "load_model", tripwire)
    monkeypatch.setattr(viz_cli, "load_scene_by_name", tripwire)


def _argv(command, world, out):
    root, names, results = world
    return {
        "world": ["world", "--out", out, "--quiet"],
        "eval": ["eval", "--dataroot", root, "--results", results, "--out", out],
        "viz": ["viz", "--dataroot", root, "--results", results, "--scene", names[0], "--out", out, "--no-progress"],
        "demo": ["demo", "--out", out, "--no-progress"],
        "track": ["track", "--dataroot", root, "--config", "tiny", "--init", "random", "--out", out, "--no-progress"],
    }[command]


WRITERS = ("world", "eval", "viz", "demo", "track")


@pytest.mark.parametrize("command", WRITERS)
def test_output_under_a_file_stops_before_work(world, tmp_path, capsys, no_work, command):
    """--out is a regular file (folder commands) or lies under one (track's results file): one line, exit 2."""
    blocker = tmp_path / "SOMEFILE"
    blocker.write_text("mine")
    out = blocker / "results.json" if command == "track" else blocker
    rc = cli.main([str(a) for a in _argv(command, world, out)])
    line = _one_error_line(capsys, command)
    assert rc == 2 and "field=--out" in line and f"file={out}" in line, line
    assert ("is a file, not a folder" if command != "track" else f"{blocker} is a file, not a folder") in line
    assert blocker.read_text() == "mine"


@pytest.mark.parametrize("command", ("world", "eval", "viz", "demo"))
def test_output_folder_below_a_file_stops_before_work(world, tmp_path, capsys, no_work, command):
    blocker = tmp_path / "SOMEFILE"
    blocker.write_text("mine")
    rc = cli.main([str(a) for a in _argv(command, world, blocker / "sub")])
    line = _one_error_line(capsys, command)
    assert rc == 2 and f"{blocker} is not a folder" in line and "field=--out" in line, line


def test_track_output_that_is_a_folder(world, tmp_path, capsys, no_work):
    rc = cli.main([str(a) for a in _argv("track", world, tmp_path)])
    line = _one_error_line(capsys, "track")
    assert rc == 2 and "is a folder; give a file name" in line and f"file={tmp_path}" in line


def _unprivileged():
    """argv prefix running a command without the power to write where its mode bits forbid:
    as a normal user, plain; as root, under setpriv without CAP_DAC_OVERRIDE / CAP_DAC_READ_SEARCH."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: cannot make a folder unwritable")
    drop = "-dac_override,-dac_read_search"
    prefix = [setpriv, f"--bounding-set={drop}", f"--inh-caps={drop}"]
    probe = subprocess.run(prefix + ["true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"setpriv cannot drop capabilities here: {probe.stderr.decode().strip()}")
    return prefix


@pytest.fixture
def read_only(tmp_path):
    ro = tmp_path / "RO"
    ro.mkdir()
    ro.chmod(0o555)
    yield ro
    ro.chmod(0o755)


@pytest.mark.parametrize("command", WRITERS)
def test_unwritable_output_folder_one_line_exit_2(world, read_only, command):
    """chmod 555 folder (a real one: the kernel says no): one line naming it, exit 2, nothing created."""
    prefix = _unprivileged()
    out = read_only / ("results.json" if command == "track" else "out")
    argv = [str(a) for a in _argv(command, world, out)]
    proc = subprocess.run(prefix + [sys.executable, "-m", "pfjax", *argv], capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"pfjax {command}: error: cannot create the output ")
    assert f"in {read_only}: Permission denied" in lines[0] and f"file={out}" in lines[0] and "field=--out" in lines[0]
    assert list(read_only.iterdir()) == []


def test_unwritable_existing_output_folder(world, read_only):
    """The folder itself exists but cannot be written in (world into it)."""
    prefix = _unprivileged()
    proc = subprocess.run(prefix + [sys.executable, "-m", "pfjax", "world", "--out", str(read_only), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "cannot write in the output folder: Permission denied" in proc.stderr
    assert list(read_only.iterdir()) == []


@pytest.mark.parametrize("steps", ["-5", "0"])
def test_train_bad_steps_stop_before_work(world, tmp_path, capsys, no_work, steps):
    root, _, _ = world
    rc = cli.main(["train", "--config", "tiny_f1", "--dataroot", str(root), "--workdir", str(tmp_path / "w"),
                   "--steps", steps])
    line = _one_error_line(capsys, "train")
    assert rc == 2 and f"--steps must be >= 1" in line and steps in line, line
    assert not (tmp_path / "w").exists()


def test_train_unwritable_workdir_stops_before_the_data_loads(world, read_only):
    prefix = _unprivileged()
    root, _, _ = world
    work = read_only / "w"
    proc = subprocess.run(prefix + [sys.executable, "-m", "pfjax", "train", "--config", "tiny_f1", "--dataroot",
                                    str(root), "--workdir", str(work), "--no-progress"],
                          capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "cannot create the workdir" in lines[0] and "Permission denied" in lines[0] and "field=--workdir" in lines[0]
    assert "loading" not in proc.stderr and list(read_only.iterdir()) == []


def test_viz_error_leaves_no_empty_output_folder(world, tmp_path, capsys):
    """An error found while drawing (results that lack the scene's samples) leaves no folder behind."""
    root, names, _ = world
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({"meta": {"use_camera": True}, "results": {_tokens(root, names[:1])[0]: []}}))
    out = tmp_path / "viz_out"
    rc = cli.main(["viz", "--dataroot", str(root), "--results", str(partial), "--scene", names[0],
                   "--out", str(out), "--no-progress"])
    assert rc == 2 and "results lack" in capsys.readouterr().err
    assert not out.exists()


def test_output_checks_create_nothing(tmp_path):
    from pfjax.outputs import check_output_dir, check_output_file, write_text_atomic

    check_output_dir(tmp_path / "a" / "b")
    check_output_file(tmp_path / "c" / "r.json")
    assert list(tmp_path.iterdir()) == []
    write_text_atomic(tmp_path / "c" / "r.json", "{}")
    assert [p.name for p in (tmp_path / "c").iterdir()] == ["r.json"]
    assert (tmp_path / "c" / "r.json").stat().st_mode & 0o044  # readable by others, as open() makes it


# ----------------------------------------------------------------------------------- dataroot
def _data_argv(command, root, world, version=VERSION):
    _, names, results = world
    return [str(a) for a in {
        "data": ["data", "check", "--dataroot", root, "--version", version, "--no-progress"],
        "eval": ["eval", "--dataroot", root, "--version", version, "--results", results],
        "track": ["track", "--dataroot", root, "--version", version, "--out", Path(root).parent / "r.json",
                  "--no-progress"],
        "viz": ["viz", "--dataroot", root, "--version", version, "--results", results, "--scene", names[0],
                "--out", Path(root).parent / "viz", "--no-progress"],
    }[command]]


DATA_COMMANDS = ("data", "eval", "track", "viz")


@pytest.fixture
def no_model(monkeypatch):
    from pfjax.models import load as model_load

    def tripwire(*a, **k):
        raise AssertionError("the model was loaded before the data was checked")

    monkeypatch.setattr(model_load, "load_model", tripwire)


@pytest.mark.parametrize("command", DATA_COMMANDS)
def test_missing_dataroot_is_named(world, tmp_path, capsys, no_model, command):
    nope = tmp_path / "no_such_dataroot"
    rc = cli.main(_data_argv(command, nope, world))
    line = _one_error_line(capsys, command)
    assert rc == 2 and "dataroot does not exist" in line and f"file={nope}" in line and "field=dataroot" in line


@pytest.mark.parametrize("command", DATA_COMMANDS)
def test_dataroot_without_version_folder_lists_what_it_holds(world, tmp_path, capsys, no_model, command):
    root = tmp_path / "not_a_dataset"
    root.mkdir()
    (root / "notes.txt").write_text("x")
    (root / "samples").mkdir()
    rc = cli.main(_data_argv(command, root, world))
    line = _one_error_line(capsys, command)
    assert rc == 2 and "dataroot holds no v1.0-* folder (it holds notes.txt, samples)" in line, line


@pytest.mark.parametrize("command", DATA_COMMANDS)
def test_dataroot_with_another_version_names_it(world, capsys, no_model, command):
    root = world[0]
    rc = cli.main(_data_argv(command, root, world, version="v1.0-mini"))
    line = _one_error_line(capsys, command)
    assert rc == 2 and "dataroot has no v1.0-mini folder; it holds v1.0-trainval" in line
    assert "field=version" in line and "value='v1.0-mini'" in line


def test_track_checks_the_split_before_the_model(world, capsys, no_model):
    root = world[0]
    argv = _data_argv("track", root, world) + ["--split", "nosuch"]
    assert cli.main(argv) == 2
    assert "unknown split" in _one_error_line(capsys, "track")


# ----------------------------------------------------------------------------------- splits
@pytest.mark.parametrize("where", ["DATAROOT", "DATAROOT/VERSION"])
def test_custom_split_is_read_alike_by_data_check_loader_and_eval(fresh_world, tmp_path, capsys, where):
    from pfjax.data import LoaderConfig, load_scenes

    root, names = fresh_world
    path = root / "splits.json" if where == "DATAROOT" else root / VERSION / "splits.json"
    splits = json.loads(path.read_text()) if path.exists() else {}
    splits["mysplit"] = [names[1]]
    path.write_text(json.dumps(splits))

    assert cli.main(["data", "check", "--dataroot", str(root), "--version", VERSION, "--split", "mysplit",
                     "--json", "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out)["scenes"] == 1
    cfg = LoaderConfig(final_size=(32, 16), cache=False)
    assert [s.name for s in load_scenes(root, VERSION, "mysplit", cfg, progress=False)] == [names[1]]

    results = tmp_path / "mysplit.json"
    results.write_text(json.dumps({"meta": {}, "results": {t: [] for t in _tokens(root, [names[1]])}}))
    assert cli.main(["eval", "--dataroot", str(root), "--version", VERSION, "--split", "mysplit",
                     "--results", str(results), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gt"] >= 0
    # the split really is one scene: results for both scenes are refused
    both = tmp_path / "both.json"
    both.write_text(json.dumps({"meta": {}, "results": {t: [] for t in _tokens(root, names)}}))
    assert cli.main(["eval", "--dataroot", str(root), "--version", VERSION, "--split", "mysplit",
                     "--results", str(both)]) == 2
    assert "not in the split" in _one_error_line(capsys, "eval")


def test_unknown_split_names_the_places_looked_at(world, capsys):
    root, _, results = world
    for argv in (["data", "check", "--dataroot", str(root), "--version", VERSION, "--no-progress"],
                 ["eval", "--dataroot", str(root), "--version", VERSION, "--results", str(results)]):
        assert cli.main(argv + ["--split", "nosuch"]) == 2
        line = _one_error_line(capsys, argv[0])
        assert "unknown split" in line and "custom: train, val in" in line and "value='nosuch'" in line
        assert f"file={root / 'splits.json'}" in line


# ----------------------------------------------------------------------------------- progress
def test_error_during_a_progress_bar_gets_a_line_of_its_own(fresh_world, zero_model, capsys, monkeypatch, tmp_path):
    """A corrupt image of the second scene stops `pfjax track` while the loading bar is drawn: the
    bar ends its line first, the error is the last line, and no bar is drawn after it."""
    import gc

    root, names = fresh_world
    sample_data = json.loads((root / VERSION / "sample_data.json").read_text())
    scene_of = {s["token"]: s["scene_token"] for s in json.loads((root / VERSION / "sample.json").read_text())}
    second = next(s["token"] for s in json.loads((root / VERSION / "scene.json").read_text()) if s["name"] == names[1])
    bad = next(sd for sd in sample_data if "CAM_FRONT/" in sd["filename"] and scene_of[sd["sample_token"]] == second)
    (root / bad["filename"]).write_bytes((root / bad["filename"]).read_bytes()[:200])
    monkeypatch.setenv("PFJAX_CACHE_DIR", str(tmp_path / "cache"))
    rc = cli.main(["track", "--dataroot", str(root), "--checkpoint", str(zero_model), "--out", str(tmp_path / "r.json")])
    gc.collect()  # a bar left open would redraw itself when collected
    err = capsys.readouterr().err
    assert rc == 2 and "load val" in err, err
    last = err.rstrip("\n").split("\n")[-1]
    assert last.startswith("pfjax track: error: ") and bad["filename"] in last and "\r" not in last, repr(err[-400:])
    assert not (tmp_path / "r.json").exists()


def test_track_progress_counts_frames_and_warnings_are_one_line(world, zero_model, tmp_path, capsys, monkeypatch):
    """The tracking bar counts frames (2 scenes x 3 keyframes: 6/6, not 2/2); a warning raised on the
    way (here: the image cache cannot be written) is one line `pfjax track: warning: ...`."""
    root = world[0]
    blocker = tmp_path / "FILE"
    blocker.write_text("")
    monkeypatch.setenv("PFJAX_CACHE_DIR", str(blocker / "cache"))  # the cache cannot be made: a warning
    rc = cli.main(["track", "--dataroot", str(root), "--checkpoint", str(zero_model), "--mode", "loop",
                   "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert re.search(r"track val: 100%\|.*\| 6/6 \[.*frame", err), err
    warned = [line.strip() for line in re.split(r"[\r\n]", err) if "warn" in line.lower()]
    assert all(line.startswith("pfjax track: warning: ") for line in warned), err
    assert any(line.startswith("pfjax track: warning: image cache not written") for line in warned), err
    assert "warnings.warn" not in err and "UserWarning" not in err


def test_run_scene_chunks_carry_the_state_and_report_every_frame(monkeypatch):
    """run_scene (scan) runs chunks of ``bucket`` frames of one shape (the last padded with the
    last frame), passes each chunk the state the previous one returned, reports each chunk's real
    frames to on_frames and returns the outputs of the scene's own frames, in order."""
    import numpy as np

    from pfjax import tracker
    from pfjax.tracker.run import run_scene

    class State(int):
        overflow = False

    seen = []

    def fake(params, cfg, frames, rng=None, state=None):
        seen.append((int(state), frames["images"][:, 0, 0, 0, 0].tolist()))
        return State(len(seen)), {"ids": frames["images"][:, 0, 0, 0, :1].astype(np.int32)}

    monkeypatch.setattr(tracker, "track_sequence", fake)
    monkeypatch.setattr(tracker, "init_state", lambda cfg: State(0))
    frames = {"images": np.arange(5, dtype=np.uint8)[:, None, None, None, None] * np.ones((5, 1, 1, 1, 3), np.uint8),
              "timestamp": np.arange(5.0)}
    calls = []
    out, overflow = run_scene(None, None, frames, bucket=2, on_frames=calls.append)
    assert seen == [(0, [0, 1]), (1, [2, 3]), (2, [4, 4])]  # state carried; the last chunk padded
    assert calls == [2, 2, 1]
    assert out["ids"][:, 0].tolist() == [0, 1, 2, 3, 4] and overflow is False


# ----------------------------------------------------------------------------------- help
def test_warnings_reach_the_user_as_one_line(monkeypatch, capsys):
    import warnings

    from pfjax.data import cli as data_cli

    def run(args):
        warnings.warn("the first thing\n  went  odd", UserWarning)
        return 0

    monkeypatch.setattr(data_cli, "run", run)
    assert cli.main(["data"]) == 0
    assert capsys.readouterr().err == "pfjax data: warning: the first thing went odd\n"


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out == f"pfjax {importlib.metadata.version('pfjax')}\n"


def test_top_level_help_has_examples(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "examples:" in out and "--version" in out
    for command in ("demo", "world", "track", "eval", "viz", "data check"):
        assert re.search(rf"^  pfjax {command} ", out, re.M), command


def _options(command):
    parser = cli.build_parser(command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    todo, found = [(command, sub)], []
    while todo:
        name, p = todo.pop()
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                todo += [(f"{name} {n}", s) for n, s in a.choices.items()]
            elif a.option_strings and not isinstance(a, argparse._HelpAction):
                found.append((name, a))
    return found


@pytest.mark.parametrize("command", [c for c in cli.COMMANDS if c != "train"])  # train's help: pfjax/train
def test_every_option_has_help(command):
    missing = [(n, a.option_strings) for n, a in _options(command) if not a.help]
    assert missing == []


@pytest.mark.parametrize("command", ["demo", "world", "data", "track", "eval", "viz", "bench", "train", "convert"])
def test_help_cites_nothing_a_user_cannot_open(command):
    parser = cli.build_parser(command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    text = sub.format_help()
    assert not re.search(r"(PFTRACK|INTERFACES|WORLD)\.md|§|\bissue \d", text), text


def test_tracking_table_overall_gt_is_the_total():
    from pfjax.eval.report import tracking_table

    label = {m: {"car": a, "pedestrian": b, "bus": float("nan")}
             for m, a, b in (("amota", 0.5, 0.25), ("gt", 120.0, 75.0), ("ids", 3.0, 1.0))}
    summary = dict(label_metrics=label, amota=0.375, gt=97.5, ids=4.0, amotp=1.0, eval_time=0.25)
    text = tracking_table(summary)
    overall = next(line for line in text.splitlines() if line.startswith("overall")).split()
    assert overall == ["overall", "0.375", "195*", "4"]
    assert "195 boxes in all" in text and "per-class mean, 97.5" in text
    assert text.splitlines()[-1].startswith("AMOTA 0.3750")
    assert not tracking_table(summary, footer=False).splitlines()[-1].startswith("AMOTA")
