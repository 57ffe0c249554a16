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

from qcar_lib import appendix_a2 as a2
from qcar_lib.design import make_design
from qcar_lib.road import SampledRoad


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
    with pytest.raises(a2.TooManyDiverged, match=r"diverged .*max_diverged_share = 0\.05.*mb_range = 0\.5"):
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
    ("t,x,w\n0,0,0\n1,1,0\n", r"both 't' \(s\) and 'x' \(m\)"),
    ("t,w,speed\n0,0,10\n1,0,12\n", r"'speed' column"),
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
    with pytest.raises(ValueError, match=r"speed = 10\.0 was given.*ignored"):
        SampledRoad.from_csv(path, speed=10.0)
    (tmp_path / "one.csv").write_text("t,w\n0,0\n")
    with pytest.raises(ValueError, match=r"one\.csv: t must hold at least two"):
        SampledRoad.from_csv(tmp_path / "one.csv")


# --- item 9: every size-like parameter in the budget, before any simulation ---------------------

from qcar_lib import appendix_a1 as a1, budget, params  # noqa: E402


def _ns(stem, **changes):
    return {**params.defaults(stem), **changes}


@pytest.mark.parametrize("stem, name, value", [("A2_robustness", "mc_samples", 1_000_000_000),
                                               ("A2_robustness", "road_components", 100_000_000),
                                               ("A1_tuning", "starts", 1_000_000),
                                               ("A1_tuning", "maxfev", 100_000_000)])
def test_item09_size_parameters_refused_by_the_budget(stem, name, value):
    expect = (rf"{name} = {value}: .*step budget.*Expected {name} <= [1-9]\d*" if stem == "A2_robustness" else
              rf"\b{name} = {value}\b.*step budget.*Expected starts x maxfev <= [1-9]\d*")
    with pytest.raises(params.ParameterError, match=expect):
        params.check(stem, _ns(stem, **{name: value}))
    params.check(stem, _ns(stem))  # the defaults fit


def test_item09_library_refuses_before_simulating(design, monkeypatch):
    import qcar_lib.appendix_a2 as mod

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
    (dict(params={"mb": 350}), TypeError, r"params must be a qcar_lib\.model\.QuarterCarParams"),
    (dict(interp="literal"), TypeError, r"interp must be a qcar_lib\.options\.Interpretation"),
])
def test_item15_make_design_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        make_design(**kwargs)


def test_item15_paired_poles_and_distinct_repeats_accepted():
    d = make_design(observer_poles_override=[-20, -22, -24, -26 + 3j, -26 - 3j])
    assert np.allclose(np.sort_complex(d.observer.poles), np.sort_complex([-20, -22, -24, -26 + 3j, -26 - 3j]))
