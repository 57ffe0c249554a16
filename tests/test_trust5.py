"""Issue 29, fourth confirming pass: the breaks and the unclear cases it found.

Each ``test_c4_<N>_...`` is named after break N of the pass (docs/reliability.md, "fourth
confirming"); each failed on the code before its fix. In-process only (arguments, refusals before
any kernel, stubs where a run would take minutes), except the Makefile's checks, run as ``make -n``
in a scratch copy of the Makefile (no recipe runs).
"""

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

from qcar_lib.pipeline import run_notebooks as rn

ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _no_kernel(monkeypatch):
    """run_notebooks.run replaced: a refusal must come before it (a kernel would start there)."""
    started = []
    monkeypatch.setattr(rn, "run", lambda *a, **k: started.append(a) or 0)
    return started


# ---------------------------------------------------------------- 1: the source notebook replaced


def test_c4_1_output_that_is_the_input_notebook_is_refused_before_any_kernel(tmp_path, monkeypatch, capsys):
    nb = tmp_path / "nb" / "01_model.ipynb"
    nb.parent.mkdir()
    shutil.copy(ROOT / "notebooks" / "01_model.ipynb", nb)
    before = nb.read_bytes()
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    started = _no_kernel(monkeypatch)
    assert rn.main([str(nb), str(nb), "-p", "mb", "300"]) == 2
    err = capsys.readouterr().err
    assert "is the notebook run" in err and str(nb) in err and "Traceback" not in err, err
    assert not started and nb.read_bytes() == before
    # through another spelling of the same file (a link to it)
    link = tmp_path / "link.ipynb"
    link.symlink_to(nb)
    assert rn.main([str(nb), str(link)]) == 2
    assert not started


def test_c4_1_output_under_the_checkouts_notebooks_folder_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("QCAR_OUTPUT_DIR", raising=False)  # the default build: outputs may go anywhere
    started = _no_kernel(monkeypatch)
    target = ROOT / "notebooks" / "02_pismc.ipynb"
    assert rn.main([str(ROOT / "notebooks" / "01_model.ipynb"), str(target)]) == 2
    err = capsys.readouterr().err
    assert "notebooks folder" in err and "02_pismc.ipynb" in err and "01_model.ipynb" in err, err
    assert not started


def test_c4_1_a_plain_output_elsewhere_still_runs(tmp_path, monkeypatch):
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    started = _no_kernel(monkeypatch)
    assert rn.main([str(ROOT / "notebooks" / "01_model.ipynb"), str(tmp_path / "x.ipynb")]) == 0
    assert len(started) == 1


# ---------------------------------------------------------------- 2: a side run into the default build


@pytest.mark.parametrize("where", [".", "./", "{root}", "{root}/figures", "{root}/results", "{root}/build/notebooks"])
def test_c4_2_side_run_into_the_checkouts_default_build_is_refused(where, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("QCAR_OUTPUT_DIR", where.format(root=ROOT))
    started = _no_kernel(monkeypatch)
    code = rn.main([str(ROOT / "notebooks" / "04_simulations.ipynb"), "--reading", "k_sign=lqr"])
    err = capsys.readouterr().err
    assert code == 2 and "QCAR_OUTPUT_DIR" in err and "default build" in err and "Traceback" not in err, err
    assert not started


def test_c4_2_side_run_in_a_folder_of_its_own_still_runs(tmp_path, monkeypatch):
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path / "side"))
    started = _no_kernel(monkeypatch)
    assert rn.main([str(ROOT / "notebooks" / "04_simulations.ipynb"), "--reading", "k_sign=lqr"]) == 0
    assert len(started) == 1


# ---------------------------------------------------------------- 2, 6, 7: the Makefile's path checks


def _make_n(tmp_path, *args):
    """``make -n`` with the checkout's Makefile in a scratch folder (a linked stamp-only .venv: no recipe runs)."""
    import subprocess

    work = tmp_path / "co"
    if not work.exists():
        (tmp_path / "venv").mkdir()
        (tmp_path / "venv" / ".installed").touch()
        work.mkdir()
        shutil.copy(ROOT / "Makefile", work / "Makefile")
        (work / ".venv").symlink_to(tmp_path / "venv")
        for d in ("figures", "results", "build/notebooks", "side"):
            (work / d).mkdir(parents=True)
    p = subprocess.run(["make", "-n", *args], cwd=work, capture_output=True, text=True, timeout=60)
    return p.returncode, p.stdout + p.stderr, work


