"""Tests of qcar_lib.studies.robustness.study (Appendix A2): ISO roads, ride comfort, Monte Carlo, frequency response.

Independent checks where possible: the road variance against the closed-form
integral of the ISO 8608 PSD, the Welch estimate against the PSD, the passive
loop's frequency response against the model's transmissibility, the
zero-range Monte Carlo against single nominal runs, and the linearity of the
passive car (class D = 2 x class C).
"""

from __future__ import annotations

import numpy as np
import pytest

from qcar_lib.model import quarter_car as model
from qcar_lib.studies.robustness import study as rb
from qcar_lib.model.iso8608 import ISO8608_CLASSES, harmonics_eval, iso8608_harmonics, iso_road
from qcar_lib.model.iso2631 import wk_gain
from qcar_lib.sim.observer import noise_levels
from qcar_lib.model.road import HarmonicRoad, rp1
from qcar_lib.sim.design import CONTROLLERS, loop_for, make_design, run


@pytest.fixture(scope="module")
def design():
    return make_design()


@pytest.fixture(scope="module")
def comfort(design):
    # passive only: the linearity checks need the linear loop; 10 s, 2 s transient
    return rb.ride_comfort_by_class(design, classes=("C", "D"), speed=20.0, duration=10.0, seed=11,
                                    transient=2.0, controllers=("passive",))


# --- ISO 8608 roads ---------------------------------------------------------

@pytest.mark.parametrize("road_class", ["A", "C", "E"])
def test_iso_road_variance_matches_closed_form(road_class):
    """Var(w) ~ Gd(n0) n0^2 (1/n_min - 1/n_max): the PSD integral over the band, for several seeds.

    The midpoint rule of the harmonics under-counts the steep 1/n^2 PSD in the
    lowest bin (about -3 % at 400 harmonics), so 6 % is the tolerance.
    """
    expected = ISO8608_CLASSES[road_class] * 0.1 ** 2 * (1 / 0.011 - 1 / 2.83)
    assert rb.road_variance_closed_form(road_class) == pytest.approx(expected, rel=1e-12)
    speed = 20.0
    period = 400 / ((2.83 - 0.011) * speed)  # the harmonics' common period, s (7.1 s)
    t = np.arange(0.0, 3 * period, 2e-3)
    for seed in (0, 1, 2, 3):
        road = iso_road(road_class, speed, np.random.default_rng(seed))
        var = float(np.var(road.height(t)))
        assert var == pytest.approx(expected, rel=0.06), (seed, var, expected)


def test_iso_road_is_the_iso_harmonic_sum_and_its_exact_rate():
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    road = iso_road("B", 15.0, rng_a, n_components=50)
    amp, om, ph = iso8608_harmonics("B", 15.0, rng_b, n_components=50)
    assert isinstance(road, HarmonicRoad)
    t = np.linspace(0.0, 3.0, 7)
    assert np.allclose(road.height(t), harmonics_eval(t, amp, om, ph, 0), rtol=0, atol=1e-14)
    # the generic HarmonicRoad (sine form) gives the same road
    generic = HarmonicRoad(road.amplitudes, road.omegas, road.phases)
    assert np.allclose(road.height(t), generic.height(t), rtol=0, atol=1e-13)
    assert np.allclose(road.rate(t), generic.rate(t), rtol=0, atol=1e-12)
    h = 1e-6  # central difference of the height against the exact rate
    fd = (road.height(t + h) - road.height(t - h)) / (2 * h)
    assert np.allclose(road.rate(t), fd, rtol=1e-6, atol=1e-8)


def test_road_psd_check_agrees_with_the_standard():
    chk = rb.road_psd_check("C", 20.0, 20.0, 1e-3, seeds=[1, 2, 3])
    assert chk["f_hz"].shape == chk["psd_welch"].shape == chk["psd_iso"].shape
    band = chk["in_band"] & (chk["f_hz"] > 1.0)  # well inside the band, above the Welch resolution
    ratio = chk["psd_welch"][band] / chk["psd_iso"][band]
    assert np.median(ratio) == pytest.approx(1.0, abs=0.1)
    assert np.all((ratio > 0.3) & (ratio < 3.0))
    # ISO PSD in time frequency: G(f) = Gd(f/v)/v, one point by hand
    k = np.flatnonzero(band)[0]
    f, v = chk["f_hz"][k], 20.0
    assert chk["psd_iso"][k] == pytest.approx(256e-6 * (f / v / 0.1) ** -2 / v, rel=1e-12)


