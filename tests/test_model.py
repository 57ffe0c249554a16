"""Tests of qcar_lib.model.quarter_car: the quarter-car matrices (thesis Chapter 2, eqs. 5.1/5.2),
the passive response to the RP1 bump against two independent solvers, closed forms,
and input validation.

Thesis: A. Ahmad (2005), restated in docs/thesis.md.
"""

from __future__ import annotations

import math
import re

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from qcar_lib.studies import chapter2
from qcar_lib.model import quarter_car as model
from qcar_lib.sim.controllers import LQR, PISMC, Passive
from qcar_lib.model.road import Bump, BumpRoad, rp1
from qcar_lib.sim.loop import build_loop
from qcar_lib.sim.simulate import simulate

# Table 2.1 of the thesis, typed in here (not taken from the library).
MB, MW, KB, KW, CB = 290.0, 59.0, 16812.0, 190000.0, 1000.0  # kg, kg, N/m, N/m, N s/m

# ---------------------------------------------------------------------------
# Matrices against the printed eqs. (5.1) and (5.2)
# ---------------------------------------------------------------------------

# Each printed entry with half a unit of its last *significant* printed digit.
# Integers printed with a trailing zero (-3510, 3220) are read as three
# significant figures, like every other entry of (5.1)/(5.2): 3505.3 prints as
# 3510 only under that reading. "-58" is printed with two digits (tol 0.5).
# eq. (5.1), first two rows of A_p (rows 3, 4 are the exact kinematic 1's and 0's).
PRINTED_AP_ROWS = [
    [(-3.45, 0.005), (3.45, 0.005), (-58.0, 0.5), (58.0, 0.5)],  # eq. (5.1) row 1
    [(16.9, 0.05), (-16.9, 0.05), (285.0, 0.5), (-3510.0, 5.0)],  # eq. (5.1) row 2
]
PRINTED_FP = [(0.0, 0.0), (3220.0, 5.0), (0.0, 0.0), (0.0, 0.0)]  # eq. (5.1), road input column
PRINTED_A_COL5 = [(0.0, 0.0), (3220.0, 5.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)]  # eq. (5.2)
PRINTED_B = [(0.0345, 0.00005), (-0.0169, 0.00005), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)]  # eq. (5.2)


def test_passive_matrices_match_printed_eq_5_1():
    # eq. (5.1): the two dynamic rows agree with the printed numbers to half a
    # unit of their last printed digit; the kinematic rows are exactly
    # [1 0 0 0] and [0 1 0 0] (xb' and xw' are states); F_p = [0 3220 0 0]^T.
    Ap, Fp = model.passive_matrices()
    assert Ap.shape == (4, 4) and Fp.shape == (4, 1)
    for i, row in enumerate(PRINTED_AP_ROWS):
        for j, (printed, tol) in enumerate(row):
            assert abs(Ap[i, j] - printed) <= tol, (i, j, Ap[i, j], printed)
    np.testing.assert_array_equal(Ap[2:], [[1, 0, 0, 0], [0, 1, 0, 0]])
    for i, (printed, tol) in enumerate(PRINTED_FP):
        assert abs(Fp[i, 0] - printed) <= tol


def test_passive_matrices_exact_from_table_2_1():
    # eqs. (2.10)-(2.13) with Table 2.1: exact closed forms (rounding only).
    Ap, Fp = model.passive_matrices()
    expected = np.array([
        [-CB / MB, CB / MB, -KB / MB, KB / MB],
        [CB / MW, -CB / MW, KB / MW, -(KB + KW) / MW],
        [1, 0, 0, 0],
        [0, 1, 0, 0],
    ])
    np.testing.assert_allclose(Ap, expected, rtol=1e-15, atol=0)
    np.testing.assert_allclose(Fp[:, 0], [0, KW / MW, 0, 0], rtol=1e-15, atol=0)