@pytest.mark.integration
@pytest.mark.parametrize("out", ["./", "{co}", "{co}/figures", "figures/", "results", "build/notebooks"])
def test_c4_2_make_refuses_a_side_run_into_the_default_build(out, tmp_path):
    _, _, co = _make_n(tmp_path, "help")
    code, text, _ = _make_n(tmp_path, "figures-locked", f"OUT={out.format(co=co)}", "READING=k_sign=lqr")
    assert code == 2 and "OUT = " in text and "default build" in text, text
    assert "run_notebooks" not in text.split("***")[0], text  # nothing echoed to run


@pytest.mark.integration
def test_c4_2_make_keeps_a_side_run_in_a_folder_of_its_own(tmp_path):
    code, text, _ = _make_n(tmp_path, "figures-locked", "OUT=side", "READING=k_sign=lqr")
    assert "default build" not in text and "--reading 'k_sign=lqr'" in text, text


@pytest.mark.integration
@pytest.mark.parametrize("out, shown", [("/tmp/adv5/a=b", "a ="), ("/tmp/a;b", "a ;"), ("/tmp/a#b", "a #"),
                                        ("/tmp/a\nb", "a newline"), ("/tmp/a\tb", "a tab"), ("/tmp/a b", "a space")])
def test_c4_6_7_make_refuses_an_out_with_a_character_it_cannot_name(out, shown, tmp_path):
    code, text, _ = _make_n(tmp_path, "figures-locked", f"OUT={out}")
    assert code == 2 and "OUT = " in text and f"has {shown};" in text, text
    assert "missing separator" not in text and "notebooks built" not in text, text


@pytest.mark.integration
def test_c4_6_make_still_takes_an_out_with_letters_digits_and_the_allowed_signs(tmp_path):
    code, text, _ = _make_n(tmp_path, "figures-locked", "OUT=/tmp/ok/é-x_1+2,@.d")
    assert "cannot name" not in text and "QCAR_OUTPUT_DIR='/tmp/ok/é-x_1+2,@.d'" in text, text


# ---------------------------------------------------------------- 4: bench_tests.py, Ctrl-C and failed runs


@pytest.fixture
def bench(tmp_path, monkeypatch):
    mod = _load("bench_tests")
    record = tmp_path / "benchmarks" / "test_times.json"
    record.parent.mkdir()
    record.write_text('{"check": {"median_wall_s": 50.0}}\n')
    monkeypatch.setattr(mod, "ROOT", tmp_path)
    monkeypatch.setattr(mod, "JSON", record)
    mod.record, mod.before = record, record.read_text()
    return mod


class _FakeMake:
    """A child ``make`` whose output is interrupted by Ctrl-C; records the signals its group is sent
    (``os.killpg``, replaced: the group is stopped whole, test_trust6's c5_5 with real processes)."""

    pid = -12345

    def __init__(self, *a, **k):
        self.signals, self.returncode, self.calls = [], None, 0
        _FakeMake.last = self

    def communicate(self, timeout=None):
        self.calls += 1
        if self.calls == 1:
            raise KeyboardInterrupt
        return "", ""

    def poll(self):
        return self.returncode

    def send_signal(self, sig):  # the first, SIGINT, goes to make itself (as Ctrl-C does), the others to its group
        self.signals.append(sig)
        self.returncode = -sig

    @staticmethod
    def killpg(pgid, sig):
        me = _FakeMake.last
        assert pgid == me.pid
        if sig == 0:
            if me.returncode is not None:
                raise ProcessLookupError
            return
        me.signals.append(sig)
        me.returncode = -sig


def test_c4_4_bench_tests_ctrl_c_stops_make_says_one_line_exits_130_and_keeps_the_json(bench, monkeypatch, capsys):
    import os
    import signal

    monkeypatch.setattr(bench.subprocess, "Popen", _FakeMake)
    monkeypatch.setattr(os, "killpg", _FakeMake.killpg)
    with pytest.raises(SystemExit) as exc:
        bench.main(["--runs", "1", "--targets", "check"])
    err = capsys.readouterr().err
    assert exc.value.code == 130 and "interrupted" in err and len(err.strip().splitlines()) == 1, err
    assert _FakeMake.last.signals == [signal.SIGINT]  # the child make stopped, by the signal Ctrl-C sends
    assert bench.record.read_text() == bench.before


