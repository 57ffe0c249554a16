"""The multiverse's fast engine (evaluate_chunk, qcar_lib.studies.multiverse.readings.evaluate_rows) against the per-reading reference.

Issue 28's contract: ``evaluate_chunk(indices, params, all_claims)`` returns, for every index,
exactly the row of ``evaluate(index, params, all_claims)`` (the reference, one reading through
Chapter 5's ``compute``): same keys in the same order, strings identical, floats equal to
1e-12 relative. The sample is fixed: the first 300 readings of the seeded order (built, failed
and unstable ones), plus whole sibling groups (readings that differ only in ``k_sign`` and
``disturbance_estimate``, whose passive and LQR runs the engine shares) and design groups (readings
that differ only in the options a design does not read, ``DESIGN_FREE``: they share the design, its
loops and every run whose loop, road and span are equal), visited shuffled.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qcar_lib.studies.multiverse import readings as mr

REL = 1e-12


def _per():
    ax = mr.axes()
    return mr.n_readings() // math.prod(len(ax[s]) for s in mr.STRATA)


def _siblings(index: int) -> list[int]:
    per = _per()
    return [s * per + index % per for s in range(mr.n_readings() // per)]


def _differences(a: list[dict], b: list[dict]) -> list[str]:
    """Where two lists of rows differ: keys and their order, strings exactly, floats beyond 1e-12 relative."""
    if len(a) != len(b):
        return [f"{len(a)} rows against {len(b)}"]
    out = []
    for ra, rb in zip(a, b):
        if list(ra) != list(rb):
            out.append(f"reading {ra.get('index')}: columns {list(ra)} against {list(rb)}")
            continue
        for k in ra:
            x, y = ra[k], rb[k]
            if type(x) is not type(y):
                out.append(f"reading {ra['index']}, {k}: type {type(x).__name__} against {type(y).__name__}")
            elif isinstance(x, float):
                if not ((math.isnan(x) and math.isnan(y)) or abs(x - y) <= REL * max(abs(x), abs(y))):
                    out.append(f"reading {ra['index']}, {k}: {x!r} against {y!r}")
            elif x != y:
                out.append(f"reading {ra['index']}, {k}: {x!r:.120} against {y!r:.120}")
    return out


def _design_group(index: int, fig=None, delays=None) -> list[int]:
    """The readings of ``index``'s design under each span, Fig 5.1 road and RP2 delay (its disturbance reading kept)."""
    ax = mr.axes()
    r = mr.reading(index)
    return [mr.reading_index({**r, "t_end": te, "fig51_road": f, "rp2_second_bump_delay": d})
            for te in ax["t_end"] for f in (fig or ax["fig51_road"]) for d in (delays or ax["rp2_second_bump_delay"])]


def _sample() -> list[int]:
    head = mr.reading_order(2005)[:300].tolist()
    ref = {i: mr.evaluate(i) for i in head[:12]}
    built = [i for i in head[:12] if ref[i]["status"] == "built"][:3]
    extra = [j for i in built for j in _siblings(i) if j not in head]
    extra += [j for i in built[:2] for j in _design_group(i) if j not in head and j not in extra]
    sample = head + extra
    np.random.default_rng(28).shuffle(sample)  # the engine regroups; the rows must come back in this order
    return sample


@pytest.fixture(scope="module")
def sample():
    return _sample()


@pytest.fixture(scope="module")
def reference(sample):
    return [mr.evaluate(i) for i in sample]


def test_the_sample_holds_built_failed_and_unstable_readings_and_whole_sibling_groups(sample, reference):
    assert len(sample) >= 300
    statuses = {r["status"] for r in reference}
    assert {"built", "failed", "unstable"} <= statuses, statuses
    groups = {}
    for i in sample:
        groups.setdefault(mr.sibling_key(i, _per()), set()).add(i)
    assert sum(len(g) == 10 for g in groups.values()) >= 3
    designs = {}
    for i in sample:
        r = mr.reading(i)
        designs.setdefault(tuple(v for k, v in r.items() if k not in mr.DESIGN_FREE), set()).add(i)
    assert sum(len(g) >= 24 for g in designs.values()) >= 2  # whole design groups: 3 spans x 2 roads x 4 delays


