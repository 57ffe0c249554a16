"""The two tiers of the suite (tests/conftest.py): the marks, and the guard that keeps `make check` fast.

The guard is shown refusing what it is there to refuse (a python subprocess, `make`, a notebook
kernel, a Dask cluster) and letting the rest through; the last test runs pytest on a test built to
sneak a subprocess into the fast tier and sees it fail, then pass once it carries the mark.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import GUARDED_PROGRAMS, INTEGRATION_MODULES, TierError, install_guard

ROOT = Path(__file__).resolve().parents[1]


def test_the_guard_refuses_a_python_subprocess(monkeypatch):
    install_guard(monkeypatch, "probe")
    with pytest.raises(TierError, match="probe: a subprocess of 'python.*@pytest.mark.integration"):
        subprocess.run([sys.executable, "-c", "pass"], check=True)
    with pytest.raises(TierError, match="a subprocess of 'make'"):
        subprocess.run(["make", "--version"], capture_output=True)
    with pytest.raises(TierError, match="a subprocess of 'sh'"):
        subprocess.run("sh -c true", shell=False)


def test_the_guard_refuses_a_notebook_kernel_and_a_dask_cluster(monkeypatch):
    install_guard(monkeypatch, "probe")
    import nbformat
    from distributed import LocalCluster
    from nbclient import NotebookClient

    with pytest.raises(TierError, match="nbclient"):
        NotebookClient(nbformat.v4.new_notebook(), kernel_name="python3").execute()
    with pytest.raises(TierError, match="LocalCluster"):
        LocalCluster(n_workers=1, processes=False, dashboard_address=None)


def test_the_guard_lets_git_and_in_process_work_through(monkeypatch):
    install_guard(monkeypatch, "probe")
    r = subprocess.run(["git", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and "git" in r.stdout


def test_the_guard_is_off_outside_the_fast_tier_or_for_a_marked_test():
    # this module runs under `make test` too: there, and for marked tests, Popen is the real one
    import conftest
    if not conftest.FAST_TIER:
        assert subprocess.Popen.__name__ == "Popen"


def test_modules_of_processes_are_marked_integration_and_unit_tests_are_not(request):
    items = request.session.items
    marked = [i for i in items if i.path.stem in INTEGRATION_MODULES]
    assert all(i.get_closest_marker("integration") for i in marked)
    unit = [i for i in items if i.path.stem == "test_tiers" and i.name.startswith("test_the_guard")]
    assert unit and not any(i.get_closest_marker("integration") for i in unit)


_SNEAKY = '''
import subprocess, sys

import pytest


def test_sneaked():
    subprocess.run([sys.executable, "-c", "pass"], check=True)


@pytest.mark.integration
def test_declared():
    subprocess.run([sys.executable, "-c", "pass"], check=True)
'''


@pytest.mark.integration  # runs pytest in a subprocess
def test_a_test_that_sneaks_a_subprocess_into_the_fast_tier_fails(tmp_path):
    (tmp_path / "conftest.py").write_text((ROOT / "tests" / "conftest.py").read_text())
    (tmp_path / "test_sneak.py").write_text(textwrap.dedent(_SNEAKY))
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    integration: see tests/conftest.py\n")
    env = {**os.environ, "QCAR_TIER": "check"}
    args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)]
    fast = subprocess.run(args + ["-m", "not integration"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)
    assert fast.returncode == 1, fast.stdout + fast.stderr
    assert "TierError" in fast.stdout and "test_sneaked: a subprocess of 'python" in fast.stdout, fast.stdout
    assert "1 failed, 1 deselected" in fast.stdout, fast.stdout
    declared = subprocess.run(args + ["-m", "integration"], cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=120)
    assert declared.returncode == 0 and "1 passed, 1 deselected" in declared.stdout, declared.stdout
    assert "python" in GUARDED_PROGRAMS
