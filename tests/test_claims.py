"""The claims ledger follows the numbers: fabricated measurements that satisfy or break each rule."""

import copy

import pytest

from qcar_lib import claims


def _m(peak, rms):
    return {"peak": peak, "rms": rms}


def _scenario(pismc, lqr):
    """Metrics where every criterion of PISMC is ``pismc`` and of LQR ``lqr`` (same peak and RMS)."""
    crit = ("body_acceleration", "suspension_travel", "wheel_deflection")
    return {"PISMC": {c: _m(pismc, pismc) for c in crit}, "LQR": {c: _m(lqr, lqr) for c in crit},
            "passive": {c: _m(2.0, 2.0) for c in crit}}


@pytest.fixture
def good():
    """Measurements under which every claim holds."""
    return {
        "metrics": {"fig5_1": _scenario(0.5, 1.0), "RP1": _scenario(0.5, 1.0), "RP2": _scenario(0.5, 1.0)},
        "sigma": {"max_abs": 3.0, "delta": 15.0, "final_abs": 0.1, "fraction_inside": 1.0},
        "estimates": {"LQR": {"body_acceleration": 0.01, "suspension_travel": 0.0, "wheel_deflection": 0.02},
                      "PISMC": {"body_acceleration": 0.01, "suspension_travel": 0.0, "wheel_deflection": 0.02}},
        "road": {"LQR": 0.001, "PISMC": 0.001},
        "bump_height": 0.1,
        "rho": {"positive": {"violations": 0, "outside": 10, "diverged": False},
                "negative": {"violations": 50, "outside": 50, "diverged": False}},
        "chattering": {"hf_fraction_pismc": 1e-4, "hf_fraction_lqr": 1e-6, "tv_pismc": 10.0, "tv_lqr": 5.0,
                       "switching_bound": 0.4},
    }


def test_all_reproduced_when_every_rule_holds(good):
    verdicts = {k: v["verdict"] for k, v in claims.judge_all(good).items()}
    assert set(verdicts) == set(claims.CLAIMS)
    assert all(v == "reproduced" for v in verdicts.values()), verdicts


def test_pismc_worse_than_lqr_breaks_the_comparative_claims(good):
    bad = copy.deepcopy(good)
    for sc in ("fig5_1", "RP1", "RP2"):
        bad["metrics"][sc] = _scenario(1.5, 1.0)  # PISMC 50 % worse everywhere
    v = claims.judge_all(bad)
    for cid in ("C1", "C2", "C3", "C7", "C10"):
        assert v[cid]["verdict"] == "not reproduced", cid
    assert v["C5"]["verdict"] == "reproduced"  # the observer claims do not depend on it


def test_peak_better_rms_worse_is_partly(good):
    bad = copy.deepcopy(good)
    bad["metrics"]["fig5_1"]["PISMC"]["body_acceleration"] = _m(0.5, 1.2)  # peak below, RMS above LQR's 1.0
    assert claims.judge_all(bad)["C2"]["verdict"] == "partly reproduced"


def test_c10_needs_handling_retained_within_tolerance(good):
    bad = copy.deepcopy(good)
    # ride better, wheel deflection 10 % worse than LQR: beyond the 5 % of RETAIN_TOL
    bad["metrics"]["fig5_1"]["PISMC"]["wheel_deflection"] = _m(1.10, 1.10)
    v = claims.judge_all(bad)["C10"]
    assert v["verdict"] == "partly reproduced"
    assert v["values"]["improves_ride"] and not v["values"]["retains_handling"]
    ok = copy.deepcopy(good)
    ok["metrics"]["fig5_1"]["PISMC"]["wheel_deflection"] = _m(1.04, 1.04)  # 4 %: retained
    assert claims.judge_all(ok)["C10"]["verdict"] == "reproduced"


def test_sigma_outside_layer_then_back_is_partly(good):
    m = copy.deepcopy(good)
    m["sigma"].update(max_abs=150.0, final_abs=0.3)
    assert claims.judge_all(m)["C4"]["verdict"] == "partly reproduced"
    m["sigma"].update(final_abs=40.0)
    assert claims.judge_all(m)["C4"]["verdict"] == "not reproduced"


def test_estimation_and_road_thresholds(good):
    m = copy.deepcopy(good)
    m["estimates"]["PISMC"]["wheel_deflection"] = 0.08  # 8 % > 5 %: one of six fails
    assert claims.judge_all(m)["C5"]["verdict"] == "partly reproduced"
    m["road"] = {"LQR": 0.006, "PISMC": 0.006}  # 6 mm > 5 % of 0.1 m
    assert claims.judge_all(m)["C6"]["verdict"] == "not reproduced"


def test_rho_claim(good):
    m = copy.deepcopy(good)
    m["rho"]["negative"] = {"violations": 0, "outside": 0, "diverged": False}  # rho < 0 harmless
    assert claims.judge_all(m)["C8"]["verdict"] == "partly reproduced"
    m["rho"]["negative"]["diverged"] = True
    assert claims.judge_all(m)["C8"]["verdict"] == "reproduced"
    m["rho"]["positive"]["violations"] = 3
    assert claims.judge_all(m)["C8"]["verdict"] == "partly reproduced"


def test_chattering_rule(good):
    m = copy.deepcopy(good)
    m["chattering"]["hf_fraction_pismc"] = 0.2  # 20 % of the energy above 30 Hz: chattering
    assert claims.judge_all(m)["C9"]["verdict"] == "not reproduced"


def test_ledger_markdown_escapes_pipes(good):
    text = claims.ledger_markdown(claims.judge_all(good))
    rows = [r for r in text.splitlines() if r.startswith("| C")]
    assert len(rows) == 10
    for r in rows:  # 4 columns -> 5 unescaped pipes
        assert r.replace("\\|", "").count("|") == 5, r