def test_evaluate_chunk_gives_exactly_the_rows_of_evaluate_on_the_fixed_sample(sample, reference):
    mr.clear_memos()
    rows = mr.evaluate_chunk(sample)
    assert [r["index"] for r in rows] == sample
    assert _differences(rows, reference) == []


def test_evaluate_chunk_gives_exactly_the_rows_of_evaluate_with_all_claims():
    head = mr.reading_order(2005)[:14].tolist()
    built = next(i for i in head if mr.evaluate(i)["status"] == "built")
    sample = head + [j for j in _siblings(built)[:4] if j not in head]
    sample += [j for j in _design_group(built, fig=("rp1",), delays=(0.25, 2.0)) if j not in sample][:4]
    reference = [mr.evaluate(i, all_claims=True) for i in sample]
    assert {"built", "failed"} <= {r["status"] for r in reference}
    assert any(r["C8"] not in (mr.FAILED, "not testable") for r in reference)  # the rho cases really ran
    assert _differences(mr.evaluate_chunk(sample, all_claims=True), reference) == []


def test_evaluate_chunk_gives_the_rows_of_evaluate_under_other_vehicle_parameters():
    params = {"ms": 320.0}
    head = mr.reading_order(2005)[:8].tolist()
    reference = [mr.evaluate(i, params) for i in head]
    assert _differences(mr.evaluate_chunk(head, params), reference) == []


def _first_built() -> int:
    head = mr.reading_order(2005)[:12].tolist()
    return next(i for i in head if mr.evaluate(i)["status"] == "built")


def test_a_design_group_runs_each_loop_once_per_road_span_and_kind_of_run(monkeypatch):
    """Readings of one design (spans x Fig 5.1 roads x two RP2 delays) share every run whose inputs are equal
    (a stored run serves a reading that needs only its metrics)."""
    from qcar_lib.sim import simulate as sim

    group = _design_group(_first_built(), delays=(0.25, 2.0))  # 3 spans x 2 roads x 2 delays = 12 readings
    labels, off = [], []
    real_batch, real_one = sim.simulate_batch, sim.simulate

    def counting(loops, roads, **kw):
        labels.append(loops.label)
        return real_batch(loops, roads, **kw)

    def counting_one(loop, road, **kw):
        off.append(loop.label)
        return real_one(loop, road, **kw)

    monkeypatch.setattr(sim, "simulate_batch", counting)
    monkeypatch.setattr(sim, "simulate", counting_one)
    mr.clear_memos()
    rows = mr.evaluate_chunk(group)
    assert {r["status"] for r in rows} == {"built"}
    # per span: passive on RP1 once and on RP2 once per delay (metrics only); LQR and PISMC the same, stored on
    # the Fig 5.1 road (RP2's stored runs serve the RP1 readings' metrics), plus RP1 once metrics only (for the
    # RP2 readings, visited first)
    assert sorted(labels) == sorted((["passive"] * 3 + ["lqr", "pismc"] * 4) * 3)
    # PISMC off the surface on the Fig 5.1 road: RP1 once per span, RP2 once per span and delay
    assert off == ["pismc"] * 3 * (1 + 2)


def test_the_engine_makes_one_design_per_design_group(monkeypatch):
    from qcar_lib.sim import design as design_mod

    group = _design_group(_first_built(), delays=(0.25, 2.0))
    calls = []
    real = design_mod.make_design
    monkeypatch.setattr(design_mod, "make_design", lambda *a, **k: calls.append(1) or real(*a, **k))
    mr.clear_memos()
    mr.evaluate_chunk(group)
    assert len(calls) == 1


def test_the_run_key_changes_with_one_ulp_of_any_loop_matrix_or_a_road():
    from qcar_lib.sim.design import loop_for, make_design, thesis_roads

    d = make_design()
    lp = loop_for(d, "lqr")
    roads = [thesis_roads(d.interp)["RP1"]]
    key = mr._run_key(lp, roads, 5.0, 1e-3)
    assert mr._run_key(loop_for(d, "lqr"), [thesis_roads(d.interp)["RP1"]], 5.0, 1e-3) == key
    for name in ("M", "N", "Yz", "Yhat_z", "Fz"):
        a = np.array(getattr(lp, name), dtype=float)
        a.flat[0] = np.nextafter(a.flat[0], np.inf)
        import dataclasses
        assert mr._run_key(dataclasses.replace(lp, **{name: a}), roads, 5.0, 1e-3) != key, name
    assert mr._run_key(lp, [thesis_roads(d.interp)["RP2"]], 5.0, 1e-3) != key
    assert mr._run_key(lp, roads, 3.0, 1e-3) != key


