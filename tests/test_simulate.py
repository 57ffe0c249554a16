"""Tests of qcar_lib.sim.simulate: the exponential Runge-Kutta core, batches, divergence, validation.

The independent references are ``simulate_reference`` (solve_ivp DOP853 on a
right-hand side built from the plant, observer and controller objects, not
from the Loop matrices) and python-control's ``forced_response``. Road: RP1,
eq. (2.26), a 10 cm bump from 2.25 s to 2.5 s; runs stop at 3.0 s (0.5 s
after the bump) to keep the file fast.
"""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np
import pytest

from qcar_lib.sim.lqr import K_PRINTED
from qcar_lib.model.quarter_car import QuarterCarParams, active_matrices
from qcar_lib.sim.observer import design_observer
from qcar_lib.sim.controllers import LQR, PISMC, Passive
from qcar_lib.model.road import rp1
from qcar_lib.sim.simulate import (DIVERGENCE_BOUND, SimulationDiverged, StepRefined, grid, max_step, resolving_step,
                               simulate, simulate_batch, simulate_reference)
from qcar_lib.sim.loop import build_loop
from qcar_lib.sim.design import make_design

T_END = 3.0  # s
DT = 1e-3  # s, the documented default step
CRITERIA = ("body_acceleration", "suspension_travel", "wheel_deflection")


@pytest.fixture(scope="module")
def design():
    return make_design()


@pytest.fixture(scope="module")
def road():
    return rp1()


def _rel_err(a, b):
    """max |a - b| / max |b| (relative to the signal's peak)."""
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def _controller(design, name):
    return {"passive": design.passive, "lqr": design.lqr, "pismc": design.pismc}[name]


