"""experiments/train_pftrack.py runs its whole path on the CPU at tiny settings (so the GPU run works
the first time): worlds, f1, f3 from f1, detection and tracking metrics, a loadable export."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_train_pftrack_tiny_end_to_end(tmp_path):
    from pfjax.models.export import is_model_dir, read_model_info

    run = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "experiments" / "train_pftrack.py"), str(run), "--profile", "tiny", "--workers", "1"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + (run / "stages.log").read_text()[-3000:]
    summary = json.loads((run / "export" / "summary.json").read_text())
    assert summary["device"].startswith("cpu") and summary["exported"]
    for stage in ("f1", "f3"):
        s = summary["stages"][stage]
        assert s["exit_code"] == 0 and s["steps"] == s["planned_steps"] == 3, s
        rows = (run / "export" / f"{stage}_metrics.jsonl").read_text().splitlines()
        assert json.loads(rows[-1])["step"] == 3
    assert 0.0 <= summary["f1_detection"]["mean_ap"] <= 1.0, summary["f1_detection"]
    assert 0.0 <= summary["f3_tracking"]["amota"] <= 1.0, summary["f3_tracking"]
    for stage, key in (("f1", "mean_ap"), ("f3", "amota")):   # the learning curve: the kept checkpoint, scored
        (point,) = summary["curve"][stage]
        assert point["step"] == 3 and 0.0 <= point[key] <= 1.0 and point["minutes"] > 0, point
    assert (run / "export" / "learning_curve.png").stat().st_size > 1000
    model = run / "export" / "model"
    assert is_model_dir(model)
    info = read_model_info(model)
    assert info["config"].startswith("tiny_f3") and info["training"]["init_run"]["step"] == 3
    f3_config = json.loads((run / "f3" / "config.json").read_text())
    assert Path(f3_config["init"]) == run / "f1"


def _script():
    import importlib.util
    spec = importlib.util.spec_from_file_location("train_pftrack", ROOT / "experiments" / "train_pftrack.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_train(calls, s_per_step=0.5, first=10.0):
    """A stand-in for `python -m pfjax train`: logs one metrics row per step up to --steps."""
    def fake(*args, deadline=None, log=None):
        args = [str(a) for a in args]
        calls.append(args)
        workdir = Path(args[args.index("--workdir") + 1])
        workdir.mkdir(parents=True, exist_ok=True)
        rows = [json.loads(r) for r in (workdir / "metrics.jsonl").read_text().splitlines()] \
            if (workdir / "metrics.jsonl").exists() else []
        start = rows[-1]["step"] if rows else 0
        with open(workdir / "metrics.jsonl", "a") as f:
            for s in range(start + 1, int(args[args.index("--steps") + 1]) + 1):
                f.write(json.dumps(dict(step=s, loss=1.0, s_per_step=first if s == start + 1 else s_per_step)) + "\n")
        return 0, ""
    return fake


def test_train_stage_sizes_the_schedule_to_the_deadline(tmp_path, monkeypatch):
    """Calibration: 20 steps, then total_steps = 20 + (time left - 60 s) / median s/step; an
    estimate instead: (time left - its compile s) / its s/step; a finished stage is not rerun."""
    import time

    mod = _script()
    calls = []
    monkeypatch.setattr(mod, "pfjax", _fake_train(calls))
    info = mod.train_stage("f1", tmp_path / "f1", "gpu_f1", tmp_path, deadline=time.time() + 100, calibrate=20,
                           min_steps=5, max_steps=10_000)
    assert [c[c.index("--steps") + 1] for c in calls] == ["20", str(info["planned_steps"])]
    assert 95 <= info["planned_steps"] <= 100 and info["steps"] == info["planned_steps"], info
    assert calls[1][calls[1].index("--config") + 1] == f"gpu_f1:total_steps={info['planned_steps']}"
    assert info["s_per_step"] == 0.5 and info["first_step_s"] == 10.0
    calls.clear()
    info3 = mod.train_stage("f3", tmp_path / "f3", "gpu_f3", tmp_path, deadline=time.time() + 100, calibrate=0,
                            estimate=(2.0, 40.0), min_steps=5, max_steps=10_000, init=tmp_path / "f1")
    assert len(calls) == 1 and 28 <= info3["planned_steps"] <= 30, info3
    assert calls[0][calls[0].index("--init") + 1] == str(tmp_path / "f1")
    calls.clear()
    assert mod.train_stage("f3", tmp_path / "f3", "gpu_f3", tmp_path, deadline=time.time() + 100, calibrate=0,
                           estimate=(2.0, 40.0), min_steps=5, max_steps=10_000) == info3 and not calls
    # past the deadline already: the stage still trains its minimum
    info_min = mod.train_stage("f1", tmp_path / "late", "gpu_f1", tmp_path, deadline=time.time() - 10, calibrate=0,
                               estimate=(1.0, 0.0), min_steps=5, max_steps=10_000)
    assert info_min["planned_steps"] == 5
