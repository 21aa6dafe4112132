"""experiments/train_gpu.py runs its whole path on the CPU at tiny settings (so the GPU run works
the first time): worlds, f1, f3 from f1, detection and tracking metrics, a loadable export."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_train_gpu_tiny_end_to_end(tmp_path):
    from pfjax.models.export import is_model_dir, read_model_info

    run = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "experiments" / "train_gpu.py"), str(run), "--tiny", "--workers", "1"]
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
    model = run / "export" / "model"
    assert is_model_dir(model)
    info = read_model_info(model)
    assert info["config"].startswith("tiny_f3") and info["training"]["init_run"]["step"] == 3
    f3_config = json.loads((run / "f3" / "config.json").read_text())
    assert Path(f3_config["init"]) == run / "f1"
