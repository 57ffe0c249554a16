"""Issue 29: side runs stay on the side, publishing crosses filesystems, bad paths are refused by name.

Tests named ``test_item<NN>_...`` reproduce item NN of the issue (each failed on the code before
its fix); the Makefile's own (item 1) are in tests/test_make.py. The runs use the fixture
notebook of tests/test_make.py (tests/fixtures/0_fixture.ipynb: one result, one figure).
"""

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from qcar_lib.pipeline import run_notebooks as rn

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "0_fixture.ipynb"
SHM = Path("/dev/shm")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "QCAR_QUICK", "MAKEFLAGS", "MAKELEVEL")}
    env["QCAR_FIXTURE_MODE"] = "ok"
    env.update(extra)
    return env


def runner(*args, cwd=ROOT, timeout=180, **env):
    return subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", *map(str, args)], cwd=cwd, env=_env(**env),
                          capture_output=True, text=True, timeout=timeout)


def _other_filesystem(tmp_path) -> Path:
    if not SHM.is_dir() or os.stat(SHM).st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("needs /dev/shm on another filesystem than the temporary folder")
    d = SHM / f"qcar-test-{uuid.uuid4().hex[:8]}"
    d.mkdir()
    return d


@pytest.fixture
def shm(tmp_path):
    d = _other_filesystem(tmp_path)
    yield d
    shutil.rmtree(d, ignore_errors=True)


# ---------------------------------------------------------------- item 6: a side run writes only under its folder


def test_item06_a_side_run_refuses_to_write_the_executed_notebook_outside_its_folder(tmp_path):
    side, default_build = tmp_path / "side", tmp_path / "checkout" / "build" / "notebooks"
    executed = default_build / "0_fixture.ipynb"
    r = runner(FIXTURE, executed, QCAR_OUTPUT_DIR=str(side))
    assert r.returncode == 2, r.stdout + r.stderr
    assert "output = " in r.stderr and "is outside QCAR_OUTPUT_DIR" in r.stderr and "Traceback" not in r.stderr
    assert not default_build.exists()  # today's main: the default build's executed notebook was replaced
    r = runner(FIXTURE, side / "build" / "notebooks" / "0_fixture.ipynb", "--manifest", tmp_path / "m.json",
               QCAR_OUTPUT_DIR=str(side))
    assert r.returncode == 2 and "--manifest = " in r.stderr and not (tmp_path / "m.json").exists()