# ---------------------------------------------------------------------------
# Fast core vs the solve_ivp reference and python-control
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("observed", [False, True], ids=["full_state", "observer"])
@pytest.mark.parametrize("name", ["passive", "lqr", "pismc"])
def test_fast_core_matches_reference(design, road, name, observed):
    # Documented accuracy (simulate module docstring, options 'dt'): at
    # dt = 1 ms every criterion on the grid is within 1e-6 (of its peak) of a DOP853
    # reference on the same grid. PISMC uses the observer's input estimate
    # (4.2) when observed, the exact road rate (Chapter 3) otherwise.
    ctrl = _controller(design, name)
    obs = design.observer if observed else None
    est = "none" if name != "pismc" else ("observer" if observed else "exact")
    loop = build_loop(ctrl, observer=obs, disturbance_estimate=est)
    res = simulate(loop, road, t_end=T_END, dt=DT)
    # rtol 1e-12: under the literal k_sign (u = +Kx) the observed PISMC loop has poles near -300 1/s
    # and DOP853 at rtol 1e-10 is itself only ~1.4e-6 accurate (at 1e-12: 3e-9)
    ref = simulate_reference(ctrl, road, observer=obs, disturbance_estimate=est, t_end=T_END, dt=DT,
                             rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(res.t, ref["t"])
    for k in CRITERIA:
        assert _rel_err(res.criteria[k], ref["criteria"][k]) < 1e-6, k
    if name != "passive":
        assert _rel_err(res.u, ref["u"]) < 1e-6
    if observed:
        assert _rel_err(res.x_hat, ref["x_hat"]) < 1e-6
    if name == "pismc":
        # sigma: 1e-6 of its peak, or of the boundary layer delta = 15 (Section
        # 5.1.1) when it stays ~0 (phi(sigma) = sigma / (|sigma| + delta) only
        # resolves sigma on the scale of delta).
        delta = design.pismc.delta
        scale = max(np.max(np.abs(ref["sigma"])), delta)
        assert np.max(np.abs(res.sigma - ref["sigma"])) < 1e-6 * scale
        if not observed:
            # exact f: sigma' = -rho phi(sigma) (3.19) from sigma(0) = 0, so the
            # state never leaves the surface (C4, fig. 5.7): sigma = 0 up to roundoff
            assert np.max(np.abs(ref["sigma"])) < 1e-6 * delta
    # the bump really excited the loop: body acceleration of several m/s^2
    assert np.max(np.abs(ref["criteria"]["body_acceleration"])) > 1.0


def test_lqr_observer_loop_matches_python_control(design, road):
    # The LQR + observer loop is LTI: z' = M z + N w', y = Yz z + Yr w'.
    # python-control's forced_response (first-order hold on a 0.05 ms grid;
    # its hold error ~ (omega h)^2 ~ 1e-7 of the peak for omega = 8 pi) is an
    # independent integrator of the same matrices.
    loop = build_loop(design.lqr, observer=design.observer, disturbance_estimate="none")
    assert not loop.nonlinear
    sys = ct.ss(loop.M, loop.N[:, None], loop.Yz, loop.Yr[:, None])
    h = 5e-5
    t = np.linspace(0.0, T_END, int(round(T_END / h)) + 1)
    resp = ct.forced_response(sys, T=t, U=road.rate(t))
    res = simulate(loop, road, t_end=T_END, dt=DT)
    every = int(round(DT / h))
    np.testing.assert_allclose(t[::every], res.t, atol=1e-12)
    for i, k in enumerate(CRITERIA):
        assert _rel_err(resp.outputs[i][::every], res.criteria[k]) < 1e-6, k
    assert _rel_err(resp.outputs[3][::every], res.u) < 1e-6  # row 3: control force


# ---------------------------------------------------------------------------
# Order of accuracy
# ---------------------------------------------------------------------------


# Step-halving loop, pinned so that option defaults do not move it: the
# printed K of Section 5.1.1 (u = -K x, so K_pismc = -K), C of Section 5.1.1,
# an observer on suspension travel and body displacement with poles
# 4 x 58.8 rad/s (the fastest LQR pole) x [1, 1.1, 1.2, 1.3, 1.4].
HALVING_POLES = -235.2 * np.array([1.0, 1.1, 1.2, 1.3, 1.4])
HALVING_DTS = [2.5e-3, 1.25e-3, 0.625e-3]  # s; all divide 2.25 s and 0.25 s
HALVING_FINE = 2.5e-3 / 32  # s


def _halving_loop(rho, delta):
    A, B, _ = active_matrices(QuarterCarParams())
    obs = design_observer(QuarterCarParams(), HALVING_POLES, sensors="travel_and_body_displacement")
    ctrl = PISMC(A, B, -K_PRINTED, rho=rho, delta=delta)
    return build_loop(ctrl, observer=obs, disturbance_estimate="observer")


def _halving_errors(loop, road, dts=HALVING_DTS, dt_fine=HALVING_FINE):
    """Per dt: max error of the body acceleration and RMS error of the loop state
    (each state scaled by its peak), against the same loop at dt_fine."""
    fine = simulate(loop, road, t_end=T_END, dt=dt_fine)
    scale = np.maximum(np.max(np.abs(fine.z), axis=0), 1e-300)
    acc, state = [], []
    for dt in dts:
        r = simulate(loop, road, t_end=T_END, dt=dt)
        every = int(round(dt / dt_fine))
        acc.append(np.max(np.abs(r.criteria["body_acceleration"]
                                 - fine.criteria["body_acceleration"][::every])))
        state.append(np.sqrt(np.mean(((r.z - fine.z[::every]) / scale) ** 2)))
    return np.array(acc), np.array(state), fine


def test_grid_accepts_the_halving_steps(road):
    # 0.25 s (the bump length) and 2.25 s are whole multiples of 5, 2.5,
    # 1.25, 0.625 and 0.078125 ms, but 2.25 / 4 ms = 562.5 is not.
    for dt in (5e-3, 2.5e-3, 1.25e-3, 0.625e-3, 2.5e-3 / 32):
        t = grid(T_END, dt, road.edges)
        assert np.min(np.abs(t - 2.25)) < 1e-12 and np.min(np.abs(t - 2.5)) < 1e-12
        assert t[-1] == pytest.approx(T_END, abs=1e-12)
    with pytest.raises(ValueError, match="dt"):
        grid(T_END, 4e-3, road.edges)


def test_step_halving_shows_third_order(road):
    # Exponential RK3: global error O(dt^3), so halving dt divides the error
    # by 2^3 = 8 (accept 5 .. 12). The order shows where the nonlinear
    # (boundary-layer) part dominates the error: rho = 3000, delta = 150
    # (at the thesis's rho = 3 the linear part, integrated to fourth order,
    # dominates; see the next test). Reference: the same loop at 2.5 ms / 32.
    loop = _halving_loop(rho=3000.0, delta=150.0)
    acc, state, fine = _halving_errors(loop, road)
    peak = np.max(np.abs(fine.criteria["body_acceleration"]))
    # well above roundoff (~1e-14 of the peak after ~5e4 steps)
    assert np.all(acc > 1e-12 * peak) and np.all(state > 1e-12)
    for errs in (acc, state):
        ratios = errs[:-1] / errs[1:]
        assert np.all((ratios > 5) & (ratios < 12)), ratios
    # the switching term is really active: |sigma| far outside the boundary layer
    assert np.max(np.abs(fine.sigma)) > 3 * 150.0


def test_step_halving_thesis_gains_at_least_third_order(road):
    # With the thesis's rho = 3, delta = 15 (Section 5.1.1) the error must fall
    # at least as fast as third order: ratio >= 5 per halving (8 expected
    # for order 3; up to 16 when the exactly-integrated linear part dominates).
    loop = _halving_loop(rho=3.0, delta=15.0)
    acc, state, fine = _halving_errors(loop, road)
    peak = np.max(np.abs(fine.criteria["body_acceleration"]))
    assert np.all(acc > 1e-12 * peak) and np.all(state > 1e-12)
    for errs in (acc, state):
        ratios = errs[:-1] / errs[1:]
        assert np.all(ratios > 5), ratios


# ---------------------------------------------------------------------------
# Batches
# ---------------------------------------------------------------------------


def _assert_same_run(batch, i, single):
    # Same arithmetic up to the order of floating-point operations in the
    # batched products: 1e-12 of each signal's peak.
    for k in CRITERIA:
        np.testing.assert_allclose(batch.criteria[k][i], single.criteria[k], rtol=0,
                                   atol=1e-12 * np.max(np.abs(single.criteria[k])))
    np.testing.assert_allclose(batch.u[i], single.u, rtol=0, atol=1e-12 * np.max(np.abs(single.u)))
    scale = np.maximum(np.max(np.abs(single.z), axis=0), 1e-300)
    assert np.all(np.abs(batch.z[i] - single.z) <= 1e-12 * scale)


def test_batch_of_roads_equals_single_runs(design):
    # (a) one PISMC + observer loop, four bump heights (2, 5, 10, 15 cm).
    loop = build_loop(design.pismc, observer=design.observer, disturbance_estimate="observer")
    roads = [rp1(h) for h in (0.02, 0.05, 0.10, 0.15)]
    batch = simulate_batch(loop, roads, t_end=T_END, dt=DT)
    assert batch.z.shape[0] == 4
    peaks = []
    for i, rd in enumerate(roads):
        single = simulate(loop, rd, t_end=T_END, dt=DT)
        _assert_same_run(batch, i, single)
        peaks.append(single.metrics["suspension_travel"]["peak"])
    # the runs really differ (the bump height changes the response)
    assert len(set(np.round(peaks, 6))) == 4
    # metrics_only keeps the same peaks and RMS (running max / sum of squares)
    m = simulate_batch(loop, roads, t_end=T_END, dt=DT, metrics_only=True)
    for k in batch.metrics:
        np.testing.assert_allclose(m.metrics[k]["peak"], batch.metrics[k]["peak"], rtol=1e-12)
        np.testing.assert_allclose(m.metrics[k]["rms"], batch.metrics[k]["rms"], rtol=1e-12)


def test_batch_of_loops_equals_single_runs(design, road):
    # (b) three plants (body mass 250, 290, 330 kg; Table 2.1 has 290 kg)
    # under the same PISMC + observer design, one road. The road-height estimate (the
    # literal default): with the input estimate 'observer', the sensors read the true plant and the
    # accelerometer's feedthrough 1/mb differs from the design's, which destabilises the 250 kg loop.
    loops = [build_loop(design.pismc, plant=QuarterCarParams(mb=mb), observer=design.observer,
                        disturbance_estimate="road_height") for mb in (250.0, 290.0, 330.0)]
    batch = simulate_batch(loops, road, t_end=T_END, dt=DT)
    peaks = []
    for i, lp in enumerate(loops):
        single = simulate(lp, road, t_end=T_END, dt=DT)
        _assert_same_run(batch, i, single)
        peaks.append(single.metrics["body_acceleration"]["peak"])
    assert len(set(np.round(peaks, 6))) == 3
    m = simulate_batch(loops, road, t_end=T_END, dt=DT, metrics_only=True)
    for k in batch.metrics:
        np.testing.assert_allclose(m.metrics[k]["peak"], batch.metrics[k]["peak"], rtol=1e-12)
        np.testing.assert_allclose(m.metrics[k]["rms"], batch.metrics[k]["rms"], rtol=1e-12)


def test_batch_of_loops_with_different_delta(design, road):
    # A per-loop boundary layer (delta 15 and 60) enters the stepper's
    # linearisation M + E Sz / delta; each batch member must match its single run.
    loops = [build_loop(PISMC(design.A, design.B, design.K_pismc, rho=300.0, delta=dl),
                        observer=design.observer, disturbance_estimate="observer")
             for dl in (15.0, 60.0)]
    batch = simulate_batch(loops, road, t_end=T_END, dt=DT)
    for i, lp in enumerate(loops):
        _assert_same_run(batch, i, simulate(lp, road, t_end=T_END, dt=DT))


def test_metrics_only_holds_no_trajectories(design):
    loop = build_loop(design.lqr, observer=design.observer, disturbance_estimate="none")
    m = simulate_batch(loop, [rp1(0.05), rp1(0.1)], t_end=T_END, dt=DT, metrics_only=True)
    for attr in ("z", "x", "x_hat", "s", "w", "w_dot", "u", "sigma", "f_hat", "criteria",
                 "criteria_hat"):
        assert getattr(m, attr) is None, attr
    for k in CRITERIA + ("control_force",):
        assert m.metrics[k]["peak"].shape == (2,)
    # LTI loop: peak scales linearly with the bump height (5 cm vs 10 cm -> factor 2)
    np.testing.assert_allclose(m.metrics["suspension_travel"]["peak"][1],
                               2 * m.metrics["suspension_travel"]["peak"][0], rtol=1e-9)


# ---------------------------------------------------------------------------
# Divergence
# ---------------------------------------------------------------------------


def _unstable_loop():
    # u = -K x with K = [0, 0, -1e5, 0, 0]: a +1e5 N/m force on the body
    # displacement outweighs the spring kb = 16812 N/m (Table 2.1), so the
    # body has a net negative stiffness: a real pole near
    # +sqrt((1e5 - kb) / mb) ~ +17 1/s (about +14 1/s with the wheel
    # coupled): a genuinely diverging loop.
    return build_loop(LQR(np.array([[0.0, 0.0, -1e5, 0.0, 0.0]])), disturbance_estimate="none")


def test_unstable_loop_raises_simulation_diverged(road):
    loop = _unstable_loop()
    assert np.max(np.linalg.eigvals(loop.M).real) > 10.0
    with pytest.raises(SimulationDiverged) as info:
        simulate(loop, road, t_end=T_END, dt=DT)
    err = info.value
    assert isinstance(err, RuntimeError)
    # the road is flat before 2.25 s, so the state is exactly 0 until then
    assert 2.25 < err.time <= T_END
    state = np.asarray(err.state)
    assert state.shape == (loop.nz,)
    assert (not np.all(np.isfinite(state))) or np.max(np.abs(state[2:5])) > DIVERGENCE_BOUND


def test_unstable_loop_truncates(road):
    loop = _unstable_loop()
    with pytest.raises(SimulationDiverged) as info:
        simulate(loop, road, t_end=T_END, dt=DT)
    res = simulate(loop, road, t_end=T_END, dt=DT, on_divergence="truncate")
    assert res.truncated is True
    assert res.t_diverged == pytest.approx(info.value.time, abs=1e-12)
    after = res.t >= res.t_diverged
    assert np.all(np.isnan(res.z[after]))
    assert np.all(np.isfinite(res.z[res.t < 2.25]))
    assert np.all(res.z[res.t <= 2.25] == 0.0)


@pytest.fixture(scope="module")
def rho_negative(design, road):
    # Section 5.1.3: rho = -100000 ("the reaching condition is not satisfied"),
    # delta = 15 (Section 5.1.1), observer in the loop.
    ctrl = PISMC(design.A, design.B, design.K_pismc, rho=-1e5, delta=15.0)
    loop = build_loop(ctrl, observer=design.observer, disturbance_estimate="observer")
    ref = simulate_reference(ctrl, road, observer=design.observer, disturbance_estimate="observer",
                             t_end=T_END, dt=DT)
    return loop, ref


def test_rho_negative_reaching_condition_fails(rho_negative):
    # C8 (Section 5.1.3): with rho < 0, sigma sigma' > 0 outside the boundary
    # layer, so |sigma| grows instead of reaching 0: beyond delta = 15 within
    # 0.1 s of the bump start and still growing at the end.
    _, ref = rho_negative
    t, sig = ref["t"], ref["sigma"]
    assert np.all(sig[t < 2.25] == 0.0)
    assert np.max(np.abs(sig[(t > 2.25) & (t < 2.35)])) > 15.0
    late = t > 2.6
    assert np.all(np.diff(np.abs(sig[late])) > 0)
    assert np.abs(sig[-1]) > 100 * 15.0


def test_rho_negative_true_loop_stays_bounded(rho_negative, road):
    # The force term -rho phi / CB is bounded by |rho / CB| ~ 1.3e4 N and
    # A + B K is stable, so the vehicle states stay bounded: the reference
    # never leaves the divergence bound (no SimulationDiverged is due), and
    # the fast core agrees with it once its step resolves the boundary-layer
    # time constant delta/|rho| = 15/1e5 = 0.15 ms (dt = 0.1 ms: within 2 %
    # of the peaks; the layer amplifies step errors at |rho|/delta ~ 7e3 1/s).
    loop, ref = rho_negative
    assert np.max(np.abs(ref["x"][:, 2:5])) < DIVERGENCE_BOUND
    assert np.max(np.abs(ref["x_hat"][:, 2:5])) < DIVERGENCE_BOUND
    fine = simulate(loop, road, t_end=T_END, dt=1e-4)
    assert not fine.truncated
    for k in CRITERIA:
        assert _rel_err(fine.criteria[k][::10], ref["criteria"][k]) < 2e-2, k


def test_rho_negative_default_step_is_refined_and_said_so(rho_negative, road):
    # dt = 1 ms is 6.7 x the boundary-layer time constant delta/|rho| =
    # 15 / 1e5 = 0.15 ms: the explicit part of the scheme cannot follow the
    # layer (at this dt the integrator blew up and reported a spurious
    # divergence at ~2.30 s). The rule of every entry point: refine and say so.
    loop, _ = rho_negative
    assert max_step(loop) == pytest.approx(15.0 / 1e5, rel=1e-9)
    with pytest.warns(StepRefined, match=r"dt = 0\.001 s does not resolve the boundary layer") as info:
        res = simulate(loop, road, t_end=T_END, dt=DT, on_divergence="truncate")
    assert "dt/7" in str(info[0].message)
    # the refined step keeps the 1 ms grid: 1 ms / ceil(1 / 0.15) = 1 ms / 7
    assert resolving_step(loop, DT) == pytest.approx(DT / 7, rel=1e-12)
    assert res.dt == resolving_step(loop, DT) and res.dt_requested == DT
    # the same run as with the refined step chosen by the caller, who gets no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same = simulate(loop, road, t_end=T_END, dt=resolving_step(loop, DT), on_divergence="truncate")
    assert np.array_equal(res.z, same.z, equal_nan=True) and same.dt == same.dt_requested
    # and a step that resolves the layer is used as given
    lin = simulate(build_loop(Passive(), disturbance_estimate="none"), road, t_end=T_END, dt=DT)
    assert lin.dt == lin.dt_requested == DT and lin.t.size == round(T_END / DT) + 1


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------


def test_dt_that_does_not_resolve_the_bump(design):
    # 2.8 s = 4000 x 0.7 ms, but 2.25 s / 0.7 ms = 3214.3: the bump start
    # falls between grid points.
    loop = build_loop(design.lqr, disturbance_estimate="none")
    with pytest.raises(ValueError, match=r"dt = 0\.0007") as info:
        simulate(loop, rp1(), t_end=2.8, dt=0.0007)
    assert "road" in str(info.value)


def test_mismatched_batch_shapes(design, road):
    loops = [build_loop(design.lqr, disturbance_estimate="none")] * 2
    roads = [rp1(0.05), rp1(0.1), rp1(0.15)]
    with pytest.raises(ValueError, match="2 loops and 3 roads"):
        simulate_batch(loops, roads, t_end=T_END, dt=DT)


@pytest.mark.parametrize("t_end", [math.inf, math.nan, -1.0, 0.0])
def test_bad_t_end(design, road, t_end):
    loop = build_loop(design.lqr, disturbance_estimate="none")
    with pytest.raises(ValueError, match="t_end"):
        simulate(loop, road, t_end=t_end, dt=DT)


def test_t_end_not_whole_number_of_steps(design, road):
    loop = build_loop(design.lqr, disturbance_estimate="none")
    with pytest.raises(ValueError, match="t_end"):
        simulate(loop, road, t_end=3.0005, dt=DT)


def test_unknown_disturbance_estimate(design):
    with pytest.raises(ValueError, match="disturbance_estimate"):
        build_loop(design.pismc, observer=design.observer, disturbance_estimate="magic")


def test_observer_estimate_without_observer(design):
    with pytest.raises(ValueError, match="observer"):
        build_loop(design.pismc, observer=None, disturbance_estimate="observer")


def test_unknown_on_divergence(design, road):
    loop = build_loop(design.lqr, disturbance_estimate="none")
    with pytest.raises(ValueError, match="on_divergence"):
        simulate(loop, road, t_end=T_END, dt=DT, on_divergence="ignore")


def test_simulate_needs_a_loop(design, road):
    with pytest.raises(TypeError, match="Loop"):
        simulate(design.lqr, road, t_end=T_END, dt=DT)


def test_stored_signals_follow_the_loop_matrices():
    # the compiled assembly of a stored run against the Loop's output equations, in plain numpy
    from qcar_lib.sim.controllers import saturation
    from qcar_lib.sim.design import loop_for, make_design

    lp = loop_for(make_design(), "pismc")
    std = [0.05, 5e-4, 5e-4]
    for noise in (None, std):
        kw = {"noise_std": noise, "rng": np.random.default_rng(1)} if noise else {}
        r = simulate(lp, rp1(), t_end=3.0, **kw)
        sig = r.z @ lp.Sz
        phi = saturation(sig, lp.delta)
        n = (r.u - (r.z @ lp.Yz[3] + lp.Yr[3] * r.w_dot + lp.Yphi[3] * phi)) if noise else 0.0
        u = r.z @ lp.Yz[3] + lp.Yr[3] * r.w_dot + lp.Yphi[3] * phi
        if noise is None:
            assert np.allclose(r.u, u, rtol=0, atol=1e-9 * np.max(np.abs(u)))
            assert not np.allclose(r.u, u - lp.Yphi[3] * phi, rtol=0, atol=1e-6 * np.max(np.abs(u)))  # can fail
        else:
            assert np.max(np.abs(n)) > 0  # noise enters the force
        assert np.allclose(r.sigma, sig, rtol=0, atol=1e-9 * max(np.max(np.abs(sig)), 1.0))
        yh = r.z @ lp.Yhat_z[0] + lp.Yhat_r[0] * r.w_dot + lp.Yhat_phi[0] * phi
        if noise is None:
            assert np.allclose(r.criteria_hat["body_acceleration"], yh, rtol=0, atol=1e-9 * np.max(np.abs(yh)))
            assert np.allclose(r.f_hat, r.z @ lp.Fz + lp.Fr * r.w_dot + lp.Fphi * phi, rtol=0, atol=1e-12)
        # the metrics the kernel kept while writing the signals (stored_signals' stats): the
        # peak exactly, the trapezoidal time average (written out here) to rounding
        signals = dict(r.criteria, control_force=r.u)
        for k, y in signals.items():
            assert r.metrics[k]["peak"] == np.max(np.abs(y)), k
            y2 = y ** 2
            assert r.metrics[k]["rms"] == pytest.approx(np.sqrt((y2.sum() - 0.5 * (y2[0] + y2[-1])) / (y2.size - 1)),
                                                        rel=1e-13), k
        # the check can fail: each metric is its own signal's
        assert r.metrics["suspension_travel"]["rms"] != pytest.approx(
            np.sqrt(np.mean(r.criteria["wheel_deflection"] ** 2)), rel=1e-3)


def test_signal_rows_cache_is_keyed_on_the_loop_fields():
    # a stored run's signal rows are cached on the bytes of the fields they read: an array of
    # the loop changed in place must miss the cache (the estimated criteria follow the change)
    import dataclasses

    from qcar_lib.sim.design import loop_for, make_design
    from qcar_lib.sim import sim_result as results

    lp = loop_for(make_design(), "pismc")
    lp = dataclasses.replace(lp, Yhat_z=lp.Yhat_z.copy())
    a = simulate(lp, rp1(), t_end=1.0)
    assert results._signal_rows([lp]) is results._signal_rows([lp])  # the second call hits
    lp.Yhat_z[0] *= 2.0
    b = simulate(lp, rp1(), t_end=1.0)
    np.testing.assert_array_equal(b.z, a.z)  # the dynamics do not read Yhat_z
    np.testing.assert_allclose(b.criteria_hat["body_acceleration"],
                               a.criteria_hat["body_acceleration"] + (lp.Yhat_z[0] / 2.0) @ a.z.T, rtol=1e-12,
                               atol=1e-12)
    with pytest.raises(ValueError):
        results._signal_rows([lp])[0][0, 0, 0] = 1.0  # cached arrays are read-only


def test_the_caches_can_be_shared_between_threads():
    # the module-level caches (matrix exponentials, signal rows, bump columns) are one locked LRU:
    # threads that look up and evict at once lose no key (an unlocked OrderedDict raised
    # KeyError here between get() and move_to_end())
    import sys
    import threading

    from qcar_lib.sim import simulate as sim
    from qcar_lib.sim._memo import LRU
    from qcar_lib.model.road import Bump, BumpRoad

    families = [[BumpRoad([Bump(0.01 * (i + 1), 1.0, 1.25)])] for i in range(40)]  # more than the 16 kept
    errors = []

    def work(seed):
        try:
            for k in range(3000):
                cols = sim._bump_columns(families[(k * 7 + seed) % len(families)])
                assert cols[0][0, 0] == 0.01 * ((k * 7 + seed) % len(families) + 1)
        except Exception as exc:  # noqa: BLE001 - any failure in a thread is the finding
            errors.append(repr(exc))

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=work, args=(s,)) for s in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(old)
    assert errors == []
    # the LRU itself: the least recently used entry goes first, a hit refreshes an entry
    c = LRU(2)
    c.put("a", 1)
    c.put("b", 2)
    assert c.get("a") == 1
    c.put("c", 3)
    assert (c.get("b"), c.get("a"), c.get("c"), len(c)) == (None, 1, 3, 2)
    with pytest.raises(ValueError, match="size"):
        LRU(0)