# --- ride comfort -----------------------------------------------------------

def test_ride_comfort_passive_weighted_below_unweighted_and_plausible(comfort):
    c = comfort["C"]["passive"]
    aw, au = c["iso2631_weighted_rms"], c["unweighted_rms"]
    assert aw < au
    # the body mode (~1.2 Hz) dominates, where Wk is about 0.5; the wheel hop (~9 Hz) is weighted ~0.8
    assert 0.45 * au < aw < 0.95 * au
    assert wk_gain(1.2) < 0.6
    # class C at 20 m/s: about 1 m/s^2 r.m.s. (passive quarter cars: ~0.5-2 m/s^2), travel ~ 1 cm
    assert 0.3 < au < 3.0
    assert 0.003 < c["rms_suspension_travel"] < 0.05
    assert 0.001 < c["rms_wheel_deflection"] < 0.02
    assert c["rms_control_force"] == 0.0


def test_ride_comfort_class_d_is_twice_class_c_for_the_linear_passive_car(comfort):
    """Same seed, PSD ratio 4 -> amplitude ratio 2; the passive car is linear."""
    c, d = comfort["C"]["passive"], comfort["D"]["passive"]
    for key in ("unweighted_rms", "iso2631_weighted_rms", "rms_suspension_travel", "rms_wheel_deflection"):
        assert d[key] / c[key] == pytest.approx(2.0, rel=0.05), key


def test_ride_comfort_same_road_for_every_controller(design):
    out = rb.ride_comfort_by_class(design, classes=("B",), duration=4.0, transient=1.0, seed=3)
    assert set(out["B"]) == set(CONTROLLERS)
    assert out["B"]["lqr"]["rms_control_force"] > 0
    assert 0.0 <= out["B"]["pismc"]["fraction_inside_boundary_layer"] <= 1.0
    again = rb.ride_comfort_by_class(design, classes=("B",), duration=4.0, transient=1.0, seed=3,
                                     controllers=("lqr",))
    assert again["B"]["lqr"] == out["B"]["lqr"]  # reproducible from the seed, no global state


# --- Monte Carlo ------------------------------------------------------------

def test_monte_carlo_zero_ranges_reproduce_the_nominal_run(design):
    n = 3
    mc = rb.monte_carlo(design, n, np.random.default_rng(0), mb_range=0.0, kw_range=0.0, cb_range=0.0)
    assert np.all(mc["parameters"]["mb"] == design.params.mb)
    for name in CONTROLLERS:
        ref = run(design, name, rp1()).metrics
        ctl = mc["controllers"][name]
        assert ctl["n_build_failed"] == 0 and ctl["n_diverged"] == 0 and ctl["n_valid"] == n
        for metric, stats in ctl["metrics"].items():
            for s, v in stats.items():
                assert v.shape == (n,)
                assert np.allclose(v, ref[metric][s], rtol=1e-9, atol=1e-12), (name, metric, s)
        p = ctl["percentiles"]["body_acceleration"]["peak"]
        assert p["p5"] == pytest.approx(p["p95"], rel=1e-12)


def test_monte_carlo_draws_within_ranges_and_percentiles_ordered(design):
    mc = rb.monte_carlo(design, 40, np.random.default_rng(1), mb_range=0.2, kw_range=0.1, cb_range=0.2,
                        controllers=("passive", "pismc"))
    nom = design.params
    for k, r in (("mb", 0.2), ("kw", 0.1), ("cb", 0.2)):
        v = mc["parameters"][k] / getattr(nom, k)
        assert np.all(np.abs(v - 1) <= r) and np.ptp(v) > r  # spread over most of the range
    for name, ctl in mc["controllers"].items():
        for metric, stats in ctl["percentiles"].items():
            for s, p in stats.items():
                assert p["p5"] <= p["p50"] <= p["p95"], (name, metric, s)
        assert np.ptp(ctl["metrics"]["body_acceleration"]["peak"]) > 0  # the plants differ


