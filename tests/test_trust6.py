"""The fifth confirming pass of issue 29 (docs/reliability.md, "fifth confirming"): each break fixed, with a
test ``test_c5_<N>_*`` that fails on the code before the fix."""

from __future__ import annotations

import json

import pytest

from qcar_lib import multiverse

RUN2 = ["--limit", "2", "--local-workers", "0", "--quiet"]


def test_c5_1_a_user_summary_beside_the_output_is_not_replaced(tmp_path, capsys):
    out = tmp_path / "g.parquet"
    theirs = tmp_path / "g.summary.json"
    theirs.write_text('{"mine": 1}\n')
    with pytest.raises(SystemExit) as e:
        multiverse.main(RUN2 + ["--output", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "g.summary.json" in err and "did not write it" in err and "--restart" in err, err
    assert theirs.read_text() == '{"mine": 1}\n' and not out.exists()
    # the command's own summary carries the mark and is recognised; --restart replaces a foreign one
    assert multiverse.main(RUN2 + ["--output", str(out), "--restart"]) == 0
    held = json.loads(theirs.read_text())
    assert held[multiverse.SUMMARY_MARK] == multiverse.WRITTEN_BY.decode()
    assert multiverse._summary_ours(theirs)


def test_c5_2_a_finished_run_is_not_replaced_after_its_dataset_folder_is_deleted(tmp_path, capsys):
    import shutil

    out = tmp_path / "x.parquet"
    assert multiverse.main(RUN2 + ["--output", str(out)]) == 0
    before = out.read_bytes(), out.with_name("x.summary.json").read_text()
    shutil.rmtree(multiverse.dataset_folder(out))
    capsys.readouterr()
    for extra in ([], ["--resume"]):  # --resume has no run left to continue
        with pytest.raises(SystemExit) as e:
            multiverse.main(RUN2 + ["--output", str(out)] + extra)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "finished run" in err and "--restart" in err and "is gone" in err, err
    assert (out.read_bytes(), out.with_name("x.summary.json").read_text()) == before
    assert multiverse.main(RUN2 + ["--output", str(out), "--restart"]) == 0


def test_c5_2_the_a3_notebooks_parquet_under_a_side_folder_is_not_replaced(tmp_path):
    from qcar_lib.studies.multiverse import study

    a3 = tmp_path / "side" / "results" / "A3_multiverse.parquet"
    a3.parent.mkdir(parents=True)
    study.write_parquet(study.run(limit=1, local_workers=0), a3)  # as the A3 notebook writes it
    with pytest.raises(ValueError, match="finished run.*--restart"):
        multiverse.check_output(a3)
    assert multiverse.check_output(a3, restart=True) == a3


def test_c5_2_resume_of_the_held_run_still_writes_its_files(tmp_path):
    out = tmp_path / "x.parquet"
    assert multiverse.main(RUN2 + ["--output", str(out)]) == 0
    assert multiverse.main(RUN2 + ["--output", str(out), "--resume"]) == 0


# ---------------------------------------------------------------- 3: --manifest onto an output or an input

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _no_kernel(monkeypatch):
    """run_notebooks.run replaced: a refusal must come before it (a kernel would start there)."""
    from qcar_lib.pipeline import run_notebooks as rn

    started = []
    monkeypatch.setattr(rn, "run", lambda *a, **k: started.append(a) or 0)
    return started


@pytest.mark.parametrize("where, said", [("results/03_observer.json", "published results"),
                                         ("figures/x.json", "published figures"),
                                         ("build/failed/03_observer.json", None)])
def test_c5_3_a_manifest_onto_what_the_run_writes_is_refused_naming_both(where, said, tmp_path, monkeypatch, capsys):
    from qcar_lib.pipeline import run_notebooks as rn

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    started = _no_kernel(monkeypatch)
    target = tmp_path / where
    target.parent.mkdir(parents=True)
    target.write_text('{"key": "a result"}\n')
    nb = str(ROOT / "notebooks" / "03_observer.ipynb")
    if said is None:  # not an output of this run: taken
        assert rn.main([nb, "--manifest", str(target)]) == 0 and started
        return
    assert rn.main([nb, "--manifest", str(target)]) == 2
    err = capsys.readouterr().err
    assert "--manifest" in err and str(target) in err and said in err and "Traceback" not in err, err
    assert not started and target.read_text() == '{"key": "a result"}\n'


def test_c5_3_a_manifest_that_is_the_executed_notebook_or_a_source_is_refused(tmp_path):
    from qcar_lib.pipeline import notebook_params, run_notebooks as rn

    src = (ROOT / "notebooks" / "03_observer.ipynb").resolve()
    out_nb = tmp_path / "03_observer.json"  # an executed notebook given a .json name
    with pytest.raises(notebook_params.ParameterError, match="executed notebook"):
        rn.check_manifest_not_output(out_nb, out_nb, src, tmp_path)
    with pytest.raises(notebook_params.ParameterError, match="source notebooks"):
        rn.check_manifest_not_output(ROOT / "notebooks" / "m.json", tmp_path / "x.ipynb", src, tmp_path)
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "results" / "r.json")
    with pytest.raises(notebook_params.ParameterError, match="published results"):
        rn.check_manifest_not_output(link, tmp_path / "x.ipynb", src, tmp_path)
    rn.check_manifest_not_output(tmp_path / "build" / "manifest" / "m.json", tmp_path / "x.ipynb", src, tmp_path)


# ---------------------------------------------------------------- 4: a --limit beyond the factorial


@pytest.mark.parametrize("limit", ["{n}+1", "10**400"])
def test_c5_4_a_limit_beyond_the_factorial_is_refused_with_the_range(limit, monkeypatch, capsys):
    from qcar_lib.studies.multiverse import readings

    n = readings.n_readings()
    value = str(eval(limit.format(n=n)))  # noqa: S307 - the two literal cases above
    monkeypatch.setattr(multiverse, "run", lambda **k: pytest.fail("a reading was run"))
    with pytest.raises(SystemExit) as e:
        multiverse.main(["--limit", value, "--local-workers", "0", "--quiet", "--output", "/tmp/never.parquet"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"expected 1 to {n} readings" in err and "--limit" in err and len(err) < 2000, err


def test_c5_4_a_limit_of_the_whole_factorial_is_taken(monkeypatch, tmp_path):
    from qcar_lib.studies.multiverse import readings

    class Ran(Exception):
        pass

    def fake(**k):
        raise Ran(k["limit"])

    monkeypatch.setattr(multiverse, "run", fake)
    with pytest.raises(Ran, match=str(readings.n_readings())):
        multiverse.main(["--limit", str(readings.n_readings()), "--local-workers", "0", "--quiet",
                         "--output", str(tmp_path / "r.parquet")])


# ---------------------------------------------------------------- 5, 7: the benchmark scripts' children


def _group(pgid: int) -> list:
    """The pids of the live (not zombie) processes whose process group is ``pgid``, from /proc."""
    import os

    found = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                found.append(int(d))
    return found


def _children(pid: int) -> list:
    try:
        return [int(c) for c in open(f"/proc/{pid}/task/{pid}/children").read().split()]
    except OSError:
        return []


def _wait_for(cond, timeout: float, what: str):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.2)
    pytest.fail(f"timed out waiting for {what}")


def _kill_group(pgid: int) -> None:
    """What a failed test left running (the group of a process this test started), killed."""
    import contextlib
    import os
    import signal

    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)


def _start(cmd, **kw):
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", **kw.pop("env", {})}
    env.pop("QCAR_TIER", None)
    return subprocess.Popen([sys.executable, *cmd], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, **kw)


@pytest.mark.integration
def test_c5_5_sigterm_to_bench_tests_stops_its_make_and_every_process_make_started(tmp_path):
    import os
    import signal

    fake = tmp_path / "bin" / "make"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\nsleep 300 &\nsleep 300\n")  # a background job ignores SIGINT: TERM is needed
    fake.chmod(0o755)
    p = _start(["benchmarks/bench_tests.py", "--runs", "1", "--targets", "check"],
               env={"PATH": f"{fake.parent}:{os.environ['PATH']}"})
    try:
        child = p.pid  # until the child is found: a failure below kills what this test started
        child = _wait_for(lambda: [c for c in _children(p.pid) if len(_group(c)) >= 3], 60,
                          "the fake make in its own process group")[0]
        os.kill(p.pid, signal.SIGTERM)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 143, err
        assert len(err.strip().splitlines()) == 1 and "SIGTERM" in err and "Traceback" not in err, err
        assert _group(child) == [], "processes of the child make still running"
    finally:
        _kill_group(child)
        _kill_group(p.pid)


def _multiverse_full_command(tmp_path):
    return _start(["benchmarks/multiverse_full.py", "--command", "--limit", "300",
                   "--out", str(tmp_path / "rec.json")])


@pytest.mark.integration
@pytest.mark.parametrize("how", ["SIGTERM to the PID", "Ctrl-C to the group"])
def test_c5_5_stopping_multiverse_full_command_stops_the_multiverse_and_its_dask_workers(how, tmp_path):
    import os
    import signal

    p = _multiverse_full_command(tmp_path)
    # the command and at least one Dask worker process started (the command, its nanny(s), its worker(s))
    try:
        child = p.pid  # until the child is found: a failure below kills what this test started
        child = _wait_for(lambda: [c for c in _children(p.pid) if len(_group(c)) >= 3], 180,
                          "the Dask workers in the command's own process group")[0]
        if how == "SIGTERM to the PID":
            os.kill(p.pid, signal.SIGTERM)
        else:  # as a terminal sends it: to the foreground process group
            os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
        assert p.returncode == (143 if how.startswith("SIGTERM") else 130), err
        ours = [ln for ln in err.splitlines() if ln.startswith("multiverse_full.py")]
        assert len(ours) == 1 and "were stopped" in ours[0] and "Traceback" not in err, err
        assert _group(child) == [], "the multiverse command or its Dask workers still running"
        assert not (tmp_path / "rec.json").exists()
    finally:
        _kill_group(child)
        _kill_group(p.pid)


# ---------------------------------------------------------------- 6: Ctrl-C to the multiverse's process group


@pytest.mark.integration
def test_c5_6_ctrl_c_to_the_multiverse_group_prints_no_worker_traceback(tmp_path):
    import os
    import signal

    p = _start(["-m", "qcar_lib.multiverse", "--limit", "1500", "--local-workers", "2", "--quiet",
                "--output", str(tmp_path / "r.parquet")])
    try:  # the workers up and a first chunk done (a Ctrl-C while the cluster starts is ignored: docs/reliability.md)
        _wait_for(lambda: list((tmp_path / "r.parts").glob("part-*.parquet")), 180, "a first chunk")
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 130, err
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
        assert any(ln.startswith("multiverse: interrupted") for ln in err.splitlines()), err
    finally:
        _kill_group(p.pid)


# ---------------------------------------------------------------- 10: an int beyond a float in the explorer


@pytest.mark.parametrize("name", ["mb", "rho", "t_end", "dt", "bump_height", "C1", "q_weight", "bump_length",
                                  "observer_pole_scale"])
def test_c5_10_an_int_beyond_a_float_is_refused_naming_the_setting(name):
    from qcar_lib.studies import explorer

    with pytest.raises(ValueError, match=rf"^{name} = 1000.*too large for a float"):
        explorer.compute({name: 10 ** 400})


# ---------------------------------------------------------------- 11: a tls:// scheduler address


def test_c5_11_a_tls_scheduler_is_refused_naming_the_option_and_the_accepted_forms(capsys):
    from qcar_lib.pipeline import notebook_params
    from qcar_lib.studies.multiverse import study

    with pytest.raises(ValueError, match=r"--scheduler = 'tls://127.0.0.1:1'.*tcp://host:port"):
        study.check_scheduler("tls://127.0.0.1:1", "--scheduler")
    with pytest.raises(SystemExit) as e:
        multiverse.main(["--scheduler", "tls://127.0.0.1:1", "--limit", "1", "--output", "/tmp/never.parquet"])
    assert e.value.code == 2 and "certificates" in capsys.readouterr().err
    assert "tcp://host:port" in notebook_params._a3_scheduler("tls://127.0.0.1:1")


# ---------------------------------------------------------------- 9: a path that starts with - is an option to make


@pytest.mark.integration
@pytest.mark.parametrize("target", ["figures", "figures-locked", "clean"])
def test_c5_9_make_refuses_an_out_that_starts_with_a_dash_before_creating_it(target, tmp_path):
    from test_trust5 import _make_n  # tests/ is on sys.path (pytest's default prepend import mode)

    code, text, work = _make_n(tmp_path, target, "OUT=-x")
    assert code == 2 and "OUT = '-x' has a leading -" in text, text
    assert "invalid option" not in text and "usage" not in text.lower(), text
    assert not (work / "-x").exists()


@pytest.mark.integration
def test_c5_9_make_still_takes_an_out_with_a_dash_inside(tmp_path):
    from test_trust5 import _make_n  # tests/ is on sys.path (pytest's default prepend import mode)

    code, text, _ = _make_n(tmp_path, "figures-locked", "OUT=/tmp/a-b/-c")
    assert "cannot name" not in text and "QCAR_OUTPUT_DIR='/tmp/a-b/-c'" in text, text


# ---------------------------------------------------------------- unclear: an --output that ends in a slash


def test_c5_unclear_multiverse_output_with_a_trailing_slash_is_a_folder_not_the_file(tmp_path):
    with pytest.raises(ValueError) as exc:
        multiverse.check_output(f"{tmp_path}/x.parquet/")
    text = str(exc.value)
    assert "--output" in text and "ends in a slash" in text and "x.parquet/rows.parquet" in text, text
    assert not (tmp_path / "x.parquet").exists()
    assert multiverse.check_output(f"{tmp_path}/x.parquet") == tmp_path / "x.parquet"  # the file itself: taken
