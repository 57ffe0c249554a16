"""The multiverse of readings (qcar_lib.studies.multiverse.study): enumeration, order, Dask execution, analysis.

The execution tests run the same 64 readings in-process, on a 2-worker
LocalCluster and on a scheduler and two workers started as separate processes on
127.0.0.1 (the way a cluster is used), and require identical rows; a worker
killed during a run (issue 29, item 3) must change no row. Issue 29 items 7 and
17 (the command's input), issue 25 section 8 (the counts: values kept out,
fractions over the built readings, stability from the eigenvalues) and issue 26
(published modes) have their tests here, each named after what it checks.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qcar_lib import multiverse
from qcar_lib.studies.multiverse import study as mv
from qcar_lib.studies.multiverse import readings as mr
from qcar_lib.studies.claims import CLAIMS
from qcar_lib.model.options import OPTIONS


@pytest.fixture(autouse=True)
def _fresh_engine_memos():
    """The engine remembers designs and runs across calls in a process: a test that patches the design or the
    simulator under it must not meet another test's (mr.clear_memos)."""
    mr.clear_memos()
    yield
    mr.clear_memos()

N64 = 64


def _differences(a: list[dict], b: list[dict]) -> list[str]:
    """Where two lists of rows differ (NaN equal to NaN: the metrics of failed readings); empty if nowhere."""
    if len(a) != len(b):
        return [f"{len(a)} rows against {len(b)}"]
    out = []
    for ra, rb in zip(a, b):
        if ra.keys() != rb.keys():
            out.append(f"reading {ra.get('index')}: columns {sorted(set(ra) ^ set(rb))}")
            continue
        for k in ra:
            x, y = ra[k], rb[k]
            if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
                continue
            if x != y:
                out.append(f"reading {ra['index']}, {k}: {x!r:.120} against {y!r:.120}")
    return out


def _same(a: list[dict], b: list[dict]) -> bool:
    """Rows equal value for value (see :func:`_differences`)."""
    return not _differences(a, b)


@pytest.fixture(scope="module")
def in_process_rows():
    return mv.run(limit=N64, local_workers=0)


# ------------------------------------------------------------------ enumeration and order


def test_axes_cover_every_choice_option_and_the_numeric_levels():
    ax = mr.axes()
    kept_out = {(u["option"], u["value"]) for u in mr.unbuildable_by_construction()}
    for name, (choices, _, _) in OPTIONS.items():
        if choices is not None:
            assert ax[name] == tuple(c for c in choices if (name, c) not in kept_out)
    for name, levels in mr.NUMERIC_LEVELS.items():
        assert ax[name] == levels
    assert "dt" not in ax  # the step is a numerical setting, not a reading
    assert mr.n_readings() == math.prod(len(v) for v in ax.values())
    assert mr.n_readings() > 100_000  # "hundreds of thousands of readings" (issue 16)


def test_reading_and_index_are_inverse():
    rng = np.random.default_rng(0)
    for i in [0, mr.n_readings() - 1, *rng.integers(0, mr.n_readings(), 50).tolist()]:
        assert mr.reading_index(mr.reading(i)) == i


def test_every_default_reading_is_in_the_multiverse():
    default = {k: OPTIONS[k][1] for k in mr.axes()}
    assert mr.reading(mr.reading_index(default)) == default


@pytest.mark.parametrize("bad", [-1, 10**9, 1.5, "3", True])
def test_reading_refuses_bad_index(bad):
    with pytest.raises((ValueError, TypeError), match="index"):
        mr.reading(bad)


