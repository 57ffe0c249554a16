"""environment/pytest_shards.py: N pytest processes share one run (``make check``, ``make test``)."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "environment" / "pytest_shards.py"


def _shards():
    spec = importlib.util.spec_from_file_location("pytest_shards_under_test", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_merged_summary_sums_the_counts_and_takes_deselected_once():
    mod = _shards()
    line = mod.merged_summary([["....", "3 passed, 1 skipped, 5 deselected, 2 warnings in 1.00s"],
                               ["F.", "1 failed, 4 passed, 5 deselected, 1 warning in 2.00s"]], 3.0)
    assert line == "1 failed, 7 passed, 1 skipped, 5 deselected, 3 warnings in 3.00s (2 pytest processes)"
    assert mod.merged_summary([["1 error in 0.5s"], ["2 passed in 0.1s"]], 1.0).startswith("2 passed, ")
    assert "1 errors" in mod.merged_summary([["1 error in 0.5s"], ["2 passed in 0.1s"]], 1.0)


# a session fixture shared by two files (as the Chapter 5 ones are), counting its builds; six plain files
_CONFTEST = """
import glob
import os
import sys
import time
import pytest


def _log(what):
    with open(os.environ["SHARD_TEST_LOG"], "a") as f:
        f.write(f"{what} {os.environ.get('QCAR_SHARD', '-')} {os.getpid()}\\n")


@pytest.fixture(scope="session")
def chapter5_literal():
    def build():
        _log("built")
        time.sleep(2)  # long enough that the other process asks while it is built
        return {"builder": os.getpid()}
    return sys.modules["pytest_shards"].shared_value("chapter5_literal", build)


def pytest_sessionstart(session):
    open(os.environ["SHARD_TEST_LOG"] + "." + os.environ.get("QCAR_SHARD", "-").replace("/", "of"), "w").close()


@pytest.fixture(autouse=True)
def _each(request):
    # both processes started before any test runs, and each test takes a while: both take a share
    deadline = time.monotonic() + 120
    while len(glob.glob(os.environ["SHARD_TEST_LOG"] + ".*")) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    _log(request.node.nodeid)
"""


def _suite(tmp_path, failing=None):
    suite = tmp_path / "suite"
    (suite / "tests").mkdir(parents=True)
    (suite / "tests" / "conftest.py").write_text(_CONFTEST)
    for i in range(6):
        body = "".join(f"def test_{i}_{j}():\n    assert {'False' if (i, j) == failing else 'True'}\n\n\n"
                       for j in range(3))
        (suite / "tests" / f"test_plain{i}.py").write_text(body)
    for name in ("a", "b"):
        (suite / "tests" / f"test_shared_{name}.py").write_text(
            f"def test_{name}(chapter5_literal):\n    print(chapter5_literal)\n"
            f"    with open({str(suite / 'builders.log')!r}, 'a') as f:\n"
            f"        f.write(str(chapter5_literal['builder']) + '\\n')\n")
    return suite


def _run(suite, *extra):
    log = suite / "ran.log"
    env = {**os.environ, "SHARD_TEST_LOG": str(log)}
    env.pop("QCAR_SHARD", None)
    env.pop("QCAR_SHARD_CLAIMS", None)
    proc = subprocess.run([sys.executable, str(SCRIPT), "--processes", "2", "--", "tests", "-q", "-p", "no:cacheprovider",
                           *extra], cwd=suite, env=env, capture_output=True, text=True, timeout=300)
    lines = log.read_text().splitlines() if log.exists() else []
    return proc, lines


@pytest.mark.integration  # starts pytest processes
def test_every_test_runs_once_and_a_session_fixture_both_processes_use_is_built_once(tmp_path):
    proc, lines = _run(_suite(tmp_path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    ran = [ln.split()[0] for ln in lines if not ln.startswith("built")]
    assert len(ran) == 20 and len(set(ran)) == 20, sorted(ran)  # 6 files x 3 + 2 shared, each once
    shards = {ln.split()[1] for ln in lines}
    assert shards == {"0/2", "1/2"}, lines  # both processes ran some
    built = [ln for ln in lines if ln.startswith("built")]
    assert len(built) == 1, lines  # the session fixture both files use is built once in the run
    seen = (tmp_path / "suite" / "builders.log").read_text().split()
    assert seen == [built[0].split()[2]] * 2, (seen, lines)  # both tests got the builder's value
    users = {ln.split()[2] for ln in lines if "test_shared_" in ln}
    assert len(users) == 2, lines  # one test in each process: one built it, the other loaded it
    assert "20 passed in " in proc.stdout.splitlines()[-1] and "(2 pytest processes)" in proc.stdout


@pytest.mark.integration  # starts pytest processes
def test_a_failure_in_either_process_fails_the_run_and_is_shown(tmp_path):
    proc, lines = _run(_suite(tmp_path, failing=(4, 1)))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "test_plain4.py::test_4_1" in proc.stdout  # the failing test's report, whichever process ran it
    assert "(FAILED: see its output above)" in proc.stdout
    assert proc.stdout.splitlines()[-2].startswith("1 failed, 19 passed in ")
    last = proc.stdout.splitlines()[-1]
    assert "temporary folders are kept in" in last
    shutil.rmtree(last.rsplit(" ", 1)[-1], ignore_errors=True)


def test_auto_takes_one_process_per_free_core_and_at_least_one():
    mod = _shards()
    assert mod.auto_processes(2, 0.2)[0] == 2
    assert mod.auto_processes(2, 1.2)[0] == 1  # one core taken by other work
    assert mod.auto_processes(2, 6.0)[0] == 1  # both taken: still one process
    assert mod.auto_processes(4, 1.0)[0] == 3
    assert "load average 1.20" in mod.auto_processes(2, 1.2)[1]


def test_shared_value_loads_a_built_value_and_builds_itself_when_the_builder_failed_or_died(tmp_path, monkeypatch):
    import pickle

    mod = _shards()
    monkeypatch.setenv(mod.SHARED_ENV, str(tmp_path))
    calls = []

    def build():
        calls.append(1)
        return {"x": [0.1, 1 / 3]}

    assert mod.shared_value("a", build) == {"x": [0.1, 1 / 3]} and len(calls) == 1  # first asker builds
    assert pickle.loads((tmp_path / "a.pickle").read_bytes()) == {"x": [0.1, 1 / 3]}
    assert mod.shared_value("a", build) == {"x": [0.1, 1 / 3]} and len(calls) == 1  # then it is loaded
    (tmp_path / "b.lock").write_text(str(os.getpid()))  # a live builder (this process) that failed
    (tmp_path / "b.failed").touch()
    assert mod.shared_value("b", build) == {"x": [0.1, 1 / 3]} and len(calls) == 2
    (tmp_path / "c.lock").write_text(str(2 ** 22 + 7))  # a builder that is gone (above any pid)
    assert mod.shared_value("c", build) == {"x": [0.1, 1 / 3]} and len(calls) == 3
    monkeypatch.delenv(mod.SHARED_ENV)
    assert mod.shared_value("a", build) == {"x": [0.1, 1 / 3]} and len(calls) == 4  # not a sharded run


def test_shared_value_gives_up_on_a_live_builder_that_never_finishes(tmp_path, monkeypatch):
    mod = _shards()
    monkeypatch.setenv(mod.SHARED_ENV, str(tmp_path))
    (tmp_path / "d.lock").write_text(str(os.getpid()))  # alive, and never writes d.pickle
    with pytest.raises(TimeoutError, match=r"'d': waited 0.3 s for process \d+"):
        mod.shared_value("d", lambda: 1, poll=0.05, wait_limit=0.3)
