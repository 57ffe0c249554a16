"""Tests of qcar_lib.model.road (thesis Section 2.3, eqs. 2.25-2.26) and of the simulator's grid.

Thesis: A. Ahmad (2005), restated in docs/thesis.md.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from qcar_lib.model import road
from qcar_lib.sim.controllers import Passive
from qcar_lib.model.road import Bump, BumpRoad, HarmonicRoad, SampledRoad, pothole, rp1, rp2
from qcar_lib.sim.loop import build_loop
from qcar_lib.sim.simulate import grid, simulate

A = 0.10  # m, "a = 10 cm", eq. (2.26)
T1, T2 = 2.25, 2.5  # s, eq. (2.26)


def _thesis_bump(t):
    """Eq. (2.25) as printed, absolute time: a (1 - cos 8 pi t)/2 on [t1, t2], 0 otherwise."""
    t = np.asarray(t, float)
    return np.where((t >= T1) & (t <= T2), A * (1 - np.cos(8 * np.pi * t)) / 2, 0.0)


def test_rp1_constants():
    # eq. (2.26): a = 10 cm = 0.10 m (SI), t1 = 2.25 s, t2 = 2.5 s.
    assert road.RP1_HEIGHT == 0.10 and road.RP1_T1 == 2.25 and road.RP1_T2 == 2.5
    r = rp1()
    assert r.edges == (2.25, 2.5)
    assert len(r.bumps) == 1


def test_rp1_equals_printed_formula():
    # eq. (2.25) with absolute t: w = a (1 - cos 8 pi t)/2 on [2.25, 2.5]; the
    # library writes it relative to t1, equal because 8 pi * 2.25 = 18 pi.
    # Rounding of cos at |arg| ~ 63 rad: ~1e-15 * a.
    t = np.linspace(0.0, 5.0, 100001)
    np.testing.assert_allclose(rp1().height(t), _thesis_bump(t), rtol=0, atol=1e-14)
    # 0 outside [t1, t2] exactly.
    out = (t < T1) | (t > T2)
    assert np.all(rp1().height(t[out]) == 0.0)
    assert np.all(rp1().rate(t[out]) == 0.0)
    # Continuous at the edges: w(t1) = w(t2) = 0 to rounding.
    assert abs(float(rp1().height(T1))) < 1e-15
    assert abs(float(rp1().height(T2))) < 1e-15


def test_rp1_peak():
    # The raised cosine peaks at the middle t = (2.25 + 2.5)/2 = 2.375 s with
    # value a = 0.10 m, and nowhere exceeds it.
    assert float(rp1().height(2.375)) == pytest.approx(A, rel=1e-15)
    t = np.linspace(0.0, 5.0, 50001)
    w = rp1().height(t)
    assert t[np.argmax(w)] == pytest.approx(2.375, abs=1e-12)
    assert np.max(w) <= A * (1 + 1e-15)
    assert np.min(w) >= 0.0


def test_rp1_rate_closed_form_and_central_difference():
    # d/dt [a (1 - cos 8 pi t)/2] = 4 pi a sin(8 pi t) on (2.25, 2.5): peak
    # 4 pi a = 1.2566 m/s at t = 2.3125 s. A central difference with h = 1e-6 s
    # has truncation error h^2/6 * max|w'''| = 1.7e-13 * a (8 pi)^3 / 2 = 1.3e-10
    # and rounding ~ eps a / h = 2e-11, so 1e-8 m/s is ample.
    t = np.linspace(T1 + 1e-4, T2 - 1e-4, 2001)
    rate = rp1().rate(t)
    np.testing.assert_allclose(rate, 4 * np.pi * A * np.sin(8 * np.pi * t), rtol=0, atol=1e-12)
    h = 1e-6
    fd = (rp1().height(t + h) - rp1().height(t - h)) / (2 * h)
    np.testing.assert_allclose(rate, fd, rtol=0, atol=1e-8)
    assert float(rp1().rate(2.3125)) == pytest.approx(4 * np.pi * A, rel=1e-12)
    # The rate is continuous at the edges (sin 18 pi = sin 20 pi = 0).
    assert abs(float(rp1().rate(T1))) < 1e-14 and abs(float(rp1().rate(T2))) < 1e-14


def test_rp1_vectorised_shapes():
    # height/rate keep the shape of t (scalars give 0-d arrays).
    t = np.linspace(2.2, 2.6, 12).reshape(3, 4)
    assert rp1().height(t).shape == (3, 4)
    assert rp1().rate(t).shape == (3, 4)
    assert np.ndim(rp1()(2.3)) == 0


def test_rp2_two_bumps_separated_by_delay():
    # RP2, "the double disturbance 10 cm bump height" (Section 5.1.2): the RP1
    # bump and its copy delayed by d (here 0.8 s and the default 1 s).
    for d in (0.8, 1.0):
        r = rp2(second_bump_delay=d) if d != 1.0 else rp2()
        assert r.edges == (T1, T2, T1 + d, T2 + d)
        t = np.linspace(0.0, 6.0, 60001)
        expected = _thesis_bump(t) + _thesis_bump(t - d)
        np.testing.assert_allclose(r.height(t), expected, rtol=0, atol=1e-13)
        # Two peaks of height a at 2.375 s and 2.375 + d s.
        assert float(r.height(2.375)) == pytest.approx(A, rel=1e-12)
        assert float(r.height(2.375 + d)) == pytest.approx(A, rel=1e-12)
        # Flat between the bumps.
        between = (t > T2) & (t < T1 + d)
        assert np.all(r.height(t[between]) == 0.0)


def test_rp2_touching_bumps_allowed():
    # delay = t2 - t1 = 0.25 s: bumps touch at 2.5 s without overlapping; w is
    # continuous there (both bumps are 0 at the shared edge).
    r = rp2(second_bump_delay=0.25)
    assert float(r.height(2.5)) == pytest.approx(0.0, abs=1e-15)
    assert float(r.height(2.625)) == pytest.approx(A, rel=1e-12)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(height=0.1, t1=2.5, t2=2.25), "t2"),  # t2 < t1
        (dict(height=0.1, t1=2.25, t2=2.25), "t2"),  # t2 == t1
        (dict(height="0.1", t1=2.25, t2=2.5), "height"),  # negative heights are potholes, strings are not
        (dict(height=math.nan, t1=2.25, t2=2.5), "height"),
        (dict(height=math.inf, t1=2.25, t2=2.5), "height"),
        (dict(height=0.1, t1=math.nan, t2=2.5), "t1"),
        (dict(height=0.1, t1=-1.0, t2=2.5), "t1"),
        (dict(height=0.1, t1=2.25, t2=math.inf), "t2"),
    ],
)
def test_bump_bad_input(kwargs, name):
    # Each invalid bump raises ValueError whose message names the parameter.
    with pytest.raises((ValueError, TypeError), match=rf"\b{name}\b"):
        Bump(**kwargs)


def test_bump_bad_type():
    with pytest.raises(TypeError, match=r"\bheight\b"):
        Bump("0.1", 2.25, 2.5)


def test_overlapping_bumps_rejected():
    # Two bumps [2.25, 2.5] and [2.4, 2.65] overlap on [2.4, 2.5].
    with pytest.raises(ValueError, match="overlap"):
        BumpRoad([Bump(0.1, 2.25, 2.5), Bump(0.1, 2.4, 2.65)])
    # Order of the arguments does not matter.
    with pytest.raises(ValueError, match="overlap"):
        BumpRoad([Bump(0.1, 2.4, 2.65), Bump(0.1, 2.25, 2.5)])
    # rp2 with a delay shorter than the 0.25 s bump.
    with pytest.raises(ValueError, match="second_bump_delay"):
        rp2(second_bump_delay=0.2)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="second_bump_delay"):
            rp2(second_bump_delay=bad)


def test_bumproad_needs_bumps():
    with pytest.raises(TypeError, match="bumps"):
        BumpRoad([])
    with pytest.raises(TypeError, match="bumps"):
        BumpRoad([(0.1, 2.25, 2.5)])


def test_general_bump_duration():
    # A bump of length L = 0.5 s: omega = 2 pi / L = 4 pi rad/s, peak at its
    # middle, rate a omega/2 sin(omega (t - t1)).
    b = BumpRoad([Bump(0.05, 1.0, 1.5)])
    assert b.bumps[0].omega == pytest.approx(4 * np.pi, rel=1e-15)
    assert float(b.height(1.25)) == pytest.approx(0.05, rel=1e-15)
    t = np.linspace(1.01, 1.49, 97)
    np.testing.assert_allclose(b.rate(t), 0.05 * 2 * np.pi * np.sin(4 * np.pi * (t - 1.0)), atol=1e-14)


# ---------------------------------------------------------------------------
# SampledRoad and HarmonicRoad
# ---------------------------------------------------------------------------


def test_sampled_road_reproduces_smooth_function():
    # w = sin(t) on [0, pi] sampled every h = pi/60: w'' = -sin t vanishes at
    # both ends, so the natural spline's end conditions are exact and the
    # cubic-spline error bounds hold: |w - s| <= 5/384 h^4 max|w''''| = 3.5e-7,
    # |w' - s'| <= h^3/24 max|w''''| ~ 6e-6 (we allow 2x each).
    h = np.pi / 60
    ts = np.arange(61) * h
    r = SampledRoad(ts, np.sin(ts), interpolation="cubic")  # the natural spline's bounds
    t = np.linspace(0.0, np.pi, 5001)
    np.testing.assert_allclose(r.height(t), np.sin(t), rtol=0, atol=2 * 5 / 384 * h**4)
    np.testing.assert_allclose(r.rate(t), np.cos(t), rtol=0, atol=2 * h**3 / 24)
    # Knots are interpolated exactly.
    np.testing.assert_allclose(r.height(ts), np.sin(ts), rtol=0, atol=1e-15)
    # Outside the samples: held at the end values with zero rate.
    assert float(r.height(-1.0)) == pytest.approx(0.0, abs=1e-15)
    assert float(r.height(10.0)) == pytest.approx(np.sin(np.pi), abs=1e-15)
    assert float(r.rate(-1.0)) == 0.0 and float(r.rate(10.0)) == 0.0
    assert r.edges == (0.0, pytest.approx(np.pi))


def test_sampled_road_rate_is_derivative_of_height():
    # Between knots the spline is a cubic: its rate equals the central
    # difference of its height to O(h^2 * |s'''|) (h = 1e-6): < 1e-7 m/s.
    rng = np.random.default_rng(1)
    ts = np.linspace(0.0, 2.0, 41)
    r = SampledRoad(ts, 0.01 * rng.normal(size=ts.size), interpolation="cubic")
    t = np.linspace(0.013, 1.987, 400)
    fd = (r.height(t + 1e-6) - r.height(t - 1e-6)) / 2e-6
    np.testing.assert_allclose(r.rate(t), fd, rtol=0, atol=1e-7)


def test_sampled_road_bad_input():
    with pytest.raises(ValueError, match=r"\bt\b"):
        SampledRoad([0.0, 1.0, 1.0], [0.0, 0.1, 0.2])  # not strictly increasing
    with pytest.raises(ValueError, match=r"\bt\b"):
        SampledRoad([0.0], [0.0])  # one sample
    with pytest.raises(ValueError, match=r"\bw\b"):
        SampledRoad([0.0, 1.0, 2.0], [0.0, 0.1])  # shape mismatch
    with pytest.raises(ValueError, match=r"\bw\b"):
        SampledRoad([0.0, 1.0], [0.0, math.nan])


def test_harmonic_road_rate_equals_derivative():
    # w = sum a_i sin(omega_i t + phi_i): rate sum a_i omega_i cos(...), checked
    # against the closed form and a central difference (h = 1e-6 s: truncation
    # h^2/6 * sum a w^3 ~ 1e-12, rounding eps * |w| / h ~ 1e-11).
    a = np.array([0.01, 0.005, 0.002])
    om = np.array([2.0, 7.5, 40.0])
    ph = np.array([0.3, -1.0, 2.0])
    r = HarmonicRoad(a, om, ph)
    t = np.linspace(0.0, 3.0, 1001)
    np.testing.assert_allclose(r.height(t), (a * np.sin(np.outer(t, om) + ph)).sum(1), atol=1e-15)
    np.testing.assert_allclose(r.rate(t), (a * om * np.cos(np.outer(t, om) + ph)).sum(1), atol=1e-14)
    fd = (r.height(t + 1e-6) - r.height(t - 1e-6)) / 2e-6
    np.testing.assert_allclose(r.rate(t), fd, rtol=0, atol=1e-8)
    assert r.edges == ()


def test_harmonic_road_bad_input():
    with pytest.raises(ValueError, match="omegas"):
        HarmonicRoad([0.01, 0.02], [1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="phases"):
        HarmonicRoad([0.01], [1.0], [math.inf])


# ---------------------------------------------------------------------------
# The simulator's grid must resolve the road's edges
# ---------------------------------------------------------------------------


def test_grid_contains_bump_edges():
    # dt = 2 ms divides 2.25 s (1125 steps) and 2.5 s (1250 steps).
    t = grid(5.0, 0.002, rp1().edges)
    assert t.size == 2501 and t[0] == 0.0 and t[-1] == pytest.approx(5.0, abs=1e-12)
    for e in rp1().edges:
        assert np.min(np.abs(t - e)) < 1e-12
    np.testing.assert_allclose(np.diff(t), 0.002, rtol=1e-9)


def test_grid_rejects_dt_not_resolving_edge():
    # dt = 0.7 ms: t_end = 4.9 s is 7000 steps, but 2.25 / 0.0007 = 3214.29 is
    # not an integer, so the bump start falls between grid points.
    with pytest.raises(ValueError) as exc:
        grid(4.9, 0.0007, rp1().edges)
    msg = str(exc.value)
    assert re.search(r"\bdt\b", msg) and "0.0007" in msg and "2.25" in msg, msg
    # The same through simulate.
    loop = build_loop(Passive(), disturbance_estimate="none")
    with pytest.raises(ValueError, match=r"\bdt\b"):
        simulate(loop, rp1(), t_end=4.9, dt=0.0007)


def test_grid_rejects_bad_span():
    with pytest.raises(ValueError, match="t_end"):
        grid(5.0, 0.003)  # 5 / 0.003 = 1666.7 steps
    with pytest.raises(ValueError, match=r"\bdt\b"):
        grid(5.0, 0.0)
    with pytest.raises(ValueError, match="t_end"):
        grid(-1.0, 0.001)


def test_simulated_road_state_tracks_sampled_road_with_rate_jump():
    # The 5-state model's road state obeys x5' = w' (eq. 2.23), so x5(t) must
    # equal w(t) - w(0) for any road; here a smoothstep to 5 cm over 0.5 s given
    # by samples, whose natural spline ends with slope s'(0.5) = 0.0173 m/s and
    # is then held (rate 0): the rate jumps at the edge t = 0.5 s, which the
    # grid contains. The integrator is exact for the piecewise-quadratic spline
    # rate when the knots are grid points, so 1e-12 m is ample.
    ts = np.linspace(0.0, 0.5, 11)
    s = ts / 0.5
    r = SampledRoad(ts, 0.05 * (3 * s**2 - 2 * s**3), interpolation="cubic")
    assert float(r.rate(0.5)) != 0.0  # the left limit of the rate at the edge
    res = simulate(build_loop(Passive(), disturbance_estimate="none"), r, t_end=1.0)
    np.testing.assert_allclose(res.x[:, 4], r.height(res.t), rtol=0, atol=1e-12)


def test_simulated_road_state_tracks_bump():
    # For the bump the rate is continuous at its edges (sin 0 = sin 2 pi = 0),
    # and the simulator's road state reproduces eq. (2.25) to rounding: its
    # quadrature of w' is exact for quadratics, error O(dt^4 w'''') ~ 1e-12 m.
    res = simulate(build_loop(Passive(), disturbance_estimate="none"), rp1())
    np.testing.assert_allclose(res.x[:, 4], _thesis_bump(res.t), rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.w, _thesis_bump(res.t), rtol=0, atol=1e-14)
    np.testing.assert_allclose(res.w_dot, rp1().rate(res.t), rtol=0, atol=0)


# ---------------------------------------------------------------------------
# Potholes, several events, measured profiles (a researcher's own roads)
# ---------------------------------------------------------------------------


def test_pothole_is_the_bump_mirrored():
    t = np.linspace(0.0, 5.0, 5001)
    hole = BumpRoad([pothole(A, T1, T2)])
    np.testing.assert_allclose(hole.height(t), -rp1().height(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(hole.rate(t), -rp1().rate(t), rtol=0, atol=1e-15)
    assert float(hole.height(0.5 * (T1 + T2))) == pytest.approx(-A, rel=1e-15)


@pytest.mark.parametrize("depth", [0.0, -0.02, math.nan])
def test_pothole_refuses_a_depth_that_is_not_positive(depth):
    with pytest.raises(ValueError, match="depth"):
        pothole(depth, 1.0, 1.2)


def test_passive_response_to_a_pothole_is_minus_the_bump_response():
    # The passive car is linear: a mirrored road gives a mirrored response (superposition).
    from qcar_lib.sim.design import make_design, run

    d = make_design()
    up = run(d, "passive", rp1(), observed=False)
    down = run(d, "passive", BumpRoad([pothole(A, T1, T2)]), observed=False)
    for k in up.criteria:
        np.testing.assert_allclose(down.criteria[k], -up.criteria[k], rtol=0,
                                   atol=1e-12 * np.max(np.abs(up.criteria[k])))


def test_linear_sampled_road_has_segment_slopes_and_every_sample_as_edge():
    r = SampledRoad([0.0, 0.5, 1.0, 2.0], [0.0, 0.01, -0.01, 0.0], interpolation="linear")
    assert r.edges == (0.0, 0.5, 1.0, 2.0)
    np.testing.assert_allclose(r.rate(np.array([0.25, 0.75, 1.5, 3.0, -1.0])), [0.02, -0.04, 0.01, 0.0, 0.0])
    np.testing.assert_allclose(r.height(np.array([0.25, 0.75, 1.5])), [0.005, 0.0, -0.005], atol=1e-15)
    with pytest.raises(ValueError, match="interpolation"):
        SampledRoad([0.0, 1.0], [0.0, 0.0], interpolation="quadratic")


def test_sampled_road_from_distance_and_csv(tmp_path):
    x = np.linspace(0.0, 20.0, 81)  # m
    w = 0.02 * np.sin(2 * np.pi * x / 10.0)  # m
    by_x = SampledRoad.from_distance(x, w, speed=10.0)
    expect = 0.02 * np.sin(2 * np.pi * np.array([2.5, 10.0]) / 10.0)
    np.testing.assert_allclose(by_x.height(np.array([0.25, 1.0])), expect, atol=1e-6)
    (tmp_path / "along.csv").write_text("x,w\n" + "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(x, w)) + "\n")
    (tmp_path / "in_time.csv").write_text("t,w,comment\n0.0,0.0,1\n1.0,0.01,2\n2.0,0.0,3\n")
    from_csv = SampledRoad.from_csv(tmp_path / "along.csv", speed=10.0)
    t = np.linspace(0.0, 2.0, 201)
    np.testing.assert_allclose(from_csv.height(t), by_x.height(t), rtol=0, atol=1e-15)
    assert from_csv.name == "along"
    tr = SampledRoad.from_csv(tmp_path / "in_time.csv", interpolation="linear")
    assert float(tr.height(0.5)) == pytest.approx(0.005)
    with pytest.raises(ValueError, match="speed"):
        SampledRoad.from_csv(tmp_path / "along.csv")
    (tmp_path / "bad.csv").write_text("time,height\n0,0\n1,0\n")
    with pytest.raises(ValueError, match="columns"):
        SampledRoad.from_csv(tmp_path / "bad.csv")
    with pytest.raises(ValueError, match="speed"):
        SampledRoad.from_distance(x, w, speed=0.0)
    (tmp_path / "text.csv").write_text("t,w\n0,0\n1,high\n2,0\n")
    with pytest.raises(ValueError, match=r"text\.csv.*row 2"):
        SampledRoad.from_csv(tmp_path / "text.csv")


def test_a_finely_sampled_rp1_gives_the_rp1_response():
    # Independent check of the sampled path: RP1 sampled every 2.5 ms and splined gives the
    # passive response of the exact bump to 1e-3 of each peak (the spline's error is O(h^3)).
    from qcar_lib.sim.design import make_design, run

    d = make_design()
    ts = np.arange(0.0, 5.0 + 1e-12, 0.0025)
    sampled = SampledRoad(ts, rp1().height(ts))
    exact = run(d, "passive", rp1(), observed=False)
    approx = run(d, "passive", sampled, observed=False)
    for k in exact.criteria:
        peak = np.max(np.abs(exact.criteria[k]))
        assert np.max(np.abs(approx.criteria[k] - exact.criteria[k])) <= 1e-3 * peak, k