def test_order_is_a_seeded_permutation():
    a, b, c = mr.reading_order(7), mr.reading_order(7), mr.reading_order(8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(np.sort(a), np.arange(mr.n_readings()))


def test_order_is_stratified_so_a_prefix_is_balanced():
    ax = mr.axes()
    order = mr.reading_order(2005)
    n_strata = math.prod(len(ax[s]) for s in mr.STRATA)
    prefix = [mr.reading(int(i)) for i in order[: 5 * n_strata]]
    cells = {}
    for r in prefix:
        key = tuple(r[s] for s in mr.STRATA)
        cells[key] = cells.get(key, 0) + 1
    assert len(cells) == n_strata and set(cells.values()) == {5}
    # and a plain random permutation would not be balanced: the check can fail
    rng = np.random.default_rng(0)
    plain = [mr.reading(int(i)) for i in rng.permutation(mr.n_readings())[: 5 * n_strata]]
    counts = {}
    for r in plain:
        key = tuple(r[s] for s in mr.STRATA)
        counts[key] = counts.get(key, 0) + 1
    assert set(counts.values()) != {5}


@pytest.mark.parametrize("kwargs,match", [({"limit": 0}, "limit"), ({"limit": 2.5}, "limit"),
                                          ({"chunk_size": 0, "limit": 2}, "chunk_size"),
                                          ({"local_workers": -1, "limit": 2}, "local_workers"),
                                          ({"params": {"mb": -290.0}, "limit": 2}, "mb"),
                                          ({"seed": -3, "limit": 2}, "seed")])
def test_run_refuses_bad_arguments_before_any_work(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        mv.run(local_workers=kwargs.pop("local_workers", 0), **kwargs)


# ------------------------------------------------------------------ rows


def test_rows_judge_with_the_ledger_and_match_chapter5(in_process_rows):
    from qcar_lib.studies.chapter5 import study as chapter5
    from qcar_lib.model.options import Interpretation

    ok = [r for r in in_process_rows if not r["error"]]
    assert ok, "at least one of the 64 readings must build"
    r = ok[0]
    res = chapter5.compute(interp=Interpretation(**mr.reading(r["index"])), include_rho=False, include_chattering=False)
    assert {cid: r[cid] for cid in CLAIMS} == {cid: res["claims"][cid]["verdict"] for cid in CLAIMS}
    assert r["pismc/body_acceleration/peak"] == res["inputs"]["metrics"]["fig5_1"]["pismc"]["body_acceleration"]["peak"]


def test_a_reading_that_raises_is_recorded_and_the_others_complete(monkeypatch):
    from qcar_lib.sim import design

    indices = mr.reading_order(2005)[:6].tolist()
    real = design.make_design
    bad = indices[2]

    def make_design(params, interp, **kw):  # what the engine (evaluate_chunk) and evaluate both call
        if mr.reading_index({k: getattr(interp, k) for k in mr.axes()}) == bad:
            raise RuntimeError("built to fail")
        return real(params, interp, **kw)

    monkeypatch.setattr(design, "make_design", make_design)
    rows = mv.run(indices=indices, local_workers=0)
    assert [r["index"] for r in rows] == indices
    assert rows[2]["error"] == "RuntimeError: built to fail"
    assert all(rows[2][c] == mr.FAILED for c in CLAIMS)
    assert all("built to fail" not in r["error"] for i, r in enumerate(rows) if i != 2)


def test_summary_fractions_add_up(in_process_rows):
    s = mv.summarize(in_process_rows)
    assert s["n_readings"] == N64
    assert s["n_failed"] == sum(bool(r["error"]) for r in in_process_rows)
    assert s["n_built"] + s["n_failed"] + s["n_task_failed"] == N64 and s["n_task_failed"] == 0
    assert s["n_built"] == sum(r["status"] == "built" for r in in_process_rows)
    for c in s["claims"].values():
        total = sum(v for k, v in c.items() if k.startswith("fraction_"))
        assert total == pytest.approx(1.0)  # over the built readings: the others are counted apart
        assert sum(c["counts"].values()) == N64


def test_parquet_round_trip(in_process_rows, tmp_path):
    path = mv.write_parquet(in_process_rows, tmp_path / "rows.parquet")
    assert _same(mv.read_parquet(path), in_process_rows)
    assert not list(tmp_path.glob(".*.tmp"))


# ------------------------------------------------------------------ analysis on hand-made rows


def _rows(rule):
    ax = {"k_sign": ("lqr", "as_printed"), "disturbance_estimate": ("observer", "exact", "none"),
          "t_end": (3.0, 5.0)}
    rows = []
    for k in ax["k_sign"]:
        for d in ax["disturbance_estimate"]:
            for t in ax["t_end"]:
                for rep in range(2):
                    r = {"k_sign": k, "disturbance_estimate": d, "t_end": t, "error": ""}
                    r["C1"] = "reproduced" if rule(r) else "not reproduced"
                    rows.append(r)
    return rows


def test_smallest_conditions_finds_the_pair_that_decides():
    rows = _rows(lambda r: r["k_sign"] == "as_printed" and r["disturbance_estimate"] == "none")
    got = mv.smallest_conditions(rows, "C1", min_support=2)
    assert got["conditions"] == {"k_sign": "as_printed", "disturbance_estimate": "none"}
    assert got["support"] == 4 and got["fraction"] == 1.0


def test_smallest_conditions_reports_none_when_no_conjunction_suffices():
    rows = _rows(lambda r: r["k_sign"] == "as_printed")
    for i, r in enumerate(rows):  # break every conjunction: one failure in each cell pair
        if r["k_sign"] == "as_printed" and i % 2 == 0:
            r["C1"] = "not reproduced"
    got = mv.smallest_conditions(rows, "C1", min_support=2)
    assert got["conditions"] is None


def test_influence_matches_a_hand_computed_anova():
    rows = _rows(lambda r: r["k_sign"] == "as_printed")
    got = mv.influence(rows, "C1", names=("k_sign", "disturbance_estimate", "t_end"))
    assert got == {"k_sign": 1.0, "disturbance_estimate": 0.0, "t_end": 0.0}
    # half of the as_printed rows fail too: k_sign explains (between SS / total SS) by hand
    rows = _rows(lambda r: r["k_sign"] == "as_printed" and r["t_end"] == 5.0)
    y = np.array([r["C1"] == "reproduced" for r in rows], float)  # 6 of 24 reproduced
    total = np.sum((y - y.mean()) ** 2)
    between_k = 12 * (0.5 - 0.25) ** 2 + 12 * (0.0 - 0.25) ** 2
    got = mv.influence(rows, "C1", names=("k_sign", "t_end"))
    assert got["k_sign"] == pytest.approx(between_k / total)
    assert got["t_end"] == pytest.approx(between_k / total)  # the same design by symmetry


# ------------------------------------------------------------------ Dask


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.integration  # mv.run(local_workers=2): a Dask LocalCluster
def test_local_cluster_gives_identical_rows(in_process_rows):
    before = {k: os.environ.get(k) for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    rows = mv.run(limit=N64, local_workers=2, chunk_size=4)
    diff = _differences(rows, in_process_rows)
    assert not diff, diff[:5]
    # the workers got one thread each through their environment; this process's is as it was
    # (a changed NUMBA_NUM_THREADS makes numba refuse the next parallel compile here)
    assert {k: os.environ.get(k) for k in before} == before


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_scheduler_and_workers_started_by_hand_give_identical_rows(in_process_rows, tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    bindir = Path(sys.executable).parent
    procs = [subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([str(bindir / "dask"), "worker", address, "--nthreads", "1",
                                           "--nworkers", "1", "--no-dashboard", "--local-directory", str(tmp_path)],
                                          env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:  # wait until both workers have joined
            try:
                with Client(address, timeout=5) as c:
                    if len(c.scheduler_info()["workers"]) >= 2:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail("scheduler and workers did not come up in 60 s")
            time.sleep(0.5)
        out = tmp_path / "rows.parquet"
        cli = subprocess.run([sys.executable, "-m", "qcar_lib.multiverse", "--scheduler", address,
                              "--limit", str(N64), "--chunk-size", "4", "--output", str(out), "--no-progress"],
                             capture_output=True, text=True, timeout=600, env=env)
        assert cli.returncode == 0, cli.stderr
        got = mv.read_parquet(out)
        diff = _differences(got, in_process_rows)
        assert not diff, (diff[:5], sorted({r["error"][:200] for r in got if r["error"]}))
        summary = out.with_name("rows.summary.json")
        assert summary.exists() and '"n_readings": 64' in summary.read_text()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_unreachable_scheduler_names_the_address(tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(mv.SchedulerUnreachable, match=address.replace(".", r"\.")):
        mv.run(limit=2, scheduler=address, timeout=2)
    cli = subprocess.run([sys.executable, "-m", "qcar_lib.multiverse", "--scheduler", address, "--limit", "2",
                          "--timeout", "2", "--output", str(tmp_path / "rows.parquet")], capture_output=True, text=True,
                         timeout=120)
    assert cli.returncode == 2 and address in cli.stderr


# ------------------------------------------------------------------ docs/multiverse.md


@pytest.mark.integration  # mv.run(local_workers=2): a Dask LocalCluster
def test_docs_multiverse_paragraph_is_what_a_fresh_run_says():
    """docs/multiverse.md's sentences are regenerated from the subset A3 runs (its parameters cell)."""
    from qcar_lib.studies.multiverse import figures as mf

    root = Path(__file__).resolve().parents[1]
    blocks = mf.doc_blocks_in((root / "docs" / "multiverse.md").read_text(encoding="utf-8"))
    assert "multiverse" in blocks, "docs/multiverse.md has no multiverse block"
    subset = mf.notebook_subset(root / "notebooks" / "A3_multiverse.ipynb")
    fresh = mf.readme_block(mv.run(**subset, local_workers=2))
    assert blocks["multiverse"] == fresh, f"docs/multiverse.md's multiverse block is stale; a fresh run says:\n{fresh}"


def test_sentences_change_when_the_rows_do(in_process_rows):
    """The paragraph is computed: other rows give other words (the page's test can fail)."""
    from qcar_lib.studies.multiverse import figures as mf

    flipped = [{**r, "C1": "reproduced"} if r["status"] == "built" else r for r in in_process_rows]
    assert mf.readme_block(flipped) != mf.readme_block(in_process_rows)


def test_all_claims_runs_the_refined_cases_and_the_default_leaves_them_not_testable():
    idx = [r for r in mr.reading_order(2005)[:40].tolist()]
    core = mv.run(indices=idx[:12], local_workers=0)
    built = [r for r in core if not r["error"]]
    assert built and all(r["C8"] == "not testable" and r["C9"] == "not testable" for r in built)
    full = mv.run(indices=[built[0]["index"]], local_workers=0, all_claims=True)[0]
    assert full["all_claims"] and full["C8"] != "not testable" and full["C9"] in ("reproduced", "not reproduced", "not testable")
    same = {k: v for k, v in full.items() if k not in ("C8", "C9", "all_claims")}
    assert same == {k: v for k, v in built[0].items() if k not in ("C8", "C9", "all_claims")}


def test_options_survive_pickling():
    """Dask ships task arguments and globals by pickle: an Option must come back whole."""
    import pickle

    from qcar_lib.model.options import OPTIONS

    for name, opt in OPTIONS.items():
        back = pickle.loads(pickle.dumps(opt))
        assert tuple(back) == tuple(opt) and back.literal == opt.literal and back.buildable == opt.buildable, name


# ------------------------------------------------------------------ issue 29 item 3: a lost worker


def _kill_a_busy_worker_once(address: str, stop, killed: list):
    """From another client: wait until a worker is processing a task, then kill its process (SIGKILL)."""
    import signal

    from distributed import Client

    with Client(address, timeout=30) as c:
        pids = c.run(os.getpid)  # worker address -> its process id
        while not stop.is_set():
            busy = [w for w, tasks in c.processing().items() if tasks and w in pids]
            if busy:
                pid = pids[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.05)


def _run_with_a_kill(limit: int, retries: int):
    """``mv.run`` on a 2-process LocalCluster (nannies restart a killed worker), one worker killed mid-run.

    The scheduler lets no task survive a worker's death (``allowed-failures`` 0), as a strict cluster
    does: a task that was running on the killed worker is ``KilledWorker`` at once.
    """
    import threading

    import dask
    from distributed import LocalCluster

    env = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                          env=env) as cluster:
            stop, killed = threading.Event(), []
            killer = threading.Thread(target=_kill_a_busy_worker_once, args=(cluster.scheduler_address, stop, killed))
            killer.start()
            try:
                try:
                    rows, raised = mv.run(limit=limit, scheduler=cluster.scheduler_address, chunk_size=2,
                                          retries=retries, timeout=30), None
                except mv.TasksFailed as exc:
                    rows, raised = exc.rows, exc
            finally:
                stop.set()
                killer.join(timeout=30)
    assert killed, "no worker was killed: the test did not test anything"
    return rows, raised


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_item03_killed_worker_rows_equal_clean_run(in_process_rows):
    """A worker killed during the run: its tasks are resubmitted, and every row equals the clean run's."""
    rows, raised = _run_with_a_kill(16, retries=3)
    assert raised is None, raised
    diff = _differences(rows, in_process_rows[:16])
    assert not diff, diff[:5]


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_item03_a_task_lost_after_every_retry_is_reported_apart_not_as_a_reading(in_process_rows):
    """Without retries the killed worker's readings are lost: an error, and rows apart from the unbuildable ones."""
    rows, raised = _run_with_a_kill(16, retries=0)
    assert isinstance(raised, mv.TasksFailed) and "lost to the cluster" in str(raised)
    lost = [r for r in rows if r["status"] == mr.TASK_FAILED]
    assert lost and raised.lost == len(lost) and all("KilledWorker" in r["error"] for r in lost)
    kept = [r for r in rows if r["status"] != mr.TASK_FAILED]
    same = {r["index"]: r for r in in_process_rows[:16]}
    assert not _differences(kept, [same[r["index"]] for r in kept])
    s = mv.summarize(rows)
    assert s["n_task_failed"] == len(lost)
    # the lost readings are not counted among those that cannot be built, nor among the built
    assert s["n_failed"] == sum(same[r["index"]]["status"] in ("failed", "unstable") for r in kept)
    assert s["n_built"] == sum(same[r["index"]]["status"] == "built" for r in kept)


def test_item03_the_command_exits_non_zero_when_readings_were_lost(monkeypatch, tmp_path, capsys):
    from qcar_lib import multiverse

    rows = mr.failed_rows([0, 1], "task failed after 3 retries: KilledWorker: built to fail", False)
    rows.insert(0, mr.evaluate(mr.reading_index({k: OPTIONS[k][1] for k in mr.axes()})))

    def lost(**kw):
        raise mv.TasksFailed("2 reading(s) lost to the cluster after 3 retries (KilledWorker)", rows, 2)

    monkeypatch.setattr(multiverse, "run", lost)
    out = tmp_path / "rows.parquet"
    assert multiverse.main(["--local-workers", "0", "--limit", "3", "--output", str(out), "--no-progress"]) == 3
    err = capsys.readouterr().err
    assert "lost to the cluster" in err and "1 built, 0 not built" in err
    assert [r["status"] for r in mv.read_parquet(out)] == ["built", mr.TASK_FAILED, mr.TASK_FAILED]
    import json

    s = json.loads(out.with_name("rows.summary.json").read_text())
    assert (s["n_task_failed"], s["n_failed"], s["n_built"]) == (2, 0, 1)


# ------------------------------------------------------------------ issue 29 items 7 and 17: the command's input


def _no_reading(monkeypatch):
    """Make any reading an error: the command must refuse its input before the first one."""
    from qcar_lib import multiverse

    def run(**kw):
        raise AssertionError(f"a reading was run with {kw}")

    monkeypatch.setattr(mv, "run", run)
    monkeypatch.setattr(multiverse, "run", run, raising=False)


@pytest.mark.parametrize("case", ["folder", "proc", "under_a_file", "device"])
def test_item07_bad_output_is_refused_before_the_first_reading(case, tmp_path, monkeypatch, capsys):
    _no_reading(monkeypatch)
    afile = tmp_path / "a_file.txt"
    afile.write_text("x")
    output = {"folder": str(tmp_path), "proc": "/proc/x.parquet", "under_a_file": str(afile / "x.parquet"),
              "device": os.devnull}[case]
    with pytest.raises(SystemExit) as ex:
        multiverse.main(["--local-workers", "0", "--limit", "2", "--output", output, "--no-progress"])
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert "--output" in err and repr(output) in err and "expected" in err
    assert afile.read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["a_file.txt"]


def test_item07_a_good_output_is_accepted_and_nothing_is_left_by_the_check(tmp_path):
    from qcar_lib.multiverse import check_output

    target = tmp_path / "new" / "deeper" / "rows.parquet"
    assert check_output(target) == target
    assert list(tmp_path.iterdir()) == []  # the check made no folder and left no probe


@pytest.mark.parametrize("value", ["nan", "-5", "0", "inf", "soon"])
def test_item17_timeout_nan_or_negative_is_refused_by_argparse(value, monkeypatch, capsys):
    _no_reading(monkeypatch)
    with pytest.raises(SystemExit) as ex:
        multiverse.main(["--timeout", value, "--limit", "2", "--output", os.devnull])
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert "--timeout" in err and repr(value) in err and "seconds > 0" in err


@pytest.mark.parametrize("value", [float("nan"), -5.0, 0, "10"])
def test_item17_run_refuses_a_bad_timeout_naming_it(value):
    with pytest.raises(ValueError, match="timeout"):
        mv.run(limit=2, scheduler="tcp://127.0.0.1:1", timeout=value)


# ------------------------------------------------------------------ issue 25 section 8: the counts


def test_values_unbuildable_by_construction_are_kept_out_and_listed():
    listed = mr.unbuildable_by_construction()
    assert [(u["option"], u["value"]) for u in listed] == [("observer_design_model", "A_star")]
    u = listed[0]
    assert "A_star" not in mr.axes()["observer_design_model"]
    assert u["reason"] == OPTIONS["observer_design_model"].literal_note and "Not buildable" in u["reason"]
    # the other axes as they are: one more level of observer_design_model adds one more copy of them
    assert u["readings_added"] == mr.n_readings() // len(mr.axes()["observer_design_model"])
    assert u["factorial_with"] == mr.n_readings() + u["readings_added"]


def test_the_kept_out_value_fails_in_every_combination_that_decides_the_observer():
    """The evidence for keeping A_star out: it fails wherever its observer is designed, and A builds there."""
    import itertools

    from qcar_lib.sim.design import make_design
    from qcar_lib.model.options import Interpretation

    ax = mr.axes()
    combos = list(itertools.product(*(ax[a] for a in mr.OBSERVER_AXES)))
    assert len(combos) > 100
    built_with_A = 0
    for k, combo in enumerate(combos):
        values = dict(zip(mr.OBSERVER_AXES, combo))
        with pytest.raises(ValueError):
            make_design(interp=Interpretation(**values, observer_design_model="A_star"))
        if k % 32 == 0:  # the control: the same readings with the sampled value build
            make_design(interp=Interpretation(**values, observer_design_model="A"))
            built_with_A += 1
    assert built_with_A == len(range(0, len(combos), 32))
    row = mr.evaluate_values({**mr.reading(0), "observer_design_model": "A_star"})
    assert row["status"] == "failed" and row["error"].startswith("ValueError")


def _hand_rows():
    rows = []
    for status, c1 in (("built", "reproduced"), ("built", "not reproduced"), ("failed", mr.FAILED),
                       ("unstable", mr.FAILED)):
        r = {"index": len(rows), "status": status, "error": "" if status == "built" else f"{status}: x"}
        r.update({cid: (c1 if cid == "C1" else ("not testable" if status == "built" else mr.FAILED)) for cid in CLAIMS})
        rows.append(r)
    return rows


def test_fractions_are_over_the_built_readings_everywhere(monkeypatch, tmp_path, capsys):
    import json

    from qcar_lib import multiverse

    rows = _hand_rows()
    s = mv.summarize(rows)
    assert (s["n_built"], s["n_failed"], s["n_unstable"]) == (2, 2, 1)
    assert s["claims"]["C1"]["fraction_reproduced"] == 0.5 and s["claims"]["C2"]["fraction_not_testable"] == 1.0
    monkeypatch.setattr(mv, "run", lambda **kw: rows)
    monkeypatch.setattr(multiverse, "run", lambda **kw: rows, raising=False)
    out = tmp_path / "rows.parquet"
    assert multiverse.main(["--local-workers", "0", "--limit", "4", "--output", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "C1: reproduced in 50.0% of the 2 built readings" in err
    # a claim judged in no built reading is said to be untestable, not "reproduced in 0.0%" (it read as a finding)
    assert "C2: not testable in any of the 2 built readings" in err and "C2: reproduced in" not in err, err
    summary = json.loads(out.with_name("rows.summary.json").read_text())
    assert summary["claims"]["C1"]["fraction_reproduced"] == 0.5
    from qcar_lib.studies.multiverse import figures as mf

    fig = mf.fraction_figure(s, "t")
    bars = [p.get_width() for p in fig.axes[0].patches]
    assert max(bars) == 1.0 and 0.5 in bars  # C2's not testable fills the built readings; C1 half reproduced
    assert "2 built readings" in fig.axes[0].get_xlabel()


#: a reading (Table 2.1 car) whose LQR loop is unstable (the printed K on the printed B): with t_end = 3 s the
#: divergence detector does not fire before the end, and it used to be judged (LQR peak body acceleration 89 m/s^2)
UNSTABLE_READING = {'k_sign': 'as_printed', 'disturbance_estimate': 'road_height', 'lqr_design_model': 'A_star',
                    'gain_source': 'printed', 'lqr_comparison_design': 'same_as_pismc', 'plant_road_input': 'road_rate',
                    'sensors': 'travel_and_body_displacement', 'observer_design_model': 'A',
                    'observer_gain_structure': 'all_outputs', 'fig51_road': 'rp1', 'b_matrix': 'as_printed',
                    'rp2_second_bump_delay': 0.25, 't_end': 3.0, 'observer_pole_scale': 2.0}


def test_an_unstable_loop_is_not_judged_but_recorded_with_its_eigenvalue():
    row = mr.evaluate(mr.reading_index(UNSTABLE_READING))
    assert all(row[c] == mr.FAILED for c in CLAIMS), {c: row[c] for c in CLAIMS}
    assert row["status"] == "unstable" and row["error"].startswith("unstable: loop 'lqr' has eigenvalue 4.487")
    assert math.isnan(row["lqr/body_acceleration/peak"])
    # the control: the same reading on the corrected B is stable and judged
    ok = mr.evaluate(mr.reading_index({**UNSTABLE_READING, "b_matrix": "corrected"}))
    assert ok["status"] == "built" and ok["error"] == "" and ok["C1"] != mr.FAILED


def test_loop_eigenvalues_see_the_boundary_layer_of_a_sliding_loop():
    """PISMC's loop is linearised with phi' = 1/delta: without that term its spectrum is another one."""
    from qcar_lib.sim.design import loop_for, make_design

    lp = loop_for(make_design(), "pismc")
    with_layer = mr.loop_eigenvalues(lp)
    without = np.linalg.eigvals(lp.M)
    assert lp.nonlinear and not np.allclose(np.sort_complex(with_layer), np.sort_complex(without))
    assert with_layer[0].real <= mr.UNSTABLE_REL_TOL * np.abs(with_layer).max()
    assert mr.unstable_loops(make_design()) == {}


# ------------------------------------------------------------------ issue 26: published modes


def test_parquet_and_every_writer_publish_an_ordinary_file_mode(tmp_path, monkeypatch):
    """Under umask 022 and 027 each writer's file gets 0666 less the umask (mkstemp alone gives 0600)."""
    from matplotlib.figure import Figure

    from qcar_lib.publish import outputs

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    for mask in (0o022, 0o027):
        old = os.umask(mask)
        try:
            fig = Figure(layout="constrained")
            fig.subplots().plot([0, 1])
            files = outputs.save_figure(fig, "A3", 99, "mode_check")
            files.append(outputs.write_results("mode_check", {"x": 1.0}))
            files.append(outputs.atomic_write_text(tmp_path / "results" / "mode_check.md", "# x\n"))
            files.append(mv.write_parquet([{"index": 0, "error": ""}], tmp_path / "results" / "mode_check.parquet"))
        finally:
            os.umask(old)
        assert {p.suffix for p in files} == {".png", ".svg", ".json", ".md", ".parquet"}
        for p in files:
            assert p.stat().st_mode & 0o777 == 0o666 & ~mask, (p.name, oct(p.stat().st_mode & 0o777), oct(mask))


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_every_published_file_of_a_notebook_run_has_the_mode_of_an_ordinary_file(tmp_path):
    """notebooks/A3_multiverse.ipynb run as make figures runs it (quick): every file it publishes is 0644."""
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "QCAR_OUTPUT_DIR": str(tmp_path), "QCAR_QUICK": "1"}
    r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", str(root / "notebooks" / "A3_multiverse.ipynb"),
                        str(tmp_path / "A3.ipynb")], env=env, capture_output=True, text=True, timeout=600,
                       preexec_fn=lambda: os.umask(0o022))
    assert r.returncode == 0, r.stderr[-3000:]
    published = [p for p in tmp_path.rglob("*") if p.is_file() and not any(
        part.startswith(".") for part in p.relative_to(tmp_path).parts) and "timings" not in p.parts]
    assert {".json", ".png", ".svg", ".parquet", ".ipynb"} <= {p.suffix for p in published}
    bad = {str(p.relative_to(tmp_path)): oct(p.stat().st_mode & 0o777) for p in published
           if p.stat().st_mode & 0o777 != 0o644}
    assert not bad, bad


# ------------------------------------------------------------------ the command's names


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_the_multiverse_command_has_one_behaviour_under_each_name():
    bindir = Path(sys.executable).parent
    runs = [[sys.executable, "-m", "qcar_lib.multiverse", "--help"],
            [str(bindir / "qcar-multiverse"), "--help"]]  # pyproject's [project.scripts], installed by make venv
    outs = [subprocess.run(cmd, capture_output=True, text=True, timeout=120) for cmd in runs]
    assert all(o.returncode == 0 for o in outs), [o.stderr[-500:] for o in outs]
    assert len({o.stdout for o in outs}) == 1 and "--retries" in outs[0].stdout
    import tomllib

    scripts = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["qcar-multiverse"] == "qcar_lib.multiverse:main"


# ------------------------------------------------------------------ docs/multiverse.md


def test_docs_space_block_is_what_the_code_says_and_would_see_a_change(monkeypatch):
    from qcar_lib.studies.multiverse import figures as mf

    root = Path(__file__).resolve().parents[1]
    blocks = mf.doc_blocks_in((root / "docs" / "multiverse.md").read_text(encoding="utf-8"))
    assert blocks.get("multiverse-space") == mf.space_block(), "docs/multiverse.md's space block is stale"
    # a fourth observer pole scale changes the numbers the docs quote
    monkeypatch.setitem(mr.NUMERIC_LEVELS, "observer_pole_scale", (2.0, 4.0, 6.0, 8.0, 10.0))
    assert mf.space_block() != blocks["multiverse-space"]


# ------------------------------------------------------------------ issue 28: runs that survive


class _Killed(BaseException):
    """Stands for the process dying (not an Exception: nothing in the run may catch it)."""


def _killed_after(monkeypatch, n_chunks: int) -> list:
    """Make the in-process run die when it starts its chunk number ``n_chunks``; returns the readings run."""
    real, ran = mv.evaluate_chunk, []

    def chunk(indices, params=None, all_claims=False):
        if len(ran) >= n_chunks:
            raise _Killed(f"killed before chunk {n_chunks}")
        ran.append(list(indices))
        return real(indices, params, all_claims)

    monkeypatch.setattr(mv, "evaluate_chunk", chunk)
    return ran


L12 = 12


@pytest.fixture(scope="module")
def clean_rows_12():
    return mv.run(limit=L12, local_workers=0)


def test_resume_after_a_kill_ends_with_exactly_the_rows_of_a_clean_run(monkeypatch, tmp_path, clean_rows_12):
    parts = tmp_path / "rows.parts"
    first = _killed_after(monkeypatch, 3)
    with pytest.raises(_Killed):
        mv.run(limit=L12, local_workers=0, chunk_size=2, dataset=parts)
    assert len(list(parts.glob("part-*.parquet"))) == 3  # each finished chunk is on disk at once
    monkeypatch.undo()
    again = _killed_after(monkeypatch, 99)
    rows = mv.run(limit=L12, local_workers=0, chunk_size=2, dataset=parts, resume=True)
    assert _differences(rows, clean_rows_12) == []
    done_first = {i for ch in first for i in ch}
    assert {i for ch in again for i in ch} == {r["index"] for r in clean_rows_12} - done_first  # only what was left
    import pyarrow.dataset as ds

    assert sorted(ds.dataset(parts, format="parquet").to_table().column("index").to_pylist()) == \
        sorted(r["index"] for r in clean_rows_12)  # the folder is one dataset of every row, once


def test_resume_runs_again_a_half_written_part_and_removes_the_writers_temporary(monkeypatch, tmp_path, clean_rows_12):
    import pyarrow.parquet as pq

    parts = tmp_path / "rows.parts"
    _killed_after(monkeypatch, 3)
    with pytest.raises(_Killed):
        mv.run(limit=L12, local_workers=0, chunk_size=3, dataset=parts)
    monkeypatch.undo()
    on_disk = {i for f in parts.glob("part-*.parquet") for i in pq.read_table(f).column("index").to_pylist()}
    cut = sorted(parts.glob("part-*.parquet"))[1]
    in_cut = set(pq.read_table(cut).column("index").to_pylist())
    data = cut.read_bytes()
    cut.write_bytes(data[: len(data) // 2])  # a part cut short (a full disk, a copy stopped half-way)
    (parts / f".{cut.name}.x1y2.tmp").write_bytes(data[:100])  # the writer's file of a process killed mid-write
    again = _killed_after(monkeypatch, 99)
    rows = mv.run(limit=L12, local_workers=0, chunk_size=3, dataset=parts, resume=True)
    assert _differences(rows, clean_rows_12) == []
    # the cut part's readings ran again, with the chunk never run, and nothing else
    assert len(on_disk) == 9  # three chunks of three ran before the kill
    assert {i for ch in again for i in ch} == in_cut | ({r["index"] for r in clean_rows_12} - on_disk)
    assert (parts / ("_broken-" + cut.name)).exists() and not list(parts.glob(".*.tmp"))


def test_resume_refuses_a_dataset_of_another_run_naming_what_differs(tmp_path):
    from qcar_lib.studies.multiverse import store

    parts = tmp_path / "rows.parts"
    mv.run(indices=[0, 1], local_workers=0, dataset=parts)
    held = sorted(p.stat().st_mtime_ns for p in parts.glob("part-*.parquet"))
    for kwargs, named in (({"indices": [0, 2]}, "indices_sha256"), ({"indices": [0, 1], "all_claims": True}, "all_claims"),
                          ({"indices": [0, 1], "params": {"mb": 300.0}}, "params"),
                          ({"limit": 2, "seed": 7}, "seed")):
        with pytest.raises(store.ForeignDataset, match=named):
            mv.run(local_workers=0, dataset=parts, resume=True, **kwargs)
    with pytest.raises(store.DatasetExists, match="--resume"):  # without --resume nothing is overwritten
        mv.run(indices=[0, 1], local_workers=0, dataset=parts)
    assert sorted(p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")) == held


def test_the_command_refuses_resume_of_a_foreign_dataset_by_name(tmp_path, capsys):
    out = tmp_path / "rows.parquet"
    assert multiverse.main(["--limit", "2", "--local-workers", "0", "--output", str(out), "--quiet"]) == 0
    assert multiverse.main(["--limit", "3", "--local-workers", "0", "--output", str(out), "--quiet", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "--resume" in err and "limit: 2 there, 3 here" in err
    assert multiverse.main(["--limit", "2", "--local-workers", "0", "--output", str(out), "--quiet"]) == 2
    assert "--restart" in capsys.readouterr().err
    assert multiverse.main(["--limit", "2", "--local-workers", "0", "--output", str(out), "--quiet", "--restart"]) == 0
    assert len(mv.read_parquet(out)) == 2


def test_full_and_limit_together_are_refused_by_name(monkeypatch, capsys):
    _no_reading(monkeypatch)
    with pytest.raises(SystemExit) as e:
        multiverse.main(["--full", "--limit", "10", "--local-workers", "0"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--full" in err and "--limit" in err


def test_full_runs_the_whole_buildable_factorial(monkeypatch, tmp_path):
    seen = {}

    def run(**kw):
        seen.update(kw)
        return _hand_rows()

    monkeypatch.setattr(multiverse, "run", run)
    assert multiverse.main(["--full", "--local-workers", "0", "--output", str(tmp_path / "r.parquet"), "--quiet"]) == 0
    assert seen["limit"] is None and seen["dataset"] == tmp_path / "r.parts"
    import json

    s = json.loads((tmp_path / "r.summary.json").read_text())
    assert s["full"] is True and s["n_left_out_by_construction"] == sum(
        u["readings_added"] for u in mr.unbuildable_by_construction())


@pytest.mark.parametrize("address", ["garbage", "tcp://", "localhost", "127.0.0.1:99999", "http://127.0.0.1:8786",
                                     "tcp://host:port", " 127.0.0.1:8786"])
def test_scheduler_garbage_is_refused_by_name_before_anything_runs(address, monkeypatch, tmp_path, capsys):
    _no_reading(monkeypatch)
    with pytest.raises(SystemExit) as e:
        multiverse.main(["--scheduler", address, "--limit", "2", "--output", str(tmp_path / "r.parquet")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--scheduler" in err and repr(address) in err and "host:port" in err
    monkeypatch.undo()
    with pytest.raises(ValueError, match="scheduler = "):
        mv.run(limit=2, scheduler=address)
    assert not (tmp_path / "r.parts").exists()


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "127.0.0.1:8786", "tcp://node-7.example.org:8786",
                                     "[::1]:8786", "tcp://[fe80::1]:1"])
def test_a_scheduler_address_is_accepted(address):
    assert mv.check_scheduler(address) == address


class _Tty:
    def __init__(self, tty: bool):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_shows_done_total_rate_and_time_left_on_a_terminal():
    import re

    out = _Tty(True)
    bar = mv._Bar(200, True, stream=out, every=0.0)
    bar.t0 -= 10.0  # 10 s in
    bar.update(50)
    last = out.text.split("\r")[-1]
    assert "50/200 readings" in last
    rate = float(re.search(r"([\d.]+) readings/s", last).group(1))
    assert 4.9 < rate < 5.1  # 50 readings in 10 s
    assert "about 0:30 left" in last  # 150 more at 5/s
    bar.update(150)
    assert out.text.endswith("\n") and "200/200" in out.text


@pytest.mark.parametrize("tty,enabled", [(False, True), (True, False)])
def test_progress_bar_is_off_when_not_a_terminal_or_quiet(tty, enabled):
    out = _Tty(tty)
    bar = mv._Bar(10, enabled, stream=out, every=0.0)
    bar.update(5)
    bar.update(5)
    assert out.text == ""


def test_the_command_draws_the_bar_on_a_terminal_and_not_with_quiet(monkeypatch, tmp_path):
    import re

    for quiet in (False, True):
        out = _Tty(True)
        monkeypatch.setattr(sys, "stderr", out)
        args = ["--limit", "2", "--local-workers", "0", "--output", str(tmp_path / f"r{quiet}.parquet")]
        assert multiverse.main(args + (["--quiet"] if quiet else [])) == 0
        drawn = re.findall(r"\r\[[# ]{30}\] \d+/2 readings, [\d.]+ readings/s, \S+ elapsed, about \S+ left", out.text)
        assert bool(drawn) is (not quiet), out.text[:1000]


def test_summary_counts_ran_built_failed_unstable_task_failed_and_left_out():
    rows = _hand_rows() + mr.failed_rows([5, 6, 7], "task failed after 3 retries: KilledWorker: x", False)
    s = mv.summarize(rows)
    left = sum(u["readings_added"] for u in mr.unbuildable_by_construction())
    assert left > 0
    assert (s["n_readings"], s["n_built"], s["n_failed"], s["n_unstable"], s["n_task_failed"],
            s["n_left_out_by_construction"]) == (7, 2, 2, 1, 3, left)
    assert multiverse.summary_line(s) == (f"7 ran: 2 built, 2 not built (1 of them unstable), 3 lost to the cluster; "
                                          f"{left:,} left out by construction")


def test_default_chunk_size_amortises_the_task_and_balances_the_workers():
    assert mv.default_chunk_size(mr.n_readings(), 2) == mv.CHUNK_MAX
    assert mv.default_chunk_size(40, 2) == 5  # 8 tasks: 4 per worker
    assert mv.default_chunk_size(3, 8) == 1


def _parts_when_killed(proc, parts: Path, at_least: int, limit_s: float = 240.0) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s and proc.poll() is None:
        n = len(list(parts.glob("part-*.parquet")))
        if n >= at_least:
            return n
        time.sleep(0.02)
    raise AssertionError(f"the run ended or stalled before {at_least} part files (exit {proc.poll()})")


@pytest.mark.integration  # the command in a subprocess, killed; a LocalCluster
@pytest.mark.parametrize("workers", ["0", "2"])
def test_command_killed_with_sigkill_resumes_to_the_rows_of_a_clean_run(workers, tmp_path):
    import signal

    limit, out = 48, tmp_path / "rows.parquet"
    parts = multiverse.dataset_folder(out)
    cmd = [sys.executable, "-m", "qcar_lib.multiverse", "--limit", str(limit), "--local-workers", workers,
           "--chunk-size", "2", "--output", str(out), "--quiet"]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        n = _parts_when_killed(proc, parts, 3)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the whole process group: the command and its workers
        except ProcessLookupError:
            pass
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL and not out.exists()
    assert n < limit // 2  # killed mid-run
    r = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert _differences(mv.read_parquet(out), mv.run(limit=limit, local_workers=0)) == []


def test_docs_cluster_block_is_the_committed_measurement():
    from qcar_lib.studies.multiverse import cluster, figures as mf

    root = Path(__file__).resolve().parents[1]
    blocks = mf.doc_blocks_in((root / "docs" / "multiverse.md").read_text(encoding="utf-8"))
    assert blocks.get("multiverse-cluster") == cluster.committed_block(root).strip(), \
        "docs/multiverse.md's cluster block is stale: make docs"


def test_cluster_block_shows_the_measured_numbers_and_moves_with_them():
    import copy
    import json

    from qcar_lib.studies.multiverse import cluster

    root = Path(__file__).resolve().parents[1]
    data = json.loads((root / cluster.MEASURED).read_text(encoding="utf-8"))
    text = cluster.cluster_markdown(data)
    for r in data["runs"]:
        assert f"| {r['run']} | {r['workers']} | {r['seconds']:.1f} | {r['readings_per_s']:.1f} |" in text
        assert abs(r["efficiency"] - r["speedup"] / r["workers"]) < 1e-12
    assert f"{1e3 * data['task_overhead_s']:.1f} ms" in text
    slower = copy.deepcopy(data)
    slower["runs"][-1]["seconds"] *= 2
    assert cluster.cluster_markdown(slower) != text


def test_resume_does_not_take_a_part_file_of_another_run(tmp_path):
    import shutil

    ours, theirs = tmp_path / "ours.parts", tmp_path / "theirs.parts"
    clean = mv.run(indices=[0, 1], local_workers=0, chunk_size=2, dataset=ours)
    mv.run(indices=[0, 1], local_workers=0, chunk_size=2, dataset=theirs, params={"mb": 330.0})
    shutil.copy(theirs / "part-000000.parquet", ours / "part-000007.parquet")  # same readings, another car
    rows = mv.run(indices=[0, 1], local_workers=0, chunk_size=2, dataset=ours, resume=True)
    assert _differences(rows, clean) == []
    assert (ours / "_broken-part-000007.parquet").exists()


def test_chunks_keep_design_groups_together_and_rows_stay_in_the_order(monkeypatch):
    """A run chunks its readings by design (the engine's visit order), and gives the rows back in its own order."""
    a, b = mr.reading(11), mr.reading(5 * 4096 + 3)
    assert any(a[k] != b[k] for k in a if k not in mr.DESIGN_FREE)  # two designs
    group = lambda r: [mr.reading_index({**r, "t_end": t, "fig51_road": f}) for t in (3.0, 10.0) for f in ("rp1", "rp2")]
    wanted = [x for pair in zip(group(a), group(b)) for x in pair]  # the two designs interleaved
    seen = []
    monkeypatch.setattr(mv, "evaluate_chunk", lambda ch, params=None, all_claims=False:
                        (seen.append(list(ch)), [{"index": int(i)} for i in ch])[1])
    rows = mv.run(indices=wanted, local_workers=0, chunk_size=4)
    assert [r["index"] for r in rows] == wanted
    assert sorted(map(sorted, seen)) == sorted([sorted(group(a)), sorted(group(b))])