def test_active_matrices_match_printed_eq_5_2_except_B1():
    # eq. (5.2): A is A_p bordered by the road column [0 3220 0 0 0]^T and a zero
    # road row; D = [0 0 0 0 1]^T (the road rate enters the road state); B is
    # printed [0.0345 -0.0169 0 0 0]^T. B(2) = -1/59 = -0.016949 agrees with
    # -0.0169 to 5e-5; B(1) = 1/290 = 0.0034483 does NOT agree with 0.0345 (a
    # factor-10 typo, docs/thesis.md "What the thesis leaves open").
    A, B, D = model.active_matrices()
    for i, row in enumerate(PRINTED_AP_ROWS):
        for j, (printed, tol) in enumerate(row):
            assert abs(A[i, j] - printed) <= tol
    for i, (printed, tol) in enumerate(PRINTED_A_COL5):
        assert abs(A[i, 4] - printed) <= tol
    np.testing.assert_array_equal(A[2:4], [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0]])
    np.testing.assert_array_equal(A[4], np.zeros(5))
    np.testing.assert_array_equal(D[:, 0], [0, 0, 0, 0, 1])
    assert abs(B[1, 0] - PRINTED_B[1][0]) <= PRINTED_B[1][1]
    np.testing.assert_array_equal(B[2:, 0], 0.0)
    # The typo: computed 1/290, not the printed 0.0345; off by exactly a factor ~10.
    assert B[0, 0] == pytest.approx(1 / 290, rel=1e-15)
    assert abs(B[0, 0] - PRINTED_B[0][0]) > 100 * PRINTED_B[0][1]
    assert PRINTED_B[0][0] / B[0, 0] == pytest.approx(10.005, abs=1e-3)  # 0.0345 * 290


def test_compare_with_printed_flags_only_B1():
    # compare_with_printed must report exactly one disagreement, B(1) of (5.2)
    # (0.0345 printed vs 1/290 = 0.00345), and every other entry of (5.1)/(5.2)
    # in agreement. Its "printed" column must carry the thesis numbers typed above.
    rows = chapter2.compare_with_printed()
    # 16 + 4 + 25 + 5 entries of A_p, F_p, A, B.
    assert len(rows) == 16 + 4 + 25 + 5
    bad = [(r["matrix"], r["row"], r["col"]) for r in rows if not r["agrees"]]
    assert bad == [("B (5.2)", 1, 1)]
    by_key = {(r["matrix"], r["row"], r["col"]): r for r in rows}
    assert by_key[("B (5.2)", 1, 1)]["printed"] == 0.0345  # eq. (5.2)
    assert by_key[("B (5.2)", 2, 1)]["printed"] == -0.0169  # eq. (5.2)
    assert by_key[("A (5.2)", 2, 4)]["printed"] == -3510.0  # eq. (5.2)
    assert by_key[("A (5.2)", 2, 5)]["printed"] == 3220.0  # eq. (5.2)
    assert by_key[("F_p (5.1)", 2, 1)]["printed"] == 3220.0  # eq. (5.1)
    for i, row in enumerate(PRINTED_AP_ROWS):
        for j, (printed, _) in enumerate(row):
            assert by_key[("A_p (5.1)", i + 1, j + 1)]["printed"] == printed
            assert by_key[("A (5.2)", i + 1, j + 1)]["printed"] == printed
    # Every tolerance the library uses is no larger than half a unit of the
    # last printed digit (the ones typed above).
    for i, row in enumerate(PRINTED_AP_ROWS):
        for j, (_, tol) in enumerate(row):
            assert by_key[("A_p (5.1)", i + 1, j + 1)]["tolerance"] <= tol + 1e-15


def test_compare_with_printed_sees_a_changed_parameter():
    # With mb = 300 kg instead of 290, -kb/mb = -56.04 differs from the printed
    # -58 by 1.96 > 0.5, so A_p(1,3) must be flagged: the comparison can fail.
    rows = chapter2.compare_with_printed(model.QuarterCarParams(mb=300.0))
    flagged = {(r["matrix"], r["row"], r["col"]) for r in rows if not r["agrees"]}
    assert ("A_p (5.1)", 1, 3) in flagged


def test_mismatch_ranks():
    # eq. (2.24): rank B = 1, rank [B, D] = 2 (the disturbance enters a row where
    # B is zero), hence "mismatched" (Section 5.1 after eq. 5.2).
    r = chapter2.mismatch_ranks()
    assert r == {"rank_B": 1, "rank_BD": 2, "mismatched": True}