def test_monte_carlo_reports_loops_that_cannot_be_built(design, monkeypatch):
    """A ValueError from loop construction is counted, not hidden; the rest still run."""
    real = rb.loop_for
    calls = {"n": 0}

    def flaky(des, controller, observed=True, plant=None, **kw):
        if controller == "pismc":
            calls["n"] += 1
            if calls["n"] == 2:
                raise ValueError("CB singular for this draw")
        return real(des, controller, observed, plant=plant, **kw)

    monkeypatch.setattr(rb, "loop_for", flaky)
    mc = rb.monte_carlo(design, 4, np.random.default_rng(2), controllers=("pismc",))
    ctl = mc["controllers"]["pismc"]
    assert ctl["n_build_failed"] == 1 and list(ctl["build_failed_index"]) == [1]
    assert ctl["n_valid"] == 3 and ctl["n_diverged"] == 0
    assert np.isnan(ctl["metrics"]["body_acceleration"]["rms"][1])
    assert "CB singular" in ctl["build_errors"][0]


def test_monte_carlo_with_sensor_noise_changes_the_observed_controllers_only(design):
    """Noise on the displacement sensors enters through the observer: the passive car ignores it,
    PISMC passes it to its force (through the observer state, or the innovation itself)."""
    std = noise_levels(design.observer.sensors, 1e-3, 0.0)
    assert std.tolist() == [0.0, 1e-3, 1e-3]  # acceleration, travel, body displacement
    kw = dict(mb_range=0.0, kw_range=0.0, cb_range=0.0, controllers=("passive", "lqr", "pismc"))
    clean = rb.monte_carlo(design, 2, np.random.default_rng(4), **kw)
    noisy = rb.monte_carlo(design, 2, np.random.default_rng(4), noise_std=std, **kw)

    def get(mc, c, m, s):
        return mc["controllers"][c]["metrics"][m][s]

    assert np.allclose(get(noisy, "passive", "body_acceleration", "rms"),
                       get(clean, "passive", "body_acceleration", "rms"), rtol=1e-12)
    lqr_n, lqr_c = get(noisy, "lqr", "control_force", "peak"), get(clean, "lqr", "control_force", "peak")
    assert np.all(lqr_n != lqr_c) and lqr_n[0] != lqr_n[1]  # each scenario draws its own noise
    # under the literal road-height reading the noise reaches PISMC's force through the observer state
    pn, pc = get(noisy, "pismc", "body_acceleration", "rms"), get(clean, "pismc", "body_acceleration", "rms")
    assert np.all(pn != pc) and pn[0] != pn[1]
    # under the input-estimate reading ('observer', the old default) gamma K_obs times the innovation passes
    # it straight to the force: more than 20 % more body acceleration (the assertion this test made before)
    from dataclasses import replace as _replace

    d_obs = make_design(interp=_replace(design.interp, disturbance_estimate="observer"))
    kw_p = dict(kw, controllers=("pismc",))
    clean_o = rb.monte_carlo(d_obs, 2, np.random.default_rng(4), **kw_p)
    noisy_o = rb.monte_carlo(d_obs, 2, np.random.default_rng(4), noise_std=std, **kw_p)
    assert np.all(get(noisy_o, "pismc", "body_acceleration", "rms")
                  > 1.2 * get(clean_o, "pismc", "body_acceleration", "rms"))


# --- frequency response -----------------------------------------------------

def test_passive_frequency_response_equals_transmissibility(design):
    f = np.logspace(-1, 2, 120)
    got = rb.closed_loop_frequency_response(loop_for(design, "passive", True), f)
    ref = model.transmissibility(design.params, f)
    for k in model.CRITERIA:
        assert np.allclose(got[k], ref[k], rtol=1e-9, atol=0), k


def test_frequency_response_low_frequency_limits(design):
    """Quasi-static road (f -> 0): static equilibrium, derived by hand, not from the loop matrices.

    The wheel follows the road (deflection -> 0), the body moves by a static
    gain g (acceleration -> g (2 pi f)^2 per m), the travel is g - 1 and the
    body's static balance needs the actuator to carry the spring:
    u = kb (xb - xw). Passive: g = 1, u = 0.
    """
    f = np.array([1e-4, 2e-4])
    w2 = (2 * np.pi * f) ** 2
    for name in CONTROLLERS:
        r = rb.closed_loop_frequency_response(loop_for(design, name, True), f, include_force=True)
        g = r["body_acceleration"] / w2
        assert g[1] == pytest.approx(g[0], rel=1e-4), name  # acceleration ~ f^2
        assert r["suspension_travel"][0] == pytest.approx(abs(g[0] - 1), rel=1e-3, abs=1e-6), name
        assert r["wheel_deflection"][0] < 1e-6, name
        assert r["control_force"][0] == pytest.approx(design.params.kb * r["suspension_travel"][0],
                                                      rel=1e-3, abs=1e-3), name
        if name == "passive":
            assert g[0] == pytest.approx(1.0, rel=1e-5)