def test_peak_and_squares_every_remainder():
    # the eight interleaved partial sums of _signals._peak_and_squares, for every length mod 8
    # (the tail of n mod 8 samples goes to sums of its own): the peak exact, the sum to rounding
    from qcar_lib.sim._signals import _peak_and_squares

    rng = np.random.default_rng(3)
    for n in list(range(1, 20)) + [64, 65, 71, 1007]:
        for where in (0, n - 1, n // 2):  # the largest sample first, last, in the middle
            y = rng.uniform(-1.0, 1.0, n)
            y[where] = -3.0
            peak, ssq = _peak_and_squares(y)
            assert peak == 3.0, (n, where)
            assert ssq == pytest.approx(np.sum(y ** 2), rel=1e-14), (n, where)
    # the check can fail: a sum that drops the tail is caught
    y = np.ones(13)
    assert _peak_and_squares(y)[1] == 13.0 and _peak_and_squares(y[:8])[1] != 13.0


def test_bump_columns_follow_the_road():
    # the bump columns are cached on the bumps' values: a road whose bumps are replaced is another road
    from qcar_lib.model.road import Bump, BumpRoad

    from qcar_lib.sim.design import loop_for, make_design

    lp = loop_for(make_design(), "passive", False)
    road = BumpRoad([Bump(0.1, 1.0, 1.25)])
    a = simulate(lp, road, t_end=2.0)
    road.bumps = (Bump(0.05, 1.0, 1.25),)
    b = simulate(lp, road, t_end=2.0)
    np.testing.assert_allclose(b.z, a.z / 2.0, rtol=1e-12, atol=1e-15)  # a linear car: half the bump, half the response
    assert not np.allclose(b.z, a.z)
