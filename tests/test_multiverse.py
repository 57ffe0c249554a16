"""The multiverse of readings (qcar_lib.appendix_a3): enumeration, order, Dask execution, analysis.

The execution tests run the same 64 readings in-process, on a 2-worker
LocalCluster and on a scheduler and two workers started as separate processes on
127.0.0.1 (the way a cluster is used), and require identical rows.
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

from qcar_lib import appendix_a3 as mv
from qcar_lib import appendix_a3_readings as mr
from qcar_lib.claims import CLAIMS
from qcar_lib.options import OPTIONS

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
    for name, (choices, _, _) in OPTIONS.items():
        if choices is not None:
            assert ax[name] == tuple(choices)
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
    from qcar_lib import chapter5
    from qcar_lib.options import Interpretation

    ok = [r for r in in_process_rows if not r["error"]]
    assert ok, "at least one of the 64 readings must build"
    r = ok[0]
    res = chapter5.compute(interp=Interpretation(**mr.reading(r["index"])), include_rho=False, include_chattering=False)
    assert {cid: r[cid] for cid in CLAIMS} == {cid: res["claims"][cid]["verdict"] for cid in CLAIMS}
    assert r["pismc/body_acceleration/peak"] == res["inputs"]["metrics"]["fig5_1"]["pismc"]["body_acceleration"]["peak"]


def test_a_reading_that_raises_is_recorded_and_the_others_complete(monkeypatch):
    from qcar_lib import chapter5

    indices = mr.reading_order(2005)[:6].tolist()
    real = chapter5.compute
    bad = indices[2]

    def compute(params, interp, **kw):
        if mr.reading_index({k: getattr(interp, k) for k in mr.axes()}) == bad:
            raise RuntimeError("built to fail")
        return real(params, interp, **kw)

    monkeypatch.setattr(chapter5, "compute", compute)
    rows = mv.run(indices=indices, local_workers=0)
    assert [r["index"] for r in rows] == indices
    assert rows[2]["error"] == "RuntimeError: built to fail"
    assert all(rows[2][c] == mr.FAILED for c in CLAIMS)
    assert all("built to fail" not in r["error"] for i, r in enumerate(rows) if i != 2)


def test_summary_fractions_add_up(in_process_rows):
    s = mv.summarize(in_process_rows)
    assert s["n_readings"] == N64
    assert s["n_failed"] == sum(bool(r["error"]) for r in in_process_rows)
    for c in s["claims"].values():
        total = sum(v for k, v in c.items() if k.startswith("fraction_") and not k.endswith("_of_built"))
        assert total == pytest.approx(1.0)
        built = sum(v for k, v in c.items() if k.endswith("_of_built"))
        assert built == pytest.approx(1.0)  # the failed readings are left out of these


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


def test_local_cluster_gives_identical_rows(in_process_rows):
    before = {k: os.environ.get(k) for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    rows = mv.run(limit=N64, local_workers=2, chunk_size=4)
    diff = _differences(rows, in_process_rows)
    assert not diff, diff[:5]
    # the workers got one thread each through their environment; this process's is as it was
    # (a changed NUMBA_NUM_THREADS makes numba refuse the next parallel compile here)
    assert {k: os.environ.get(k) for k in before} == before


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
        cli = subprocess.run([sys.executable, "-m", "qcar_lib.appendix_a3", "--scheduler", address,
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


def test_unreachable_scheduler_names_the_address():
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(mv.SchedulerUnreachable, match=address.replace(".", r"\.")):
        mv.run(limit=2, scheduler=address, timeout=2)
    cli = subprocess.run([sys.executable, "-m", "qcar_lib.appendix_a3", "--scheduler", address, "--limit", "2",
                          "--timeout", "2", "--output", os.devnull], capture_output=True, text=True, timeout=120)
    assert cli.returncode == 2 and address in cli.stderr


# ------------------------------------------------------------------ docs/multiverse.md


def test_readme_multiverse_paragraph_is_what_a_fresh_run_says():
    """docs/multiverse.md's sentences (moved from the README, issue 26) are regenerated from the subset A3 runs."""
    import re

    from qcar_lib import appendix_a3_figures as mf

    root = Path(__file__).resolve().parents[1]
    m = re.search(r"<!-- multiverse:start -->\n(.*?)\n<!-- multiverse:end -->", (root / "docs" / "multiverse.md").read_text(), re.S)
    assert m, "docs/multiverse.md has no multiverse block"
    subset = mf.notebook_subset(root / "notebooks" / "A3_multiverse.ipynb")
    fresh = mf.readme_block(mv.run(**subset, local_workers=2))
    assert m.group(1).strip() == fresh, f"docs/multiverse.md's multiverse block is stale; a fresh run says:\n{fresh}"


def test_sentences_change_when_the_rows_do(in_process_rows):
    """The paragraph is computed: other rows give other words (the page's test can fail)."""
    from qcar_lib import appendix_a3_figures as mf

    flipped = [{**r, "C1": "reproduced"} if not r["error"] else r for r in in_process_rows]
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

    from qcar_lib.options import OPTIONS

    for name, opt in OPTIONS.items():
        back = pickle.loads(pickle.dumps(opt))
        assert tuple(back) == tuple(opt) and back.literal == opt.literal and back.buildable == opt.buildable, name