def test_frequency_response_pismc_uses_the_boundary_layer_slope(design):
    """Doubling delta halves the switching slope: the PISMC response must change (E != 0 is used)."""
    from dataclasses import replace

    from qcar_lib.sim.loop import Loop

    lp = loop_for(design, "pismc", True)
    assert isinstance(lp, Loop) and lp.nonlinear
    f = np.array([1.0, 5.0])
    a = rb.closed_loop_frequency_response(lp, f)["body_acceleration"]
    b = rb.closed_loop_frequency_response(replace(lp, delta=2 * lp.delta), f)["body_acceleration"]
    assert not np.allclose(a, b, rtol=1e-6)


# --- bad input --------------------------------------------------------------

def test_bad_input_raises_naming_the_parameter(design):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="road_class"):
        iso_road("Z", 20.0, rng)
    with pytest.raises(ValueError, match="speed"):
        iso_road("C", 0.0, rng)
    with pytest.raises(ValueError, match="speed"):
        iso_road("C", -5.0, rng)
    with pytest.raises(TypeError, match="rng"):
        iso_road("C", 20.0, 42)
    with pytest.raises(ValueError, match="road_class"):
        rb.road_psd_check("Q", 20.0, 5.0, 1e-3, [1])
    with pytest.raises(ValueError, match="speed"):
        rb.road_psd_check("C", -1.0, 5.0, 1e-3, [1])
    with pytest.raises(ValueError, match="classes"):
        rb.ride_comfort_by_class(design, classes=("C", "X"))
    with pytest.raises(ValueError, match="speed"):
        rb.ride_comfort_by_class(design, classes=("C",), speed=0.0)
    with pytest.raises(ValueError, match="transient"):
        rb.ride_comfort_by_class(design, classes=("C",), duration=2.0, transient=5.0)
    with pytest.raises(ValueError, match="n must"):
        rb.monte_carlo(design, 0, rng)
    with pytest.raises(ValueError, match="n must"):
        rb.monte_carlo(design, -3, rng)
    with pytest.raises(ValueError, match="mb_range"):
        rb.monte_carlo(design, 5, rng, mb_range=-0.1)
    with pytest.raises(ValueError, match="kw_range"):
        rb.monte_carlo(design, 5, rng, kw_range=-0.01)
    with pytest.raises(ValueError, match="cb_range"):
        rb.monte_carlo(design, 5, rng, cb_range=1.5)
    with pytest.raises(ValueError, match="noise_std"):
        rb.monte_carlo(design, 5, rng, noise_std=[-1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="f_hz"):
        rb.closed_loop_frequency_response(loop_for(design, "lqr", True), [0.0, 1.0])
    with pytest.raises(TypeError, match="loop"):
        rb.closed_loop_frequency_response("not a loop", [1.0])


def test_force_limit_saturates_the_actuator_and_no_limit_matches_the_fast_core():
    # |u| <= limit is enforced by the reference solver; limit 0 (none) is the fast core's run,
    # which must agree with the reference to its documented accuracy (1e-6 of the peak).
    from qcar_lib.sim.simulate import simulate_reference
    from qcar_lib.sim.design import make_design

    design = make_design()
    out = rb.force_limit_study(design, [0.0, 300.0], t_end=3.0, controllers=("lqr",))
    free, limited = out["rows"]
    assert limited["peak |u| (N)"] <= 300.0 * (1 + 1e-12) < free["peak |u| (N)"]
    assert limited["time saturated (fraction)"] > 0
    ref = simulate_reference(design.lqr, rp1(), design.params, design.observer, "none", t_end=3.0)
    fast = out["runs"]["lqr"][0.0]
    for c in ("body_acceleration", "suspension_travel", "wheel_deflection"):
        assert np.max(np.abs(fast["criteria"][c] - ref["criteria"][c])) <= 1e-6 * np.max(np.abs(ref["criteria"][c]))
    with pytest.raises(ValueError, match="limits"):
        rb.force_limit_study(design, [-1.0], t_end=3.0, controllers=("lqr",))
