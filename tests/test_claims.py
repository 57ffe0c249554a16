"""The claims ledger follows the numbers: fabricated measurements that satisfy or break each rule,
and the same rules fed by real simulations (chapter5_runs.claim_inputs)."""

import copy
import dataclasses

import numpy as np
import pytest

from qcar_lib.studies.chapter5 import study as chapter5, runs as chapter5_runs
from qcar_lib.studies import claims


def _m(peak, rms):
    return {"peak": peak, "rms": rms}


def _scenario(pismc, lqr, passive=2.0):
    """Metrics where every criterion of PISMC is ``pismc`` and of LQR ``lqr`` (same peak and RMS)."""
    crit = ("body_acceleration", "suspension_travel", "wheel_deflection")
    return {"pismc": {c: _m(pismc, pismc) for c in crit}, "lqr": {c: _m(lqr, lqr) for c in crit},
            "passive": {c: _m(passive, passive) for c in crit}}


@pytest.fixture
def good():
    """Measurements under which every claim holds."""
    return {
        "metrics": {"fig5_1": _scenario(0.5, 1.0), "RP1": _scenario(0.5, 1.0), "RP2": _scenario(0.5, 1.0)},
        "horizon": {"t_end": 5.0, "last_edge": {"fig5_1": 2.5, "RP1": 2.5, "RP2": 3.5}},
        "sigma": {"max_abs": 3.0, "delta": 15.0, "final_abs": 0.1, "fraction_inside": 1.0},
        "reaching": {"sigma0": 150.0, "delta": 15.0, "reached": True, "t_reach": 0.01, "deadline": 2.25},
        "estimates": {"lqr": {"body_acceleration": 0.01, "suspension_travel": 0.0, "wheel_deflection": 0.02},
                      "pismc": {"body_acceleration": 0.01, "suspension_travel": 0.0, "wheel_deflection": 0.02}},
        "measured": ["body_acceleration", "suspension_travel"],
        "road": {"lqr": 0.001, "pismc": 0.001},
        "bump_height": 0.1,
        "rho": {"positive": {"violations": 0, "outside": 10, "diverged": False},
                "negative": {"violations": 50, "outside": 50, "diverged": False}},
        "chattering": {"switching_bound": 0.4, "dt": 1e-4,
                       "thesis": {"rho": 3.0, "hf_fraction_layer": 1e-6, "hf_fraction_sign": 1e-6},
                       "decided": {"rho": 1e5, "hf_fraction_layer": 1e-4, "hf_fraction_sign": 0.9}},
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
    bad["metrics"]["fig5_1"]["pismc"]["body_acceleration"] = _m(0.5, 1.2)  # peak below, RMS above LQR's 1.0
    assert claims.judge_all(bad)["C2"]["verdict"] == "partly reproduced"


def test_c10_needs_handling_retained_within_tolerance(good):
    bad = copy.deepcopy(good)
    # ride better, wheel deflection 10 % worse than LQR: beyond the 5 % of RETAIN_TOL
    bad["metrics"]["fig5_1"]["pismc"]["wheel_deflection"] = _m(1.10, 1.10)
    v = claims.judge_all(bad)["C10"]
    assert v["verdict"] == "partly reproduced"
    assert v["values"]["improves_ride"] and not v["values"]["retains_handling"]
    ok = copy.deepcopy(good)
    ok["metrics"]["fig5_1"]["pismc"]["wheel_deflection"] = _m(1.04, 1.04)  # 4 %: retained
    assert claims.judge_all(ok)["C10"]["verdict"] == "reproduced"


def test_c4_needs_reaching_and_staying(good):
    # The old rule judged staying alone (from sigma(0) = 0); reaching from an off-surface start now counts too.
    m = copy.deepcopy(good)
    m["sigma"].update(max_abs=150.0, final_abs=0.3)  # leaves the layer: staying fails
    assert claims.judge_all(m)["C4"]["verdict"] == "partly reproduced"
    m["reaching"].update(reached=False, t_reach=None)  # never reaches either
    assert claims.judge_all(m)["C4"]["verdict"] == "not reproduced"
    late = copy.deepcopy(good)
    late["reaching"]["t_reach"] = 3.0  # reaches only after the bump has started
    assert claims.judge_all(late)["C4"]["verdict"] == "partly reproduced"
    assert not claims.judge_all(late)["C4"]["values"]["reaches"]


def test_estimation_and_road_thresholds(good):
    m = copy.deepcopy(good)
    m["estimates"]["pismc"]["wheel_deflection"] = 0.08  # 8 % > 5 %: one of six fails
    v = claims.judge_all(m)["C5"]
    assert v["verdict"] == "partly reproduced"
    # measured and unmeasured estimates apart: the failing one is the unmeasured wheel deflection
    assert v["values"]["verdict_measured"] == "reproduced"
    assert v["values"]["verdict_unmeasured"] == "partly reproduced"
    assert set(v["values"]["measured"]) == {f"{c}/{k}" for c in ("lqr", "pismc")
                                            for k in ("body_acceleration", "suspension_travel")}
    m["road"] = {"lqr": 0.006, "pismc": 0.006}  # 6 mm > 5 % of 0.1 m
    assert claims.judge_all(m)["C6"]["verdict"] == "not reproduced"


def test_rho_claim(good):
    m = copy.deepcopy(good)
    m["rho"]["negative"] = {"violations": 0, "outside": 0, "diverged": False}  # rho < 0 harmless
    assert claims.judge_all(m)["C8"]["verdict"] == "partly reproduced"
    m["rho"]["negative"]["diverged"] = True
    assert claims.judge_all(m)["C8"]["verdict"] == "reproduced"
    m["rho"]["positive"]["violations"] = 3
    assert claims.judge_all(m)["C8"]["verdict"] == "partly reproduced"


def test_c8_is_vacuous_if_the_positive_run_never_leaves_the_layer(good):
    m = copy.deepcopy(good)
    m["rho"]["positive"]["outside"] = 0  # the condition was never exercised
    v = claims.judge_all(m)["C8"]
    assert v["verdict"] == "not testable" and "never leaves" in v["note"]


def test_chattering_rule(good):
    m = copy.deepcopy(good)
    m["chattering"]["decided"]["hf_fraction_layer"] = 0.2  # 20 % of the energy above 30 Hz: chattering
    assert claims.judge_all(m)["C9"]["verdict"] == "not reproduced"


def test_c9_not_testable_where_the_sign_function_does_not_chatter(good):
    # At the thesis's rho = 3 neither a layer nor a sign function chatters: the rule cannot tell them apart.
    v = claims.judge_all(good)["C9"]
    assert v["values"]["verdict_thesis_rho"] == "not testable"
    assert "not testable at the thesis's values" in v["note"]
    m = copy.deepcopy(good)
    m["chattering"]["decided"]["hf_fraction_sign"] = 1e-5  # the deciding rho does not chatter either
    assert claims.judge_all(m)["C9"]["verdict"] == "not testable"


def test_missing_runs_are_not_testable(good):
    for key, cids in (("rho", ["C8"]), ("chattering", ["C9"]), ("reaching", ["C4"]),
                      ("estimates", ["C5"]), ("road", ["C6"])):
        m = copy.deepcopy(good)
        del m[key]
        v = claims.judge_all(m)
        for cid in cids:
            assert v[cid]["verdict"] == "not testable", (key, cid)
    m = copy.deepcopy(good)
    m["rho"]["positive"]["not_run"] = True
    assert claims.judge_all(m)["C8"]["verdict"] == "not testable"
    m = copy.deepcopy(good)
    del m["metrics"]["RP2"]
    assert claims.judge_all(m)["C7"]["verdict"] == "not testable"


def test_horizon_before_the_event_is_not_testable(good):
    # issue 15, break 4: t_end before the bump ends, or RP2's second bump outside the run
    m = copy.deepcopy(good)
    m["horizon"]["t_end"] = 2.0
    v = claims.judge_all(m)
    for cid in ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C9", "C10"):
        assert v[cid]["verdict"] == "not testable", cid
        assert "after t_end = 2 s" in v[cid]["note"]
    m = copy.deepcopy(good)
    m["horizon"]["t_end"] = 3.0  # RP2's second bump ends at 3.5 s
    v = claims.judge_all(m)
    assert v["C7"]["verdict"] == "not testable" and "RP2" in v["C7"]["note"]
    assert v["C1"]["verdict"] == "reproduced"


def test_change_against_passive_beside_the_verdict(good):
    m = copy.deepcopy(good)
    m["metrics"]["fig5_1"] = _scenario(2.5, 3.0, passive=2.0)  # PISMC beats LQR, both worse than passive
    v = claims.judge_all(m)["C2"]
    assert v["verdict"] == "reproduced"
    assert v["values"]["pismc_peak_vs_passive_pct"] == pytest.approx(25.0)
    assert v["values"]["lqr_rms_vs_passive_pct"] == pytest.approx(50.0)
    assert v["values"]["both_worse_than_passive"]
    assert "PISMC +25.0 %" in v["note"] and "LQR +50.0 %" in v["note"]
    text = claims.ledger_markdown(claims.judge_all(m))
    assert "+25.0 %" in text


def test_ledger_markdown_escapes_pipes(good):
    text = claims.ledger_markdown(claims.judge_all(good))
    rows = [r for r in text.splitlines() if r.startswith("| C")]
    assert len(rows) == 10
    for r in rows:  # 6 columns -> 7 unescaped pipes
        assert r.replace("\\|", "").count("|") == 7, r
    rob = {cid: {"label": "robust", "flips": [], "undecided": []} for cid in claims.CLAIMS}
    rob["C7"] = {"label": "fragile", "flips": [{"option": "rp2_second_bump_delay", "value": 0.5,
                                                 "verdict": "partly reproduced"}], "undecided": []}
    text = claims.ledger_markdown(claims.judge_all(good), rob)
    c7 = next(r for r in text.splitlines() if r.startswith("| C7 "))
    assert "fragile: flips at rp2_second_bump_delay=0.5 (partly reproduced)" in c7
    assert c7.replace("\\|", "").count("|") == 8


# ---------------------------------------------------------------------------
# The same rules fed by real simulations
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def literal(chapter5_literal):
    return chapter5_literal  # chapter5.compute(), built once per session (tests/conftest.py)


def test_claim_inputs_from_real_runs(literal):
    inp = literal["inputs"]
    design, sims = literal["design"], literal["sims"]
    # recomputed here from the stored runs, independently of claim_inputs
    r = sims["fig5_1"]["pismc"]
    assert inp["sigma"]["max_abs"] == pytest.approx(float(np.max(np.abs(r.sigma))))
    assert inp["sigma"]["delta"] == design.pismc.delta
    lq = sims["fig5_1"]["lqr"]
    err = np.max(np.abs(lq.criteria_hat["wheel_deflection"] - lq.criteria["wheel_deflection"]))
    assert inp["estimates"]["lqr"]["wheel_deflection"] == pytest.approx(
        err / np.max(np.abs(lq.criteria["wheel_deflection"])))
    assert inp["road"]["pismc"] == pytest.approx(float(np.max(np.abs(r.x_hat[:, 4] - r.x[:, 4]))))
    assert set(inp["measured"]) == {"body_acceleration", "suspension_travel"}  # the default sensors
    # the off-surface runs really start off the surface, and the rho > 0 one leaves the layer
    assert inp["reaching"]["sigma0"] == pytest.approx(chapter5_runs.SIGMA0_FACTOR * design.pismc.delta)
    assert sims["rho_positive_off_surface"]["pismc"].sigma[0] == pytest.approx(inp["reaching"]["sigma0"])
    assert inp["rho"]["positive"]["outside"] > 0
    assert inp["horizon"]["last_edge"]["RP2"] > inp["horizon"]["last_edge"]["RP1"]
    assert inp["metrics"]["fig5_1"]["passive"]["control_force"]["peak"] == 0.0
    verdicts = {k: v["verdict"] for k, v in literal["claims"].items()}
    assert set(verdicts) == set(claims.CLAIMS) and set(verdicts.values()) <= set(claims.VERDICTS)


def test_claim_inputs_without_runs_are_not_testable(literal):
    design, sims, roads = literal["design"], literal["sims"], literal["roads"]
    partial = {k: v for k, v in sims.items() if not k.startswith("rho_") and k != "fig5_1_off_surface"}
    inp = chapter5_runs.claim_inputs(design, partial, 0.1, roads)
    v = claims.judge_all(inp)
    assert v["C4"]["verdict"] == "not testable"
    assert v["C8"]["verdict"] == "not testable"
    assert v["C9"]["verdict"] == "not testable"


def test_break4_runs_that_cannot_decide_a_claim_are_not_testable():
    # issue 15, break 4, on real runs. t_end = 2 s (the bump starts at 2.25 s): nothing can be decided
    # (C8 because its runs were not made, include_rho=False)
    from qcar_lib.model.options import literal_interpretation

    res = chapter5.compute(interp=literal_interpretation(t_end=2.0), include_rho=False)
    for cid in ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9", "C10"):
        assert res["claims"][cid]["verdict"] == "not testable", cid
    # RP2's second bump (1 s after the first: 3.25-3.5 s) outside a 3 s run: C7 is not judged
    res = chapter5.compute(interp=literal_interpretation(t_end=3.0), include_rho=False)
    assert res["claims"]["C7"]["verdict"] == "not testable"
    assert "RP2's last road event ends at 3.5 s" in res["claims"]["C7"]["note"]
    assert res["claims"]["C1"]["verdict"] != "not testable"  # the Fig 5.1 bump is inside the run


def test_force_decomposition_sums_to_the_force(literal):
    d = chapter5_runs.force_decomposition(literal["design"], literal["sims"]["fig5_1"]["pismc"])
    u = literal["sims"]["fig5_1"]["pismc"].u
    assert d["total_minus_u"] < 1e-9 * np.max(np.abs(u))
    # the switching term is bounded by rho / |CB| (Section 5.1.1 values: about 0.39 N)
    p = literal["design"].pismc
    assert np.max(np.abs(d["switching"])) <= abs(p.rho / p.CB) + 1e-12


# ---------------------------------------------------------------------------
# A margin for every tolerance (issue 25, section 2)
# ---------------------------------------------------------------------------


def _just(x, side):
    """A tolerance a relative 1e-6 below or above ``x`` (in the direction of the number line)."""
    return x + side * 1e-6 * abs(x)


@pytest.mark.parametrize("cid", sorted(claims.TOLERANCES))
def test_margin_flips_the_verdict_of_the_rule_itself(good, cid):
    m = copy.deepcopy(good)
    # make C10's handling a 3 % loss to LQR so that its flip point lies inside the positive tolerances
    m["metrics"]["fig5_1"]["pismc"]["wheel_deflection"] = _m(1.03, 1.02)
    param, default, _ = claims.TOLERANCES[cid]
    g = claims.judge_all(m)[cid]["margin"]
    assert g["parameter"] == param and g["tolerance"] == default
    assert g["flips"], cid
    for f in g["flips"]:
        # the rule, called with its tolerance just below and just above the flip point, disagrees
        below = claims.judge_all(m, **{param: _just(f["at"], -1)})[cid]["verdict"]
        above = claims.judge_all(m, **{param: _just(f["at"], +1)})[cid]["verdict"]
        assert (below, above) == (f["below"], f["above"]) and below != above, (cid, f)
    # and between flip points the verdict does not change (each flip was found)
    pts = [f["at"] for f in g["flips"]]
    for lo, hi in zip(pts, pts[1:]):
        mids = np.linspace(lo, hi, 7)[1:-1]
        assert len({claims.judge_all(m, **{param: x})[cid]["verdict"] for x in mids}) == 1


def test_margin_values_are_the_measured_statistics(good):
    m = copy.deepcopy(good)
    m["estimates"]["pismc"]["wheel_deflection"] = 0.0448
    m["metrics"]["fig5_1"]["pismc"]["wheel_deflection"] = _m(1.03, 1.02)
    v = claims.judge_all(m)
    assert v["C5"]["margin"]["margin"] == pytest.approx(0.0448)
    assert v["C5"]["margin"]["text"] == "tolerance 5 %: reproduced down to 4.48 % (partly reproduced below)"
    assert v["C6"]["margin"]["margin"] == pytest.approx(0.001 / 0.1)
    assert v["C9"]["margin"]["margin"] == pytest.approx(1e-4)
    assert [f["at"] for f in v["C9"]["margin"]["flips"]] == pytest.approx([1e-4, 0.9])
    assert v["C9"]["margin"]["flips"][1]["above"] == "not testable"  # the sign function no longer exceeds it
    assert v["C10"]["margin"]["margin"] == pytest.approx(0.03)
    assert v["C1"]["margin"] is None  # no tolerance
    # a tolerance tighter than the statistic: the verdict is the other side's, and the text says so
    tight = claims.judge_all(m, follow_tol=0.04)["C5"]
    assert tight["verdict"] == "partly reproduced"
    assert tight["margin"]["text"] == "tolerance 4 %: partly reproduced up to 4.48 % (reproduced from there)"
    table = claims.ledger_markdown(v)
    assert "reproduced down to 4.48 %" in table and "no tolerance" in table


def test_tolerance_argument_is_checked():
    with pytest.raises(ValueError, match="follow_tol must be a finite number; got 'x'"):
        claims.judge_all({}, follow_tol="x")
    with pytest.raises(ValueError, match="chatter_fraction must be >= 0"):
        claims.judge_all({}, chatter_fraction=-0.1)


def test_margin_figure_draws_the_rule_verdict_against_tolerance(good):
    from qcar_lib.studies.chapter5 import figures as chapter5_figures

    m = copy.deepcopy(good)
    m["metrics"]["fig5_1"]["pismc"]["wheel_deflection"] = _m(1.03, 1.02)
    for cid in claims.TOLERANCES:
        d = chapter5_figures.verdict_against_tolerance(m, cid, n=200)
        x, v = d["tolerance"], d["verdict"]
        changes = [x[i] for i in range(1, len(x)) if v[i] != v[i - 1]]  # each change lands on a flip point
        assert changes == pytest.approx([f["at"] for f in d["margin"]["flips"]]), cid
    fig = chapter5_figures.tolerance_margin_figure(m)
    assert len(fig.axes) == len(claims.TOLERANCES)
    assert chapter5_figures.MARGIN_FIGURE == ("b3", "tolerance_margins")
    with pytest.raises(ValueError, match="cid must be one of"):
        chapter5_figures.verdict_against_tolerance(m, "C1")


# ---- one rule function per claim, and the one wrapper of the not-testable shape (issue 26)

#: what each claim needs, written here independently of ``claims.RULES``: the inputs (paths into
#: the inputs) whose absence makes it not testable, and the roads whose horizon it depends on
_NEEDS = {
    "C1": ([("metrics", "fig5_1")], ("fig5_1",)),
    "C2": ([("metrics", "fig5_1")], ("fig5_1",)),
    "C3": ([("metrics", "fig5_1")], ("fig5_1",)),
    "C4": ([("sigma",), ("reaching",)], ("fig5_1",)),
    "C5": ([("estimates",)], ("fig5_1",)),
    "C6": ([("road",)], ("fig5_1",)),
    "C7": ([("metrics", "RP1"), ("metrics", "RP2")], ("RP1", "RP2")),
    "C8": ([("rho",), ("rho", "positive"), ("rho", "negative")], ()),
    "C9": ([("chattering",), ("chattering", "decided")], ("fig5_1",)),
    "C10": ([("metrics", "fig5_1")], ("fig5_1",)),
}
_TOL = {"follow_tol": claims.FOLLOW_TOL, "retain_tol": claims.RETAIN_TOL, "chatter_fraction": claims.CHATTER_FRACTION}


def _without(m, path):
    m = copy.deepcopy(m)
    d = m
    for k in path[:-1]:
        d = d[k]
    del d[path[-1]]
    return m


def _wrapper_failures(good, rules):
    """(claim, case) where the shared wrapper over ``rules`` does not give what :data:`_NEEDS` says.

    Each missing input must give 'not testable' with a 'no ... run' note, each road of the claim
    ending after ``t_end`` 'not testable' with that road's gap as the note, and a gap on another
    road must leave the claim as it is on ``good`` (reproduced).
    """
    bad = []

    def judge(cid, m):
        try:
            return claims._judge_claim(cid, m, _TOL, rules)
        except Exception as exc:  # a rule run on inputs that are not there
            return {"verdict": "raised", "note": repr(exc)}

    for cid, (paths, roads) in _NEEDS.items():
        for path in paths:
            e = judge(cid, _without(good, path))
            if e["verdict"] != "not testable" or not e["note"].startswith("no "):
                bad.append((cid, "missing " + "/".join(path), e["verdict"]))
        for sc in ("fig5_1", "RP1", "RP2"):
            m = copy.deepcopy(good)
            m["horizon"]["last_edge"][sc] = m["horizon"]["t_end"] + 1.0
            e = judge(cid, m)
            if sc in roads and (e["verdict"] != "not testable" or not e["note"].startswith(f"{sc}'s last road event")):
                bad.append((cid, f"gap on {sc}", e["verdict"]))
            if sc not in roads and e["verdict"] != "reproduced":
                bad.append((cid, f"gap on {sc} (not its road)", e["verdict"]))
    return bad


def test_each_claim_has_its_own_rule_function_in_the_registry():
    assert list(claims.RULES) == list(claims.CLAIMS)
    judges = [r.judge for r in claims.RULES.values()]
    assert len(set(judges)) == len(judges)
    for cid, r in claims.RULES.items():
        assert r.judge.__name__ == f"_rule_{cid.lower()}", (cid, r.judge.__name__)


def test_judge_all_is_the_registry_in_a_loop(good, monkeypatch):
    """judge_all takes each verdict from RULES: a rule swapped in the registry changes that claim alone."""
    before = claims.judge_all(good, with_margins=False)
    rules = dict(claims.RULES)
    rules["C2"] = dataclasses.replace(rules["C2"], judge=lambda m, tol: ("not reproduced", {}, "swapped"))
    monkeypatch.setattr(claims, "RULES", rules)
    after = claims.judge_all(good, with_margins=False)
    assert after["C2"]["verdict"] == "not reproduced" and after["C2"]["note"] == "swapped"
    assert {c: v for c, v in after.items() if c != "C2"} == {c: v for c, v in before.items() if c != "C2"}


def test_shared_wrapper_makes_every_claim_not_testable_on_a_missing_input_or_a_horizon_gap(good):
    assert all(v["verdict"] == "reproduced" for v in claims.judge_all(good, with_margins=False).values())
    assert _wrapper_failures(good, claims.RULES) == []


def test_wrapper_check_catches_a_rule_that_ignores_the_horizon_or_a_missing_input(good):
    """The check above on registries built to break it: C5 blind to the horizon, C6 blind to a missing road."""
    rules = dict(claims.RULES)
    rules["C5"] = dataclasses.replace(rules["C5"], scenarios=())
    rules["C6"] = dataclasses.replace(rules["C6"], missing=lambda m: "")
    rules["C7"] = dataclasses.replace(rules["C7"], scenarios=("RP1", "RP2", "fig5_1"))
    assert _wrapper_failures(good, rules) == [("C5", "gap on fig5_1", "reproduced"),
                                              ("C6", "missing road", "raised"),
                                              ("C7", "gap on fig5_1 (not its road)", "not testable")]
