"""`make figures` as an adversary drives it (issue 15, break 1 and 2): failures, SIGINT, SIGTERM,
a killed kernel, deleted and corrupted outputs, two runs at once, `make clean`.

Each test runs the real Makefile in a subprocess (bounded in time) on a tiny fixture notebook
(tests/fixtures/0_fixture.ipynb) with a scratch output folder: the mechanism is the one the
real notebooks go through (`NBDIR` and `OUT` are the Makefile's only test hooks).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "0_fixture.ipynb"
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


@pytest.fixture
def proj(tmp_path):
    nbdir = tmp_path / "nbs"
    nbdir.mkdir()
    shutil.copy(FIXTURE, nbdir / FIXTURE.name)
    out = tmp_path / "out"
    out.mkdir()
    return nbdir, out


def _env(mode):
    env = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "QCAR_QUICK", "MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    env["QCAR_FIXTURE_MODE"] = mode
    return env


def make(proj, mode="ok", target="figures", timeout=180):
    nbdir, out = proj
    return subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), target, f"NBDIR={nbdir}", f"OUT={out}"],
                          env=_env(mode), capture_output=True, text=True, timeout=timeout)


#: runs a command with SIGINT at its default, as a terminal's foreground job has it: a test run
#: started in the background by a non-interactive shell inherits SIGINT ignored, and make and
#: Python keep ignoring a signal ignored at their start (so Ctrl-C could not be tested there)
_SIGINT_DEFAULT = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
                   "os.execvp(sys.argv[1], sys.argv[1:])")


def start(proj, mode):
    nbdir, out = proj
    cmd = ["make", "--no-print-directory", "-C", str(ROOT), "figures", f"NBDIR={nbdir}", f"OUT={out}"]
    return subprocess.Popen([sys.executable, "-c", _SIGINT_DEFAULT] + cmd,  # exec: the same process, make's pid
                            env=_env(mode), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def manifest(out):
    return out / "build" / "manifest" / "0_fixture.json"


def leftovers(out):
    """What an interrupted or failed run must not leave: staging folders, a manifest, an executed copy."""
    return ([p.name for p in out.glob(".staging-*")]
            + [str(p) for p in (manifest(out), out / "build" / "notebooks" / "0_fixture.ipynb") if p.exists()])


def failed_copy(out, stderr):
    """The partly executed copy a failed run names on stderr, as text (its outputs so far)."""
    copy = out / "build" / "failed" / "0_fixture.ipynb"
    assert f"partly executed copy: {copy}" in stderr, stderr
    return copy.read_text()


def runs(out):
    log = out / "fixture-runs.log"
    return log.read_text().split() if log.exists() else []


def wait_for_kernel(out, proc, timeout=90):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if runs(out):  # the cell that sleeps has started
            return
        if proc.poll() is not None:
            raise AssertionError(proc.communicate())
        time.sleep(0.2)
    raise AssertionError("the fixture never started")


def test_break1_stale_success_a_failed_run_is_not_built_and_the_next_make_figures_fails_again(proj):
    nbdir, out = proj
    for _ in range(2):  # today's main: the second exits 0 ("up to date")
        r = make(proj, "fail")
        assert r.returncode != 0, r.stdout
        assert "FAILED 0_fixture.ipynb: cell" in r.stderr and "RuntimeError: fixture failure" in r.stderr
        assert "0 of 1 notebooks built" in r.stdout
        assert "kernel options:" in failed_copy(out, r.stderr)  # what the failing cell printed first, kept
        assert not leftovers(out)
        assert not (out / "results").exists()  # the result written before the failure was not published
    assert runs(out) == ["fail", "fail"]
    r = make(proj, "ok")
    assert r.returncode == 0, r.stderr
    assert "1 of 1 notebooks built and verified" in r.stdout and "1 PNG and 1 SVG" in r.stdout
    r = make(proj, "fail")  # built and intact: nothing runs
    assert r.returncode == 0 and runs(out) == ["fail", "fail", "ok"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_break1_stale_success_an_interrupted_run_leaves_no_target_and_no_staging(proj, sig):
    nbdir, out = proj
    proc = start(proj, "sleep")
    wait_for_kernel(out, proc)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C: the whole foreground group
    else:
        os.kill(proc.pid, sig)  # `kill <make>`: make passes it on to its children
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert f"FAILED 0_fixture.ipynb: interrupted" in stderr, stderr
    assert "kernel options:" in failed_copy(out, stderr)  # the interrupted cell's output so far, kept
    assert not leftovers(out)
    assert not (out / "figures").exists() and not (out / "results").exists()
    r = make(proj, "ok")  # not "up to date": it runs
    assert r.returncode == 0 and runs(out)[-1] == "ok", r.stderr


def test_break1_stale_success_a_killed_kernel_is_a_clear_failure(proj):
    nbdir, out = proj
    r = make(proj, "die")
    assert r.returncode != 0
    assert "FAILED 0_fixture.ipynb: DeadKernelError" in r.stderr, r.stderr
    assert not leftovers(out)
    assert make(proj, "die").returncode != 0  # still not built


def test_break2_missing_or_corrupt_outputs_make_it_rerun(proj):
    nbdir, out = proj
    assert make(proj, "ok").returncode == 0
    (out / "figures" / "fig_T_1_line.png").unlink()
    r = make(proj, "ok")
    assert r.returncode == 0 and "rerun   0_fixture.ipynb: figures/fig_T_1_line.png missing" in r.stdout, r.stdout
    assert (out / "figures" / "fig_T_1_line.png").exists() and runs(out) == ["ok", "ok"]
    (out / "results" / "0_fixture.json").write_text("{")
    r = make(proj, "ok")
    assert "results/0_fixture.json changed" in r.stdout and r.returncode == 0
    json.loads((out / "results" / "0_fixture.json").read_text())
    shutil.rmtree(out / "results")  # the summary counts what is there, and says so
    r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", "--summary", str(nbdir / FIXTURE.name)],
                       env={**_env("ok"), "QCAR_OUTPUT_DIR": str(out)}, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "0 of 1 notebooks built" in r.stdout and "results/0_fixture.json missing" in r.stderr


def test_break2_a_changed_notebook_makes_it_rerun_even_with_an_old_timestamp(proj):
    nbdir, out = proj
    assert make(proj, "ok").returncode == 0
    nb = nbdir / FIXTURE.name
    st = nb.stat()
    nb.write_text(nb.read_text().replace('label = \\"fixture\\"', 'label = \\"changed\\"'))
    os.utime(nb, (st.st_atime, st.st_mtime - 3600))  # make's timestamps alone would miss it
    r = make(proj, "ok")
    assert "the notebook changed since" in r.stdout and len(runs(out)) == 2


def test_two_make_figures_at_once_run_the_notebook_once(proj):
    nbdir, out = proj
    a = start(proj, "wait")
    wait_for_kernel(out, a)
    b = start(proj, "wait")
    oa, ea = a.communicate(timeout=120)
    ob, eb = b.communicate(timeout=120)
    assert a.returncode == 0 and b.returncode == 0, (ea, eb)
    assert "waiting: another `make figures`" in ob
    assert runs(out) == ["wait"]  # the second found the first one's outputs
    assert "1 of 1 notebooks built and verified" in ob


def test_make_clean_removes_staging_folders(proj):
    nbdir, out = proj
    (out / ".staging-0_fixture-abc").mkdir()
    (out / ".staging-0_fixture-abc" / "x.png").write_bytes(b"x")
    r = make(proj, target="clean")
    assert r.returncode == 0 and not list(out.glob(".staging-*"))


def test_orphan_staging_of_a_dead_process_is_removed_by_the_next_make_figures(proj):
    nbdir, out = proj
    d = out / ".staging-0_fixture-dead"
    d.mkdir()
    (d / ".owner-pid").write_text("999999999")
    r = make(proj, "ok")
    assert r.returncode == 0 and not d.exists() and "removed .staging-0_fixture-dead" in r.stdout


def test_break7_byte_identical_outputs_across_jobs_1_and_2_and_across_two_runs(proj):
    nbdir, out = proj

    def snap():
        return {p.relative_to(out): p.read_bytes() for d in ("figures", "results") for p in sorted((out / d).rglob("*"))}

    nb, o = proj
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "figures", f"NBDIR={nb}", f"OUT={o}", "JOBS=1"],
                       env=_env("ok"), capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    first = snap()
    assert make(proj, target="clean").returncode == 0
    assert make(proj, "ok").returncode == 0  # JOBS=2, the default
    assert snap() == first and first


def test_break3_a_non_default_run_is_foreign_to_make_figures(tmp_path):
    # today's main: after the README's papermill example, `make figures` said "up to date"
    nbdir, out = tmp_path / "nbs", tmp_path / "out"
    nbdir.mkdir()
    shutil.copy(ROOT / "notebooks" / "01_model.ipynb", nbdir / "01_model.ipynb")
    env = {**_env("ok"), "QCAR_OUTPUT_DIR": str(out)}
    r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", str(nbdir / "01_model.ipynb"),
                        str(out / "build" / "notebooks" / "01_model.ipynb"), "-p", "mb", "350"],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    prov = json.loads((out / "results" / "01_model.json").read_text())["provenance"]
    assert prov["non_default"] == {"mb": 350.0} and not prov["quick"]
    r = make((nbdir, out), "ok", timeout=300)
    assert r.returncode == 0, r.stderr
    assert "rerun   01_model.ipynb: made under a non-default reading, non-default parameters" in r.stdout
    prov = json.loads((out / "results" / "01_model.json").read_text())["provenance"]
    assert prov["non_default"] == {} and prov["default_reading"]


def test_the_manifest_times_the_figures_the_kernel_saved_and_nothing_else_is_left(proj):
    # `make bench` splits make figures' time with these numbers (README, Speed): the runner has the
    # kernel log each figure file's saving time and sums the log into the manifest; the log is not published
    nbdir, out = proj
    assert make(proj, "ok").returncode == 0
    t = json.loads(manifest(out).read_text())["timings_s"]
    assert t["figure_files_saved"] == 2 and 0 < t["saving_figures_s"] < t["wall"]  # the fixture's PNG and SVG
    assert not list(out.rglob("figure_saves.tsv"))
    # the count is the kernel's, not the folder's: a figure that is not saved in this run is not counted
    assert make(proj, "ok", target="clean").returncode == 0
    src = FIXTURE.read_text()
    (nbdir / FIXTURE.name).write_text(src.replace('outputs.save_figure(fig, \\"T\\", 1, \\"line\\")', 'pass'))
    assert "save_figure" in src and "save_figure" not in (nbdir / FIXTURE.name).read_text()
    assert make(proj, "ok").returncode == 0
    t = json.loads(manifest(out).read_text())["timings_s"]
    assert t["figure_files_saved"] == 0 and t["saving_figures_s"] == 0


def test_make_figures_kernels_freeze_the_heap_at_exit_and_leak_no_names(proj):
    # run_engine.KERNEL_FAST_EXIT reaches the kernel (its exit skips the finalization's collections,
    # timed by make bench), and the names it uses are gone before the first cell
    from qcar_lib.pipeline.run_engine import KERNEL_FAST_EXIT

    nbdir, out = proj
    assert make(proj, "ok").returncode == 0
    nb = json.loads((out / "build" / "notebooks" / "0_fixture.ipynb").read_text())
    text = "".join("".join(o.get("text", "")) for c in nb["cells"] for o in c.get("outputs", []))
    assert "kernel options: [" in text and "leaked: []" in text, text
    assert repr(KERNEL_FAST_EXIT) in text and "_a.register(_g.freeze)" in KERNEL_FAST_EXIT
    r = make(proj, "ok", target="clean"), make(proj, "ok")
    assert r[1].returncode == 0 and "without encryption" not in r[1].stderr, r[1].stderr  # the kernel's TCP warning


def test_the_fast_exit_goes_to_ipython_kernels_only(tmp_path, monkeypatch):
    # an IPKernelApp option would mean nothing to another kernel (or stop it from starting)
    from qcar_lib.pipeline.run_engine import KERNEL_FAST_EXIT, KERNEL_QUIET, kernel_arguments

    spec = tmp_path / "kernels" / "other"
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({"argv": ["/bin/other-kernel", "-f", "{connection_file}"],
                                                  "display_name": "other", "language": "other"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path))
    assert kernel_arguments("other") == []
    assert kernel_arguments("python3") == [KERNEL_FAST_EXIT, KERNEL_QUIET]


# ---------------------------------------------------------------- issue 29


@pytest.fixture
def spaced_checkout(tmp_path):
    """A checkout at ``…/démo/victim copy`` (a space and a non-ASCII letter) next to ``…/démo/victim``.

    Only what the Makefile reads is copied (it, pyproject.toml, environment/: the requirements, the
    kernels' warm step and the test launcher); ``.venv`` is this
    checkout's, linked (its qcar_lib is the editable install of this checkout), with the stamp
    newer than the copies, so make does not rebuild it. The fixture notebook is in ``nbs/``.
    """
    parent = tmp_path / "démo"
    sibling = parent / "victim"  # what `rm -rf …/démo/victim copy/build` deleted
    sibling.mkdir(parents=True)
    (sibling / "keep.txt").write_text("the sibling's own file\n")
    co = parent / "victim copy"
    (co / "environment").mkdir(parents=True)
    for rel in ("Makefile", "pyproject.toml", "environment/requirements.txt", "environment/warm_kernels.py",
                "environment/pytest_shards.py"):
        shutil.copyfile(ROOT / rel, co / rel)
    stamp = ROOT / ".venv" / ".installed"
    if not stamp.exists():
        pytest.skip("needs this checkout's .venv (make venv)")
    for rel in ("pyproject.toml", "environment/requirements.txt"):
        os.utime(co / rel, (stamp.stat().st_mtime - 60,) * 2)
    (co / ".venv").symlink_to(ROOT / ".venv")
    (co / "nbs").mkdir()
    shutil.copy(FIXTURE, co / "nbs" / FIXTURE.name)
    (co / "tests").mkdir()
    (co / "tests" / "test_probe.py").write_text(
        "import os\nfrom pathlib import Path\n\n\ndef test_probe():\n"
        "    out = Path(os.environ['QCAR_OUTPUT_DIR'])\n"
        "    assert out == Path.cwd() / 'build' / 'test-output', out\n"
        "    out.mkdir(parents=True, exist_ok=True)\n    (out / 'probe.txt').write_text('ran')\n")
    return co, sibling


def _make_in(co, *args, timeout=180):
    return subprocess.run(["make", "--no-print-directory", *args], cwd=co, env=_env("ok"), capture_output=True,
                          text=True, timeout=timeout)


def test_item01_make_clean_path_with_space_keeps_sibling(spaced_checkout):
    # today's main: `make clean` ran `rm -rf …/démo/victim copy/build …` and deleted …/démo/victim;
    # `make figures` and `make test` stopped with "sp: not found"
    co, sibling = spaced_checkout
    (co / "build" / "old").mkdir(parents=True)
    r = _make_in(co, "clean")
    assert r.returncode == 0, r.stderr
    assert (sibling / "keep.txt").read_text() == "the sibling's own file\n", "make clean deleted the sibling"
    assert not (co / "build").exists()
    r = _make_in(co, "figures", "NBDIR=nbs")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 of 1 notebooks built and verified" in r.stdout
    assert (co / "figures" / "fig_T_1_line.png").is_file() and (co / "results" / "0_fixture.json").is_file()
    assert json.loads((co / "build" / "manifest" / "0_fixture.json").read_text())["status"] == "ok"
    probe = Path("tests", "test_probe.py")  # written into the copied checkout above, not a file of this one
    r = _make_in(co, "test", f"PYTEST_ARGS={probe.as_posix()}")
    assert r.returncode == 0, r.stdout + r.stderr
    assert (co / "build" / "test-output" / "probe.txt").read_text() == "ran"
    r = _make_in(co, "clean")
    assert r.returncode == 0 and sibling.is_dir() and (sibling / "keep.txt").exists()
    # nothing strayed: the checkout holds what it held (and the fixture's log), the parent the two folders
    assert sorted(p.name for p in co.iterdir() if p.name != ".pytest_cache") == [
        ".venv", "Makefile", "environment", "fixture-runs.log", "nbs", "pyproject.toml", "tests"]
    assert sorted(p.name for p in co.parent.iterdir()) == ["victim", "victim copy"]


@pytest.mark.parametrize("out", ["with space", "a:b", "it's", "100%"])
def test_item01_an_output_folder_make_cannot_name_is_refused_before_anything(spaced_checkout, out):
    co, sibling = spaced_checkout
    target = co.parent / out
    (target / "build").mkdir(parents=True)
    for goal in ("clean", "figures"):
        r = _make_in(co, goal, f"OUT={target}", "NBDIR=nbs")
        assert r.returncode != 0 and f"OUT = '{target}' has" in r.stderr, r.stderr
        assert "docs/side_runs.md" in r.stderr
    env = {**_env("ok"), "QCAR_OUTPUT_DIR": str(target)}
    r = subprocess.run(["make", "clean"], cwd=co, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and f"QCAR_OUTPUT_DIR = '{target}' has" in r.stderr, r.stderr
    assert (target / "build").is_dir() and (sibling / "keep.txt").exists()  # nothing was touched