def test_item06_a_side_run_without_paths_writes_everything_under_its_folder(tmp_path):
    side = tmp_path / "side"
    r = runner(FIXTURE, QCAR_OUTPUT_DIR=str(side))
    assert r.returncode == 0, r.stderr
    m = json.loads((side / "build" / "manifest" / "0_fixture.json").read_text())
    assert m["executed"] == "build/notebooks/0_fixture.ipynb" and (side / m["executed"]).is_file()
    assert sorted(m["outputs"]) == ["figures/fig_T_1_line.png", "figures/fig_T_1_line.svg", "results/0_fixture.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["side"]  # nothing beside it (the fixture's log is inside)


# ---------------------------------------------------------------- item 8: publishing across filesystems


def test_item08_publish_across_filesystems_stages_on_the_destination(tmp_path, shm):
    staging = tmp_path / "staging"
    staging.mkdir()
    (staging / "a.png").write_bytes(b"new a")
    (shm / "figures").mkdir()
    (shm / "figures" / "a.png").write_bytes(b"old a")
    rn.publish([(staging / "a.png", shm / "figures" / "a.png")], staging / ".backup")  # today: EXDEV
    assert (shm / "figures" / "a.png").read_bytes() == b"new a"
    assert sorted(p.name for p in (shm / "figures").iterdir()) == ["a.png"]  # no hidden staged or set-aside file


def test_item08_a_failed_publish_across_filesystems_puts_everything_back(tmp_path, shm):
    staging = tmp_path / "staging"
    staging.mkdir()
    (staging / "a.png").write_bytes(b"new a")
    (staging / "b.json").write_text("{}")
    (shm / "figures").mkdir()
    (shm / "figures" / "a.png").write_bytes(b"old a")
    (shm / "results").write_text("a file where a folder must be")  # the second move cannot be made
    with pytest.raises(OSError):
        rn.publish([(staging / "a.png", shm / "figures" / "a.png"), (staging / "b.json", shm / "results" / "b.json")],
                   staging / ".backup")
    assert (shm / "figures" / "a.png").read_bytes() == b"old a"
    assert sorted(p.name for p in (shm / "figures").iterdir()) == ["a.png"]


def test_item08_a_run_whose_figures_folder_is_on_another_filesystem_publishes(tmp_path, shm):
    out = tmp_path / "out"
    out.mkdir()
    (shm / "figures").mkdir()
    (out / "figures").symlink_to(shm / "figures")  # figures on a RAM disk, staging on the output folder's disk
    r = runner(FIXTURE, QCAR_OUTPUT_DIR=str(out))
    assert r.returncode == 0, r.stderr  # today's main: "[Errno 18] Invalid cross-device link"
    assert sorted(p.name for p in (shm / "figures").iterdir()) == ["fig_T_1_line.png", "fig_T_1_line.svg"]
    assert rn.problems(FIXTURE, out, want_default=False) == []  # verified against its manifest
    assert not list(out.glob(".staging-*"))


# ---------------------------------------------------------------- item 12: QCAR_OUTPUT_DIR a file or not writable


@pytest.mark.parametrize("mode", ["run", "verify", "summary", "lock"])
def test_item12_output_dir_that_is_a_file_is_refused_by_name(tmp_path, mode):
    f = tmp_path / "a file"
    f.write_text("x")
    args = {"run": [FIXTURE], "verify": ["--verify", FIXTURE], "summary": ["--summary", FIXTURE],
            "lock": ["--lock", tmp_path / "l", "true"]}[mode]
    r = runner(*args, QCAR_OUTPUT_DIR=str(f))
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"QCAR_OUTPUT_DIR = {str(f)!r} is a file, not a folder; expected a folder" in r.stderr
    assert "Traceback" not in r.stderr and f.read_text() == "x"


def test_item12_output_dir_that_cannot_be_written_is_refused_by_name():
    r = runner(FIXTURE, QCAR_OUTPUT_DIR="/proc/qcar-not-writable")  # not writable, even as root
    assert r.returncode == 2, r.stdout + r.stderr
    assert "QCAR_OUTPUT_DIR = '/proc/qcar-not-writable' cannot be written (" in r.stderr
    assert "expected a folder (created if missing) that this user can write" in r.stderr and "Traceback" not in r.stderr


def test_item12_make_figures_with_a_file_as_output_dir_says_which_variable(tmp_path):
    if shutil.which("make") is None:
        pytest.skip("needs make")
    f = tmp_path / "out.txt"
    f.write_text("x")
    nbdir = tmp_path / "nbs"
    nbdir.mkdir()
    shutil.copy(FIXTURE, nbdir)
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "figures", f"NBDIR={nbdir}"],
                       env=_env(QCAR_OUTPUT_DIR=str(f)), capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and f"QCAR_OUTPUT_DIR = {str(f)!r} is a file" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "Not a directory" not in r.stderr


# ---------------------------------------------------------------- item 13: the notebook argument


