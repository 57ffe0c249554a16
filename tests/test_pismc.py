"""Tests of qcar_lib.sim.controllers: proportional-integral sliding mode control (thesis Chapter 3).

Thesis: A. Ahmad (2005), restated in docs/thesis.md. Here K is the gain
of u = K x with A + B K stable (eqs. 3.4, 3.17); the LQR gain of Section 5.1.1 enters
as K = -K_lqr (u = -K_lqr x, eq. 5.4).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.special import lambertw

from qcar_lib.sim import controllers, sliding_mode
from qcar_lib.model import quarter_car as model
from qcar_lib.sim.controllers import LQR, PISMC, Passive
from qcar_lib.model.road import Bump, BumpRoad, rp1
from qcar_lib.sim.simulate import SimulationDiverged, StepRefined, max_step, resolving_step, simulate, simulate_batch
from qcar_lib.sim.loop import build_loop

# Section 5.1.1, typed in here:
K_LQR_PRINTED = np.array([[30.3, 0.0, -2652.6, -99.3, -6530.2]])  # "Matrix K", u = -K x
C_SURF = np.array([[200.0, 500.0, 7500.0, 8000.0, 5000.0]])  # "Matrix C"
RHO, DELTA = 3.0, 15.0  # rho = 3, delta = 15
# Table 2.1.
MB, MW, KB, KW, CB_DAMP = 290.0, 59.0, 16812.0, 190000.0, 1000.0
# RP1, eq. (2.26): a = 0.1 m over 0.25 s: max |w'| = a * 4 pi.
W_MAX, W_RATE_MAX = 0.1, 0.1 * 4 * np.pi

A, B, D = model.active_matrices()
K = -K_LQR_PRINTED  # u = K x, A + B K stable (k_sign = 'lqr')
# C B = 200/290 - 500/59 = -7.78492 (nonzero: Section 3.2.1), C D = 5000.
CB_HAND = 200 / MB - 500 / MW
CD_HAND = 5000.0


def _pismc(rho=RHO, delta=DELTA, K=K):
    return PISMC(A, B, K, C=C_SURF, rho=rho, delta=delta)


def _sigma_closed_form(sigma0, rho, delta, t):
    """Solution of sigma' = -rho sigma / (|sigma| + delta) for sigma of constant sign.

    d/dt (delta ln|sigma| + |sigma|) = -rho, so with c(t) = delta ln|sigma0| + |sigma0| - rho t,
    |sigma|/delta + ln|sigma| = c/delta, i.e. |sigma| = delta W(exp(c/delta)/delta) (Lambert W).
    """
    c = delta * np.log(abs(sigma0)) + abs(sigma0) - rho * np.asarray(t)
    return np.sign(sigma0) * delta * np.real(lambertw(np.exp(c / delta) / delta))


# ---------------------------------------------------------------------------
# Sliding variable in closed form (eqs. 3.4, 3.17)
# ---------------------------------------------------------------------------


def test_sliding_variable_matches_closed_form():
    # With the exact disturbance f = D w' (no observer), substituting (3.17)
    # into sigma' = C x' - (C A + C B K) x (from 3.4) gives
    #   sigma' = -rho sigma / (|sigma| + delta),
    # whatever the road and the state (Theorem 2's proof). From xb(0) = +-1 cm,
    # s(0) = 0: sigma0 = C x0 = 7500 * 0.01 = +-75, outside the layer (delta = 15).
    # With rho = 50 it reaches the layer at
    #   t* = (delta ln(75/15) + 75 - 15) / rho = 1.6828 s
    # and then decays like exp(-rho t / delta). The integrator is O(dt^3)
    # (dt = 1 ms); allow 1e-6 of |sigma0| (measured 2e-8 absolute).
    rho = 50.0
    loop = build_loop(_pismc(rho=rho), disturbance_estimate="exact")
    z0 = np.zeros((2, 6))
    z0[0, 2], z0[1, 2] = 0.01, -0.01
    res = simulate_batch(loop, [rp1(), rp1()], z0=z0)
    for b, sigma0 in enumerate((75.0, -75.0)):
        # sigma recomputed here from the state: C x - s (eq. 3.4).
        sig = res.x[b] @ C_SURF[0] - res.s[b][:, 0]
        np.testing.assert_allclose(res.sigma[b], sig, rtol=0, atol=1e-9)
        assert sig[0] == pytest.approx(sigma0, rel=1e-12)
        ref = _sigma_closed_form(sigma0, rho, DELTA, res.t)
        np.testing.assert_allclose(sig, ref, rtol=0, atol=1e-6 * 75)
        # Boundary-layer entry time.
        t_star = (DELTA * math.log(75 / 15) + 75 - 15) / rho
        assert t_star == pytest.approx(1.6828, abs=1e-4)
        k = np.argmax(np.abs(sig) <= DELTA)
        assert res.t[k] == pytest.approx(t_star, abs=1.5e-3)
        # Sign never changes (the layer is approached, not crossed).
        assert np.all(np.sign(sig) == np.sign(sigma0))


def test_sliding_variable_with_negative_rho_grows():
    # rho = -3 (the sign of Section 5.1.3's Case 2, at the magnitude of 5.1.1):
    # the same closed form with -rho: |sigma| grows (dsigma/dt ~ +3 sgn(sigma)
    # far outside the layer), the reaching condition sigma sigma' < 0 fails at
    # every sample outside the layer (sigma' from np.gradient).
    rho = -3.0
    loop = build_loop(_pismc(rho=rho), disturbance_estimate="exact")
    z0 = np.zeros((2, 6))
    z0[0, 2], z0[1, 2] = 0.01, -0.01
    res = simulate_batch(loop, [rp1(), rp1()], z0=z0)
    for b, sigma0 in enumerate((75.0, -75.0)):
        sig = res.sigma[b]
        np.testing.assert_allclose(sig, _sigma_closed_form(sigma0, rho, DELTA, res.t),
                                   rtol=0, atol=1e-6 * 75)
        assert np.all(np.diff(np.abs(sig)) > 0)
        # |sigma(5)| from the closed form: ~87.7.
        assert abs(sig[-1]) == pytest.approx(87.66, abs=0.01)
        rc = sliding_mode.reaching_condition(sig, np.gradient(sig, res.t), DELTA)
        assert rc["outside"] == res.t.size
        assert rc["violations"] == res.t.size
        assert rc["holds"] is False


def test_positive_rho_reaching_condition_holds_outside_layer():
    # Mirror of the previous test with rho = +3: from sigma0 = 75 every sample
    # outside the layer has sigma sigma' < 0 (reaching condition, Theorem 2).
    loop = build_loop(_pismc(rho=RHO), disturbance_estimate="exact")
    z0 = np.zeros(6)
    z0[2] = 0.01
    res = simulate(loop, rp1(), z0=z0)
    rc = sliding_mode.reaching_condition(res.sigma, np.gradient(res.sigma, res.t), DELTA)
    # d/dt(15 ln sigma + sigma) = -3: after 5 s, 15 ln sigma + sigma = 15 ln 75 + 75 - 15.
    assert rc["outside"] == res.t.size  # still outside the layer after 5 s (slow, rho = 3)
    assert rc["violations"] == 0 and rc["holds"] is True
    np.testing.assert_allclose(res.sigma, _sigma_closed_form(75.0, RHO, DELTA, res.t), atol=1e-4)


def test_exact_disturbance_from_rest_stays_on_surface():
    # Section 5.1.1 values rho = 3, delta = 15, exact f, start at rest
    # (sigma(0) = 0): sigma' = -rho sat(sigma) has sigma = 0 as its solution,
    # so sigma stays 0 through the RP1 bump (up to rounding, < 1e-6), far inside
    # the boundary layer |sigma| <= delta (claim C4, Figure 5.7).
    loop = build_loop(_pismc(), disturbance_estimate="exact")
    res = simulate(loop, rp1())
    assert np.max(np.abs(res.sigma)) < 1e-6
    assert np.max(np.abs(res.sigma)) <= DELTA
    rc = sliding_mode.reaching_condition(res.sigma, np.gradient(res.sigma, res.t), DELTA)
    assert rc["holds"] and rc["outside"] == 0
    # The run is not trivial: the car does move over the bump.
    assert res.metrics["suspension_travel"]["peak"] > 1e-3


def test_without_disturbance_term_sigma_leaves_layer():
    # Contrast (what makes the test above meaningful): dropping the -(CB)^-1 C f
    # term ('none'), sigma' = C D w' - rho sat(sigma) with C D = 5000; over the
    # rising half of the bump C D * a = 500 dwarfs rho * 0.125 s = 0.4, so
    # |sigma| peaks near 500 >> delta and the reaching condition fails while
    # the road pushes sigma outward.
    loop = build_loop(_pismc(), disturbance_estimate="none")
    res = simulate(loop, rp1())
    assert np.max(np.abs(res.sigma)) == pytest.approx(500.0, rel=0.01)
    rc = sliding_mode.reaching_condition(res.sigma, np.gradient(res.sigma, res.t), DELTA)
    assert rc["outside"] > 0 and rc["violations"] > 0 and not rc["holds"]


def test_large_negative_rho_stays_bounded_like_reference():
    # Section 5.1.3, Case 2: rho = -100000 ("not satisfying the reaching mode
    # condition"). With the exact f, sigma' = +1e5 sigma/(|sigma| + 15): sigma
    # runs away, but |sigma/(|sigma| + delta)| < 1 bounds the switching force
    # by |rho/CB| = 12845 N and A + B K is stable, so the state stays bounded
    # (a wrong sign gives a large offset, not a divergence).
    # Reference: Radau (rtol 1e-9) on the closed loop written out here from
    # eqs. (2.24), (3.4), (3.17). sigma0 = C x0 = 75 (xb(0) = 1 cm).
    rho = -100000.0
    C = C_SURF[0]
    integral_row = (C_SURF @ A + CB_HAND * K)[0]
    road = rp1()

    def rhs(t, z):
        x, s = z[:5], z[5]
        sig = C @ x - s
        u = K[0] @ x - CD_HAND * road.rate(t) / CB_HAND - rho * sig / (abs(sig) + DELTA) / CB_HAND
        return np.r_[A @ x + B[:, 0] * u + D[:, 0] * road.rate(t), integral_row @ x]

    z0 = np.zeros(6)
    z0[2] = 0.01
    sol = solve_ivp(rhs, (0.0, 0.5), z0, method="Radau", rtol=1e-9, atol=1e-12, dense_output=True)
    assert sol.success
    loop = build_loop(_pismc(rho=rho), disturbance_estimate="exact")
    # The layer's time constant is delta/|rho| = 1.5e-4 s; the default dt = 1 ms
    # cannot resolve it: it is refined (and said so), not run into a spurious divergence.
    with pytest.warns(StepRefined, match=r"\bdt\b"):
        assert simulate(loop, road, t_end=0.5, z0=z0).dt == pytest.approx(1e-3 / 7, rel=1e-12)
    assert max_step(loop) == pytest.approx(DELTA / abs(rho), rel=1e-12)
    dt = resolving_step(loop, 1e-3)  # 1 ms / 7
    assert dt == pytest.approx(1e-3 / 7, rel=1e-12)
    errs = []
    for h in (dt, dt / 2):
        res = simulate(loop, road, t_end=0.5, dt=h, z0=z0)
        ref = sol.sol(res.t).T
        assert np.max(np.abs(ref[:, 2:4])) < 2.0  # bounded: metres, not tens of metres
        errs.append(max(np.max(np.abs(res.x[:, k] - ref[:, k])) / np.max(np.abs(ref[:, k]))
                        for k in range(4)))
        # sigma runs away at ~|rho| = 1e5 per second: |sigma(0.5)| ~ 5e4.
        assert abs(res.sigma[-1]) == pytest.approx(abs(rho) * 0.5, rel=0.01)
    # At dt = delta/|rho| the stiff layer limits the accuracy to ~1 % of each
    # state's peak (measured 0.9 %); allow 2 %, and require convergence:
    # halving dt at least halves the error.
    assert errs[0] < 2e-2
    assert errs[1] < errs[0] / 2


def test_genuine_divergence_raises_and_truncates():
    # A truly unstable loop: u = -K x with K = [0 0 -20000 0 0] is a negative
    # spring of 20000 N/m > kb on the body, so A - B K has a real pole +1.96 1/s.
    # From xb(0) = 1 cm on a flat road the exact solution expm((A - B K) t) x0
    # first leaves |xb|, |xw|, |w| <= 10 m at t_cross (computed here, ~3.69 s);
    # the simulator checks every 25 steps, so it must report a time in
    # [t_cross, t_cross + 26 dt].
    Kbad = np.array([[0.0, 0.0, -20000.0, 0.0, 0.0]])
    Mc = A - B @ Kbad
    assert np.max(np.linalg.eigvals(Mc[:4, :4]).real) == pytest.approx(1.96, abs=0.01)
    x0 = np.array([0.0, 0.0, 0.01, 0.0, 0.0])
    dt = 1e-3
    Phi = sla.expm(Mc * dt)
    x, t_cross = x0.copy(), None
    for k in range(5001):
        if np.max(np.abs(x[2:5])) > 10.0:
            t_cross = k * dt
            break
        x = Phi @ x
    assert t_cross is not None and 3.0 < t_cross < 4.5
    flat = BumpRoad([Bump(0.0, 2.25, 2.5)])
    loop = build_loop(LQR(Kbad), disturbance_estimate="none")
    with pytest.raises(SimulationDiverged) as exc:
        simulate(loop, flat, z0=x0)
    assert t_cross - 1e-9 <= exc.value.time <= t_cross + 26 * dt
    assert np.max(np.abs(exc.value.state[2:5])) > 10.0
    res = simulate(loop, flat, z0=x0, on_divergence="truncate")
    assert res.truncated is True
    assert res.t_diverged == pytest.approx(exc.value.time, abs=1e-12)
    k_div = int(round(res.t_diverged / dt))
    assert np.all(np.isfinite(res.x[:k_div]))
    assert np.all(np.isnan(res.x[k_div:]))


def test_stable_loop_is_not_truncated():
    # The Section 5.1.1 PISMC loop on RP1 (exact f) stays small: no truncation.
    res = simulate(build_loop(_pismc(), disturbance_estimate="exact"), rp1(), on_divergence="truncate")
    assert res.truncated is False and res.t_diverged is None


# ---------------------------------------------------------------------------
# Equivalent control, sliding dynamics, Theorem 1
# ---------------------------------------------------------------------------


def test_cb_value():
    # C B = 200/290 - 500/59 = -7.784921 (Section 3.2.1 needs it nonzero).
    assert controllers.check_sliding_matrix(C_SURF, B) == pytest.approx(CB_HAND, rel=1e-14)
    assert CB_HAND == pytest.approx(-7.784921, abs=1e-6)


def test_equivalent_control_by_hand():
    # eq. (3.7): u_eq = K x - (C B)^-1 C f, checked on random x, f and a batch.
    rng = np.random.default_rng(2)
    x = rng.normal(size=5)
    f = rng.normal(size=5)
    expected = sum(K[0, i] * x[i] for i in range(5)) - sum(C_SURF[0, i] * f[i] for i in range(5)) / CB_HAND
    assert sliding_mode.equivalent_control(x, f, K, C_SURF, B) == pytest.approx(expected, rel=1e-13)
    X = rng.normal(size=(3, 5))
    F = rng.normal(size=(3, 5))
    got = sliding_mode.equivalent_control(X, F, K, C_SURF, B)
    np.testing.assert_allclose(got, [X[j] @ K[0] - F[j] @ C_SURF[0] / CB_HAND for j in range(3)], rtol=1e-13)
    # Independent meaning: with u = u_eq and f = D w', sigma' = C x' - (C A + C B K) x = 0.
    w_dot = 0.7
    u = sliding_mode.equivalent_control(x, D[:, 0] * w_dot, K, C_SURF, B)
    sigma_dot = C_SURF[0] @ (A @ x + B[:, 0] * u + D[:, 0] * w_dot) - (C_SURF @ A + CB_HAND * K)[0] @ x
    assert abs(sigma_dot) < 1e-9 * (np.abs(C_SURF[0]) @ np.abs(A @ x) + 1)


def test_sliding_dynamics_by_hand():
    # eq. (3.8): x' = (A + B K) x + (I - B (CB)^-1 C) f. The second matrix is
    # the oblique projector onto ker C along B: P B = 0, C P = 0, P^2 = P.
    Atil, P = sliding_mode.sliding_dynamics(A, B, C_SURF, K)
    np.testing.assert_allclose(Atil, A + B @ K, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(P, np.eye(5) - B @ C_SURF / CB_HAND, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(P @ B, 0, atol=1e-15)
    np.testing.assert_allclose(C_SURF @ P, 0, atol=1e-9)
    np.testing.assert_allclose(P @ P, P, atol=1e-10)
    # The road row of the projector is untouched (B has no road entry): f's
    # road component passes unchanged -> the mismatch of eq. (2.24).
    np.testing.assert_array_equal(P[4], [0, 0, 0, 0, 1])


def test_controllable_poles_of_thesis_gain():
    # A + B K with K = -K_printed: the four vehicle poles (upper-left block) are
    # stable; the full 5x5 A + B K adds the road eigenvalue 0.
    poles = controllers.controllable_poles(A, B, K)
    hand = np.linalg.eigvals((A + B @ K)[:4, :4])
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(hand), rtol=1e-12)
    assert np.all(poles.real < 0)
    full = np.linalg.eigvals(A + B @ K)
    assert np.min(np.abs(full)) < 1e-9


def test_theorem1():
    # Theorem 1 on the vehicle states: A4 = (A + B K)[:4, :4], P solves
    # A4' P + P A4 = -I (checked by the residual and by an independent Kronecker
    # solve, not Bartels-Stewart); beta1 = ||a_w|| w_max + ||b_f|| w_rate_max
    # (Section 3.2.2, ||F~|| <= beta1) with the road column of A + B K,
    # a_w = [K5/mb, kw/mw - K5/mw, 0, 0], and b_f = [(I - B (CB)^-1 C) D][:4]
    # = -B[:4] C5 / CB (C5 = 5000); eta = 2 beta1 ||P||_2 / lambda_min(I).
    # RP1 bounds: |w| <= 0.1 m, |w'| <= 4 pi * 0.1 m/s (eq. 2.26).
    th = sliding_mode.theorem1(A, B, C_SURF, K, W_MAX, W_RATE_MAX)
    A4 = (A + B @ K)[:4, :4]
    P = th["P"]
    I4 = np.eye(4)
    assert np.linalg.norm(A4.T @ P + P @ A4 + I4) < 1e-9 * np.linalg.norm(P)
    P_kron = np.linalg.solve(np.kron(I4, A4.T) + np.kron(A4.T, I4), -I4.reshape(-1, order="F"))
    np.testing.assert_allclose(P, P_kron.reshape(4, 4, order="F"), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(P, P.T, atol=1e-12 * np.abs(P).max())
    assert np.all(np.linalg.eigvalsh(P) > 0)
    assert th["lyapunov_residual"] < 1e-8
    K5 = K[0, 4]
    a_w = np.array([K5 / MB, KW / MW - K5 / MW, 0.0, 0.0])  # road column of A + B K
    b_f = -np.array([1 / MB, -1 / MW, 0.0, 0.0]) * 5000.0 / CB_HAND
    beta1 = np.linalg.norm(a_w) * W_MAX + np.linalg.norm(b_f) * W_RATE_MAX
    assert th["beta1"] == pytest.approx(beta1, rel=1e-12)
    eta = 2 * beta1 * np.linalg.norm(P_kron.reshape(4, 4), 2) / 1.0
    assert th["eta"] == pytest.approx(eta, rel=1e-8)
    assert th["eta"] > 0
    # The radius scales linearly with the disturbance bounds (both terms).
    th2 = sliding_mode.theorem1(A, B, C_SURF, K, 2 * W_MAX, 2 * W_RATE_MAX)
    assert th2["eta"] == pytest.approx(2 * th["eta"], rel=1e-12)
    # A weighted Q: eta uses lambda_min(Q).
    th3 = sliding_mode.theorem1(A, B, C_SURF, K, W_MAX, W_RATE_MAX, Q=np.diag([4.0, 4, 4, 4]))
    assert th3["eta"] == pytest.approx(th["eta"], rel=1e-9)  # P scales by 4, lambda_min by 4


def test_theorem1_bad_input():
    with pytest.raises(ValueError, match=r"\bQ\b"):
        sliding_mode.theorem1(A, B, C_SURF, K, W_MAX, W_RATE_MAX, Q=-np.eye(4))
    with pytest.raises(ValueError, match="w_max"):
        sliding_mode.theorem1(A, B, C_SURF, K, math.nan, W_RATE_MAX)
    with pytest.raises(ValueError, match=r"\bK\b"):
        sliding_mode.theorem1(A, B, C_SURF, 10 * K, W_MAX, W_RATE_MAX)


# ---------------------------------------------------------------------------
# The controllers: force() against linear_form() and against the printed laws
# ---------------------------------------------------------------------------


def _linear_form_force(lf, x, f, s):
    sigma = x @ lf.sx + s @ lf.ss
    phi = sigma / (np.abs(sigma) + lf.delta) if lf.e != 0 else 0.0
    return x @ lf.Kx + lf.kf * f + s @ lf.Ks + lf.e * phi


@pytest.mark.parametrize("which", ["pismc", "lqr", "Passive"])
def test_force_matches_linear_form(which):
    # Two code paths of one law (the simulator uses linear_form): they must agree
    # on random states (batch of 50), including |sigma| inside and outside the layer.
    rng = np.random.default_rng(3)
    ctrl = {"pismc": _pismc(), "lqr": LQR(K_LQR_PRINTED), "Passive": Passive()}[which]
    n = ctrl.n_internal
    x = rng.normal(scale=0.01, size=(50, 5))
    f = rng.normal(size=50)
    s = rng.normal(scale=50.0, size=(50, n))
    got = ctrl.force(0.0, x, f, s)
    lf = ctrl.linear_form()
    np.testing.assert_allclose(got, _linear_form_force(lf, x, f, s), rtol=1e-12, atol=1e-9)
    assert got.shape == (50,)
    np.testing.assert_allclose(ctrl.internal_rate(0.0, x, f, s), x @ lf.Sx.T, rtol=1e-12, atol=1e-9)


def test_pismc_force_is_eq_3_17():
    # eq. (3.17): u = K x - (CB)^-1 C f - (CB)^-1 rho sigma/(|sigma| + delta),
    # f = D w' (C f = 5000 w'), sigma = C x - s (3.4); s' = (C A + C B K) x.
    rng = np.random.default_rng(4)
    c = _pismc()
    for _ in range(5):
        x = rng.normal(scale=0.02, size=5)
        w_dot = rng.normal()
        s = rng.normal(scale=100.0, size=1)
        sigma = C_SURF[0] @ x - s[0]
        u = K[0] @ x - CD_HAND * w_dot / CB_HAND - RHO * sigma / (abs(sigma) + DELTA) / CB_HAND
        assert float(c.force(0.0, x, w_dot, s)) == pytest.approx(u, rel=1e-12)
        assert float(c.sigma(x, s)) == pytest.approx(sigma, rel=1e-12)
        s_dot = (C_SURF @ A + CB_HAND * K)[0] @ x
        assert float(c.internal_rate(0.0, x, w_dot, s)[0]) == pytest.approx(s_dot, rel=1e-12)


def test_lqr_force_is_eq_5_4():
    # eq. (5.4): u = -K x.
    x = np.array([0.1, -0.2, 0.01, 0.003, 0.02])
    expected = -(30.3 * 0.1 + 0 - 2652.6 * 0.01 - 99.3 * 0.003 - 6530.2 * 0.02)
    assert float(LQR(K_LQR_PRINTED).force(0.0, x, 0.0, np.zeros(0))) == pytest.approx(expected, rel=1e-14)
    assert float(Passive().force(0.0, x, 1.0, np.zeros(0))) == 0.0


def test_saturation_function():
    # phi(sigma) = sigma/(|sigma| + delta): 0 at 0, 1/2 at sigma = delta, odd,
    # |phi| < 1, slope 1/delta at 0 (the boundary layer of Section 3.2.3).
    assert controllers.saturation(0.0, 15.0) == 0.0
    assert controllers.saturation(15.0, 15.0) == pytest.approx(0.5, rel=1e-15)
    assert controllers.saturation(-45.0, 15.0) == pytest.approx(-0.75, rel=1e-15)
    s = np.linspace(-1e6, 1e6, 10001)
    assert np.all(np.abs(controllers.saturation(s, 15.0)) < 1)
    h = 1e-6
    assert (controllers.saturation(h, 15.0) - controllers.saturation(-h, 15.0)) / (2 * h) == pytest.approx(1 / 15, rel=1e-6)


def test_reaching_condition_counts():
    # Synthetic trajectory: outside the layer (|sigma| > 1) at 3 samples, of
    # which the one with sigma sigma' >= 0 is a violation.
    sig = np.array([2.0, -3.0, 0.5, 4.0, -0.2])
    sd = np.array([-1.0, 1.0, 5.0, 1.0, -9.0])
    rc = sliding_mode.reaching_condition(sig, sd, 1.0)
    assert rc == {"outside": 3, "violations": 1, "holds": False, "max_abs_sigma": 4.0}
    rc = sliding_mode.reaching_condition(sig, -np.sign(sig), 1.0)
    assert rc["holds"] is True and rc["violations"] == 0


def test_pismc_gain_sign():
    # k_sign 'lqr': K = -K_lqr (shares the LQR closed loop); 'as_printed' (the literal default): +K.
    np.testing.assert_array_equal(controllers.pismc_gain(K_LQR_PRINTED, "lqr"), -K_LQR_PRINTED)
    np.testing.assert_array_equal(controllers.pismc_gain(K_LQR_PRINTED, "as_printed"), K_LQR_PRINTED)
    np.testing.assert_array_equal(controllers.pismc_gain(K_LQR_PRINTED), K_LQR_PRINTED)  # the default is literal
    with pytest.raises(ValueError, match="k_sign"):
        controllers.pismc_gain(K_LQR_PRINTED, "minus")


def test_pismc_thesis_constants():
    # Section 5.1.1: C = [200 500 7500 8000 5000], rho = 3, delta = 15.
    np.testing.assert_array_equal(controllers.C_THESIS, C_SURF)
    assert controllers.RHO_THESIS == 3.0 and controllers.DELTA_THESIS == 15.0


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------


def test_singular_cb_rejected():
    # C = [1, mb/mw * ..]: C B = c1/mb - c2/mw = 0 for c2 = c1 mw/mb, i.e.
    # C = [1, 59/290, 0, 0, 0] (C orthogonal to B): CB singular (Section 3.2.1).
    C_bad = np.array([[1.0, MW / MB, 0.0, 0.0, 0.0]])
    assert abs((C_bad @ B)[0, 0]) < 1e-15
    with pytest.raises(ValueError, match="CB"):
        PISMC(A, B, K, C=C_bad)
    with pytest.raises(ValueError, match="CB"):
        controllers.check_sliding_matrix(C_bad, B)
    with pytest.raises(ValueError, match="CB"):
        sliding_mode.equivalent_control(np.zeros(5), np.zeros(5), K, C_bad, B)


@pytest.mark.parametrize("delta", [0.0, -15.0, math.nan, math.inf])
def test_bad_delta(delta):
    with pytest.raises(ValueError, match="delta"):
        _pismc(delta=delta)


def test_bad_rho():
    # Any finite rho is allowed (rho < 0 is Section 5.1.3's Case 2); non-finite is not.
    _pismc(rho=-100000.0)
    with pytest.raises(ValueError, match="rho"):
        _pismc(rho=math.nan)


@pytest.mark.parametrize("K_bad", [np.zeros((1, 4)), np.zeros(5), np.zeros((5, 1))])
def test_wrong_shape_K(K_bad):
    with pytest.raises(ValueError, match=r"\bK\b"):
        PISMC(A, B, K_bad)


def test_destabilising_K_rejected():
    # Ten times the stabilising gain, K = 10 * (-K_lqr): the high gain pushes
    # a real pole of A + B K to +3.82 1/s (checked here first, before asking
    # PISMC to reject it).
    K_bad = 10 * K
    assert np.max(np.linalg.eigvals((A + B @ K_bad)[:4, :4]).real) > 0
    with pytest.raises(ValueError, match=r"\bK\b.*unstable"):
        PISMC(A, B, K_bad)
    # K = 0 leaves the passive modes, which are stable: accepted.
    PISMC(A, B, np.zeros((1, 5)))


def test_bad_matrices_shapes():
    with pytest.raises(ValueError, match=r"\bA\b"):
        PISMC(np.zeros((4, 4)), B, K)
    with pytest.raises(ValueError, match=r"\bB\b"):
        PISMC(A, B[:4], K)
    with pytest.raises(ValueError, match=r"\bC\b"):
        PISMC(A, B, K, C=np.ones((1, 4)))
