"""Referee-proof verdicts (issue 11): the literal-reading rule, the new readings, true-plant sensors,
the readings grid, the robustness labels and the README kept equal to a fresh computation."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from qcar_lib.studies.chapter5 import study as chapter5, replication_report as chapter5_report
from qcar_lib.studies import claims
from qcar_lib.sim import observer, observer_assumptions
from qcar_lib.model import options
from qcar_lib.model.quarter_car import QuarterCarParams
from qcar_lib.model.options import OPTIONS, Interpretation, Option, literal_interpretation, literal_rule_violations
from qcar_lib.model.road import rp1
from qcar_lib.sim.loop import build_loop
from qcar_lib.sim.simulate import simulate, simulate_reference
from qcar_lib.sim.design import loop_for, make_design

# ---------------------------------------------------------------------------
# 1. The literal reading is the default
# ---------------------------------------------------------------------------


def test_every_default_is_the_buildable_literal_reading():
    assert literal_rule_violations() == []
    assert Interpretation() == literal_interpretation()
    assert Interpretation().k_sign == "as_printed"
    assert Interpretation().disturbance_estimate == "road_height"
    for name, o in OPTIONS.items():  # every option records its literal reading (or why there is none)
        assert isinstance(o, Option)
        assert o.literal is not None or o.literal_note, name
        choices, default, reason = o  # still unpacks as (choices, default, reason)
        assert default == o.default


def test_literal_rule_rejects_a_correction_as_default():
    # a case built to break the rule: the literal choice is buildable but the default is the correction
    bad = dict(OPTIONS, k_sign=Option(("as_printed", "lqr"), "lqr", "a correction as default", literal="as_printed"))
    assert any(v.startswith("k_sign") for v in literal_rule_violations(bad))
    # a literal reading set aside without saying why
    bad = dict(OPTIONS, observer_design_model=Option(("A", "A_star"), "A", "r", literal="A_star", buildable=False))
    assert any(v.startswith("observer_design_model") for v in literal_rule_violations(bad))


def test_literal_observer_design_cannot_be_built():
    # the stated reason in OPTIONS: acker on A* leaves an eigenvalue of A - L C at about +1e5 1/s
    with pytest.raises(ValueError, match="unstable"):
        make_design(interp=replace(Interpretation(), observer_design_model="A_star"))
    assert not OPTIONS["observer_design_model"].buildable
    assert "about +1e5 1/s" in OPTIONS["observer_design_model"].literal_note
    lam = chapter5_report.literal_observer_pole(make_design())
    assert 4.5 < np.log10(lam) < 5.5  # the number in the note, computed
    # the same computation on the design the default uses (poles placed on A) is stable
    des = make_design()
    ev = observer.literal_design_error_poles(des.params, des.observer.poles, des.observer.sensors, des.A, des.B)
    assert np.max(ev.real) < 0


def test_plant_road_input_has_one_buildable_choice():
    assert OPTIONS["plant_road_input"].choices == ("road_rate",)
    with pytest.raises(ValueError, match="plant_road_input"):
        Interpretation(plant_road_input="road_height")
    # the number in its note: the integral of the 0.1 m, 0.25 s RP1 bump (closed form a (t2 - t1) / 2)
    assert "0.0125 m s" in OPTIONS["plant_road_input"].literal_note
    t = np.linspace(0, 5, 50001)
    assert np.trapezoid(rp1().height(t), t) == pytest.approx(0.1 * 0.25 / 2, rel=1e-6)


def test_single_output_contradicts_the_reported_rank_6():
    r = observer_assumptions.single_output_rank_bound()
    assert r["rank_top"] == 4 and r["bound"] == 5 and r["reported"] == 6
    assert max(r["ranks"].values()) == 5  # no single sensor reaches 6
    assert "4 + 1 = 5" in OPTIONS["sensors"].literal_note
    # the default three sensors do give 6 (the check it was chosen by)
    p = QuarterCarParams()
    from qcar_lib.model.quarter_car import active_matrices

    A, B, _ = active_matrices(p)
    Cy, _ = observer.sensor_matrices(p, Interpretation().sensors, B)
    assert np.linalg.matrix_rank(np.block([[A, B], [Cy, np.zeros((3, 1))]])) == 6


def test_full_state_sensors_are_the_identity_and_buildable():
    p = QuarterCarParams()
    Cy, Dy = observer.sensor_matrices(p, "full_state")
    np.testing.assert_array_equal(Cy, np.eye(5))
    assert not Dy.any()
    des = make_design(interp=replace(Interpretation(), sensors="full_state"))
    res = simulate(loop_for(des, "pismc"), rp1(), t_end=3.0)
    # buildable and estimating the road (within 1 cm of the 10 cm bump; 03_observer compares the sets)
    assert np.max(np.abs(res.x_hat[:, 4] - res.x[:, 4])) < 0.01


def test_options_markdown_has_the_literal_column():
    text = options.options_markdown()
    head = text.splitlines()[0]
    assert "literal" in head
    rows = [r for r in text.splitlines()[2:]]
    assert len(rows) == len(OPTIONS)
    for r in rows:
        assert r.replace("\\|", "").count("|") == 6, r
    assert "`A_star` (not buildable)" in text


# ---------------------------------------------------------------------------
# The road-height reading and the sensors of the true plant
# ---------------------------------------------------------------------------


def test_road_height_reading_matches_the_reference():
    des = make_design()
    ctrl = des.pismc
    lp = build_loop(ctrl, observer=des.observer, disturbance_estimate="road_height")
    res = simulate(lp, rp1(), t_end=3.0)
    ref = simulate_reference(ctrl, rp1(), observer=des.observer, disturbance_estimate="road_height", t_end=3.0,
                             rtol=1e-12, atol=1e-14)
    a = ref["criteria"]["body_acceleration"]
    assert np.max(np.abs(res.criteria["body_acceleration"] - a)) < 1e-6 * np.max(np.abs(a))
    # f_hat is the estimated road height itself
    np.testing.assert_allclose(res.f_hat, res.x_hat[:, 4], rtol=0, atol=1e-15)


def _hand_reference(des, plant, controller, t, sensors_of="true"):
    """Plant + observer + controller written out by hand (no library loop), on the time grid ``t``.

    ``sensors_of='true'``: the sensors read the true plant; ``'design'``: the old, wrong
    assumption that they read the design model (the case the test must reject).
    """
    from qcar_lib.model.quarter_car import active_matrices

    A_t, B_t, D = active_matrices(plant)  # the true plant
    A_d, B_d, _ = active_matrices(des.params)  # the design model the observer runs
    obs = des.observer
    L_eff = obs.L + obs.gamma * obs.G @ obs.K_obs
    road = rp1()

    def meas(x, u, A, B):  # accelerometer, travel transducer, body displacement (the default sensors)
        return np.array([A[0] @ x + B[0, 0] * u, x[2] - x[3], x[2]])

    def force(xh, s, nu0, dDy):
        if controller == "lqr":
            return float(-des.lqr.K[0] @ xh)
        p = des.pismc
        sig = p.C[0] @ xh - s

        def resid(u):  # u = K xhat - (CB)^-1 CD what - (CB)^-1 rho phi, what = gamma K_obs nu(u)
            what = obs.gamma * obs.K_obs[0] @ (nu0 + dDy * u)
            return u - (p.K[0] @ xh - p.CD * what / p.CB - p.rho * sig / (abs(sig) + p.delta) / p.CB)

        return brentq(resid, -1e6, 1e6, xtol=1e-13)

    def rhs(t, z):
        x, xh, s = z[:5], z[5:10], z[10] if controller == "pismc" else 0.0
        ones = np.ones(1)
        As, Bs = (A_t, B_t) if sensors_of == "true" else (A_d, B_d)
        y0 = meas(x, 0.0, As, Bs)  # without the force
        yh0 = meas(xh, 0.0, A_d, B_d)
        dDy = np.array([Bs[0, 0] - B_d[0, 0], 0.0, 0.0])
        u = force(xh, s, y0 - yh0, dDy)
        nu = meas(x, u, As, Bs) - meas(xh, u, A_d, B_d)
        dx = A_t @ x + B_t[:, 0] * u + D[:, 0] * float(road.rate(t))
        dxh = A_d @ xh + B_d[:, 0] * u + L_eff @ nu
        out = [dx, dxh]
        if controller == "pismc":
            p = des.pismc
            out.append(ones * ((p.C[0] @ A_d + p.CB * p.K[0]) @ xh))
        return np.concatenate(out)

    nz = 11 if controller == "pismc" else 10
    t_end = float(t[-1])
    Z = np.zeros((t.size, nz))
    z = np.zeros(nz)
    for a, b in ((0.0, 2.25), (2.25, 2.5), (2.5, t_end)):  # restart at the road's edges
        sol = solve_ivp(rhs, (a, b), z, method="DOP853", rtol=1e-11, atol=1e-13, dense_output=True)
        sel = (t >= a - 1e-12) & (t <= b + 1e-12)
        Z[sel] = sol.sol(t[sel]).T
        z = sol.y[:, -1]
    return Z


@pytest.mark.parametrize("controller,est", [("lqr", "none"), ("pismc", "observer")])
def test_sensors_read_the_true_plant(controller, est):
    # plant 300 kg and kb + 5 % against the 290 kg design: the accelerometer reads A_true x + B_true u.
    des = make_design()
    plant = QuarterCarParams(mb=300.0, kb=17652.6)
    ctrl = des.lqr if controller == "lqr" else des.pismc
    lp = build_loop(ctrl, plant, des.observer, est)
    res = simulate(lp, rp1(), t_end=3.0)
    Z = _hand_reference(des, plant, controller, res.t)
    for sl, name in ((slice(0, 5), "x"), (slice(5, 10), "x_hat")):
        err = np.max(np.abs(res.z[:, sl] - Z[:, sl])) / np.max(np.abs(Z[:, sl]))
        assert err < 1e-6, (name, err)
    # the old assumption (sensors read the design model) is a different loop, which this check rejects
    Zw = _hand_reference(des, plant, controller, res.t, sensors_of="design")
    err_wrong = np.max(np.abs(res.z[:, 5:10] - Zw[:, 5:10])) / np.max(np.abs(Zw[:, 5:10]))
    assert err_wrong > 1e-3, err_wrong


def test_lqr_runs_keep_the_observer_road_rate_estimate():
    des = make_design()
    res = simulate(loop_for(des, "lqr"), rp1(), t_end=3.0)
    assert np.max(np.abs(res.f_hat)) > 0.5 * np.max(np.abs(res.w_dot))  # not the zero estimate
    np.testing.assert_allclose(des.observer.road_rate_estimate(res), res.f_hat, atol=1e-9 * np.max(np.abs(res.f_hat)))
    # the force is the same as without the estimate (LQR ignores it)
    lp0 = build_loop(des.lqr, des.params, des.observer, "none")
    np.testing.assert_allclose(simulate(lp0, rp1(), t_end=3.0).u, res.u, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------
# 2., 5. The grid and the robustness labels
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def literal(chapter5_literal):
    return chapter5_literal  # chapter5.compute(), built once per session (tests/conftest.py)


def test_readings_grid_schema(literal, chapter5_grid):
    rows = chapter5_grid  # chapter5.readings_grid(base_result=literal), built once per session
    assert chapter5.GRID_FACTORS == ("k_sign", "disturbance_estimate", "sensors")
    n = len(OPTIONS["k_sign"].choices) * len(OPTIONS["disturbance_estimate"].choices) * len(chapter5.GRID_SENSORS)
    assert len(rows) == n
    lit = [r for r in rows if r["literal"]]
    assert len(lit) == 1 and lit[0]["reading"] == {"k_sign": "as_printed", "disturbance_estimate": "road_height",
                                                   "sensors": Interpretation().sensors}
    assert lit[0]["verdicts"] == {k: v["verdict"] for k, v in literal["claims"].items()}
    for r in rows:
        assert set(r) >= {"reading", "literal", "verdicts", "metrics"}
        assert set(r["verdicts"]) == set(claims.CLAIMS)
        if not r["error"]:
            assert set(r["metrics"]) == {"passive", "lqr", "pismc"}
            for c in r["metrics"].values():
                assert {"peak", "rms"} <= set(c["body_acceleration"])
    # passive and LQR do not depend on k_sign or disturbance_estimate; PISMC does; the sensors change LQR too
    for sensors in chapter5.GRID_SENSORS:
        same = [r for r in rows if r["reading"]["sensors"] == sensors and r["metrics"]]
        assert len({r["metrics"]["pismc"]["body_acceleration"]["peak"] for r in same}) > 1
        assert len({r["metrics"]["lqr"]["body_acceleration"]["peak"] for r in same}) == 1
    assert len({r["metrics"]["lqr"]["body_acceleration"]["peak"] for r in rows if r["metrics"]}) == 2


def test_grid_sensor_sets_are_those_passing_the_checks_the_thesis_reports():
    # Section 4.3 reports rank(CB) = rank B = 1 and the rank condition 6; assumption 5 needs (A, C) observable
    from qcar_lib.model.quarter_car import active_matrices, b_matrix

    p = QuarterCarParams()
    A, _, D = active_matrices(p)
    B = b_matrix(p, Interpretation().b_matrix)
    passing = []
    for name in OPTIONS["sensors"].choices:
        Cy, _ = observer.sensor_matrices(p, name, B)
        a = observer_assumptions.check_assumptions(A, B, Cy, D, 1.0)
        if a["1"]["holds"] and a["2"]["holds"] and a["5"]["holds"]:
            passing.append(name)
    assert tuple(passing) == chapter5.GRID_SENSORS
    assert "full_state" in passing and Interpretation().sensors in passing


def test_sensors_reason_no_longer_claims_a_single_candidate():
    reason = OPTIONS["sensors"].reason
    assert "only candidate" not in reason
    assert "full_state" in reason and "Assumption 1" in reason
    assert OPTIONS["sensors"].default == "acceleration_travel_and_body_displacement"  # the default stays
    assert OPTIONS["sensors"].literal is None  # the text states no sensor set (literal_note says why)
    assert "C = I" in OPTIONS["sensors"].literal_note


def _grid_rows():
    """A small built grid: two readings x two sensor sets, one of them literal, one not built."""
    v = {c: "reproduced" for c in claims.CLAIMS}
    rows = []
    for k in ("as_printed", "lqr"):
        for s in ("a", "b"):
            verdicts = dict(v) if k == "as_printed" else {c: "not reproduced" for c in claims.CLAIMS}
            rows.append({"reading": {"k_sign": k, "sensors": s}, "literal": (k, s) == ("as_printed", "a"),
                         "verdicts": verdicts, "error": ""})
    rows[1]["verdicts"]["C5"] = "partly reproduced"
    rows[2]["verdicts"]["C5"] = "reproduced"
    rows[3].update(error="ValueError: cannot be built", verdicts={c: "not testable" for c in claims.CLAIMS})
    return rows


def test_readings_share_counts_the_built_rows():
    sh = chapter5.readings_share(_grid_rows())
    assert sh["C1"] == {"holds": 2, "of": 3, "share": 2 / 3, "literal_holds": True, "not_testable": 0, "not_built": 1}
    assert sh["C5"]["holds"] == 2 and sh["C5"]["of"] == 3  # the literal row and ('lqr', 'a')
    assert all(sh[c]["literal_holds"] for c in claims.CLAIMS)
    rows = _grid_rows()
    rows[0]["verdicts"]["C2"] = "not reproduced"  # one verdict less: one fewer holding, and the literal row fails
    assert chapter5.readings_share(rows)["C2"]["holds"] == 1 and not chapter5.readings_share(rows)["C2"]["literal_holds"]


@pytest.mark.parametrize("tamper, match", [
    (lambda rows: rows[1].update(literal=True), "exactly one literal reading; got 2"),
    (lambda rows: rows[0].update(literal=False), "exactly one literal reading; got 0"),
    (lambda rows: rows.append(dict(rows[2])), "twice"),
    (lambda rows: rows[2]["verdicts"].update(C3="holds"), "expected one of"),
    (lambda rows: rows[2]["verdicts"].pop("C9"), "expected one of"),
])
def test_readings_share_rejects_a_tampered_grid(tamper, match):
    rows = _grid_rows()
    tamper(rows)
    with pytest.raises(ValueError, match=match):
        chapter5.readings_share(rows)


def test_robustness_labels(literal, chapter5_grid):
    sweep = {"observer_pole_scale": [2.0, 10.0], "t_end": [3.0]}
    grid = chapter5_grid
    rob = chapter5.robustness(base_result=literal, sweep=sweep, grid=grid)
    for cid in claims.CLAIMS:
        r = rob[cid]
        assert r["label"] in ("robust", "fragile")
        assert r["swept"] == sweep
        assert (r["label"] == "fragile") == bool(r["flips"])
        assert r["readings_share"] == rob["readings_share"][cid]
        assert r["readings_share"]["of"] == len(grid)
    # t_end = 3 s ends before RP2's second bump (3.25-3.5 s): C7 is undecided there, not flipped
    assert {"option": "t_end", "value": 3.0, "verdict": "not testable"} in rob["C7"]["undecided"]
    assert rob["_meta"]["quick"] is False
    assert set(chapter5.claim_labels(rob)) == set(claims.CLAIMS)
    text = claims.ledger_markdown(literal["claims"], chapter5.claim_labels(rob))
    assert "readings holding it" in text.splitlines()[0]
    assert f"{rob['readings_share']['C1']['holds']} of {len(grid)} built" in text


def test_robustness_bisects_each_flip_with_the_rule(literal):
    # C5 holds at observer_pole_scale = 4 and not at 5 (the sweep 2, 4, 6, ... skipped that)
    rob = chapter5.robustness(base_result=literal, sweep={"observer_pole_scale": [4.0, 5.0]})
    pts = rob["C5"]["flip_points"]
    assert len(pts) == 1
    f = pts[0]
    assert f["upper"] - f["lower"] <= chapter5.BISECT_TOL * (1 + 1e-9) and 4.0 < f["lower"] < f["upper"] < 5.0
    # the bracket's two ends, recomputed through the same path, give the two verdicts
    for end, want in (("lower", f["verdict_lower"]), ("upper", f["verdict_upper"])):
        res = chapter5.compute(interp=literal_interpretation(observer_pole_scale=f[end]))
        assert res["claims"]["C5"]["verdict"] == want
    assert (f["verdict_lower"], f["verdict_upper"]) == ("reproduced", "partly reproduced")
    assert f in rob["flip_points"]
    # a sweep whose values all agree has no flip point
    assert chapter5.robustness(base_result=literal, sweep={"observer_pole_scale": [3.0, 4.0]})["C5"]["flip_points"] == []
    with pytest.raises(ValueError, match="bisect_tol must be a finite number > 0; got 0.0"):
        chapter5.robustness(base_result=literal, sweep={"observer_pole_scale": [3.0]}, bisect_tol=0.0)


def test_full_sweep_grid_steps_half_units_of_the_pole_scale():
    v = chapter5.ROBUSTNESS_SWEEP["observer_pole_scale"]
    assert v[0] == 2.0 and v[-1] == 10.0 and np.allclose(np.diff(v), 0.5)
    assert 4.5 in v and 5.0 in v


def test_robustness_marks_a_flip(literal):
    # a case built to be fragile: sweeping k_sign flips the performance claims (see the grid)
    rob = chapter5.robustness(base_result=literal, sweep={"k_sign": ["as_printed", "lqr"]})
    other = chapter5.compute(interp=literal_interpretation(k_sign="lqr"))
    flipped = [c for c in claims.CLAIMS if literal["claims"][c]["verdict"] != other["claims"][c]["verdict"]
               and other["claims"][c]["verdict"] != "not testable"]
    assert flipped
    for c in claims.CLAIMS:
        assert (rob[c]["label"] == "fragile") == (c in flipped), c
    assert rob["C2"]["flips"] == [{"option": "k_sign", "value": "lqr", "verdict": other["claims"]["C2"]["verdict"]}]
    text = claims.ledger_markdown(literal["claims"], chapter5.claim_labels(rob))
    assert "fragile: flips at k_sign=lqr" in text


# ---------------------------------------------------------------------------
# The README is the literal row with its labels, and its summary is computed
# ---------------------------------------------------------------------------


def test_report_heading_names_the_reading(literal):
    text = chapter5_report.report_markdown(literal["claims"], literal["design"].interp, [], [])
    assert "## Verdicts under the literal reading" in text
    other = replace(literal["design"].interp, k_sign="lqr")
    text = chapter5_report.report_markdown(literal["claims"], other, [], [])
    assert "## Verdicts under a non-literal reading (k_sign=lqr)" in text