def test_item13_a_relative_notebook_from_another_folder_is_refused_with_the_checkouts_path(tmp_path):
    r = runner("notebooks/01_model.ipynb", cwd=tmp_path, QCAR_OUTPUT_DIR=str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "notebook = 'notebooks/01_model.ipynb' does not exist (resolved from the working directory" in r.stderr
    assert f"did you mean {ROOT / 'notebooks' / '01_model.ipynb'}" in r.stderr


def test_item13_a_missing_notebook_is_refused_by_name(tmp_path):
    r = runner(tmp_path / "nope.ipynb", QCAR_OUTPUT_DIR=str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"notebook = {str(tmp_path / 'nope.ipynb')!r} does not exist" in r.stderr
    assert "expected the path of a notebook (.ipynb)" in r.stderr


@pytest.mark.parametrize("name", ["road.csv", "road.ipynb"])
def test_item13_a_csv_given_as_the_notebook_is_refused_by_name(tmp_path, name):
    csv = tmp_path / name
    csv.write_text("t,w\n0,0\n1,0.1\n")
    r = runner(csv, QCAR_OUTPUT_DIR=str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    why = "is not a .ipynb file" if name.endswith(".csv") else "does not read as a Jupyter notebook"
    assert f"notebook = {str(csv)!r} {why}" in r.stderr
    assert not (tmp_path / "o" / "build").exists()  # refused before anything was written


# ---------------------------------------------------------------- item 6: a side run under another reading


def test_item06_a_reading_goes_to_the_notebooks_that_have_the_option():
    assert rn.reading_parameters(ROOT / "notebooks" / "04_simulations.ipynb", {"k_sign": "lqr"}) == [("k_sign", "lqr")]
    assert rn.reading_parameters(ROOT / "notebooks" / "01_model.ipynb", {"k_sign": "lqr"}) == []  # it has none


def test_item06_a_side_run_under_a_reading_is_kept_by_verify_under_that_reading(tmp_path):
    side, nb = tmp_path / "side", ROOT / "notebooks" / "01_model.ipynb"
    r = runner("--reading", "t_end=4", "--reading", "k_sign=lqr", nb, QCAR_OUTPUT_DIR=str(side), timeout=300)
    assert r.returncode == 0, r.stderr
    assert "note: 01_model.ipynb has no option k_sign: it runs as it is" in r.stdout
    prov = json.loads((side / "results" / "01_model.json").read_text())["provenance"]
    assert prov["non_default"] == {"t_end": 4.0} and "k_sign" not in prov["options_used"]
    r = runner("--reading", "t_end=4", "--reading", "k_sign=lqr", "--verify", nb, QCAR_OUTPUT_DIR=str(side))
    assert r.returncode == 0 and "rerun" not in r.stdout, r.stdout  # made under the reading asked for: kept
    r = runner("--reading", "t_end=4", "--reading", "k_sign=lqr", "--summary", nb, QCAR_OUTPUT_DIR=str(side))
    assert r.returncode == 0 and "1 of 1 notebooks built and verified" in r.stdout, r.stdout + r.stderr
    r = runner("--reading", "t_end=3", "--verify", nb, QCAR_OUTPUT_DIR=str(side))  # another reading: rerun it
    assert "rerun   01_model.ipynb: not made under the reading asked for" in r.stdout, r.stdout
    assert not (side / "build" / "manifest" / "01_model.json").exists()


def test_item06_a_reading_is_refused_without_a_side_folder_or_with_an_unknown_option(tmp_path):
    r = runner("--reading", "k_sign=lqr", FIXTURE)
    assert r.returncode == 2 and "needs QCAR_OUTPUT_DIR set" in r.stderr, r.stderr
    r = runner("--reading", "ksign=lqr", FIXTURE, QCAR_OUTPUT_DIR=str(tmp_path))
    assert r.returncode == 2 and "--reading 'ksign=lqr': expected NAME=VALUE with NAME one of the options" in r.stderr
    r = runner("--reading", "k_sign=lqr", "-p", "k_sign", "lqr", ROOT / "notebooks" / "02_pismc.ipynb",
               QCAR_OUTPUT_DIR=str(tmp_path))
    assert r.returncode == 2 and "given both by --reading and by -p" in r.stderr


def test_item06_make_with_a_reading_and_no_side_folder_is_refused():
    if shutil.which("make") is None:
        pytest.skip("needs make")
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "figures", "READING=k_sign=lqr"],
                       env=_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "READING = 'k_sign=lqr' needs OUT=<a folder>" in r.stderr, r.stderr


# ---------------------------------------------------------------- item 10: the kernel start race


def _failing_starts(monkeypatch, n):
    """The first ``n`` kernel starts fail as the port race makes them fail (zmq: Address already in use)."""
    import errno

    import zmq
    from nbclient.client import NotebookClient

    real = NotebookClient.start_new_kernel  # what papermill's client calls (nbclient's setup_kernel)
    calls = []

    def start(self, **kwargs):
        calls.append(1)
        if len(calls) <= n:
            raise zmq.error.ZMQError(errno.EADDRINUSE, "Address already in use (forced by the test)")
        return real(self, **kwargs)

    monkeypatch.setattr(NotebookClient, "start_new_kernel", start)
    return calls


def test_item10_kernel_start_race_a_failed_start_is_retried_once_saying_so(tmp_path, monkeypatch, capsys):
    # today's main: "FAILED 0_fixture.ipynb: ZMQError: Address already in use", exit 1
    out = tmp_path / "out"
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(out))
    monkeypatch.setenv("QCAR_FIXTURE_MODE", "ok")
    calls = _failing_starts(monkeypatch, 1)
    rc = rn.run(FIXTURE, out / "build" / "notebooks" / FIXTURE.name, "python3", {})
    err = capsys.readouterr().err
    assert rc == 0, err
    assert len(calls) == 2 and "did not start (ZMQError: Address already in use" in err and "once" in err
    assert rn.problems(FIXTURE, out, want_default=False) == []
    assert (out / "fixture-runs.log").read_text().split() == ["ok"]  # the notebook ran once


def test_item10_kernel_start_race_a_second_failure_is_a_clear_failure(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(out))
    calls = _failing_starts(monkeypatch, 2)
    rc = rn.run(FIXTURE, out / "build" / "notebooks" / FIXTURE.name, "python3", {})
    err = capsys.readouterr().err
    assert rc == 1 and len(calls) == 2
    assert "FAILED 0_fixture.ipynb: the kernel did not start, twice (no cell ran): ZMQError" in err, err
    assert not (out / "build" / "manifest").exists() and not list(out.glob(".staging-*"))


def test_item10_a_kernel_that_dies_in_a_cell_is_not_started_again(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(out))
    monkeypatch.setenv("QCAR_FIXTURE_MODE", "die")
    rc = rn.run(FIXTURE, out / "build" / "notebooks" / FIXTURE.name, "python3", {})
    err = capsys.readouterr().err
    assert rc == 1 and "did not start" not in err and "DeadKernelError" in err, err
    assert (out / "fixture-runs.log").read_text().split() == ["die"]


@pytest.mark.parametrize("where", ["under a file", "a folder"])
def test_item13_an_executed_notebook_path_that_cannot_be_written_is_refused_before_the_run(tmp_path, where):
    f = tmp_path / "a file"
    f.write_text("x")
    target = f / "x.ipynb" if where == "under a file" else tmp_path / "d.ipynb"
    if where == "a folder":
        target.mkdir()
    r = runner(FIXTURE, target, QCAR_OUTPUT_DIR=str(tmp_path))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"output = {str(target)!r} " + ("cannot be written" if where == "under a file" else "is a folder") in r.stderr
    assert "running" not in r.stdout  # today's main: the whole run, then "publishing failed"


def test_item12_make_report_with_a_file_as_output_dir_is_one_line(tmp_path):
    f = tmp_path / "out.txt"
    f.write_text("x")
    r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.website"], cwd=ROOT, env=_env(QCAR_OUTPUT_DIR=str(f)),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f": QCAR_OUTPUT_DIR = {str(f)!r} is a file, not a folder" in r.stderr
