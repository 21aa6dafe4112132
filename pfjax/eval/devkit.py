"""The official nuScenes devkit in a virtual environment of its own, as a reference oracle.

The devkit pins numpy<2 and does not declare motmetrics, so it cannot live beside pfjax.
``devkit_python()`` returns a Python interpreter that imports ``nuscenes`` (creating the venv
on first use), and ``run_devkit(code, *args)`` runs a script with it.

Location: ``$PFJAX_DEVKIT_VENV`` or ``~/.cache/pfjax/devkit-venv``.
    python -m pfjax.eval.devkit          # create it now (CI does this before the tests)
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

DEVKIT_REQUIREMENTS = ("nuscenes-devkit==1.2.0", "motmetrics==1.4.0", "numpy==1.26.4", "pandas==2.2.3")


def devkit_venv_dir() -> Path:
    return Path(os.environ.get("PFJAX_DEVKIT_VENV", Path.home() / ".cache" / "pfjax" / "devkit-venv"))


def devkit_python(create: bool = True) -> Path | None:
    """Path of the devkit venv's python, creating and filling the venv if ``create``."""
    venv = devkit_venv_dir()
    py = venv / "bin" / "python"
    marker = venv / ".pfjax-ready"
    if marker.exists() and marker.read_text() == "\n".join(DEVKIT_REQUIREMENTS):
        return py
    if not create:
        return None


    venv.parent.mkdir(parents=True, exist_ok=True)



    subprocess.run(["rm", "-rf", str(venv)], check=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(py), "-m", "pip", "install", "-q", *DEVKIT_REQUIREMENTS], check=True)
    marker.write_text("\n".join(DEVKIT_REQUIREMENTS))
    return py


def run_devkit(code: str, *args: str, timeout: float = 1800) -> subprocess.CompletedProcess:
    """Run Python ``code`` (``sys.argv[1:] == args``) under the devkit venv; raises on failure."""
    py = devkit_python()
    proc = subprocess.run([str(py), "-c", code, *args], capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"devkit script failed (exit {proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return proc


if __name__ == "__main__":
    print(devkit_python())


# One devkit process evaluates many submissions, loading each dataset once (tests, benchmarks).
_EVAL_SCRIPT = r'''
import json, sys, time, warnings, contextlib, io, multiprocessing as mp
warnings.filterwarnings("ignore")
from nuscenes import NuScenes
from nuscenes.eval.common.config import config_factory
import nuscenes.eval.tracking.evaluate as tev
import nuscenes.eval.detection.evaluate as dev
jobs, workers = json.load(open(sys.argv[1])), int(sys.argv[3])
cache, load_s = {}, {}
for job in jobs:
    key = (job["dataroot"], job["version"])
    if key not in cache:
        t0 = time.time()
        with contextlib.redirect_stdout(io.StringIO()):
            cache[key] = NuScenes(version=job["version"], dataroot=job["dataroot"], verbose=False)
        load_s[key] = time.time() - t0

def run(job):
    warnings.filterwarnings("ignore")
    nusc = cache[(job["dataroot"], job["version"])]
    t0 = time.time()
    with contextlib.redirect_stdout(io.StringIO()):
        if job["task"] == "tracking":
            tev.NuScenes = lambda *a, **k: nusc
            ev = tev.TrackingEval(config_factory("tracking_nips_2019"), job["results"], job["split"], job["out"],
                                  job["version"], job["dataroot"], verbose=False)
            summary = ev.main(render_curves=False)
        else:
            ev = dev.DetectionEval(nusc, config_factory("detection_cvpr_2019"), job["results"], job["split"],
                                   job["out"], verbose=False)
            summary = ev.main(plot_examples=0, render_curves=False)
    summary["_wall_s"] = time.time() - t0
    summary["_load_s"] = load_s[(job["dataroot"], job["version"])]
    return json.loads(json.dumps(summary))

if workers > 1:
    with mp.get_context("fork").Pool(workers) as pool:
        out = pool.map(run, jobs, chunksize=1)
else:
    out = [run(j) for j in jobs]
json.dump(out, open(sys.argv[2], "w"))
'''


def devkit_evaluate(jobs: list, workdir, workers: int = 1) -> list:
    """Evaluate submissions with the official devkit in one process.

    jobs: dicts with dataroot, version, split, task ('tracking' | 'detection'), results (path),
    out (output folder). Each dataset is loaded once (before forking ``workers`` processes).
    Returns each job's ``metrics_summary`` dict plus ``_wall_s`` (the devkit's time for that
    job: its TrackingEval/DetectionEval, without the dataset load) and ``_load_s`` (the load).
    """
    import json

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    jobs_path, out_path = workdir / "devkit_jobs.json", workdir / "devkit_out.json"
    jobs_path.write_text(json.dumps([{k: str(v) for k, v in j.items()} for j in jobs]))
    run_devkit(_EVAL_SCRIPT, str(jobs_path), str(out_path), str(workers))
    return json.loads(out_path.read_text())
