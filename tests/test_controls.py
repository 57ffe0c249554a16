"""Controls are runs (issue 25, section 1): every claim's negative control is judged 'not reproduced' and its
positive control 'reproduced' by the unchanged rule, each from its own simulations; a control built from
numbers edited after the runs (the old swap of PISMC's and LQR's values) is rejected."""

import copy
import re
from pathlib import Path

import numpy as np
import pytest

from qcar_lib.studies.chapter5 import study as chapter5, controls
from qcar_lib.studies import claims
from qcar_lib.model.quarter_car import CRITERIA

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def literal():
    return chapter5.compute(include_chattering=False)


@pytest.fixture(scope="module")
def search_rows(literal):
    return controls.performance_search(literal["design"], literal["roads"])  # read by two tests


@pytest.fixture(scope="module")
def ctrl(literal):
    return controls.controls(literal["design"], literal["sims"], literal["inputs"], literal["roads"], keep_runs=True)


@pytest.mark.parametrize("cid", list(claims.CLAIMS))
def test_negative_control_is_not_reproduced(ctrl, cid):
    neg = ctrl[cid]["negative"]
    assert neg["expected"] == "not reproduced"
    assert neg["changes"], "a control must change something from the literal reading"
    if neg["reason"]:  # C8: only its rho > 0 half can be made false; the rho < 0 half has no physical case
        assert cid == "C8"
        v = neg["values"]
        assert neg["verdict"] == "partly reproduced"
        assert v["positive"]["violations"] > 0 and v["positive"]["outside"] > 0  # the rho > 0 half fails, on runs
    else:
        assert neg["verdict"] == "not reproduced", (cid, neg["note"])


@pytest.mark.parametrize("cid", list(claims.CLAIMS))
def test_positive_control_is_reproduced(ctrl, cid):
    pos = ctrl[cid]["positive"]
    assert pos["expected"] == "reproduced" and pos["reason"] is None
    assert pos["changes"]
    assert pos["verdict"] == "reproduced", (cid, pos["note"])


@pytest.mark.parametrize("cid", list(claims.CLAIMS))
def test_control_values_are_recomputed_from_its_own_runs(ctrl, cid):
    for side in ("negative", "positive"):
        s = ctrl[cid][side]
        controls.verify(s)  # fingerprints and values from the kept runs, judged again
        sims = s["_runs"]["sims"]
        # the runs are SimResults of the case's own design, not the literal ones
        assert all(type(r).__name__ == "SimResult" for d in sims.values() for r in d.values())
    if cid in ("C1", "C2", "C3"):  # independently of claim_inputs: the peak of the stored signal itself
        crit = {"C1": "wheel_deflection", "C2": "body_acceleration", "C3": "suspension_travel"}[cid]
        for side in ("negative", "positive"):
            s = ctrl[cid][side]
            for c in ("pismc", "lqr"):
                r = s["_runs"]["sims"]["fig5_1"][c]
                assert s["values"][f"{c}_peak"] == pytest.approx(float(np.max(np.abs(r.criteria[crit]))), rel=1e-12)


@pytest.mark.parametrize("cid", list(claims.CLAIMS))
def test_control_with_an_edited_number_is_rejected(ctrl, cid):
    for side in ("negative", "positive"):
        s = copy.copy(ctrl[cid][side])
        s["values"] = copy.deepcopy(s["values"])
        _edit_first_number(s["values"])
        with pytest.raises(ValueError, match="not the values of its runs"):
            controls.verify(s)
        t = dict(ctrl[cid][side], runs={**ctrl[cid][side]["runs"]})
        t["runs"][next(iter(t["runs"]))] = "0" * 16  # a run that is not the one judged
        with pytest.raises(ValueError, match="fingerprints"):
            controls.verify(t)


def _edit_first_number(d) -> bool:
    for k, v in d.items():
        if isinstance(v, dict):
            if _edit_first_number(v):
                return True
        elif isinstance(v, (float, np.floating)) and not isinstance(v, bool) and np.isfinite(v) and v != 0:
            d[k] = 1.5 * v
            return True
        elif isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)):
            d[k] = v + 1
            return True
    return False