def test_criteria_matrices():
    # Body acceleration is row 1 of A x + B u (eq. 2.14); travel xb - xw; wheel
    # deflection xw - w (Section 1.1 / 5.1.1 criteria). Checked on a random
    # state and force against eq. (2.14) written out.
    rng = np.random.default_rng(0)
    x = rng.normal(size=5)
    u = rng.normal() * 100
    Cy, Dy = model.criteria_matrices()
    y = Cy @ x + Dy[:, 0] * u
    xb_d, xw_d, xb, xw, w = x
    acc = (-CB * (xb_d - xw_d) - KB * (xb - xw) + u) / MB  # eq. (2.14)
    np.testing.assert_allclose(y, [acc, xb - xw, xw - w], rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------------------
# Passive RP1 response: library simulator vs two independent methods
# ---------------------------------------------------------------------------

A_BUMP = 0.10  # m, eq. (2.26)
T1, T2 = 2.25, 2.5  # s, eq. (2.26)


def _w_thesis(t):
    """Eq. (2.25) with absolute t: a (1 - cos 8 pi t)/2 on [2.25, 2.5], else 0."""
    t = np.asarray(t, float)
    return np.where((t >= T1) & (t <= T2), A_BUMP * (1 - np.cos(8 * np.pi * t)) / 2, 0.0)


@pytest.fixture(scope="module")
def passive_rp1():
    loop = build_loop(Passive(), disturbance_estimate="none")
    return simulate(loop, rp1())  # t_end = 5 s, dt = 1 ms (library defaults)


def test_passive_rp1_against_forced_response(passive_rp1):
    # python-control's forced_response on passive_system() is the exact
    # discretisation of the LTI system for an input linear between samples.
    # With w sampled every 1e-4 s, the interpolation error of the bump input is
    # <= dt^2/8 * max|w''| = 1.25e-9 * a (8 pi)^2 / 2 = 4e-9 m, i.e. ~4e-8 of
    # the bump; we allow 1e-4 of each signal's peak (measured ~2e-6).
    res = passive_rp1
    dt = 1e-4
    tf = np.linspace(0.0, 5.0, 50001)
    fr = ct.forced_response(model.passive_system(), T=tf, U=_w_thesis(tf), return_x=True)
    idx = np.round(res.t / dt).astype(int)
    np.testing.assert_allclose(tf[idx], res.t, atol=1e-12)
    for i, name in enumerate(model.CRITERIA):
        ref = fr.outputs[i][idx]
        peak = np.max(np.abs(ref))
        assert peak > 0
        np.testing.assert_allclose(res.criteria[name], ref, rtol=0, atol=1e-4 * peak, err_msg=name)
    X = fr.states[:, idx].T
    for k in range(4):
        np.testing.assert_allclose(res.x[:, k], X[:, k], rtol=0, atol=1e-4 * np.max(np.abs(X[:, k])))
    # The road state of the 5-state model integrates w' exactly to w (eq. 2.23).
    np.testing.assert_allclose(res.x[:, 4], _w_thesis(res.t), rtol=0, atol=1e-9)


def test_passive_rp1_against_equations_of_motion(passive_rp1):
    # solve_ivp (DOP853, rtol 1e-11) on eqs. (2.1)-(2.2) written out here,
    #   mb xb'' + cb (xb' - xw') + kb (xb - xw) = 0
    #   mw xw'' + cb (xw' - xb') + kb (xw - xb) + kw (xw - w) = 0,
    # integrated piecewise over [0, 2.25], [2.25, 2.5], [2.5, 5] so no step
    # straddles a kink of w. The library's integrator is O(dt^3) and documents
    # 1e-6 of each criterion's peak at dt = 1 ms; we check that (measured ~3e-9).
    res = passive_rp1

    def rhs(t, y):
        xb, vb, xw, vw = y
        ab = -(CB * (vb - vw) + KB * (xb - xw)) / MB  # eq. (2.1)
        aw = -(CB * (vw - vb) + KB * (xw - xb) + KW * (xw - float(_w_thesis(t)))) / MW  # eq. (2.2)
        return [vb, ab, vw, aw]

    T = res.t
    Y = np.full((T.size, 4), np.nan)
    y = np.zeros(4)
    for a, b in [(0.0, T1), (T1, T2), (T2, 5.0)]:
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-11, atol=1e-14, dense_output=True)
        assert sol.success
        sel = (T >= a - 1e-12) & (T <= b + 1e-12)
        Y[sel] = sol.sol(T[sel]).T
        y = sol.y[:, -1]
    acc = -(CB * (Y[:, 1] - Y[:, 3]) + KB * (Y[:, 0] - Y[:, 2])) / MB
    refs = {"body_acceleration": acc, "suspension_travel": Y[:, 0] - Y[:, 2],
            "wheel_deflection": Y[:, 2] - _w_thesis(T)}
    for name, ref in refs.items():
        peak = np.max(np.abs(ref))
        np.testing.assert_allclose(res.criteria[name], ref, rtol=0, atol=1e-6 * peak, err_msg=name)
    # Before the bump the car is at rest exactly (zero input, zero initial state).
    before = T < T1
    assert np.all(res.x[before] == 0.0)
    # Physical sanity of the magnitudes: suspension travel peaks at a fraction of
    # the 10 cm bump, the body accelerates by ~1 g at most on this bump.
    assert 0.01 < res.metrics["suspension_travel"]["peak"] < A_BUMP
    assert 1.0 < res.metrics["body_acceleration"]["peak"] < 2 * 9.81