def test_the_contract_test_sees_a_run_shared_between_readings_that_do_not_share_it(monkeypatch):
    """A control: an engine that shares the runs of different loops is caught."""
    head = mr.reading_order(2005)[:40].tolist()
    reference = [mr.evaluate(i) for i in head]
    mr.clear_memos()
    monkeypatch.setattr(mr, "_run_key", lambda loop, roads, t_end, dt, loop_key=None: (loop.label,))  # the loop ignored
    assert _differences(mr.evaluate_chunk(head), reference) != []


def test_the_contract_test_sees_a_design_shared_between_readings_that_do_not_share_it(monkeypatch):
    """A control: a design key that leaves out an option the design reads (``k_sign``) is caught."""
    head = mr.reading_order(2005)[:40].tolist()
    sample = head + [j for i in head[:6] for j in _siblings(i)]
    reference = [mr.evaluate(i) for i in sample]
    mr.clear_memos()
    monkeypatch.setattr(mr, "DESIGN_FREE", mr.DESIGN_FREE + ("k_sign",))
    try:
        assert _differences(mr.evaluate_chunk(sample), reference) != []
    finally:
        mr.clear_memos()


def test_a_reading_whose_run_raises_gets_the_reference_row(monkeypatch):
    """A run that raises in the engine (its batch differs from the reference's) falls back to the reference."""
    i = _first_built()
    from qcar_lib.sim import simulate as sim

    def boom(*a, **k):
        raise sim.SimulationDiverged(0.5, np.zeros(3), "closed loop 'x' diverged (a test)")

    mr.clear_memos()
    monkeypatch.setattr(mr, "evaluate_values", lambda values, params, all_claims, index: {"index": index, "ref": 1})
    monkeypatch.setattr(sim, "simulate_batch", boom)
    assert mr.evaluate_chunk([i]) == [{"index": i, "ref": 1}]


def test_evaluate_chunk_pins_blas_to_one_thread(monkeypatch):
    from qcar_lib.studies import explorer

    calls = []
    monkeypatch.setattr(explorer, "limit_blas_threads", lambda n=1: calls.append(n) or n)
    assert mr.evaluate_chunk([]) == []
    assert calls == [1]


def test_the_place_memo_holds_every_placement_of_the_factorial():
    from qcar_lib.sim import observer

    # the factorial's distinct placement inputs (issue 28: 768, replayed in the seeded order); the
    # observer's inputs are decided by OBSERVER_AXES and the gain structure: their product bounds them
    ax = mr.axes()
    bound = math.prod(len(ax[a]) for a in mr.OBSERVER_AXES + ("observer_gain_structure",))
    assert bound <= observer.PLACE_MEMO_SIZE, (bound, observer.PLACE_MEMO_SIZE)


# ------------------------------------------------------------------ the measurements and their docs blocks

def _root():
    from pathlib import Path

    return Path(__file__).resolve().parents[1]


def test_docs_blocks_of_the_measurements_are_the_files_rendered():
    import re

    from qcar_lib.studies.multiverse import measured

    text = (_root() / "docs" / "multiverse.md").read_text(encoding="utf-8")
    blocks = measured.docs_blocks(_root())
    assert set(blocks) == {"multiverse-rate", "multiverse-full"}
    for name, body in blocks.items():
        m = re.search(rf"<!-- {name}:start -->\n(.*?)\n<!-- {name}:end -->", text, re.S)
        assert m and m.group(1) == body, f"docs/multiverse.md's {name} block is stale (make docs)"


def test_a_changed_measurement_changes_its_block():
    import json

    from qcar_lib.studies.multiverse import measured

    full = json.loads((_root() / measured.FULL_FILE).read_text(encoding="utf-8"))
    rate = json.loads((_root() / measured.RATE_FILE).read_text(encoding="utf-8"))
    key = next(iter(full))
    changed = {**full, key: {**full[key], "wall_time_s": full[key]["wall_time_s"] * 2}}
    assert measured.full_run_markdown(changed) != measured.full_run_markdown(full)
    slower = {**rate, "engine": {**rate["engine"], "readings_per_s": rate["engine"]["readings_per_s"] / 2}}
    assert measured.rate_markdown(slower) != measured.rate_markdown(rate)