def test_the_old_swap_approach_would_be_rejected(literal, ctrl):
    # the old counterfactual: the literal runs' numbers with the larger value of each comparison given to PISMC
    def swap(metrics):
        out = {}
        for sc, d in metrics.items():
            p, q = d["pismc"], d["lqr"]
            out[sc] = {**d, "pismc": {k: {s: max(p[k][s], q[k][s]) for s in p[k]} for k in p},
                       "lqr": {k: {s: min(p[k][s], q[k][s]) for s in p[k]} for k in p}}
        return out

    edited = claims.judge_all(dict(literal["inputs"], metrics=swap(literal["inputs"]["metrics"])))["C2"]
    assert edited["verdict"] == "not reproduced"  # it "passes" as a negative control ...
    fake = dict(ctrl["C2"]["negative"], verdict=edited["verdict"], values=edited["values"])
    fake["_runs"] = dict(fake["_runs"], design=literal["design"], sims=literal["sims"])
    fake["runs"] = {f"{sc}/{c}": controls.fingerprint(r) for sc, d in literal["sims"].items() for c, r in d.items()}
    with pytest.raises(ValueError):  # ... but its numbers are not those of any run
        controls.verify(fake)


def test_monkeypatching_the_simulate_path_changes_the_controls(literal, monkeypatch):
    # the controls are computed through simulate: perturb what it returns (every stored state x 1.01, and
    # C9's held-step force x 1.01) and the controls' values move with it
    import qcar_lib.studies.chapter5.runs as runs
    import qcar_lib.sim.simulate as sim

    args = (literal["design"], literal["sims"], literal["inputs"], literal["roads"])
    before = controls.controls(*args, claims=["C2", "C6", "C9"])
    orig, orig_loop = sim.stored_result, runs._switching_loop

    def scaled(loops, shared, roads, rate_of, t, Z, *rest):
        return orig(loops, shared, roads, rate_of, t, 1.01 * Z, *rest)

    def scaled_loop(*a):
        u, s = orig_loop(*a)
        return u * 1.01 + np.sin(np.arange(u.size)) * 1e-3 * np.max(np.abs(u)), s

    monkeypatch.setattr(sim, "stored_result", scaled)
    monkeypatch.setattr(runs, "_switching_loop", scaled_loop)
    after = controls.controls(*args, claims=["C2", "C6", "C9"])
    for cid in ("C2", "C6", "C9"):
        for side in ("negative", "positive"):
            assert after[cid][side]["values"] != before[cid][side]["values"], (cid, side)
            assert after[cid][side]["runs"] != before[cid][side]["runs"], (cid, side)