def test_c4_4_bench_tests_failed_run_counts_in_no_median_and_exits_non_zero(bench, monkeypatch, capsys):
    runs = iter([{"returncode": 0, "wall_s": 40.0, "cpu_s": 30.0}, {"returncode": 2, "wall_s": 1.0, "cpu_s": 1.0},
                 {"returncode": 0, "wall_s": 42.0, "cpu_s": 32.0}])
    monkeypatch.setattr(bench, "one_run", lambda t: {"target": t, "load_before": 1.0, "summary": "", "numba": "",
                                                     "failed": [], **next(runs)})
    m = bench.measure(["check"], 3)["check"]
    assert m["median_wall_s"] == 41.0 and m["median_cpu_s"] == 31.0 and m["failed_runs"] == 1
    runs = iter([{"returncode": 0, "wall_s": 40.0, "cpu_s": 30.0}, {"returncode": 2, "wall_s": 1.0, "cpu_s": 1.0}])
    with pytest.raises(SystemExit) as exc:
        bench.main(["--runs", "2", "--targets", "check"])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and "make check failed (exit 2)" in err and "left as it was" in err, err
    assert bench.record.read_text() == bench.before


# ---------------------------------------------------------------- 8: explorer.compute's timings


@pytest.mark.parametrize("bad", [[], "t", 3, ()])
def test_c4_8_explorer_compute_timings_not_a_dict_is_refused_naming_it(bad, monkeypatch):
    from qcar_lib.studies import explorer

    ran = []
    monkeypatch.setattr(explorer, "design_of", lambda s: ran.append(s) or (_ for _ in ()).throw(AssertionError))
    with pytest.raises(TypeError, match=r"timings = .*expected a dict"):
        explorer.compute({}, timings=bad)
    assert not ran  # refused before any computation


def test_c4_8_explorer_compute_fills_a_dict_given_as_timings(monkeypatch):
    from qcar_lib.studies import explorer

    t = {}
    explorer.compute({}, timings=t)
    assert set(t) == {"design", "simulations", "verdicts"} and all(v >= 0 for v in t.values())


# ---------------------------------------------------------------- 3: multiverse_full.py --merge of shards of different runs

from test_trust4 import _refused, full  # noqa: E402,F401  (the stubbed script and its one-line refusal check)


def _shards(full, tmp_path, *per_shard, shards=2):
    out = tmp_path / "r.json"
    for i, extra in enumerate(per_shard):
        assert full.main([*extra, "--shards", str(shards), "--shard", str(i), "--out", str(out)]) == 0
    return out


def test_c4_3_merge_refuses_shards_with_different_block(full, capsys, tmp_path):
    out = _shards(full, tmp_path, ["--limit", "40", "--block", "10"], ["--limit", "40", "--block", "20"])
    _refused(full, ["--merge", "--shards", "2", "--out", str(out)], capsys, "differ in block", "r.shard0.json 10",
             "r.shard1.json 20", code=1)
    assert not out.exists()


def test_c4_3_merge_refuses_shards_with_different_limit(full, capsys, tmp_path):
    out = _shards(full, tmp_path, ["--limit", "40", "--block", "10"], ["--limit", "30", "--block", "10"])
    _refused(full, ["--merge", "--shards", "2", "--out", str(out)], capsys, "differ in limit", code=1)


def test_c4_3_merge_refuses_shards_with_and_without_all_claims(full, capsys, tmp_path):
    out = tmp_path / "r.json"
    full.main(["--limit", "20", "--block", "10", "--shards", "2", "--shard", "0", "--out", str(out)])
    one = json.loads((tmp_path / "r.shard0.json").read_text())
    one["default"]["run"]["all_claims"] = True  # as a shard run with --all-claims but recorded under default
    full.main(["--limit", "20", "--block", "10", "--shards", "2", "--shard", "1", "--out", str(out)])
    (tmp_path / "r.shard0.json").write_text(json.dumps(one))
    _refused(full, ["--merge", "--shards", "2", "--out", str(out)], capsys, "differ in all_claims", code=1)


def test_c4_3_merge_refuses_a_non_shard_trial_written_as_a_shard(full, capsys, tmp_path):
    out = tmp_path / "t.json"
    assert full.main(["--limit", "20", "--block", "10", "--out", str(tmp_path / "t.shard0.json")]) == 0
    assert full.main(["--limit", "20", "--block", "10", "--shards", "2", "--shard", "1", "--out", str(out)]) == 0
    _refused(full, ["--merge", "--shards", "2", "--out", str(out)], capsys, "t.shard0.json is shard 0 of --shards 1",
             code=1)


