"""Issue 29's breaks of trust in the input and in the statistics, one test (or a few) per item.

Each test is named after its item (``test_itemNN_...``) and was seen failing on the code
before the fix. Items: 2 (Monte Carlo publishes diverged runs' peaks), 4 (a sampled road
overshoots its samples), 9 (size-like parameters outside the budget), 11 (Run All twice in
one kernel; messages of unbounded length), 14 (road CSVs), 15 (make_design's input),
16 (subnormal vehicle parameters), 18 (QCAR_STEP_BUDGET), 19 (the divergence bound),
20 (the step suggestions).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from qcar_lib.studies.robustness import study as a2
from qcar_lib.sim.design import make_design
from qcar_lib.model.road import SampledRoad


@pytest.fixture(scope="module")
def design():
    return make_design()


# --- item 2: diverged runs left out of every statistic -----------------------------------------

@pytest.fixture(scope="module")
def wide_lqr(design):
    """LQR over +-50 % body mass: a share of the plants (the light bodies) diverge."""
    return a2.monte_carlo(design, 24, np.random.default_rng(0), mb_range=0.5, controllers=("lqr",),
                          max_diverged_share=1.0)


def test_item02_a2_diverged_runs_left_out_of_peaks(wide_lqr):
    ctl = wide_lqr["controllers"]["lqr"]
    assert ctl["n_diverged"] > 0, "the case was built to diverge"
    div = np.asarray(ctl["diverged_index"])
    assert div.size == ctl["n_diverged"] and ctl["n_valid"] + ctl["n_diverged"] + ctl["n_build_failed"] == 24
    valid = np.setdiff1d(np.arange(24), div)
    for m, stats in ctl["metrics"].items():
        for s, v in stats.items():
            assert np.all(np.isnan(v[div])), (m, s)  # peaks too: no statistic of a diverged run
            assert np.all(np.isfinite(v[valid])), (m, s)
            for q in (5, 50, 95):
                assert ctl["percentiles"][m][s][f"p{q}"] == pytest.approx(np.percentile(v[valid], q), rel=1e-12)
    # every run's peak is >= its RMS, so the percentiles must be ordered the same way
    for m in ("body_acceleration", "suspension_travel", "wheel_deflection"):
        for q in (5, 50, 95):
            assert ctl["percentiles"][m]["peak"][f"p{q}"] >= ctl["percentiles"][m]["rms"][f"p{q}"]


def test_item02_a2_too_many_diverged_runs_refused(design, wide_lqr):
    share = wide_lqr["controllers"]["lqr"]["n_diverged"] / 24
    assert share > a2.MAX_DIVERGED_SHARE  # else this case does not test the refusal
    with pytest.raises(a2.TooManyDiverged, match=r"diverged .*max_diverged_share = 0\.05.*'mb': 0\.5"):
        a2.monte_carlo(design, 24, np.random.default_rng(0), mb_range=0.5, controllers=("lqr",))
    # the same runs are accepted at a share above theirs (the refusal is about the share, not the runs)
    ok = a2.monte_carlo(design, 24, np.random.default_rng(0), mb_range=0.5, controllers=("lqr",),
                        max_diverged_share=share)
    assert ok["controllers"]["lqr"]["n_diverged"] == wide_lqr["controllers"]["lqr"]["n_diverged"]
    with pytest.raises(ValueError, match="max_diverged_share"):
        a2.monte_carlo(design, 2, np.random.default_rng(0), max_diverged_share=1.5)


def test_item02_max_diverged_share_is_the_tail_above_p95():
    assert a2.MAX_DIVERGED_SHARE == pytest.approx(0.05)


# --- item 4: a sampled road cannot overshoot its samples by default ---------------------------

def test_item04_sampled_road_default_does_not_overshoot():
    r = SampledRoad([0, 1, 1.01, 1.02, 5], [0, 0, 0.02, 0, 0])
    t = np.linspace(-1.0, 6.0, 70001)
    assert r.interpolation == "pchip"
    assert np.max(r.height(t)) == pytest.approx(0.02, abs=1e-15) and np.min(r.height(t)) >= 0.0
    # the natural cubic spline, kept as an explicit alternative, is the 2.3 m road of the issue
    assert np.max(np.abs(SampledRoad([0, 1, 1.01, 1.02, 5], [0, 0, 0.02, 0, 0],
                                     interpolation="cubic").height(t))) > 2.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.2, 0.2, allow_nan=False), min_size=2, max_size=12),
       st.lists(st.floats(1e-3, 1.0), min_size=12, max_size=12))
def test_item04_sampled_road_stays_within_its_samples(w, gaps):
    t = np.concatenate([[0.0], np.cumsum(gaps[: len(w) - 1])])
    r = SampledRoad(t, w)
    tt = np.linspace(t[0] - 0.1, t[-1] + 0.1, 4001)
    h = r.height(tt)
    assert np.all(h <= max(w) + 1e-12) and np.all(h >= min(w) - 1e-12)
    # the rate is the derivative of the height (what the simulator integrates)
    inner = np.linspace(t[0], t[-1], 257)[1:-1]
    eps = 1e-7 * (t[-1] - t[0])
    fd = (r.height(inner + eps) - r.height(inner - eps)) / (2 * eps)
    near_knot = np.min(np.abs(inner[:, None] - t[None, :]), axis=1) < 2 * eps
    scale = max(np.max(np.abs(r.rate(inner))), 1e-9)
    assert np.all(np.abs(fd - r.rate(inner))[~near_knot] <= 1e-4 * scale)


# --- item 14: road CSVs that are not what the reader expects ----------------------------------

@pytest.mark.parametrize("text, match", [
    ("", r"empty"),
    ("# only a comment\n\n", r"empty"),
    ("t;w\n0;0\n1;0.01\n", r"line 1.*not comma-separated.*';'"),
    ("t,w\n0,0\n1\n2,0\n", r"line 3: 1 field\(s\), the header has 2"),
    ("t,w\n0,0\n1,0.01,7\n2,0\n", r"line 3: 3 field\(s\), the header has 2"),
    ("t,w\n0,0\n1,high\n2,0\n", r"line 3 \(data row 2\): column 'w' is 'high'"),
    ("t,x,w\n0,0,0\n1,1,0\n", r"columns 'w' \(m\) and one of 't' \(s\) or 'x' \(m\)"),
    ("t,w,speed\n0,0,10\n1,0,12\n", r"a 'speed' column.*would be ignored"),
    ("t,w,w\n0,0,0\n1,0,0\n", r"more than once"),
])
def test_item14_from_csv_clear_errors_name_file_and_line(tmp_path, text, match):
    path = tmp_path / "road.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match=match) as info:
        SampledRoad.from_csv(path)
    assert str(path) in str(info.value)


def test_item14_from_csv_accepts_bom_and_comments(tmp_path):
    path = tmp_path / "lane.csv"
    path.write_bytes("\ufeff# measured on lane 2\nt,w\n0,0\n# a note between samples\n1,0.01\n\n2,0\n".encode())
    r = SampledRoad.from_csv(path, interpolation="linear")
    assert r.edges == (0.0, 1.0, 2.0) and float(r.height(1.0)) == 0.01


def test_item14_from_csv_speed_with_times_refused(tmp_path):
    path = tmp_path / "in_time.csv"
    path.write_text("t,w\n0,0\n1,0.01\n")
    with pytest.raises(ValueError, match=r"speed = 10\.0 with times in column 't'\) would be ignored"):
        SampledRoad.from_csv(path, speed=10.0)
    (tmp_path / "one.csv").write_text("t,w\n0,0\n")
    with pytest.raises(ValueError, match=r"one\.csv: t must hold at least two"):
        SampledRoad.from_csv(tmp_path / "one.csv")


# --- item 9: every size-like parameter in the budget, before any simulation ---------------------

from qcar_lib.studies import tuning as a1
from qcar_lib.sim import budget
from qcar_lib.pipeline import notebook_params as params  # noqa: E402


def _ns(stem, **changes):
    return {**params.defaults(stem), **changes}


@pytest.mark.parametrize("stem, name, value", [("A2_robustness", "mc_samples", 1_000_000_000),
                                               ("A2_robustness", "road_components", 100_000_000),
                                               ("A1_tuning", "starts", 1_000_000),
                                               ("A1_tuning", "maxfev", 100_000_000)])
def test_item09_size_parameters_refused_by_the_budget(stem, name, value):
    expect = (rf"{name} = {value}: .*step budget.*Expected {name} <= [1-9]\d*" if stem == "A2_robustness" else
              rf"\b{name} = {value}\b.*step budget.*Expected starts x maxfev <= [1-9]\d*")
    with pytest.raises(params.ParameterError, match=expect) as info:
        params.check(stem, _ns(stem, **{name: value}))
    assert str(info.value).startswith("1 invalid parameter(s)") and "<= 0," not in str(info.value)
    params.check(stem, _ns(stem))  # the defaults fit
    from qcar_lib.publish.outputs import repo_root
    from qcar_lib.pipeline.run_notebooks import check_cli_parameters

    with pytest.raises(params.ParameterError, match=name):  # before a kernel starts
        check_cli_parameters(repo_root() / "notebooks" / f"{stem}.ipynb", [(name, str(value))])


@pytest.mark.parametrize("stem, name, value", [("A2_robustness", "psd_seeds", list(range(100_000))),
                                               ("A2_robustness", "force_limits", [0.0] * 1_000_000),
                                               ("02_pismc", "sweep_deltas", [1.0] * 1_000_000)])
def test_item09_list_lengths_refused_by_the_budget(stem, name, value):
    with pytest.raises(params.ParameterError, match=rf"len\({name}\) = {len(value)}: .*step budget") as info:
        params.check(stem, _ns(stem, **{name: value}))
    assert len(str(info.value)) < 1000


def test_item09_classes_are_bounded_by_being_distinct():
    with pytest.raises(params.ParameterError, match=r"\['C'\] are repeated") as info:
        params.check("A2_robustness", _ns("A2_robustness", classes=["C"] * 100_000))
    assert len(str(info.value)) < 1000


def test_item09_library_refuses_before_simulating(design, monkeypatch):
    import qcar_lib.studies.robustness.study as mod

    def boom(*a, **k):  # any simulation or loop building would be too late
        raise AssertionError("simulated before the budget check")

    monkeypatch.setattr(mod, "simulate_batch", boom)
    monkeypatch.setattr(mod, "loop_for", boom)
    with pytest.raises(budget.BudgetExceeded, match=r"n = 1000000000"):
        a2.monte_carlo(design, 1_000_000_000, np.random.default_rng(0))
    with pytest.raises(budget.BudgetExceeded, match=r"n_components = 100000000"):
        a2.ride_comfort_by_class(design, ("C",), n_components=100_000_000)
    with pytest.raises(budget.BudgetExceeded, match=r"n_components = 100000000"):
        a2.road_psd_check("C", 20.0, 20.0, 1e-3, [1], n_components=100_000_000)
    monkeypatch.setattr(a1, "passive_metrics", boom)
    roads = a1.tuning_roads()
    with pytest.raises(budget.BudgetExceeded, match=r"starts = 1000000"):
        a1.tune_pismc(design, roads, starts=1_000_000, maxfev=60)
    with pytest.raises(budget.BudgetExceeded, match=r"starts = 1000000"):
        a1.tune_lqr(design, roads, starts=1_000_000, maxfev=60)


# --- item 18: the budgets' environment variables --------------------------------------------

@pytest.mark.parametrize("var", ["QCAR_STEP_BUDGET", "QCAR_MEMORY_BUDGET_GIB", "QCAR_REFERENCE_STEP_BUDGET"])
@pytest.mark.parametrize("raw", ["abc", "nan", "inf", "-1", "0"])
def test_item18_step_budget_env_refused_by_name(monkeypatch, var, raw):
    monkeypatch.setenv(var, raw)
    with pytest.raises(ValueError, match=rf"environment variable {var} = '{raw}': expected a finite number > 0"):
        budget.check(10, 5, 1, reference=var == "QCAR_REFERENCE_STEP_BUDGET")


def test_item18_step_budget_env_still_works(monkeypatch):
    monkeypatch.setenv("QCAR_STEP_BUDGET", "1e3")
    with pytest.raises(budget.BudgetExceeded, match="step budget of 1e\\+03"):
        budget.check(2000, 5, 1)
    monkeypatch.setenv("QCAR_STEP_BUDGET", " ")
    assert budget.step_budget() == 2e8


# --- item 16: physically meaningful vehicle parameters ---------------------------------------

@pytest.mark.parametrize("name, value", [("mb", 1e-320), ("mb", 1e-300), ("kw", 5e-324), ("cb", 1e300), ("kb", 1e-5)])
def test_item16_subnormal_or_absurd_vehicle_parameter_refused(name, value):
    with pytest.raises(params.ParameterError, match=rf"{name} = {re.escape(repr(value))} .*: expected .*positive normal"):
        params.check("04_simulations", _ns("04_simulations", **{name: value}))


def test_item16_normal_positive_elsewhere():
    with pytest.raises(params.ParameterError, match=r"bump_height = 1e-320 m: expected a positive normal"):
        params.check("01_model", _ns("01_model", bump_height=1e-320))
    params.check("04_simulations", _ns("04_simulations", mb=350.0))  # an ordinary change is accepted


# --- item 15: make_design's input --------------------------------------------------------------

@pytest.mark.parametrize("kwargs, error, match", [
    (dict(q_weight=1e300), ValueError, r"q_weight / r_weight = 1e\+300 / 0\.1.*MAX_WEIGHT_RATIO"),
    (dict(r_weight=1e-12), ValueError, r"q_weight / r_weight"),
    (dict(q_weight=1e-320), ValueError, r"q_weight must be a positive normal number"),
    (dict(observer_poles_override=[-1] * 5), ValueError, r"observer_poles_override = \[-1, -1, -1, -1, -1\]: .*repeated 5"),
    (dict(observer_poles_override=[-1, -2, -3, -4 + 1j, -5]), ValueError, r"observer_poles_override.*conjugate"),
    (dict(params={"mb": 350}), TypeError, r"params must be a qcar_lib\.model\.quarter_car\.QuarterCarParams"),
    (dict(interp="literal"), TypeError, r"interp must be a qcar_lib\.model\.options\.Interpretation"),
])
def test_item15_make_design_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        make_design(**kwargs)


def test_item15_paired_poles_and_distinct_repeats_accepted():
    d = make_design(observer_poles_override=[-20, -22, -24, -26 + 3j, -26 - 3j])
    assert np.allclose(np.sort_complex(d.observer.poles), np.sort_complex([-20, -22, -24, -26 + 3j, -26 - 3j]))


# --- item 19: the divergence bound scales with the road ----------------------------------------

from qcar_lib.sim.controllers import LQR as _LQR  # noqa: E402
from qcar_lib.sim.design import run  # noqa: E402
from qcar_lib.sim.loop import build_loop  # noqa: E402
from qcar_lib.model.road import Bump, BumpRoad, rp1  # noqa: E402
from qcar_lib.sim import simulate as sim  # noqa: E402
from qcar_lib.sim.simulate import DIVERGENCE_BOUND, SimulationDiverged, simulate  # noqa: E402


def test_item19_huge_bump_on_a_stable_car_is_not_a_divergence(design):
    big = BumpRoad([Bump(10.0, 2.25, 2.5)], name="10 m bump")
    res = run(design, "passive", big, observed=False)  # raised "closed loop 'passive' diverged" before
    ref = run(design, "passive", rp1(), observed=False)
    for k in ref.criteria:  # the passive car is linear: 100 x the bump, 100 x the response
        np.testing.assert_allclose(res.criteria[k], 100 * ref.criteria[k], rtol=1e-9,
                                   atol=1e-9 * np.max(np.abs(100 * ref.criteria[k])))
    assert sim.divergence_bound_for(big, 5.0) == 500.0 and sim.divergence_bound_for(rp1(), 5.0) == DIVERGENCE_BOUND


def test_item19_genuine_divergence_still_detected_on_a_huge_bump():
    unstable = build_loop(_LQR(np.array([[0.0, 0.0, -1e5, 0.0, 0.0]])), disturbance_estimate="none")
    big = BumpRoad([Bump(10.0, 2.25, 2.5)])
    with pytest.raises(SimulationDiverged, match=r"beyond the divergence bound 500 m"):
        simulate(unstable, big, t_end=5.0)


def test_item19_divergence_bound_is_a_parameter_of_run(design):
    big = BumpRoad([Bump(10.0, 2.25, 2.5)])
    with pytest.raises(SimulationDiverged, match=r"bound 5 m .*divergence_bound="):
        run(design, "passive", big, observed=False, divergence_bound=5.0)
    with pytest.raises(ValueError, match="divergence_bound"):
        run(design, "passive", big, observed=False, divergence_bound=-1.0)


# --- item 20: step suggestions that are valid and distinct ---------------------------------------

def test_item20_float32_dt_message_is_distinct_and_valid(design):
    with pytest.raises(ValueError) as info:
        run(design, "passive", rp1(), dt=np.float32(0.001))
    msg = str(info.value)
    assert msg.startswith(f"dt = {float(np.float32(0.001))!r} s")  # the value as used, not as typed
    assert "float32" in msg and "e.g. dt = 0.001 s" in msg
    run(design, "passive", rp1(), dt=0.001, t_end=3.0)  # the suggestion is accepted


@pytest.mark.parametrize("gib", ["0.001", "0.0005"])
def test_item20_suggested_step_fits_the_budget(design, monkeypatch, gib):
    monkeypatch.setenv("QCAR_MEMORY_BUDGET_GIB", gib)
    with pytest.raises(ValueError) as info:
        run(design, "passive", rp1(), observed=False, dt=0.0011)
    msg = str(info.value)
    m = re.search(r"\(e\.g\. dt = ([0-9.e-]+) s\)", msg)
    if m:  # a suggestion must be one the budget then accepts
        run(design, "passive", rp1(), observed=False, dt=float(m.group(1)))
    else:
        assert "over the memory or step budget" in msg
    assert gib != "0.001" or m, "at 1 MiB the 1 ms step fits: expected it suggested"


# --- item 11: a second Run All in one kernel; messages of bounded length -----------------------

from qcar_lib.pipeline.params_cells import cell_source, validation_source  # noqa: E402


def _kernel_ns(stem, extra_cells=(), previous=None):
    """A namespace as the kernel has it at the check: the previous run's globals, then the cells' sources in In."""
    ns = dict(previous or {})
    ns.update(params.defaults(stem))
    history = list(ns.get("In", [""])) + [cell_source(stem), *extra_cells, validation_source(stem)]
    for src in extra_cells:
        exec(src, {}, ns)
    ns["In"] = history
    return ns


def test_item11_rerun_in_the_same_kernel_is_checked_like_the_first():
    first = params.check("A2_robustness", _kernel_ns("A2_robustness"))
    previous = {**_kernel_ns("A2_robustness"), **first.values, "checked": first, "mc": {"big": np.zeros(10_000)},
                "fig": object(), "rows": [{"a": 1}] * 300, "n_runs": 3, "label": "x", "timings": {"psd": 1.0}}
    again = params.check("A2_robustness", _kernel_ns("A2_robustness", previous=previous))
    assert again.values == first.values


def test_item11_injected_unknown_name_still_refused():
    with pytest.raises(params.ParameterError, match=r"unknown parameter 'mbb'"):
        params.check("01_model", _kernel_ns("01_model", ["# Parameters\nmbb = 300\n"]))
    # and with the previous run's globals around, the message lists only that name
    prev = {f"var{i}": np.arange(1000) for i in range(40)}
    with pytest.raises(params.ParameterError) as info:
        params.check("01_model", _kernel_ns("01_model", ["# Parameters\nmbb = 300\n"], previous=prev))
    assert str(info.value).startswith("1 invalid parameter(s)") and len(str(info.value)) < 600


def test_item11_messages_do_not_echo_huge_values():
    huge = list(range(30_000))  # a repr of ~170k characters
    for stem, name in (("02_pismc", "C"), ("02_pismc", "sweep_deltas"), ("01_model", "mb")):
        with pytest.raises(params.ParameterError) as info:
            params.check(stem, _ns(stem, **{name: huge if name != "sweep_deltas" else [-1.0] * 30_000}))
        assert len(str(info.value)) < 1000, (name, len(str(info.value)))
    edges = np.cumsum(np.full(30_000, 1e-4 * math.pi))  # an irregular road: 30k edges off any grid
    msg = budget.road_step_problem(1e-3, 5.0, edges=tuple(edges.tolist()))
    assert msg and len(msg) < 600 and "30000 edges" in msg


def test_item11_real_notebook_run_all_twice_in_one_kernel(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    from qcar_lib.publish.outputs import repo_root

    monkeypatch.setenv("QCAR_QUICK", "1")
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path / "out"))
    for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(k, "1")
    nb = nbformat.read(repo_root() / "notebooks" / "01_model.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=600,
                                     resources={"metadata": {"path": str(repo_root() / "notebooks")}})
    with client.setup_kernel():
        for run_all in range(2):  # Run All, then Run All again in the same kernel
            for i, cell in enumerate(nb.cells):
                if cell.cell_type == "code":
                    client.execute_cell(cell, i)  # raises CellExecutionError on any error
            errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                      if o.get("output_type") == "error"]
            assert not errors, (run_all, errors[:1])


def test_item11_check_cell_run_again_on_its_own():
    # In a kernel, re-running only the check cell (the cell before it is the check itself) reads the parameters by name
    ns = _kernel_ns("01_model", previous={"n_runs": 3, "label": "x", "peaks": [1.0, 2.0]})
    ns["In"] = ns["In"] + [validation_source("01_model")]
    assert params.check("01_model", ns).values["mb"] == 290.0