def test_no_edited_control_code_is_left_in_the_library():
    pat = re.compile(r"\bswapped\b|larger value of each|relabel")
    hits = [f"{p.name}:{i}" for p in (ROOT / "qcar_lib").rglob("*.py")
            for i, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert hits == []
    assert not hasattr(chapter5, "counterfactuals")


def test_changes_name_what_differs_from_the_literal_reading(ctrl):
    assert ctrl["C2"]["negative"]["changes"] == {"k_sign": "lqr"}
    assert ctrl["C4"]["positive"]["changes"] == {"rho": 1e5}
    assert ctrl["C9"]["negative"]["changes"] == {"c9_dt": 1e-3}
    assert ctrl["C5"]["negative"]["changes"] == {"sensors": "body_displacement", "observer_pole_scale": 0.1,
                                                 "K_obs": 0.0}


def test_run_case_names_an_unknown_claim():
    with pytest.raises(ValueError, match="claim must be one of .*'C11'"):
        controls.run_case("C11", {"case": "x"}, None, {}, 0.1)


def test_c4_starts_off_the_surface_through_the_body_velocity(literal):
    # section 5: s(0) = 0 as (3.4) defines it; sigma(0) from the plant's own state
    r = literal["sims"]["fig5_1_off_surface"]["pismc"]
    d = literal["design"]
    assert r.s[0].tolist() == [0.0]
    assert r.x[0, 0] > 0 and r.x_hat[0, 0] == r.x[0, 0] and np.all(r.x[0, 1:] == 0)
    assert r.sigma[0] == pytest.approx(10 * d.pismc.delta)
    reach = literal["inputs"]["reaching"]
    assert reach["t_reach_ideal"] == pytest.approx(
        ((150 - 15) + 15 * np.log(10)) / 3.0)  # ((s0 - d) + d ln(s0/d)) / rho at the thesis's rho
    assert reach["after_bump"]["returns"] in (True, False)
    assert "the reaching law alone" in literal["claims"]["C4"]["note"]


def test_after_bump_tells_a_return_from_a_stay_outside():
    from types import SimpleNamespace

    from qcar_lib.studies.chapter5.runs import after_bump

    t = np.linspace(0, 5, 501)
    back = SimpleNamespace(t=t, sigma=np.where((t > 2.5) & (t < 3.0), 40.0, 1.0), truncated=False)
    out = SimpleNamespace(t=t, sigma=np.where(t > 2.5, 40.0, 1.0), truncated=False)
    assert after_bump(back, 15.0, 2.5)["returns"] and after_bump(back, 15.0, 2.5)["t_return"] == pytest.approx(3.0)
    assert not after_bump(out, 15.0, 2.5)["returns"]


def test_c9_is_decided_below_the_held_layers_step_bound(literal):
    rows = chapter5.c9_step_sweep(literal["design"], literal["roads"]["fig5_1"], chapter5.C9_STEPS_QUICK)
    bound = chapter5.layer_step_bound(literal["design"].pismc.delta, chapter5.RHO_C9)
    assert bound == pytest.approx(2 * 15.0 / 1e5)
    for r in rows:  # below the bound the layer holds, above it chatters: the sweep finds the bound
        assert r["verdict"] == ("reproduced" if r["dt"] < bound else "not reproduced"), r
    assert [r["decides"] for r in rows].count(True) == 1
    assert chapter5.C9_DT < bound


def test_docs_controls_blocks_match_a_fresh_computation(literal, ctrl, search_rows):
    text = (ROOT / "docs" / "controls.md").read_text()
    fresh = chapter5.docs_blocks(ctrl=ctrl, res=literal, search=search_rows)
    assert set(fresh) == {"controls", "c9_steps", "search", "numerics"}
    for name, body in fresh.items():
        m = re.search(rf"<!-- {name}:start -->\n(.*?)\n<!-- {name}:end -->", text, re.S)
        assert m, f"docs/controls.md has no generated {name} block"
        assert m.group(1) == body, f"docs/controls.md's {name} block is stale: regenerate it (chapter5.docs_blocks)"


def test_numerics_say_what_is_true_of_the_gain_and_the_step(literal):
    from qcar_lib.studies.chapter5 import replication_report as chapter5_report

    gm = chapter5_report.gain_match(literal["design"])
    assert gm["largest_at"] == 5 and gm["beyond_rounding"] == [3, 5]  # -2652.10 vs -2652.6, -6531.01 vs -6530.2
    ps = chapter5_report.peak_sampling_error(literal["design"], literal["roads"])
    assert ps["largest"]["rel_diff"] > 1e-6  # the old sentence ('within 1e-6 of each peak') is false
    text = chapter5_report.numerics_markdown(gm, ps)
    assert "not to its rounding" in text and f"{ps['largest']['rel_diff']:.2g}" in text
    from qcar_lib.model.options import OPTIONS
    assert not any("to its rounding" in o[2] and "not to its rounding" not in o[2] for o in OPTIONS.values())
    assert "within 1e-6 of each criterion's peak" not in OPTIONS["dt"][2]


def test_no_positive_performance_case_under_the_corrected_sign(search_rows):
    # docs/controls.md says so: under k_sign=lqr no disturbance reading and no rho of the search makes all five
    # performance claims hold; under the printed sign some do (the positive controls are among them)
    rows = search_rows
    held = {ks: [r for r in rows if r["k_sign"] == ks and all(r[c] == "reproduced" for c in claims.PERFORMANCE_CLAIMS)]
            for ks in ("as_printed", "lqr")}
    assert held["lqr"] == [] and held["as_printed"]
    assert any(r["disturbance_estimate"] == "none" and r["rho"] == 3.0 for r in held["as_printed"])