# ---------------------------------------------------------------------------
# Closed forms
# ---------------------------------------------------------------------------


def test_zero_road_gives_exactly_zero_response():
    # A zero-height bump (w = 0 for all t) from static equilibrium: every loop
    # (passive, LQR, PISMC with the exact disturbance) stays exactly at 0, since
    # x' = A x + B u with x(0) = 0 and u(0) = 0 has the solution x = 0.
    flat = BumpRoad([Bump(0.0, T1, T2)])
    A, B, _ = model.active_matrices()
    K_lqr = np.array([[30.3, 0.0, -2652.6, -99.3, -6530.2]])  # printed K, Section 5.1.1
    loops = [
        build_loop(Passive(), disturbance_estimate="none"),
        build_loop(LQR(K_lqr), disturbance_estimate="none"),
        build_loop(PISMC(A, B, -K_lqr), disturbance_estimate="exact"),
    ]
    for loop in loops:
        res = simulate(loop, flat, t_end=1.0)
        assert np.all(res.z == 0.0), loop.label
        assert np.all(res.u == 0.0)
        for name in model.CRITERIA:
            assert np.all(res.criteria[name] == 0.0)


def test_static_deflection_dcgain():
    # A constant road height w: at steady state xb = xw = w (springs unloaded
    # relative to equilibrium), velocities 0, so the DC gain from w to the
    # passive states [xb', xw', xb, xw] is [0, 0, 1, 1] and to the criteria
    # [xb'', xb - xw, xw - w] is [0, 0, 0].
    Ap, Fp = model.passive_matrices()
    g_states = ct.dcgain(ct.ss(Ap, Fp, np.eye(4), np.zeros((4, 1))))
    np.testing.assert_allclose(np.ravel(g_states), [0, 0, 1, 1], atol=1e-12)
    g_crit = ct.dcgain(model.passive_system())
    np.testing.assert_allclose(np.ravel(g_crit), [0, 0, 0], atol=1e-12)


def test_static_deflection_road_step_through_simulator():
    # A road step of h = 5 cm at t = 0, put into the 5-state model as its
    # initial road state, z0 = [0, 0, 0, 0, h], on a flat road afterwards
    # (w' = 0). After 20 s the slowest passive mode (body, Re lambda = -1.47 1/s)
    # has decayed by exp(-1.47 * 20) ~ 2e-13 of its initial size, so the state is
    # xb = xw = w = h, velocities 0, body acceleration 0 (to 1e-9 m, 1e-7 m/s^2).
    h = 0.05
    flat = BumpRoad([Bump(0.0, T1, T2)])
    z0 = [0.0, 0.0, 0.0, 0.0, h]
    res = simulate(build_loop(Passive(), disturbance_estimate="none"), flat, t_end=20.0, z0=z0)
    np.testing.assert_allclose(res.x[-1], [0, 0, h, h, h], rtol=0, atol=1e-9)
    assert abs(res.criteria["body_acceleration"][-1]) < 1e-7
    assert abs(res.criteria["suspension_travel"][-1]) < 1e-9
    assert abs(res.criteria["wheel_deflection"][-1]) < 1e-9
    # The road state itself never moves (w' = 0): h at every sample, up to the
    # rounding of the matrix exponential's road row (exactly [0 0 0 0 1] in theory),
    # which accumulates over 20000 steps to ~ 20000 * eps ~ 4e-12.
    np.testing.assert_allclose(res.x[:, 4], h, rtol=1e-10, atol=0)
    # And the transient was not trivial: the wheel first deflects by ~h.
    assert res.metrics["wheel_deflection"]["peak"] == pytest.approx(h, rel=0.05)


