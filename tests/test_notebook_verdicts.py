"""The verdicts of notebooks 01_model, 03_observer, A1_tuning and A2_robustness, moved into their study
modules (issue 26: the notebook calls and shows). Each is checked on both outcomes, on cases built to
break a wrong rule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qcar_lib.studies import tuning as appendix_a1, chapter2, chapter4
from qcar_lib.studies.robustness import study as appendix_a2
from qcar_lib.model.quarter_car import QuarterCarParams


def test_printed_comparison_text_names_the_factor_ten_typo_only_when_it_is_ten():
    rows = chapter2.compare_with_printed()
    text = chapter2.printed_comparison_text(rows)
    assert text.startswith("**1 disagreement(s) of 50 entries**") and "B (5.2)[1,1]" in text
    assert "the factor-10 typo of (5.2)" in text
    b1 = next(r for r in rows if r["matrix"].startswith("B") and r["row"] == 1)
    changed = [dict(r, printed=3.0 * r["computed"]) if r is b1 else r for r in rows]  # a factor 3, not 10
    other = chapter2.printed_comparison_text(changed)
    assert "3 times the computed" in other and "typo" not in other
    without_b = [r for r in rows if not r["matrix"].startswith("B")]
    assert "B(1)" not in chapter2.printed_comparison_text(without_b)
    assert chapter2.printed_comparison_text(without_b).startswith("**0 disagreement(s) of 45 entries**")


def test_model_text_both_ways():
    m = {"natural_frequencies_hz": {"body": 1.2, "wheel": 9.5}, "damping_ratios": {"body": 0.3, "wheel": 0.2}}
    assert chapter2.model_text(m, chapter2.mismatch_ranks()).endswith("mismatched, as (2.24) states.")
    assert chapter2.model_text(m, {"mismatched": False}).endswith("**not** mismatched, unlike (2.24).")


@pytest.fixture(scope="module")
def observed_runs():
    from qcar_lib.sim.design import make_design, run
    from qcar_lib.model.road import rp1

    design = make_design()
    road = rp1()
    sims = {name: run(design, name, road, t_end=3.0) for name in ("lqr", "pismc")}
    sims["pismc, no estimate"] = run(design, "pismc", road, t_end=3.0, disturbance_estimate="none")
    return design, sims


def test_road_estimate_errors_and_text_follow_the_loop(observed_runs):
    design, sims = observed_runs
    e = {k: chapter4.road_estimate_errors(design, r, 0.1) for k, r in sims.items()}
    assert e["pismc"]["uses_input_estimate"] is True and e["pismc, no estimate"]["uses_input_estimate"] is False
    r = sims["pismc"]
    assert e["pismc"]["max_abs_road_error"] == pytest.approx(np.max(np.abs(r.x_hat[:, 4] - r.x[:, 4])))
    assert e["pismc"]["max_abs_road_error_pct_of_bump"] == pytest.approx(1000 * e["pismc"]["max_abs_road_error"])
    assert chapter4.road_estimate_text("pismc", e["pismc, no estimate"], 0.1, 1.26).endswith(
        "does not use the input estimate.")
    assert "m/s against a largest road rate of 1.26 m/s." in chapter4.road_estimate_text("pismc", e["pismc"], 0.1, 1.26)
    with pytest.raises(ValueError, match="bump_height"):
        chapter4.road_estimate_errors(design, r, 0.0)


def test_lowest_cost_is_the_minimum_not_the_first_or_last_row_and_skips_failed_designs():
    rows = [{"design": "a", "cost J": 2.0}, {"design": "b", "cost J": 1.5}, {"design": "failed", "cost J": math.inf},
            {"design": "c", "cost J": 3.0}]
    assert appendix_a1.lowest_cost(rows)["design"] == "b"
    with pytest.raises(ValueError, match="finite cost J"):
        appendix_a1.lowest_cost([{"design": "failed", "cost J": math.inf}])


def test_tuning_text_names_the_lowest_design():
    rows = [{"design": "thesis PISMC", "cost J": 1.8}, {"design": "tuned LQR", "cost J": 0.9}]
    text = appendix_a1.tuning_text(rows, {"J": 1.8}, {"best": {"J": 1.2}}, {"best": {"J": 1.0}}, {"best": {"J": 0.9}}, 2.0)
    assert "from 1.8 to 1.2 (−33.3 %)" in text and text.endswith("Lowest cost: *tuned LQR* (J = 0.9, passive = 2).")


def test_force_limit_text_takes_the_controller_rows_only():
    rows = [{"controller": "lqr", "force limit (N)": 500.0, "peak body_acceleration": 9.0, "peak |u| (N)": 480.0,
             "time saturated (fraction)": 0.0},
            {"controller": "pismc", "force limit (N)": 0.0, "peak body_acceleration": 3.0, "peak |u| (N)": 900.0,
             "time saturated (fraction)": 0.0},
            {"controller": "pismc", "force limit (N)": 500.0, "peak body_acceleration": 3.5, "peak |u| (N)": 500.0,
             "time saturated (fraction)": 0.25}]
    text = appendix_a2.force_limit_text({"rows": rows})
    assert text.count("limit ") == 2 and "9 m/s²" not in text and "saturated 25 % of the time." in text
    assert appendix_a2.force_limit_text({"rows": rows}, "lqr").startswith("**This run (LQR):** limit 500.0")
    with pytest.raises(ValueError, match="controller.*'passive'"):
        appendix_a2.force_limit_text({"rows": rows}, "passive")


def test_road_error_within_target_needs_every_run_below_it():
    below = {"lqr": {"max_abs_road_error": 0.0049}, "pismc": {"max_abs_road_error": 0.001}}
    assert chapter4.road_error_within_target(below, 0.1) is True
    one_over = {**below, "pismc": {"max_abs_road_error": 0.0051}}  # the last run, not the first, breaks it
    assert chapter4.road_error_within_target(one_over, 0.1) is False
    assert chapter4.road_error_within_target(one_over, 0.1, fraction=0.06) is True
    with pytest.raises(ValueError, match="errors"):
        chapter4.road_error_within_target({}, 0.1)


def test_sensor_sets_text_counts_only_true_as_observable():
    rows = [{"sensors": "a", "A5 observable": True}, {"sensors": "b", "A5 observable": False},
            {"sensors": "c", "A5 observable": "not built"}]  # a truthy reason is not "observable"
    assert chapter4.sensor_sets_text(rows, "a") == "**This run:** 3 sensor sets compared; observable (A5): `a`; chosen: `a`."
    assert "observable (A5): none" in chapter4.sensor_sets_text(rows[1:], "b")


def test_assumptions_record_of_the_thesis_design_keeps_the_corless_tu_reading_where_it_exists():
    from qcar_lib.sim.design import make_design
    from qcar_lib.sim.observer_assumptions import check_assumptions

    d = make_design()
    assum = check_assumptions(d.A, d.B, d.observer.Cy, d.D, 1.26)
    rec = chapter4.assumptions_record(assum)
    with_reading = {k for k, a in assum.items() if "corless_tu_D" in a}
    assert with_reading and with_reading != set(assum)  # both branches of the record are exercised
    assert set(rec) == set(assum)
    for k, a in assum.items():
        assert rec[k]["holds"] == a["holds"] and rec[k]["name"] == a["name"]
        assert ("holds_corless_tu_D_reading" in rec[k]) == ("corless_tu_D" in a)
