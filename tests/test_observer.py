"""Tests of qcar_lib.sim.observer: the Corless-Tu estimator of thesis Chapter 4 (eqs. 4.1-4.7).

Thesis numbers cite A. Ahmad (2005) as restated in docs/thesis.md. Expected values
are computed here independently of the library (closed forms, hand-made
systems with known zeros and modes, Ackermann's formula written out).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from qcar_lib.sim.lqr import a_star
from qcar_lib.model.quarter_car import QuarterCarParams, active_matrices
from qcar_lib.sim.observer import GAMMA_THESIS, K_OBS_THESIS, design_observer, sensor_matrices
from qcar_lib.sim.observer_assumptions import check_assumptions, invariant_zeros, practical_stability_radius
from qcar_lib.sim.controllers import Passive
from qcar_lib.model.road import rp1
from qcar_lib.sim.loop import build_loop
from qcar_lib.sim.simulate import simulate

P = QuarterCarParams()  # Table 2.1
# Thesis-scale observer poles: the library's default S is 12 x the fastest
# LQR pole (~58.8 rad/s) times [1, 1.1, ..., 1.4], i.e. about -700 .. -990 1/s.
FAST_POLES = -np.array([700.0, 770.0, 840.0, 910.0, 980.0])
SLOW_POLES = -np.array([10.0, 20.0, 30.0, 40.0, 50.0])
# With the thesis's gamma K_obs = 1.5 * 50 the two-sensor observers need poles
# faster than ~-100 1/s to keep A - L_eff Cy stable (design_observer refuses otherwise).
MID_POLES = -100.0 * np.array([1.0, 1.1, 1.2, 1.3, 1.4])
E0 = np.array([0.05, -0.2, 0.01, -0.02, 0.03])  # initial estimation error (m/s, m/s, m, m, m)


def _ackermann_observer_gain(A, c, poles):
    """Ackermann's formula for an observer, written out: L = phi(A) O^-1 e_n.

    phi(s) = prod (s - p_i) is the desired characteristic polynomial and
    O = [c; cA; ...; cA^(n-1)] the observability matrix of (A, c).
    """
    n = A.shape[0]
    phi = np.eye(n)
    for p in poles:
        phi = phi @ (A - p * np.eye(n))
    O = np.vstack([c @ np.linalg.matrix_power(A, k) for k in range(n)])
    e_n = np.zeros((n, 1))
    e_n[-1, 0] = 1.0
    return phi @ np.linalg.solve(O, e_n)


# ---------------------------------------------------------------------------
# Error dynamics (4.7) with zero input
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("sensors,poles", [("travel_and_body_displacement", FAST_POLES),
                                           ("body_displacement", SLOW_POLES)])
def test_zero_input_error_is_matrix_exponential(sensors, poles):
    # With u = 0 (passive) and w' = 0 (the RP1 road is flat before 2.25 s),
    # e = xhat - x obeys e' = (A - L_eff Cy) e exactly (4.7 with m = 0 and
    # L_eff = L + gamma G K_obs), so from x(0) = 0, xhat(0) = e0 the plant
    # stays at rest and e(t) = expm((A - L_eff Cy) t) e0 (closed form).
    obs = design_observer(P, poles, sensors=sensors, gamma=GAMMA_THESIS, K_obs=K_OBS_THESIS)
    A, _, _ = active_matrices(P)
    Cy, _ = sensor_matrices(P, sensors)
    L_eff = obs.L + GAMMA_THESIS * np.eye(5)[:, 4:] @ obs.K_obs  # G = D = e5, section 4.2
    Ae = A - L_eff @ Cy
    loop = build_loop(Passive(), observer=obs, disturbance_estimate="none")
    t_end = 0.02 if poles is FAST_POLES else 1.0  # several time constants of the slowest error mode
    res = simulate(loop, rp1(), t_end=t_end, dt=1e-3, z0=np.concatenate([np.zeros(5), E0]))
    assert np.all(res.x == 0.0)  # the plant never moves: nothing drives it
    e_sim = res.x_hat - res.x
    e_ref = np.array([sla.expm(Ae * t) @ E0 for t in res.t])
    # The integrator is exact on linear loops (matrix exponentials): roundoff only.
    np.testing.assert_allclose(e_sim, e_ref, rtol=0, atol=1e-9 * np.linalg.norm(E0))
    # and the error has really decayed (so the comparison is not only of zeros at t = 0)
    assert np.linalg.norm(e_ref[-1]) < 0.05 * np.linalg.norm(E0)


def test_placed_poles_set_the_decay_rate_without_input_estimate():
    # With K_obs = 0, L_eff = L and the error decays with the placed poles S.
    # Asymptotically e(t) ~ c exp(p_slow t), p_slow = -10 1/s: the slope of
    # log ||e|| over t in [1.0, 2.0] s is -10 1/s (the next pole, -20, adds
    # a relative correction ~ exp(-10 * 1.0) = 5e-5).
    obs = design_observer(P, SLOW_POLES, sensors="body_displacement", K_obs=0.0)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(obs.A - obs.L @ obs.Cy).real),
                               np.sort(SLOW_POLES), rtol=1e-6)
    loop = build_loop(Passive(), observer=obs, disturbance_estimate="none")
    res = simulate(loop, rp1(), t_end=2.0, dt=1e-3, z0=np.concatenate([np.zeros(5), E0]))
    e = np.linalg.norm(res.x_hat - res.x, axis=1)
    late = res.t >= 1.0
    slope = np.polyfit(res.t[late], np.log(e[late]), 1)[0]
    assert slope == pytest.approx(-10.0, rel=1e-3)


@pytest.mark.parametrize("sensors", ["body_displacement", "travel_and_body_displacement",
                                     "tyre_and_body_displacement"])
@pytest.mark.parametrize("poles", [MID_POLES, FAST_POLES])
def test_placed_poles_are_the_requested_ones(sensors, poles):
    # eig(A - L Cy) = S (the thesis's 4.6), to 1e-6 relative.
    obs = design_observer(P, poles, sensors=sensors)
    A, _, _ = active_matrices(P)
    Cy, _ = sensor_matrices(P, sensors)
    got = np.sort_complex(np.linalg.eigvals(A - obs.L @ Cy))
    np.testing.assert_allclose(got, np.sort_complex(poles.astype(complex)), rtol=1e-6)
    # and the effective error poles (with gamma K_obs) are stable, as design_observer promises
    L_eff = obs.L + GAMMA_THESIS * np.eye(5)[:, 4:] @ obs.K_obs
    assert np.all(np.linalg.eigvals(A - L_eff @ Cy).real < 0)


# ---------------------------------------------------------------------------
# acker for one output (Section 5.1: L = acker(A', C', S))
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("poles,rtol", [(SLOW_POLES, 1e-9), (FAST_POLES, 1e-6)])
def test_single_output_gain_is_ackermann(poles, rtol):
    # L from Ackermann's formula written out in this file, for y = xb.
    # rtol: phi(A) has entries ~1e15 for the fast poles (cancellation in the
    # product), so only ~1e-6 agreement is meaningful there.
    obs = design_observer(P, poles, sensors="body_displacement")
    A, _, _ = active_matrices(P)
    c = np.array([[0.0, 0.0, 1.0, 0.0, 0.0]])  # body displacement xb
    L_ref = _ackermann_observer_gain(A, c, poles)
    assert obs.L.shape == (5, 1)
    np.testing.assert_allclose(obs.L, L_ref, rtol=rtol, atol=rtol * np.abs(L_ref).max())


def test_a_star_design_failure_names_design_model():
    # Section 5.1's literal L = acker(A*', C', S): A* = A - T H / R (3.21) has a
    # pole near -1e5 1/s (T11 H11 / R = 100 * 100 / 0.1), so a gain placed on A*
    # does not stabilise A - L Cy. With K_obs = 0 the observer gain cannot be
    # the cause; the error should say that the design model is.
    A, _, _ = active_matrices(P)
    As = a_star(A)
    with pytest.raises(ValueError, match="design_model"):
        design_observer(P, MID_POLES, sensors="travel_and_body_displacement", K_obs=0.0,
                        design_model="A_star", A_design=As)


# ---------------------------------------------------------------------------
# Assumptions 1-6 of Section 4.3 on hand-made systems
# ---------------------------------------------------------------------------

# (s - 1) / ((s + 2)(s + 3)) = (s - 1) / (s^2 + 5 s + 6) in controllable
# canonical form: A = [[0, 1], [-6, -5]], B = [0, 1]', C = [-1, 1]; its one
# invariant zero is s = +1 (non-minimum phase). (s + 1)/(...) has C = [1, 1]
# and the zero s = -1 (minimum phase).
A_CC = np.array([[0.0, 1.0], [-6.0, -5.0]])
B_CC = np.array([[0.0], [1.0]])
C_NMP = np.array([[-1.0, 1.0]])
C_MP = np.array([[1.0, 1.0]])
D_CC = np.array([[0.0], [1.0]])


def test_invariant_zero_of_known_transfer_functions():
    # zeros of (s - 1)/((s+2)(s+3)) and (s + 1)/((s+2)(s+3)): exactly +1 and -1
    z_nmp = invariant_zeros(A_CC, B_CC, C_NMP)
    z_mp = invariant_zeros(A_CC, B_CC, C_MP)
    assert z_nmp.size == 1 and z_mp.size == 1
    assert abs(z_nmp[0] - 1.0) < 1e-9
    assert abs(z_mp[0] + 1.0) < 1e-9


def test_invariant_zeros_of_the_quarter_car():
    # u -> xb: the wheel is clamped when xb is held still only if the force
    # on it vanishes, mw s^2 + kw = 0, i.e. the tyre anti-resonance
    # s = +-j sqrt(kw/mw) = +-j 56.748 rad/s (Table 2.1); plus s = 0, the
    # road integrator that u cannot reach (an input-decoupling zero).
    A, B, D = active_matrices(P)
    c = np.array([[0.0, 0.0, 1.0, 0.0, 0.0]])
    z = invariant_zeros(A, B, c)
    z = z[np.argsort(z.imag)]
    w_tyre = np.sqrt(P.kw / P.mw)
    expected = np.array([-1j * w_tyre, 0.0, 1j * w_tyre])
    assert z.size == 3
    np.testing.assert_allclose(z, expected, atol=1e-8 * w_tyre)
    # w' -> xb: the road drives the body through the spring and damper,
    # (cb s + kb), so the zero is s = -kb/cb = -16.812 1/s.
    zd = invariant_zeros(A, D, c)
    assert zd.size == 1
    assert abs(zd[0] - (-P.kb / P.cb)) < 1e-9 * P.kb / P.cb


def test_assumption2_rhp_zero_fails_and_lhp_zero_holds():
    # Assumption 2: rank [[A - lI, B], [C, 0]] = n + rank B for Re l >= 0;
    # it fails exactly at the zero l = +1 of the non-minimum-phase system.
    bad = check_assumptions(A_CC, B_CC, C_NMP, D_CC, w_rate_max=1.0)["2"]
    good = check_assumptions(A_CC, B_CC, C_MP, D_CC, w_rate_max=1.0)["2"]
    assert bad["holds"] is False
    assert good["holds"] is True
    # the Rosenbrock matrix at l = 1 has rank 2 < n + rank B = 3 (checked here directly)
    R1 = np.block([[A_CC - np.eye(2), B_CC], [C_NMP, np.zeros((1, 1))]])
    assert np.linalg.matrix_rank(R1) == 2
    assert len(bad["thesis_B"]["rhp_zeros"]) == 1
    assert abs(bad["thesis_B"]["rhp_zeros"][0] - 1.0) < 1e-9


def test_assumption1_rank_cb():
    # rank(CB) = rank B: C orthogonal to B gives CB = 0 (rank 0 != 1).
    B = np.array([[1.0], [0.0]])
    A = np.diag([-1.0, -2.0])
    D = np.array([[1.0], [1.0]])
    fails = check_assumptions(A, B, np.array([[0.0, 1.0]]), D, 1.0)["1"]
    holds = check_assumptions(A, B, np.array([[1.0, 1.0]]), D, 1.0)["1"]
    assert fails["holds"] is False and fails["thesis_B"]["rank_CB"] == 0
    assert holds["holds"] is True and holds["thesis_B"]["rank_CB"] == 1


def test_assumption4_controllability():
    # (diag(-1, -2), [1, 0]') leaves the mode -2 untouched; [1, 1]' reaches both.
    A = np.diag([-1.0, -2.0])
    C = np.array([[1.0, 1.0]])
    D = np.array([[1.0], [0.0]])
    fails = check_assumptions(A, np.array([[1.0], [0.0]]), C, D, 1.0)["4"]
    holds = check_assumptions(A, np.array([[1.0], [1.0]]), C, D, 1.0)["4"]
    assert fails["holds"] is False
    np.testing.assert_allclose(fails["uncontrollable_modes"], [-2.0], atol=1e-12)
    assert holds["holds"] is True


def test_assumption5_observability():
    # (diag(-1, -2), C = [1, 0]) cannot see the mode -2; C = [1, 1] sees both.
    A = np.diag([-1.0, -2.0])
    B = np.array([[1.0], [1.0]])
    D = np.array([[1.0], [0.0]])
    fails = check_assumptions(A, B, np.array([[1.0, 0.0]]), D, 1.0)["5"]
    holds = check_assumptions(A, B, np.array([[1.0, 1.0]]), D, 1.0)["5"]
    assert fails["holds"] is False and fails["rank_obsv"] == 1
    np.testing.assert_allclose(fails["unobservable_modes"], [-2.0], atol=1e-12)
    assert holds["holds"] is True and holds["rank_obsv"] == 2


def test_assumptions3_and_6_bounds():
    # Assumption 3: the road rate is bounded (a finite bound holds, an infinite one does not).
    # Assumption 6: ||D|| <= eta with ||[3, 4]'|| = 5: eta = 6 holds, eta = 4 fails.
    D = np.array([[3.0], [4.0]])
    args = (A_CC, B_CC, C_MP, D)
    assert check_assumptions(*args, w_rate_max=1.0)["3"]["holds"] is True
    assert check_assumptions(*args, w_rate_max=np.inf)["3"]["holds"] is False
    assert check_assumptions(*args, w_rate_max=1.0, eta=6.0)["6"]["holds"] is True
    assert check_assumptions(*args, w_rate_max=1.0, eta=4.0)["6"]["holds"] is False
    assert check_assumptions(*args, w_rate_max=1.0, eta=6.0)["6"]["norm_D"] == pytest.approx(5.0)


def test_assumption2_rank_at_zero_is_six_as_the_thesis_reports():
    # Section 4.3 reports rank [[A, B], [C, 0]] = 6 (n + rank B = 5 + 1) for
    # the quarter car; with the default sensors (suspension travel and body
    # displacement) the rank at l = 0 is 6, computed here directly.
    A, B, D = active_matrices(P)
    Cy, _ = sensor_matrices(P, "travel_and_body_displacement")
    R0 = np.block([[A, B], [Cy, np.zeros((2, 1))]])
    assert np.linalg.matrix_rank(R0) == 6
    out = check_assumptions(A, B, Cy, D, w_rate_max=1.0)
    assert out["2"]["thesis_B"]["rank_at_0"] == 6
    assert out["2"]["holds"] is True


# ---------------------------------------------------------------------------
# Sensor sets
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("sensors", ["suspension_travel", "travel_and_body_acceleration",
                                     "travel_and_wheel_deflection"])
def test_relative_sensors_cannot_see_the_road(sensors):
    # x = [0, 0, 1, 1, 1] (car and road raised together) is in the null space
    # of A (the springs are not compressed), so it is a mode at 0; travel,
    # tyre deflection and body acceleration all read 0 on it: unobservable.
    A, _, _ = active_matrices(P)
    v = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(A @ v, 0.0, atol=1e-9)
    Cy, _ = sensor_matrices(P, sensors)
    np.testing.assert_allclose(Cy @ v, 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="sensors"):
        design_observer(P, SLOW_POLES, sensors=sensors)


@pytest.mark.parametrize("sensors", ["body_displacement", "travel_and_body_displacement"])
def test_absolute_displacement_sensors_are_observable(sensors):
    # xb reads 1 on the raised-car mode [0, 0, 1, 1, 1], and the observability
    # matrix has full rank 5 (computed here).
    A, _, _ = active_matrices(P)
    Cy, _ = sensor_matrices(P, sensors)
    O = np.vstack([Cy @ np.linalg.matrix_power(A, k) for k in range(5)])
    assert np.linalg.matrix_rank(O) == 5
    obs = design_observer(P, MID_POLES, sensors=sensors)
    assert obs.sensors == sensors


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("poles", [[-1.0, -2.0, -3.0, -4.0, 0.0],
                                   [-1.0, -2.0, -3.0, -4.0, 5.0],
                                   [-1.0, -2.0, -3.0, 1j, -1j]])
def test_poles_must_be_in_open_left_half_plane(poles):
    with pytest.raises(ValueError, match="poles"):
        design_observer(P, poles, sensors="body_displacement")


@pytest.mark.parametrize("poles", [[-1.0, -2.0, -3.0, -4.0], [-1.0, -2.0, -3.0, -4.0, -5.0, -6.0]])
def test_wrong_number_of_poles(poles):
    with pytest.raises(ValueError, match="poles"):
        design_observer(P, poles, sensors="body_displacement")


@pytest.mark.parametrize("gamma", [0.0, -1.5])
def test_gamma_must_be_positive(gamma):
    with pytest.raises(ValueError, match="gamma"):
        design_observer(P, SLOW_POLES, sensors="body_displacement", gamma=gamma)


def test_unknown_sensor_set():
    with pytest.raises(ValueError, match="sensors"):
        design_observer(P, SLOW_POLES, sensors="laser")


# ---------------------------------------------------------------------------
# Practical stability (4.6 ff.)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("Q", [None, np.diag([1.0, 2.0, 3.0, 4.0, 5.0])])
def test_practical_stability_radius(Q):
    obs = design_observer(P, MID_POLES, sensors="travel_and_body_displacement")
    w_rate_max = 0.1 * 8 * np.pi / 2  # RP1 peak rate a * omega / 2, a = 0.1 m, omega = 8 pi (2.25)
    out = practical_stability_radius(obs, w_rate_max, Q=Q)
    Qm = np.eye(5) if Q is None else Q
    A, _, _ = active_matrices(P)
    Ao = A - obs.L @ obs.Cy
    # P from the Kronecker form of (4.6): (I (x) Ao' + Ao' (x) I) vec P = -vec Q
    n = 5
    Kr = np.kron(np.eye(n), Ao.T) + np.kron(Ao.T, np.eye(n))
    P_ref = np.linalg.solve(Kr, -Qm.reshape(-1, order="F")).reshape(n, n, order="F")
    Pm = out["P"]
    np.testing.assert_allclose(Pm, P_ref, rtol=1e-8, atol=1e-10 * np.abs(P_ref).max())
    resid = Ao.T @ Pm + Pm @ Ao + Qm
    assert np.linalg.norm(resid) < 1e-9 * np.linalg.norm(Qm)
    lp = np.linalg.eigvalsh((P_ref + P_ref.T) / 2)
    assert lp.min() > 0  # Ao stable => P positive definite
    # eta = ||G|| max|w'| with G = D = e5 (||D|| = 1)
    assert out["eta"] == pytest.approx(w_rate_max, rel=1e-12)
    ball = 2 * w_rate_max * lp.max() / np.linalg.eigvalsh(Qm).min()
    assert out["decrease_radius"] == pytest.approx(ball, rel=1e-8)
    assert out["decrease_radius"] > 0
    assert out["practical_stability_radius"] == pytest.approx(ball * np.sqrt(lp.max() / lp.min()),
                                                              rel=1e-8)
    assert out["practical_stability_radius"] >= out["decrease_radius"]


def test_practical_stability_radius_rejects_bad_bound():
    obs = design_observer(P, SLOW_POLES, sensors="body_displacement")
    for bad in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="w_rate_max"):
            practical_stability_radius(obs, bad)
