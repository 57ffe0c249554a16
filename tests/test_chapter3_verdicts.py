"""The verdicts of notebook 02_pismc, moved into qcar_lib.studies.chapter3 (issue 26: the notebook calls and shows).

Each verdict is checked on both of its outcomes, on rows built to make a wrong rule (the first row,
a match by name, the last row of a sweep) give the wrong answer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qcar_lib.studies import chapter3
from qcar_lib.sim import lqr
from qcar_lib.model.quarter_car import QuarterCarParams


def _row(name, K, dev):
    return {"reading": name, "K": None if K is None else np.full(5, K, float), "max_abs_dev": dev,
            "max_rel_dev": dev / 10.0, "note": ""}


def test_closest_reading_of_the_thesis_candidates_finds_the_typo_row_by_its_gain():
    p = QuarterCarParams()
    cands = lqr.derivation_candidates(p, lqr.Q_WEIGHT, lqr.R_WEIGHT)
    typo_K = lqr.design_lqr(p, lqr.Q_WEIGHT, lqr.R_WEIGHT, "A_star", b_matrix_choice="as_printed").K
    v = chapter3.closest_reading(cands, typo_K)
    finite = [c for c in cands if np.isfinite(c["max_abs_dev"])]
    assert v["best"]["max_abs_dev"] == min(c["max_abs_dev"] for c in finite)
    assert np.allclose(v["typo"]["K"], typo_K[0]) and "printed B typo" in v["typo"]["reading"]
    assert v["unsolved"] == [c["reading"] for c in cands if c["K"] is None] and len(v["unsolved"]) == 1
    assert v["typo_only_in_print"] is bool(v["typo"]["max_abs_dev"] > v["best"]["max_abs_dev"])
    text = chapter3.closest_reading_text(v, lqr.Q_WEIGHT, lqr.R_WEIGHT)
    assert text.startswith("**This run:** the closest reading is *" + v["best"]["reading"])
    assert v["unsolved"][0] in text


def test_closest_reading_takes_the_smallest_deviation_not_the_first_row():
    v = chapter3.closest_reading([_row("far", 1.0, 5.0), _row("near", 2.0, 0.5), _row("none", None, math.nan)])
    assert v["best"]["reading"] == "near" and v["typo"] is None and v["typo_only_in_print"] is None
    assert v["unsolved"] == ["none"]
    assert "With the printed B(1) typo" not in chapter3.closest_reading_text(v, 100.0, 0.1)


def test_closest_reading_matches_the_typo_by_gain_not_by_name():
    rows = [_row("a typo-free reading", 1.0, 0.5), _row("plain name", 3.0, 9.0), _row("typo in the name", 4.0, 7.0)]
    v = chapter3.closest_reading(rows, typo_K=np.full((1, 5), 3.0))
    assert v["typo"]["reading"] == "plain name" and v["typo_only_in_print"] is True
    assert "the typo is in the printing only" in chapter3.closest_reading_text(v, 100.0, 0.1)


def test_closest_reading_says_when_the_typo_is_closer_than_the_best_reading_would_allow():
    rows = [_row("a", 1.0, 0.5), _row("b", 3.0, 0.5)]  # tie: the typo is not farther than the best
    v = chapter3.closest_reading(rows, typo_K=np.full(5, 3.0))
    assert v["typo_only_in_print"] is False
    assert "the typo is in the printing only" not in chapter3.closest_reading_text(v, 100.0, 0.1)


def test_closest_reading_without_a_finite_row_names_the_candidates():
    with pytest.raises(ValueError, match="candidates.*'none'"):
        chapter3.closest_reading([_row("none", None, math.nan)])


def _runs(effects, changes, base=1.0):
    inv = {"CB": 1.0, "CD_over_CB": -2.0, "rho_over_abs_CB": 3.0, "delta_over_abs_CB": 15.0}
    rows = [{"index": j, "state": f"x{j}", "effect": e, "peak_body_acceleration": 1.0, "max_abs_sigma": 1.0,
             "max_rel_change": c} for j, (e, c) in enumerate(zip(effects, changes))]
    return {"prediction": {"invariants": inv, "inert": [r["index"] for r in rows if r["effect"] == "none"]},
            "base": {"peak_body_acceleration": base, "max_abs_sigma": 1.0}, "rows": rows}


def test_dependence_summary_agreement_and_its_sentence():
    full = _runs(["live", "live", "none", "none", "live"], [0.1, 0.2, 0.0, 0.0, 0.3])
    obs = _runs(["live", "live", "observer correction only", "observer correction only", "live"],
                [0.1, 0.05, 1e-4, 2e-4, 0.3], base=2.0)
    s = chapter3.dependence_summary(full, obs)
    assert s["inert"] == [3, 4] and s["max_change_inert_full"] == 0.0
    assert s["max_change_not_live_observed"] == 2e-4 and s["min_change_live_observed"] == 0.05
    assert s["disagreements"] == [] and s["base_observed"] == 2.0
    text = chapter3.dependence_text(s)
    assert "C3, C4" in text and text.endswith("Prediction and simulation agree on every entry.")


def test_dependence_summary_reports_a_contradiction():
    full = _runs(["live", "live", "none", "none", "live"], [0.1, 0.0, 0.5, 0.0, 0.3])  # C2 unchanged, C3 changed
    obs = _runs(["live"] * 5, [0.1] * 5)
    s = chapter3.dependence_summary(full, obs)
    assert len(s["disagreements"]) == 2
    text = chapter3.dependence_text(s)
    assert "Disagreements: C2 (x1): predicted live" in text and "C3 (x2): predicted no effect" in text


def test_boundary_layer_text_both_ways():
    inside = chapter3.boundary_layer_text({"max_abs_sigma": 1.0, "outside": 0, "violations": 0}, 15.0)
    outside = chapter3.boundary_layer_text({"max_abs_sigma": 20.0, "outside": 1, "violations": 0}, 15.0)
    assert inside.endswith("as Chapter 3 expects with the exact disturbance.")
    assert outside.endswith("The state leaves the boundary layer.")


def test_chattering_trend_compares_the_extreme_layers_whatever_the_row_order():
    rows = [{"delta": 50.0, "total_variation_u_N": 10.0}, {"delta": 200.0, "total_variation_u_N": 300.0},
            {"delta": 1.0, "total_variation_u_N": 100.0}]  # neither first nor last row is the thinnest-thickest pair
    t = chapter3.chattering_trend(rows)
    assert (t["thin"], t["thick"], t["tv_thin"], t["tv_thick"]) == (1.0, 200.0, 100.0, 300.0)
    assert t["thicker_chatters_less"] is False
    assert "does **not** chatter less" in chapter3.chattering_text(t)
    t2 = chapter3.chattering_trend([rows[0], rows[2]])  # thickest first in the list
    assert t2["thick"] == 50.0 and t2["thicker_chatters_less"] is True
    assert "as Section 5.2 says" in chapter3.chattering_text(t2) and "(−90 %)" in chapter3.chattering_text(t2)


def test_chattering_trend_of_no_rows_is_an_error():
    with pytest.raises(ValueError, match="rows"):
        chapter3.chattering_trend([])
