"""Ctrl-C (SIGINT) never crashes a command: `pfjax train` interrupted while loading, initialising,
compiling, stepping and saving exits 130 (or 0 with the step saved), acknowledges at once, leaves no
half-written checkpoint (the rerun resumes), and `pfjax track` leaves no results file behind."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CRASH_WORDS = ("Segmentation fault", "pure virtual", "core dumped", "Fatal Python error", "Traceback", "Aborted")


def _start(args):
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "pfjax", *map(str, args)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _interrupt_when(proc, marker: str, delay: float = 0.0, timeout: float = 240.0):
    """Read the command's stderr; once a line holds ``marker``, wait ``delay`` s and send SIGINT.
    -> (exit code, stderr text, seconds from SIGINT to the first line after it)."""
    lines, sent, ack = [], [None], [None]

    def reader():
        for line in proc.stderr:
            lines.append(line)
            if sent[0] is not None and ack[0] is None:
                ack[0] = time.time() - sent[0]
            if sent[0] is None and marker in line:
                time.sleep(delay)
                sent[0] = time.time()
                proc.send_signal(signal.SIGINT)
    t = threading.Thread(target=reader, daemon=True)
    t.start()
    proc.stdout.read()
    code = proc.wait(timeout=timeout)
    t.join(timeout=10)
    return code, "".join(lines), ack[0]


# (marker in pfjax train's messages, delay after it): initialising, compiling (twice: where the native
# crashes were), a step (every step saves). Loading is test_interrupted_in_its_first_seconds[train]'s;
# a SIGINT inside a save is tests/test_train_loop.py's.
POINTS = {"init": ("initialising the model", 0.0), "compile": ("compiling the training step", 0.3),
          "compile_late": ("compiling the training step", 2.0), "step": ("training from step", 1.5)}


@pytest.mark.slow
@pytest.mark.parametrize("point", POINTS)
def test_train_interrupted_anywhere_exits_cleanly_and_resumes(tiny_world, tmp_path, point):
    marker, delay = POINTS[point]
    root, version = tiny_world
    work = tmp_path / "run"
    # checkpoint_every=1: every step saves, so a later SIGINT often lands in a save
    common = ["train", "--config", "tiny_f1:checkpoint_every=1,total_steps=400", "--dataroot", root, "--version",
              version, "--workdir", work, "--no-progress"]
    code, err, ack = _interrupt_when(_start([*common, "--steps", 400]), marker, delay)
    assert code in (0, 130), (code, err[-3000:])
    assert not any(w in err for w in CRASH_WORDS), err[-3000:]
    assert ack is not None and ack < 5.0, (ack, err[-2000:])   # acknowledged at once, not after the compile
    if code == 0:
        assert "interrupted; saved step" in err
    else:
        assert "pfjax train: interrupted" in err
    # The rerun resumes from whatever was saved (or starts anew) and finishes.
    saved = sorted(int(p.name) for p in (work / "checkpoints").iterdir() if p.name.isdigit()) \
        if (work / "checkpoints").is_dir() else []
    target = (saved[-1] if saved else 0) + 1
    proc = subprocess.run([sys.executable, "-m", "pfjax", *map(str, common), "--steps", str(target)], cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (f"resuming from step {saved[-1]}" in proc.stderr) if saved else ("initialising the model" in proc.stderr)


@pytest.mark.slow
def test_track_interrupted_leaves_no_results_file(tiny_world, tmp_path):
    root, version = tiny_world
    out = tmp_path / "results.json"
    proc = _start(["track", "--config", "tiny", "--init", "random", "--dataroot", root, "--version", version,
                   "--split", "val", "--out", out, "--mode", "loop"])
    code, err, _ = _interrupt_when(proc, "track", 0.5)
    if code == 0:   # (it finished before the signal: nothing to check but a clean exit)
        assert out.exists()
        return
    assert code == 130, err[-3000:]
    assert not any(w in err for w in CRASH_WORDS), err[-3000:]
    assert not out.exists() and not list(tmp_path.glob(".results.json.*"))


def _empty_submission(root, version, path):
    import json

    from pfjax.eval.export import META
    from pfjax.eval.gt import Tables

    tokens = Tables(root, version).split_sample_tokens("val")
    path.write_text(json.dumps(dict(meta=META, results={t: [] for t in tokens})))
    return path


def _commands(root, version, tmp):
    """Each command of the issue with arguments that do real work on the tiny world."""
    import json

    results = _empty_submission(root, version, tmp / "empty.json")
    scene = json.loads((root / "splits.json").read_text())["val"][0]
    data = ["--dataroot", root, "--version", version]
    return {
        "world": (["world", "--out", tmp / "w", "--scenes", 1, "--val-scenes", 1, "--samples", 6, "--resolution",
                   "200x112", "--quiet"], tmp / "w"),
        "track": (["track", "--config", "tiny", "--init", "random", *data, "--split", "val", "--out", tmp / "r.json",
                   "--no-progress"], tmp / "r.json"),
        "eval": (["eval", *data, "--split", "val", "--results", results, "--task", "tracking", "--out", tmp / "e"],
                 tmp / "e"),
        "viz": (["viz", *data, "--results", results, "--scene", scene, "--out", tmp / "v", "--no-progress"], tmp / "v"),
        "demo": (["demo", "--out", tmp / "d", "--scenes", 1, "--samples", 4, "--no-progress"], tmp / "d"),
        "train": (["train", "--config", "tiny_f1", *data, "--workdir", tmp / "t", "--steps", 400, "--no-progress"],
                  tmp / "t"),
    }


@pytest.mark.slow
@pytest.mark.parametrize("command", ["world", "track", "eval", "viz", "demo", "train"])
def test_interrupted_in_its_first_seconds(tiny_world, tmp_path, command):
    """SIGINT 0.2 / 0.5 / 1 / 2 s after the start: the command ends within 5 s (exit 130; 0 when it had just
    finished, or for train after saving the step), prints no traceback, and leaves nothing half-written."""
    root, version = tiny_world
    for delay in (0.2, 0.5, 1.0, 2.0):
        tmp = tmp_path / f"at{delay}"
        tmp.mkdir()
        args, out = _commands(root, version, tmp)[command]
        proc = _start(args)
        time.sleep(delay)
        finished = proc.poll() is not None
        sent = time.time()
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError(f"{command} at {delay} s: still running 60 s after SIGINT")
        took = time.time() - sent
        where = f"{command} at {delay} s: exit {proc.returncode} after {took:.1f} s\n{err[-2000:]}"
        assert not any(w in err for w in CRASH_WORDS + ("Exception ignored",)), where
        if finished:
            assert proc.returncode == 0, where
            continue
        assert took < 5.0, where
        # 0: it had just finished its work (the signal fell in its exit) or, for train, saved the step
        assert proc.returncode in (0, 130), where
        if proc.returncode == 130:
            if command == "track":
                assert not out.exists() and not list(tmp.glob(".r.json.*")), where
            if command == "world":
                assert not out.exists(), where        # the half-written world is removed
            if command == "viz":
                assert not out.exists() or not list(out.glob("*.mp4")), where
            if command == "demo" and (out / "pfjax-demo.json").exists():
                import json
                assert json.loads((out / "pfjax-demo.json").read_text())["status"] == "interrupted", where


def test_closing_bars_while_tqdm_is_still_being_imported(monkeypatch):
    """A SIGINT can land inside ``import tqdm`` (seen at 2 s into the demo): the handler's bar cleanup then
    finds a module in sys.modules without its ``tqdm`` class yet, and must leave it alone, not raise."""
    import types

    from pfjax import cli

    monkeypatch.setitem(sys.modules, "tqdm", types.ModuleType("tqdm"))
    cli._close_bars()
