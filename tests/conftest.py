"""Shared fixtures: every notebook executed once per test session, the way a reader runs it.

``executed_notebooks`` runs each notebook of ``notebooks/`` in quick mode with papermill in a
subprocess, on the kernel named in the notebook's own metadata (the standard ``python3``, which
``pip install -e .`` provides through ipykernel; no ``make``, no ``qcar`` kernel registration),
two at a time, each into its own output folder. Tests of the executed copies and of the site use it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def reader_env(out_dir: Path) -> dict:
    """The environment of a reader's shell: no venv on PATH, no Jupyter paths set by make."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JUPYTER_", "PYTEST_", "VIRTUAL_ENV")) and k not in {"MPLBACKEND"}}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if Path(sys.executable).parent != Path(p))
    env.update(QCAR_QUICK="1", QCAR_OUTPUT_DIR=str(out_dir), NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


def run_notebook(src: Path, dest_dir: Path, extra_args=()) -> dict:
    """``python -m papermill`` on ``src`` (kernel from its metadata); returns paths and the process."""
    out = dest_dir / src.stem
    out.mkdir(parents=True, exist_ok=True)
    executed = out / src.name
    proc = subprocess.run([sys.executable, "-m", "papermill", str(src), str(executed), "--cwd", str(src.parent),
                           "--no-progress-bar", *extra_args], env=reader_env(out / "output"), capture_output=True,
                          text=True, timeout=1200)
    return {"executed": executed, "output": out / "output", "returncode": proc.returncode,
            "log": proc.stdout[-3000:] + proc.stderr[-3000:]}


@pytest.fixture(scope="session")
def executed_notebooks(tmp_path_factory):
    """stem -> {"executed": path of the executed copy, "output": its figures/results root, ...}."""
    dest = tmp_path_factory.mktemp("executed")
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = dict(zip([nb.stem for nb in NOTEBOOKS], pool.map(lambda nb: run_notebook(nb, dest), NOTEBOOKS)))
    return runs


# tests/fixtures holds notebooks that tests/test_make.py runs through make; nbmake must not collect them
collect_ignore_glob = ["fixtures/*"]