def test_c4_3_merge_refuses_a_shard_file_renamed_to_another_index(full, capsys, tmp_path):
    out = _shards(full, tmp_path, ["--limit", "40", "--block", "10"], ["--limit", "40", "--block", "10"])
    (tmp_path / "r.shard1.json").write_text((tmp_path / "r.shard0.json").read_text())
    _refused(full, ["--merge", "--shards", "2", "--out", str(out)], capsys, "r.shard1.json is shard 0", code=1)


def test_c4_3_complete_whole_run_shards_with_different_block_never_replace_the_committed_record(full, capsys, monkeypatch):
    from qcar_lib.studies.multiverse import readings as mr

    monkeypatch.setattr(mr, "n_readings", lambda: 40)  # a whole run of 40 readings
    monkeypatch.setattr(full, "sibling_order", lambda: list(range(40)))
    before = full.committed.read_text()
    for i, block in enumerate(("10", "20")):
        assert full.main(["--block", block, "--shards", "2", "--shard", str(i)]) == 0
    parts = [json.loads((full.committed.parent / f"multiverse_full.shard{i}.json").read_text())["default"]
             for i in range(2)]
    assert all(p["complete"] for p in parts)  # each whole share done: only the identity tells them apart
    _refused(full, ["--merge", "--shards", "2"], capsys, "differ in block", code=1)
    assert full.committed.read_text() == before


def test_c4_3_merge_of_one_runs_shards_still_makes_the_whole_record(full, capsys, monkeypatch):
    from qcar_lib.studies.multiverse import readings as mr

    monkeypatch.setattr(mr, "n_readings", lambda: 40)
    monkeypatch.setattr(full, "sibling_order", lambda: list(range(40)))
    for i in range(2):
        assert full.main(["--block", "10", "--shards", "2", "--shard", str(i)]) == 0
    assert full.main(["--merge", "--shards", "2"]) == 0
    entry = json.loads(full.committed.read_text())["default"]
    assert entry["complete"] is True and entry["readings_done"] == 40 and entry["run"]["block"] == 10


# ---------------------------------------------------------------- 5: the site builder's folders


def _site_inputs(tmp_path):
    out = tmp_path / "out"
    nbdir = out / "build" / "notebooks"
    nbdir.mkdir(parents=True)
    return out, nbdir


@pytest.mark.parametrize("where", ["same", "inside", "holds"])
def test_c4_5_site_folder_and_notebooks_folder_related_is_refused_before_writing(where, tmp_path, monkeypatch, capsys):
    from qcar_lib.pipeline import website

    out, nbdir = _site_inputs(tmp_path)
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(out))
    monkeypatch.delenv("MAKELEVEL", raising=False)
    site = {"same": nbdir, "inside": nbdir / "site", "holds": nbdir.parent}[where]
    before = sorted(p for p in tmp_path.rglob("*"))
    assert website.main([str(nbdir), str(site)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("FAILED python -m qcar_lib.pipeline.website: site_dir = ") and "make report" not in err, err
    assert str(site) in err and f"notebooks_dir = {str(nbdir)!r}" in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p for p in tmp_path.rglob("*")) == before  # nothing written: no page, docs/ or mathjax/


def test_c4_5_site_builder_refuses_a_non_empty_folder_it_did_not_write(tmp_path, monkeypatch, capsys):
    from qcar_lib.pipeline import website

    out, nbdir = _site_inputs(tmp_path)
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(out))
    mine = tmp_path / "my_pages"
    mine.mkdir()
    (mine / "index.html").write_text("mine\n")
    assert website.main([str(nbdir), str(mine)]) == 2
    assert "did not write" in capsys.readouterr().err
    assert (mine / "index.html").read_text() == "mine\n" and sorted(mine.iterdir()) == [mine / "index.html"]


def test_c4_5_a_failed_build_leaves_nothing_half_written_and_the_old_site_as_it_was(tmp_path, monkeypatch):
    from qcar_lib.pipeline import website

    out, nbdir = _site_inputs(tmp_path)
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(out))
    site = tmp_path / "site"
    website.build_site(nbdir, site, out)  # a first site (no notebook: the index, docs/, mathjax/)
    assert (site / website.SITE_MARKER).is_file() and (site / "index.html").is_file()
    old = {p.relative_to(site): p.read_bytes() for p in site.rglob("*") if p.is_file()}

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(website, "build_docs", broken)  # fails after the mathjax copy and the pages
    with pytest.raises(OSError, match="No space"):
        website.build_site(nbdir, site, out)
    assert {p.relative_to(site): p.read_bytes() for p in site.rglob("*") if p.is_file()} == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "site"]  # no staging or old folder left
    # a new site (a folder that did not exist) is not left half-written either
    with pytest.raises(OSError):
        website.build_site(nbdir, tmp_path / "new", out)
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["out", "site"]