def test_natural_frequencies_against_undamped_two_mass_model():
    # Undamped two-mass system: omega^2 = eig(M^-1 K), M = diag(mb, mw),
    # K = [[kb, -kb], [-kb, kb + kw]] (Table 2.1) gives 1.161 Hz and 9.429 Hz.
    # The damper cb (non-proportional damping) shifts the |lambda| of the damped
    # modes by < 1 % (measured 0.75 %); allow 3 %. Body mode near 1.2 Hz,
    # wheel-hop mode near 9-10 Hz (the textbook ranges for a passenger car).
    M = np.diag([MB, MW])
    K = np.array([[KB, -KB], [-KB, KB + KW]])
    f_body, f_wheel = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real)) / (2 * np.pi)
    assert f_body == pytest.approx(1.1607, abs=1e-3)
    assert f_wheel == pytest.approx(9.4293, abs=1e-3)
    mp = model.modal_properties()
    fn = mp["natural_frequencies_hz"]
    assert fn["body"] == pytest.approx(f_body, rel=0.03)
    assert fn["wheel"] == pytest.approx(f_wheel, rel=0.03)
    assert 1.0 < fn["body"] < 1.4
    assert 9.0 < fn["wheel"] < 10.0
    # Eigenvalues are those of A_p (eq. 5.1) and the ratios are consistent.
    lam = np.linalg.eigvals(model.passive_matrices()[0])
    for name in ("body", "wheel"):
        ev = mp["eigenvalues"][name]
        assert np.min(np.abs(lam - ev)) < 1e-9 * abs(ev)
        assert mp["damping_ratios"][name] == pytest.approx(-ev.real / abs(ev), rel=1e-12)
        assert 0 < mp["damping_ratios"][name] < 1


def test_body_mode_uncoupled_estimate():
    # Independent rough estimate: the body on the series spring kb kw/(kb + kw)
    # gives sqrt(15444/290)/(2 pi) = 1.16 Hz; the wheel on kb + kw gives
    # sqrt(206812/59)/(2 pi) = 9.42 Hz; both within 3 % of modal_properties.
    k_series = KB * KW / (KB + KW)
    fn = model.modal_properties()["natural_frequencies_hz"]
    assert fn["body"] == pytest.approx(math.sqrt(k_series / MB) / (2 * math.pi), rel=0.03)
    assert fn["wheel"] == pytest.approx(math.sqrt((KB + KW) / MW) / (2 * math.pi), rel=0.03)


# ---------------------------------------------------------------------------
# QuarterCarParams validation
# ---------------------------------------------------------------------------

FIELDS = ("mb", "mw", "kb", "kw", "cb")


def test_params_defaults_are_table_2_1():
    # Table 2.1: mb 290 kg, mw 59 kg, kb 16812 N/m, kw 190000 N/m, cb 1000 N s/m.
    assert model.QuarterCarParams().as_dict() == {"mb": 290.0, "mw": 59.0, "kb": 16812.0,
                                                  "kw": 190000.0, "cb": 1000.0}


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [0.0, -1.0, -290, math.nan, math.inf, -math.inf])
def test_params_reject_non_positive_and_non_finite(name, bad):
    # Every field must be finite and > 0; the message names the field and the value.
    with pytest.raises(ValueError) as exc:
        model.QuarterCarParams(**{name: bad})
    msg = str(exc.value)
    assert re.search(rf"\b{name}\b", msg), msg
    assert repr(float(bad)) in msg, msg


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", [True, False, "290", None])
def test_params_reject_bool_and_str(name, bad):
    # bool is an int subclass but not a physical quantity; strings are not numbers.
    with pytest.raises(TypeError, match=rf"\b{name}\b"):
        model.QuarterCarParams(**{name: bad})


def test_params_accept_numpy_and_int():
    # Integers and numpy scalars are valid numbers and are stored as float.
    p = model.QuarterCarParams(mb=np.float32(300), mw=60, kb=np.int64(16000))
    assert p.mb == 300.0 and p.mw == 60.0 and p.kb == 16000.0
    assert all(type(v) is float for v in p.as_dict().values())
