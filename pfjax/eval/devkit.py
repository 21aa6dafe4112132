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
