"""Tests of qcar_lib.sim.lqr: the LQR gain of Section 5.1.1 (eqs. 5.3-5.4) on A* = A - T H / R (eq. 3.21).

Thesis: A. Ahmad (2005), restated in docs/thesis.md. python-control's
convention u = -K x (eq. 5.4) throughout.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.signal import place_poles

from qcar_lib.sim import lqr
from qcar_lib.model import quarter_car as model

# Section 5.1.1, typed in here (not read from the library):
K_PRINTED = np.array([30.3, 0.0, -2652.6, -99.3, -6530.2])  # "Matrix K"
H = np.array([[100.0, 0.15, 0.4, 0.2, 0.8]])  # H of eq. (3.22)
T = np.array([[100.0, 0.1, 0.4, 0.1, 0.3]]).T  # T of eq. (3.23)
Q = 100.0 * np.eye(5)  # q1 = ... = q5 = 1x10^2
R = 0.1  # R = [0.1]

# Table 2.1.
MB, MW, KB, KW, CB = 290.0, 59.0, 16812.0, 190000.0, 1000.0


def _A_B_by_hand():
    """eqs. (2.19)-(2.24) written out from Table 2.1."""
    A = np.array([
        [-CB / MB, CB / MB, -KB / MB, KB / MB, 0.0],
        [CB / MW, -CB / MW, KB / MW, -(KB + KW) / MW, KW / MW],
        [1, 0, 0, 0, 0],
        [0, 1, 0, 0, 0],
        [0, 0, 0, 0, 0],
    ], dtype=float)
    B = np.array([[1 / MB], [-1 / MW], [0], [0], [0]])
    return A, B


def _a_star_by_hand():
    A, B = _A_B_by_hand()
    return A - T @ H / R, B  # eq. (3.21)


@pytest.fixture(scope="module")
def design():
    return lqr.design_lqr()


@pytest.fixture(scope="module")
def accurate_K():
    """The LQR gain of (A*, B, Q, R) by two methods that avoid the ill-conditioned Schur CARE solve.

    (1) The optimal closed-loop poles are the stable eigenvalues of the
        Hamiltonian [[A*, -B R^-1 B'], [-Q, -A*']]; for one input the gain that
        places them is unique (scipy.signal.place_poles).
    (2) Newton-Kleinman: K_{k+1} = R^-1 B' S_k with
        (A* - B K_k)' S_k + S_k (A* - B K_k) = -(Q + K_k' R K_k), from the
        stabilising gain of (1); solved by a Kronecker linear system.
    The two agree to ~1e-7 relative (checked below), which makes them a
    reference for design_lqr.
    """
    As, B = _a_star_by_hand()
    Ham = np.block([[As, -B @ B.T / R], [-Q, -As.T]])
    ev = np.linalg.eigvals(Ham)
    stable = ev[ev.real < 0]
    assert stable.size == 5
    K1 = place_poles(As, B, stable).gain_matrix
    K = K1.copy()
    n = 5
    I = np.eye(n)
    for _ in range(4):
        Ac = As - B @ K
        L = np.kron(I, Ac.T) + np.kron(Ac.T, I)
        rhs = -(Q + R * K.T @ K)
        S = np.linalg.solve(L, rhs.reshape(-1, order="F")).reshape(n, n, order="F")
        S = (S + S.T) / 2
        K = B.T @ S / R
    return {"K_ham": K1[0], "K_newton": K[0], "S_newton": S, "poles": stable}


# ---------------------------------------------------------------------------
# The printed gain
# ---------------------------------------------------------------------------


def test_a_star_matches_eq_3_21():
    # eq. (3.21) with H, T, R of Section 5.1.1: A* = A - T H / R. E.g.
    # A*(1,1) = -cb/mb - 100*100/0.1 = -3.448 - 1e5.
    As, _ = _a_star_by_hand()
    np.testing.assert_allclose(lqr.a_star(model.active_matrices()[0]), As, rtol=1e-15, atol=0)
    assert As[0, 0] == pytest.approx(-1000 / 290 - 1e5, rel=1e-15)
    np.testing.assert_array_equal(lqr.H_THESIS, H)
    np.testing.assert_array_equal(lqr.T_THESIS, T)
    np.testing.assert_array_equal(lqr.K_PRINTED[0], K_PRINTED)
    assert lqr.Q_WEIGHT == 100.0 and lqr.R_WEIGHT == 0.1


def test_default_design_reproduces_printed_K(design):
    # Section 5.1.1 prints K = [30.3 0 -2652.6 -99.3 -6530.2] "calculated" by
    # LQR with Q = 100 I, R = 0.1; design_lqr's default is LQR on (A*, B).
    # Tolerance: each entry within 0.1 % of the largest |K| entry
    # (6530.2 * 1e-3 = 6.5); the measured agreement is ~2 in the 4th digit.
    # Entry 1 is printed with one decimal (30.3 +- 0.05), entry 2 as 0 (+- 0.05).
    K = design.K[0]
    assert design.K.shape == (1, 5)
    np.testing.assert_allclose(K, K_PRINTED, rtol=0, atol=1e-3 * 6530.2)
    assert abs(K[0] - 30.3) <= 0.05
    assert abs(K[1] - 0.0) <= 0.05
    # Signs as printed: the road and body-displacement gains are large and negative.
    assert np.all(np.sign(K[[0, 2, 3, 4]]) == np.sign(K_PRINTED[[0, 2, 3, 4]]))


def test_accurate_reference_reproduces_printed_K(accurate_K):
    # The two reference methods agree with each other to 1e-6 of max|K| (they
    # share no code path: eigenvalues + pole placement vs. Lyapunov iterations),
    # and the exact LQR gain of (A*, B) matches the printed K to the same
    # 0.1 %-of-max tolerance as above (measured: 0.5 and 0.8 on entries 3 and 5).
    Kh, Kn = accurate_K["K_ham"], accurate_K["K_newton"]
    np.testing.assert_allclose(Kh, Kn, rtol=0, atol=1e-6 * 6530.2)
    np.testing.assert_allclose(Kn, K_PRINTED, rtol=0, atol=1e-3 * 6530.2)
    assert abs(Kn[0] - 30.3) <= 0.05 and abs(Kn[1]) <= 0.05


def test_gain_matches_scipy_care_on_same_data(design):
    # scipy.linalg.solve_continuous_are on A* built here from eq. (3.21), B of
    # eq. (2.22), Q = 100 I, R = 0.1 (Section 5.1.1); K = R^-1 B' S. This
    # checks that design_lqr poses the problem of Section 5.1.1. The Schur
    # solve is only accurate to ~3e-4 here (ill-conditioned CARE); design_lqr
    # refines it by Newton-Kleinman, so they agree to that accuracy.
    As, B = _a_star_by_hand()
    S = sla.solve_continuous_are(As, B, Q, np.array([[R]]))
    K = (B.T @ S / R)[0]
    np.testing.assert_allclose(design.K[0], K, rtol=0, atol=5e-4 * np.abs(K).max())


def test_riccati_residual_is_what_it_says(design):
    # riccati_residual is documented as ||A*'S + S A* - S B R^-1 B' S + Q||_F
    # relative to the sum of the norms of its terms.
    As, B = _a_star_by_hand()
    S = design.S
    res = As.T @ S + S @ As - S @ B @ B.T @ S / R + Q
    scale = np.linalg.norm(As.T @ S) + np.linalg.norm(S @ B @ B.T @ S / R) + np.linalg.norm(Q)
    assert design.riccati_residual == pytest.approx(np.linalg.norm(res) / scale, rel=1e-3, abs=1e-14)
    np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-9 * np.abs(S).max())
    assert np.all(np.linalg.eigvalsh((S + S.T) / 2) > 0)  # stabilising solution is PD


def test_riccati_residual_near_zero(design):
    # A stabilising Riccati solution should satisfy the CARE to rounding: the
    # residual relative to the size of its terms ||A*'S|| + ||S A*|| +
    # ||S B R^-1 B' S|| + ||Q|| is ~eps * cond; we ask < 1e-9 (the refined
    # solution of accurate_K reaches ~1e-11), and the reported riccati_residual
    # (relative to ||Q||) < 1e-3.
    As, B = _a_star_by_hand()
    S = design.S
    terms = [As.T @ S, S @ As, S @ B @ B.T @ S / R, Q]
    res = np.linalg.norm(sum(terms[:2]) - terms[2] + terms[3])
    scale = sum(np.linalg.norm(x) for x in terms)
    assert res / scale < 1e-9
    assert design.riccati_residual < 1e-9


def test_newton_reference_satisfies_riccati(accurate_K):
    # The reference itself passes the test above (so that test can pass).
    As, B = _a_star_by_hand()
    S = accurate_K["S_newton"]
    terms = [As.T @ S, S @ As, S @ B @ B.T @ S / R, Q]
    res = np.linalg.norm(terms[0] + terms[1] - terms[2] + terms[3])
    assert res / sum(np.linalg.norm(x) for x in terms) < 1e-9


def test_gain_matches_exact_lqr_gain(design, accurate_K):
    # The LQR gain is unique; two independent computations (fixture) agree to
    # ~1e-7 relative, so design_lqr should match them to 1e-5 of max|K| (0.065).
    np.testing.assert_allclose(design.K[0], accurate_K["K_newton"], rtol=0, atol=1e-5 * 6530.2)


def test_design_poles_are_the_optimal_poles(design, accurate_K):
    # The closed-loop poles of the LQR design are the stable eigenvalues of the
    # Hamiltonian matrix (independent of any Riccati solve); they agree to
    # < 1e-3 of each pole's magnitude.
    # Values: -1.0001e5 (the T H / R mode), -8.44 +- 58.80j, -0.0240 +- 0.0406j.
    ref = accurate_K["poles"]
    got = np.asarray(design.design_poles)
    assert got.size == 5
    for p in ref:
        assert np.min(np.abs(got - p)) < 1e-3 * abs(p), (p, got)
    assert np.all(got.real < 0)


def test_closed_loop_poles_include_road_integrator(design):
    # On the real plant (eq. 2.24) the road row of A and B is zero, so
    # A - B K keeps the eigenvalue 0 of the road state whatever K; the other
    # four (vehicle) poles are stable: -1.54 +- 6.57j and -8.71 +- 58.14j.
    A, B = _A_B_by_hand()
    cl = np.asarray(design.closed_loop_poles)
    assert cl.size == 5
    assert np.min(np.abs(cl)) < 1e-9
    veh = np.linalg.eigvals((A - B @ design.K)[:4, :4])
    for p in veh:
        assert p.real < 0
        assert np.min(np.abs(cl - p)) < 1e-9 * abs(p)


def _pbh_margin(A, B, lam):
    """Smallest singular value of [A - lam I, B] (PBH test: 0 iff mode lam is uncontrollable)."""
    return np.linalg.svd(np.hstack([A - lam * np.eye(A.shape[0]), B]), compute_uv=False)[-1]


def test_plain_five_state_lqr_has_no_stabilising_solution():
    # On (A, B) of eq. (2.24) the road mode (eigenvalue 0) is uncontrollable:
    # the road row of [A - 0 I, B] is zero, so the PBH margin is exactly 0; and
    # it is not asymptotically stable, so the CARE with Q = 100 I has no
    # stabilising solution: control.lqr must raise.
    A, B = _A_B_by_hand()
    assert _pbh_margin(A, B, 0.0) == 0.0
    with pytest.raises((np.linalg.LinAlgError, ValueError)):
        ct.lqr(A, B, Q, R)
    # (A*, B) is controllable (the assumption after eq. 3.23), by the PBH test at
    # each eigenvalue of A* (the Kalman matrix ctrb(A*, B) is numerically useless
    # here: its columns grow by |A*(1,1)| = 1e5 each). A* has an unstable pair
    # +0.024 +- 0.041j with PBH margin only ~1.9e-6: it is barely controllable,
    # which is what makes this CARE ill-conditioned (see test_riccati_residual_near_zero).
    As, _ = _a_star_by_hand()
    margins = [_pbh_margin(As, B, lam) for lam in np.linalg.eigvals(As)]
    assert min(margins) > 1e-7
    assert np.sum(np.linalg.eigvals(As).real > 0) == 2


def test_passive4_design():
    # design_model='passive4': LQR on the vehicle states [xb', xw', xb, xw]
    # (A[:4,:4], B[:4]) with Q = 100 I4, R = 0.1; K5 = 0 exactly; checked against
    # scipy's CARE on the 4-state data typed here (well-conditioned: residual ~1e-11).
    d = lqr.design_lqr(design_model="passive4")
    assert d.K.shape == (1, 5) and d.K[0, 4] == 0.0
    A, B = _A_B_by_hand()
    A4, B4 = A[:4, :4], B[:4]
    S4 = sla.solve_continuous_are(A4, B4, 100 * np.eye(4), np.array([[R]]))
    np.testing.assert_allclose(d.K[0, :4], (B4.T @ S4 / R)[0], rtol=1e-8, atol=1e-10)
    assert d.S.shape == (4, 4)
    assert np.all(np.linalg.eigvals(A4 - B4 @ d.K[:, :4]).real < 0)
    assert np.all(np.asarray(d.design_poles).real < 0)
    assert d.riccati_residual < 1e-9
    assert d.design_model == "passive4"
    # On the plant, the road integrator stays at 0.
    assert np.min(np.abs(d.closed_loop_poles)) < 1e-12


def test_b_matrix_choices():
    # 'corrected' is eq. (2.22); 'as_printed' carries the (5.2) typo 10/mb = 0.0345.
    p = model.QuarterCarParams()
    np.testing.assert_allclose(model.b_matrix(p)[:, 0], [1 / 290, -1 / 59, 0, 0, 0], rtol=1e-15)
    assert model.b_matrix(p, "as_printed")[0, 0] == pytest.approx(0.0345, abs=5e-5)  # eq. (5.2)
    assert model.b_matrix(p, "as_printed")[1, 0] == pytest.approx(-1 / 59, rel=1e-15)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(q_weight=0.0), "q_weight"),
        (dict(q_weight=-100.0), "q_weight"),
        (dict(q_weight=np.inf), "q_weight"),
        (dict(r_weight=0.0), "r_weight"),
        (dict(r_weight=-0.1), "r_weight"),
        (dict(r_weight=np.nan), "r_weight"),
        (dict(design_model="plain"), "design_model"),
        (dict(b_matrix_choice="typo"), "b_matrix"),
        (dict(H=np.ones((1, 4))), "H"),
        (dict(T=np.ones((1, 5))), "T"),
    ],
)
def test_design_lqr_bad_input(kwargs, name):
    # ValueError whose message names the offending parameter.
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        lqr.design_lqr(**kwargs)
