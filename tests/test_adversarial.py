"""Breaks found by the adversarial pass of issue 29 ("Done when"), each with the case that broke it.

Every test here failed on the code before its fix (see the commit that adds it).
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from qcar_lib import road

ROOT = Path(__file__).resolve().parents[1]


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    env.update(extra)
    return env


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_adv_make_clean_keeps_a_foreign_folders_results(tmp_path):
    # before: QCAR_OUTPUT_DIR left set to a folder of another project, `make clean` deleted its
    # results/ and figures/ (exit 0)
    foreign = tmp_path / "other"
    (foreign / "results").mkdir(parents=True)
    (foreign / "figures").mkdir()
    (foreign / "results" / "data.csv").write_text("precious\n")
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "clean"], env=_env(QCAR_OUTPUT_DIR=str(foreign)),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0, r.stdout + r.stderr
    assert (foreign / "results" / "data.csv").read_text() == "precious\n"
    assert "no run of this project wrote it" in r.stderr and str(foreign) in r.stderr
    # a folder a run did write (its manifests) is still cleaned
    (foreign / "build" / "manifest").mkdir(parents=True)
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "clean"], env=_env(QCAR_OUTPUT_DIR=str(foreign)),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert not (foreign / "results").exists() and not (foreign / "build").exists()


def _run_notebooks(*args, out):
    return subprocess.run([sys.executable, "-m", "qcar_lib.run_notebooks", *args], cwd=ROOT,
                          env=_env(QCAR_OUTPUT_DIR=str(out)), capture_output=True, text=True, timeout=60)


def test_adv_lock_documented_form_runs_the_command(tmp_path):
    # before: `--lock FILE -- CMD...` (the module's documented form) raised a raw IndexError
    r = _run_notebooks("--lock", str(tmp_path / "l"), "--", sys.executable, "-c", "print('ran under the lock')",
                       out=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "ran under the lock" in r.stdout


def test_adv_lock_without_a_command_is_one_line(tmp_path):
    for args in (["--lock", str(tmp_path / "l")], ["--lock", str(tmp_path / "l"), "--"],
                 ["--lock", str(tmp_path / "l"), str(tmp_path / "no-such-command")]):
        r = _run_notebooks(*args, out=tmp_path)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and "--lock" in r.stderr, r.stderr


@pytest.mark.parametrize("t_end, n", [(float("nan"), 20001), (-1.0, 20001), (0.0, 20001), (5.0, 0), (5.0, 1)])
def test_adv_max_rate_refuses_a_span_it_cannot_sample(t_end, n):
    # before: max_rate(nan) and max_rate(-1) returned beta = 0.0 m/s silently (n=0: numpy's
    # "zero-size array" error)
    with pytest.raises((ValueError, TypeError), match="t_end|n must"):
        road.rp1().max_rate(t_end, n)


def test_adv_max_rate_still_the_bound_of_rp1():
    import math

    assert road.rp1().max_rate(5.0) == pytest.approx(0.4 * math.pi, rel=1e-4)
