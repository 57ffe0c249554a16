"""Computed narration helpers: numbers in the notebooks' prose come from these, never typed in."""

import math

import pytest

from qcar_lib.publish import md_tables as report

M = {"passive": {"body_acceleration": {"peak": 8.0, "rms": 1.5}, "suspension_travel": {"peak": 0.08, "rms": 0.02},
                 "wheel_deflection": {"peak": 0.02, "rms": 0.0025}},
     "lqr": {"body_acceleration": {"peak": 10.0, "rms": 2.0}, "suspension_travel": {"peak": 0.10, "rms": 0.025},
             "wheel_deflection": {"peak": 0.018, "rms": 0.0025}}}


def test_percent_change_by_hand():
    assert report.pct_change(10.0, 8.0) == pytest.approx(25.0)
    assert report.pct_change(6.0, 8.0) == pytest.approx(-25.0)
    assert math.isnan(report.pct_change(1.0, 0.0))
    assert report.signed_pct(10.0, 8.0) == "+25 %" and report.signed_pct(6.0, 8.0) == "−25 %"
    assert report.signed_pct(1.0, 0.0) == "n/a"


def test_quantity_converts_to_the_display_unit():
    assert report.quantity("suspension_travel", 0.0854) == "8.54 cm"
    assert report.quantity("body_acceleration", 8.149) == "8.149 m/s²"
    with pytest.raises(ValueError, match="criterion must be one of"):
        report.quantity("travel", 1.0)


def test_compare_criterion_sentence():
    s = report.compare_criterion(M, "wheel_deflection", "lqr", ["passive"])
    assert s == "LQR: peak 1.8 cm, RMS 0.25 cm; against passive peak −10 %, RMS +0 %"
    with pytest.raises(ValueError, match="'pismc' is not in metrics"):
        report.compare_criterion(M, "wheel_deflection", "pismc", ["lqr"])


def test_comparison_sentences_cover_every_criterion():
    text = report.comparison_sentences(M, "lqr", ["passive"])
    assert text.count("\n") == 2 and "**body acceleration**" in text and "+25 %" in text