def test_the_full_run_record_adds_up():
    import json

    from qcar_lib.studies.multiverse import measured

    for e in json.loads((_root() / measured.FULL_FILE).read_text(encoding="utf-8")).values():
        assert e["readings_total"] == mr.n_readings()
        assert sum(e["statuses"].values()) == e["readings_done"] <= e["readings_total"]
        assert e["complete"] == (e["readings_done"] == e["readings_total"])
        for c in e["verdicts_over_built"].values():
            assert sum(c.values()) == e["statuses"]["built"]
        assert abs(e["readings_per_s"] - e["readings_done"] / e["wall_time_s"]) <= 0.01 * e["readings_per_s"]


def test_the_full_run_visits_every_reading_once_in_whole_sibling_groups():
    import importlib.util

    spec = importlib.util.spec_from_file_location("multiverse_full", _root() / "benchmarks" / "multiverse_full.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    order = mod.sibling_order()
    assert sorted(order) == list(range(mr.n_readings()))
    keys = [mr.sibling_key(i, _per()) for i in order]
    assert all(len(set(keys[k:k + 10])) == 1 for k in range(0, len(keys), 10))


def test_the_rho_runs_off_the_surface_alone_are_those_of_the_batch_of_both_starts():
    """C8 reads the rho runs off the surface; the engine runs only those: the same sigma, flags and step."""
    from qcar_lib.sim.design import make_design, thesis_roads
    from qcar_lib.studies.chapter5.runs import rho_runs

    d = make_design()
    road = thesis_roads(d.interp)["fig5_1"]
    both = rho_runs(d, road)
    alone = rho_runs(d, road, starts=("off_surface",))
    assert sorted(alone) == ["rho_negative_off_surface", "rho_positive_off_surface"]
    for k, r in alone.items():
        a, b = r["pismc"], both[k]["pismc"]
        assert a.dt == b.dt and bool(a.truncated) == bool(b.truncated)
        np.testing.assert_array_equal(a.sigma, b.sigma)


def _built_designs(k: int = 3, rho_whole: bool = False) -> list:
    """The designs of the first ``k`` built readings of the seeded order (their span set to 10 s); with
    ``rho_whole``, only those whose rho runs off the surface no member leaves over the 10 s (not truncated)."""
    import dataclasses

    from qcar_lib.model.options import Interpretation
    from qcar_lib.sim.design import make_design, thesis_roads
    from qcar_lib.studies.chapter5.runs import rho_runs

    out = []
    for i in mr.reading_order(2005)[:60].tolist():
        if len(out) == k:
            break
        if mr.evaluate(i)["status"] != "built":
            continue
        interp = Interpretation(**{**mr.reading(i), "t_end": 10.0})
        d = make_design(interp=interp)
        road = thesis_roads(interp)["fig5_1"]
        if rho_whole and any(r["pismc"].truncated for r in rho_runs(d, road, starts=("off_surface",)).values()):
            continue
        out.append((d, road, dataclasses.replace))
    assert len(out) == k
    return out


def _span(design, t_end, replace):
    return replace(design, interp=replace(design.interp, t_end=t_end))


def _prefix_mismatch(long_runs: dict, short_runs: dict) -> list[str]:
    """Where a shorter span's switching runs are not the first samples of a longer span's, bit for bit."""
    out = []
    for key, d in short_runs.items():
        for sw in ("layer", "sign"):
            for sig in ("t", "u", "sigma"):
                a, b = d[sw][sig], long_runs[key][sw][sig]
                if a.size > b.size or not np.array_equal(a, b[:a.size]):
                    out.append(f"{key}/{sw}/{sig}")
    return out


def test_switching_runs_of_a_shorter_span_are_the_first_samples_of_a_longer_ones():
    from qcar_lib.studies.chapter5.runs import switching_runs

    for d, road, replace in _built_designs():
        long = switching_runs(d, road)
        for t_end in (3.0, 5.0):
            assert _prefix_mismatch(long, switching_runs(_span(d, t_end, replace), road)) == []


def test_the_prefix_check_sees_a_switching_recursion_that_reads_its_span(monkeypatch):
    """A counterfactual recursion whose road input depends on the span breaks the prefix property: seen."""
    from qcar_lib.studies.chapter5 import runs

    real = runs.switching_rates

    def reads_span(road, t_end, dt=runs.C9_DT):
        t, r_mid, r_at = real(road, t_end, dt)
        return t, r_mid * (1.0 + 1e-9 * t_end), r_at

    monkeypatch.setattr(runs, "switching_rates", reads_span)
    d, road, replace = _built_designs(1)[0]
    assert _prefix_mismatch(runs.switching_runs(d, road), runs.switching_runs(_span(d, 3.0, replace), road)) != []


def test_the_engines_chattering_values_at_each_span_are_the_references():
    """The engine's C9 values made from the prefix of the 10 s runs equal chattering_inputs run at each span."""
    from qcar_lib.sim.design import loop_for
    from qcar_lib.studies.chapter5.runs import chattering_inputs

    mr.clear_memos()
    for d, road, replace in _built_designs(2):
        lkey = mr._loop_key(loop_for(d, "pismc"))
        values = {t_end: mr._chattering(_span(d, t_end, replace), road, lkey) for t_end in (10.0, 5.0, 3.0)}
        for t_end in (5.0, 3.0):
            assert values[t_end] == chattering_inputs(_span(d, t_end, replace), road)
        assert values[3.0] != values[10.0]  # the comparison sees a span's values (not the longest run's)
    assert len(mr._SWITCHING) == 2  # one set of switching runs per design, not per span


def test_the_engines_rho_runs_at_each_span_are_the_first_samples_of_the_longest(monkeypatch):
    """C8's rho runs off the surface: the engine's 3 s and 5 s runs (prefixes of the 10 s run) are rho_runs' own."""
    from qcar_lib.sim.design import loop_for
    from qcar_lib.studies.chapter5 import runs

    rho_runs = runs.rho_runs
    designs = _built_designs(2, rho_whole=True)
    calls = []
    monkeypatch.setattr(runs, "rho_runs", lambda *a, **k: calls.append(a[0].interp.t_end) or rho_runs(*a, **k))
    mr.clear_memos()
    for d, road, replace in designs:
        lkey = mr._loop_key(loop_for(d, "pismc"))
        long = mr._rho_cases(d, road, lkey)
        for t_end in (5.0, 3.0):
            ds = _span(d, t_end, replace)
            mine, ref = mr._rho_cases(ds, road, lkey), rho_runs(ds, road, starts=("off_surface",))
            assert sorted(mine) == sorted(ref)
            for k in ref:
                a, b = mine[k]["pismc"], ref[k]["pismc"]
                np.testing.assert_array_equal(a.t, b.t)
                np.testing.assert_array_equal(a.sigma, b.sigma)
                assert (bool(a.truncated), a.t_diverged) == (bool(b.truncated), b.t_diverged)
                assert a.sigma.size < long[k]["pismc"].sigma.size
    assert calls == [10.0, 10.0]  # the engine ran the 10 s runs only: the shorter spans are their samples
    assert len(mr._RHO) == 2


def test_a_truncated_longer_rho_run_does_not_serve_a_shorter_span(monkeypatch):
    """A longer rho run that a member left (truncated) is not cut down for a shorter span: the span runs its own."""
    from qcar_lib.sim.design import loop_for
    from qcar_lib.studies.chapter5 import runs

    d, road, replace = _built_designs(1, rho_whole=True)[0]
    lkey = mr._loop_key(loop_for(d, "pismc"))
    mr.clear_memos()
    mr._rho_cases(d, road, lkey)
    calls = []
    real = runs.rho_runs
    monkeypatch.setattr(runs, "rho_runs", lambda *a, **k: calls.append(1) or real(*a, **k))
    mr._rho_cases(_span(d, 5.0, replace), road, lkey)
    assert calls == []  # served from the 10 s run
    for span, cases, dt in list(mr._RHO._d.values()):
        for r in cases.values():
            r.truncated = True  # as if a member had diverged after 5 s
    mr._rho_cases(_span(d, 3.0, replace), road, lkey)
    assert calls == [1]
