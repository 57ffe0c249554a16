"""Why measuring every state (sensors = full_state, C = I) leaves a wheel-deflection estimate error
(issue 25, section 6): the observer's road state lagging w', computed from the error dynamics and run."""

import copy

import pytest

from qcar_lib.studies import chapter4
from qcar_lib.studies.chapter5 import study as chapter5
from qcar_lib.sim.design import thesis_roads
from qcar_lib.model.quarter_car import QuarterCarParams
from qcar_lib.model.options import literal_interpretation


@pytest.fixture(scope="module")
def rows():
    interp = literal_interpretation()
    return chapter4.estimate_lag(QuarterCarParams(), interp, thesis_roads(interp)["fig5_1"], scales=(1.0, 2.0))


def _row(rows, sensors, scale, controller):
    return next(r for r in rows if (r["sensors"], r["observer_pole_scale"], r["controller"]) == (sensors, scale, controller))


def test_full_state_error_is_the_observer_lag_behind_the_road_rate(rows):
    lqr, pismc = _row(rows, "full_state", 4.0, "lqr"), _row(rows, "full_state", 4.0, "pismc")
    # the error model e' = (A - L_eff C) e + D w' driven by the run's w' gives the run's error
    assert lqr["model_mismatch_m"] < 1e-3 * lqr["wd_error_m"]
    # independent of the controller (the same error, different peaks: 27.7 % and 29.4 % of them)
    assert pismc["wd_error_m"] == pytest.approx(lqr["wd_error_m"], rel=1e-9)
    assert pismc["wd_rel_error"] > lqr["wd_rel_error"]
    # one first-order lag at the slowest observer pole: lag gain = 1/|pole|, prediction within 1 %
    assert abs(lqr["lag_gain_s"] * lqr["slowest_pole"]) == pytest.approx(1.0, rel=1e-3)
    assert lqr["predicted_m"] == pytest.approx(lqr["wd_error_m"], rel=0.01)
    # twice as fast poles: half the error
    fast = _row(rows, "full_state", 8.0, "lqr")
    assert lqr["wd_error_m"] / fast["wd_error_m"] == pytest.approx(2.0, rel=0.02)


def test_lag_statistic_is_the_one_c5_judges(rows):
    res = chapter5.compute(interp=literal_interpretation(sensors="full_state"))
    for c in ("lqr", "pismc"):
        assert res["inputs"]["estimates"][c]["wheel_deflection"] == pytest.approx(
            _row(rows, "full_state", 4.0, c)["wd_rel_error"], rel=1e-9)
    assert res["claims"]["C5"]["verdict"] != "reproduced" and res["claims"]["C6"]["verdict"] == "not reproduced"


def test_lag_text_follows_the_numbers(rows):
    text = chapter4.estimate_lag_markdown(rows)
    lqr = _row(rows, "full_state", 4.0, "lqr")
    assert f"{100 * lqr['wd_rel_error']:.3g} % wheel-deflection estimate error" in text
    assert "not a defect" in text and "in proportion" in text
    # a case built to break it: an error the model does not explain, and a lag that does not shrink
    bad = copy.deepcopy(rows)
    for r in bad:
        if r["sensors"] == "full_state":
            r["model_mismatch_m"] = r["wd_error_m"]
            r["wd_error_m"] = lqr["wd_error_m"]
    text = chapter4.estimate_lag_markdown(bad)
    assert "look for a defect" in text and "not a defect" not in text and "in proportion" not in text
    with pytest.raises(ValueError, match="must include the sensor set 'full_state'"):
        chapter4.estimate_lag_markdown([r for r in rows if r["sensors"] != "full_state"])


def test_verdicts_page_is_the_one_a_run_computes(chapter5_parts):
    # docs/verdicts.md is generated (python -m qcar_lib.studies.chapter5.verdicts docs/verdicts.md): a fresh
    # computation under the literal reading must give the committed page
    from pathlib import Path

    from qcar_lib.studies.chapter5 import verdicts as chapter5_verdicts

    page = (Path(__file__).resolve().parents[1] / "docs" / "verdicts.md").read_text()
    assert page == chapter5_verdicts.verdicts_page(**chapter5_parts)  # this session's computations (tests/conftest.py)