# ---------------------------------------------------------------- unclear, settled


def test_c4_unclear_kalman_q_zero_is_blamed_on_kalman_q_not_on_the_default_noise():
    from qcar_lib.pipeline.notebook_params import ParameterError, coerce_all

    with pytest.raises(ParameterError) as exc:
        coerce_all("03_observer", {"kalman_q": "0"}, complete=True)
    text = str(exc.value)
    assert "1 invalid parameter(s)" in text and "kalman_q = '0'" in text and "noise_displacement_std" not in text, text
    # the counter-case: a noise level the Kalman design cannot take is still blamed on it
    with pytest.raises(ParameterError, match=r"noise_displacement_std = .*Kalman"):
        coerce_all("03_observer", {"noise_displacement_std": "0"}, complete=True)


def test_c4_unclear_multiverse_output_named_only_parquet_suggests_a_name():
    from qcar_lib import multiverse

    with pytest.raises(ValueError) as exc:
        multiverse.check_output("build/.parquet")
    assert "no name before .parquet" in str(exc.value) and ".parquet.parquet" not in str(exc.value)
    assert "build/rows.parquet" in str(exc.value)


def test_c4_unclear_multiverse_summary_folder_suggests_another_output_not_the_folder(tmp_path):
    from qcar_lib import multiverse

    (tmp_path / "r.summary.json").mkdir()
    with pytest.raises(ValueError) as exc:
        multiverse.check_output(tmp_path / "r.parquet")
    text = str(exc.value)
    assert "is a folder" in text and f"e.g. {str(tmp_path / 'r_2.parquet')!r}" in text, text


def test_c4_unclear_multiverse_refuses_to_overwrite_a_parquet_file_it_did_not_write(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from qcar_lib import multiverse
    from qcar_lib.studies.multiverse.study import write_parquet

    theirs = tmp_path / "r.parquet"
    pq.write_table(pa.Table.from_pylist([{"x": 1}]), theirs)
    with pytest.raises(ValueError, match="did not write it.*--restart"):
        multiverse.check_output(theirs)
    assert multiverse.check_output(theirs, restart=True) == theirs
    (tmp_path / "notes.parquet").write_text("not parquet\n")
    with pytest.raises(ValueError, match="did not write it"):
        multiverse.check_output(tmp_path / "notes.parquet")
    # what the multiverse wrote (marked), or a file with its summary beside it, is left to its run's dataset
    # folder to judge (--resume or --restart; with that folder gone, refused: test_trust6's c5_2)
    ours = write_parquet([{"index": 0, "status": "failed"}], tmp_path / "ours.parquet")
    (tmp_path / "ours.parts").mkdir()
    assert multiverse.check_output(ours) == ours
    pq.write_table(pa.Table.from_pylist([{"x": 1}]), tmp_path / "old.parquet")
    (tmp_path / "old.summary.json").write_text('{"n_readings": 1, "claims": {}, "dataset": "old.parts"}\n')
    (tmp_path / "old.parts").mkdir()
    assert multiverse.check_output(tmp_path / "old.parquet") == tmp_path / "old.parquet"


def test_c4_unclear_multiverse_sigterm_says_one_line_like_ctrl_c_and_exits_143(tmp_path, monkeypatch, capsys):
    import os
    import signal

    from qcar_lib import multiverse

    def terminated(**kw):
        os.kill(os.getpid(), signal.SIGTERM)  # as `kill PID` does, in the middle of the run
        pytest.fail("SIGTERM did not stop the run")

    class Unhandled(Exception):
        pass

    def unhandled(signum, frame):  # without the command's handler, SIGTERM would end this test process
        raise Unhandled("SIGTERM reached the caller's handler: the command installs none")

    monkeypatch.setattr(multiverse, "run", terminated)
    before = signal.signal(signal.SIGTERM, unhandled)
    try:
        out = tmp_path / "rows.parquet"
        code = multiverse.main(["--limit", "4", "--local-workers", "0", "--output", str(out), "--quiet"])
        assert signal.getsignal(signal.SIGTERM) is unhandled  # the handler put back
    finally:
        signal.signal(signal.SIGTERM, before)
    assert code == 143
    err = capsys.readouterr().err
    assert "terminated (SIGTERM); 0 finished chunk(s) kept" in err and "--resume" in err and "Traceback" not in err, err
    assert not out.exists()
