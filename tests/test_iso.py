"""Tests of qcar_lib.model.iso8608: ISO 8608 road profiles and the ISO 2631-1 Wk weighting."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from scipy import signal

from qcar_lib.model import iso8608 as iso, iso2631

# ---------------------------------------------------------------------------
# ISO 8608
# ---------------------------------------------------------------------------

SPEED = 20.0  # m/s
DT = 0.005  # s (fs = 200 Hz > 2 * n_max * v = 113 Hz)
SEEDS = range(20)


def test_class_table_matches_iso8608():
    # ISO 8608 road classification table, geometric mean Gd(n0) in
    # 1e-6 m^3 at n0 = 0.1 cycles/m: A 16, B 64, C 256, ..., H 262144,
    # i.e. 16 * 4**k.
    assert list(iso.ISO8608_CLASSES) == list("ABCDEFGH")
    for k, letter in enumerate("ABCDEFGH"):
        assert iso.ISO8608_CLASSES[letter] == pytest.approx(16e-6 * 4**k, rel=1e-12)
    assert iso.ISO8608_N0 == 0.1


def test_psd_formula():
    # Gd(n) = Gd(n0) (n/n0)^-w; at n0 itself it is the table value, one
    # decade up it is 100x smaller for w = 2 and 10**-2.5 x for w = 2.5.
    assert iso.iso8608_psd(0.1, "C") == pytest.approx(256e-6, rel=1e-12)
    assert iso.iso8608_psd(1.0, "C") == pytest.approx(2.56e-6, rel=1e-12)
    assert iso.iso8608_psd(1.0, "c", waviness=2.5) == pytest.approx(256e-6 * 10**-2.5, rel=1e-12)
    n = np.array([[0.05, 0.2], [0.4, 1.6]])
    out = iso.iso8608_psd(n, "A")
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, 16e-6 * (n / 0.1) ** -2, rtol=1e-12)


def _welch_mean(road_class, **kw):
    """Welch PSD (m^2/Hz) of the profile averaged over SEEDS."""
    psds = []
    for seed in SEEDS:
        _, w = iso.iso8608_profile(road_class, SPEED, 60.0, DT, np.random.default_rng(seed), **kw)
        f, p = signal.welch(w, fs=1.0 / DT, nperseg=2048)
        psds.append(p)
    return f, np.mean(psds, axis=0)


@pytest.mark.parametrize("road_class", ["A", "C"])
def test_generated_psd_matches_iso8608(road_class):
    # Temporal one-sided PSD of a road seen at speed v: G(f) = Gd(f/v) / v.
    # Compare the seed-averaged Welch estimate with it, band-averaged over
    # octave bands with centres 0.0625 .. 1 cycles/m (1.25 .. 20 Hz at
    # 20 m/s), well inside [n_min, n_max] = [0.011, 2.83].  Tolerance +-10 %
    # per band (observed < 1 %); a wrong amplitude factor (e.g. sqrt(Gd dn)
    # instead of sqrt(2 Gd dn)) or a wrong slope gives >= 40 % errors.
    f, p = _welch_mean(road_class)
    centres = 0.0625 * 2.0 ** np.arange(5)
    ratios = []
    for nc in centres:
        band = (f >= nc / math.sqrt(2) * SPEED) & (f < nc * math.sqrt(2) * SPEED)
        assert band.sum() >= 5
        expected = iso.iso8608_psd(f[band] / SPEED, road_class) / SPEED
        ratios.append(p[band].mean() / expected.mean())
    ratios = np.array(ratios)
    assert np.all(np.abs(ratios - 1.0) < 0.10), ratios
    # and outside the generated band the PSD collapses (n > n_max = 2.83)
    above = f > 3.2 * SPEED
    assert p[above].max() < 1e-3 * (iso.iso8608_psd(2.83, road_class) / SPEED)


def test_variance_matches_psd_integral():
    # Var w = integral of Gd(n) dn over [n_min, n_max]
    #       = Gd(n0) n0^2 (1/n_min - 1/n_max) for w = 2.
    # Mean square over one quasi-period (1/dn in space), averaged over seeds:
    # within 3 % (observed 0.1 % bias, 1 % seed-to-seed scatter).
    n_min, n_max, nc = 0.011, 2.83, 2000
    duration = nc / (n_max - n_min) / SPEED
    ms = [np.mean(iso.iso8608_profile("B", SPEED, duration, DT, np.random.default_rng(s))[1] ** 2)
          for s in SEEDS]
    expected = 64e-6 * 0.1**2 * (1.0 / n_min - 1.0 / n_max)
    assert np.mean(ms) == pytest.approx(expected, rel=0.03)


def test_class_rms_scaling():
    # PSD ratio 4 per class => RMS ratio sqrt(4) = 2 per class: C = 2 B = 4 A
    # (same seeds, so the three profiles differ only in scale).
    rms = {}
    for letter in "ABC":
        rms[letter] = np.array([
            iso2631.unweighted_rms(iso.iso8608_profile(letter, SPEED, 20.0, DT, np.random.default_rng(s))[1])
            for s in range(5)
        ])
    np.testing.assert_allclose(rms["C"] / rms["B"], 2.0, rtol=0.01)
    np.testing.assert_allclose(rms["C"] / rms["A"], 4.0, rtol=0.01)


def test_profile_grid_and_reproducibility():
    t, w = iso.iso8608_profile("A", 10.0, 2.0, 0.01, np.random.default_rng(7))
    assert t.shape == w.shape == (201,)
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(np.diff(t), 0.01, rtol=1e-9)
    _, w_same = iso.iso8608_profile("A", 10.0, 2.0, 0.01, np.random.default_rng(7))
    _, w_other = iso.iso8608_profile("A", 10.0, 2.0, 0.01, np.random.default_rng(8))
    np.testing.assert_array_equal(w, w_same)
    assert not np.allclose(w, w_other)


def test_harmonics_frequencies_and_amplitudes():
    amps, omegas, phases = iso.iso8608_harmonics("D", 15.0, np.random.default_rng(1), n_components=100)
    assert amps.shape == omegas.shape == phases.shape == (100,)
    dn = (2.83 - 0.011) / 100
    n_i = 0.011 + dn * (np.arange(100) + 0.5)
    np.testing.assert_allclose(omegas, 2 * np.pi * 15.0 * n_i, rtol=1e-12)
    np.testing.assert_allclose(amps, np.sqrt(2 * 1024e-6 * (n_i / 0.1) ** -2 * dn), rtol=1e-12)
    assert np.all((phases >= 0) & (phases < 2 * np.pi))


def test_harmonics_eval_derivative_and_paths():
    amps, omegas, phases = iso.iso8608_harmonics("C", 25.0, np.random.default_rng(3), n_components=300)
    # random (non-uniform) times: direct route; compare with a naive sum
    t_rand = np.random.default_rng(0).uniform(0, 50, size=(7, 3))
    naive = np.sum(amps * np.cos(np.multiply.outer(t_rand, omegas) + phases), axis=-1)
    w = iso.harmonics_eval(t_rand, amps, omegas, phases)
    assert w.shape == (7, 3)
    np.testing.assert_allclose(w, naive, rtol=0, atol=1e-12)
    naive_d = -np.sum(amps * omegas * np.sin(np.multiply.outer(t_rand, omegas) + phases), axis=-1)
    np.testing.assert_allclose(iso.harmonics_eval(t_rand, amps, omegas, phases, derivative=1),
                               naive_d, rtol=0, atol=1e-10)
    # uniform grid (fast block-rotation route) equals the direct evaluation
    t_grid = np.linspace(1.0, 41.0, 4001)
    for d in (0, 1):
        fast = iso.harmonics_eval(t_grid, amps, omegas, phases, derivative=d)
        slow = iso.harmonics_eval(t_grid[::-1], amps, omegas, phases, derivative=d)[::-1]  # not uniform-ascending
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-11 * np.max(np.abs(slow)))
    # derivative agrees with a central difference of w
    h = 1e-6
    t0 = np.array([0.3, 2.0, 17.5])
    fd = (iso.harmonics_eval(t0 + h, amps, omegas, phases) - iso.harmonics_eval(t0 - h, amps, omegas, phases)) / (2 * h)
    np.testing.assert_allclose(iso.harmonics_eval(t0, amps, omegas, phases, derivative=1), fd, rtol=1e-5)
    # scalar in, float out
    assert isinstance(iso.harmonics_eval(1.5, amps, omegas, phases), float)


def test_harmonics_eval_chunking(monkeypatch):
    amps, omegas, phases = iso.iso8608_harmonics("B", 10.0, np.random.default_rng(5), n_components=50)
    t = np.random.default_rng(1).uniform(0, 10, 1000)
    t_grid = np.arange(3000) * 0.002
    ref = iso.harmonics_eval(t, amps, omegas, phases)
    ref_grid = iso.harmonics_eval(t_grid, amps, omegas, phases, derivative=1)
    monkeypatch.setattr(iso, "_CHUNK_ELEMENTS", 700)  # 14 times per chunk, blocks of 14
    np.testing.assert_allclose(iso.harmonics_eval(t, amps, omegas, phases), ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(iso.harmonics_eval(t_grid, amps, omegas, phases, derivative=1),
                               ref_grid, rtol=0, atol=1e-11)


# ---------------------------------------------------------------------------
# ISO 2631-1 Wk
# ---------------------------------------------------------------------------

# ISO 2631-1:1997 Table 3 (principal frequency weightings in one-third
# octaves), column Wk, factor x1000, one-third-octave centres 0.5 .. 80 Hz.
# Transcribed from secondary sources reproducing the table (the standard
# itself was not available); they agree with the Annex A formulas to within
# 0.3 %, which independently guards against transcription slips.
WK_TABLE3 = {
    0.5: 418, 0.63: 459, 0.8: 477, 1.0: 482, 1.25: 484, 1.6: 494, 2.0: 531,
    2.5: 631, 3.15: 804, 4.0: 967, 5.0: 1039, 6.3: 1054, 8.0: 1036,
    10.0: 988, 12.5: 902, 16.0: 768, 20.0: 636, 25.0: 513, 31.5: 405,
    40.0: 314, 50.0: 246, 63.0: 186, 80.0: 132,
}


def _wk_annex_a(f):
    """|Wk| by direct complex evaluation of the ISO 2631-1 Annex A factors."""
    p = 2j * np.pi * np.asarray(f, dtype=float)
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * x for x in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35))
    q4, q5, q6 = 0.63, 0.91, 0.91
    hh = 1 / (1 + math.sqrt(2) * w1 / p + (w1 / p) ** 2)
    hl = 1 / (1 + math.sqrt(2) * p / w2 + (p / w2) ** 2)
    ht = (1 + p / w3) / (1 + p / (q4 * w4) + (p / w4) ** 2)
    hs = (1 + p / (q5 * w5) + (p / w5) ** 2) / (1 + p / (q6 * w6) + (p / w6) ** 2) * (w5 / w6) ** 2
    return np.abs(hh * hl * ht * hs)


def test_wk_gain_matches_table3():
    # ISO 2631-1 Table 3 is rounded to 3 significant figures; tolerance 2 %.
    f = np.array(list(WK_TABLE3))
    table = np.array(list(WK_TABLE3.values())) / 1000.0
    np.testing.assert_allclose(iso2631.wk_gain(f), table, rtol=0.02)
    # the features of the curve: ~0.5 plateau 1-2 Hz, peak > 1 near 5-8 Hz
    assert iso2631.wk_gain(6.3) > 1.0 > iso2631.wk_gain(2.0) + 0.4


def test_wk_gain_matches_annex_a_formulas():
    f = np.logspace(-2, 3, 200)
    np.testing.assert_allclose(iso2631.wk_gain(f), _wk_annex_a(f), rtol=1e-9)
    assert isinstance(iso2631.wk_gain(4.0), float)
    assert iso2631.wk_gain(np.ones((2, 3))).shape == (2, 3)


def test_wk_transfer_function_structure():
    sys = iso2631.wk_transfer_function()
    assert isinstance(sys, ct.TransferFunction)
    assert sys.isctime()
    assert len(sys.poles()) == 8 and len(sys.zeros()) == 5
    assert np.all(sys.poles().real < 0)
    # evaluating the control object itself gives the Annex A gain
    for f in (0.5, 4.0, 31.5):
        assert abs(complex(sys(2j * np.pi * f))) == pytest.approx(_wk_annex_a(f), rel=1e-9)


@pytest.mark.parametrize(
    "dt, freqs",
    [
        (1e-3, [0.5, 1.0, 2.0, 4.0, 6.3, 8.0, 16.0, 31.5, 40.0]),
        (5e-4, [0.5, 4.0, 12.5, 31.5, 63.0, 80.0]),
    ],
)
def test_wk_filter_sine_gain(dt, freqs):
    # Steady-state RMS ratio of a filtered sine equals |Wk(j 2 pi f)| within
    # 1 %, after discarding the first 10 s (transient of the 0.4 Hz high-pass).
    # At fs = 1 kHz bilinear warping limits this to <= 40 Hz (see wk_filter).
    freqs = np.array(freqs)
    t = np.arange(int(round(30.0 / dt))) * dt
    a = 2.0 * np.sin(2 * np.pi * freqs[:, None] * t + 0.3)
    y = iso2631.wk_filter(a, dt)
    assert y.shape == a.shape
    keep = t >= 10.0
    ratio = iso2631.unweighted_rms(y[:, keep], axis=1) / iso2631.unweighted_rms(a[:, keep], axis=1)
    np.testing.assert_allclose(ratio, iso2631.wk_gain(freqs), rtol=0.01)


def test_wk_filter_axis_and_weighted_rms():
    dt = 1e-3
    t = np.arange(20000) * dt
    a = np.sin(2 * np.pi * 5.0 * t)
    y1 = iso2631.wk_filter(a, dt)
    y2 = iso2631.wk_filter(np.stack([a, 2 * a], axis=0).T, dt, axis=0)
    np.testing.assert_allclose(y2[:, 0], y1, atol=1e-12)
    np.testing.assert_allclose(y2[:, 1], 2 * y1, atol=1e-12)
    # weighted_rms = rms of the filtered signal; for a 5 Hz sine (rms 1/sqrt 2)
    # it is ~ Wk(5 Hz)/sqrt 2 = 1.039/sqrt 2 (Table 3), transient included (2 %)
    assert iso2631.weighted_rms(a, dt) == pytest.approx(iso2631.unweighted_rms(y1), rel=1e-12)
    assert iso2631.weighted_rms(a, dt) == pytest.approx(1.039 / math.sqrt(2), rel=0.02)
    assert iso2631.unweighted_rms([3.0, -3.0, 3.0]) == pytest.approx(3.0)
    # DC is removed by the band-limiting high-pass
    assert abs(iso2631.wk_filter(np.ones(20000), dt)[-1]) < 1e-3


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------

RNG = np.random.default_rng(0)


@pytest.mark.parametrize(
    "kwargs, exc, words",
    [
        (dict(road_class="Z"), ValueError, ["road_class", "'Z'", "'A'", "'H'"]),
        (dict(road_class=3), ValueError, ["road_class", "3"]),
        (dict(speed=0.0), ValueError, ["speed", "0.0"]),
        (dict(speed=-5.0), ValueError, ["speed", "-5.0"]),
        (dict(speed=float("nan")), ValueError, ["speed"]),
        (dict(duration=0.0), ValueError, ["duration", "0.0"]),
        (dict(dt=0.0), ValueError, ["dt", "0.0"]),
        (dict(dt=-0.01), ValueError, ["dt", "-0.01"]),
        (dict(dt=0.01), ValueError, ["dt", "0.01", "Nyquist"]),  # 1/(2*2.83*20) = 0.0088 s
        (dict(rng=42), TypeError, ["rng", "42", "Generator"]),
        (dict(rng=None), TypeError, ["rng", "None", "Generator"]),
        (dict(n_components=0), ValueError, ["n_components", "0"]),
        (dict(n_components=2.5), TypeError, ["n_components", "2.5"]),
        (dict(n_components=True), TypeError, ["n_components", "True"]),  # a bool is not a count
        (dict(n_min=3.0), ValueError, ["n_max", "n_min", "3.0"]),
        (dict(n_min=-1.0), ValueError, ["n_min", "-1.0"]),
        (dict(waviness=0.0), ValueError, ["waviness", "0.0"]),
    ],
)
def test_profile_bad_input(kwargs, exc, words):
    args = dict(road_class="A", speed=20.0, duration=1.0, dt=0.005, rng=np.random.default_rng(0))
    args.update(kwargs)
    with pytest.raises(exc) as info:
        iso.iso8608_profile(**args)
    for word in words:
        assert word in str(info.value)


def test_other_bad_input():
    amps, omegas, phases = iso.iso8608_harmonics("A", 20.0, RNG, n_components=10)
    with pytest.raises(TypeError, match="rng"):
        iso.iso8608_harmonics("A", 20.0, 123)
    with pytest.raises(ValueError, match="road_class"):
        iso.iso8608_harmonics("I", 20.0, RNG)
    with pytest.raises(ValueError, match="speed"):
        iso.iso8608_harmonics("A", 0.0, RNG)
    with pytest.raises(ValueError, match="derivative"):
        iso.harmonics_eval(1.0, amps, omegas, phases, derivative=2)
    with pytest.raises(ValueError, match="same length"):
        iso.harmonics_eval(1.0, amps, omegas[:-1], phases)
    with pytest.raises(ValueError, match="amplitudes"):
        iso.harmonics_eval(1.0, amps.reshape(2, 5), omegas, phases)
    with pytest.raises(ValueError, match="t "):
        iso.harmonics_eval([0.0, np.inf], amps, omegas, phases)
    with pytest.raises(ValueError, match="n "):
        iso.iso8608_psd([0.1, 0.0], "A")
    with pytest.raises(ValueError, match="road_class"):
        iso.iso8608_psd(0.1, "Q")
    with pytest.raises(ValueError, match="dt"):
        iso2631.wk_filter(np.zeros(10), 0.0)
    with pytest.raises(ValueError, match="a "):
        iso2631.wk_filter(np.array([0.0, np.nan]), 1e-3)
    with pytest.raises(ValueError, match="dt"):
        iso2631.weighted_rms(np.zeros(10), -1e-3)
    with pytest.raises(ValueError, match="f "):
        iso2631.wk_gain([1.0, np.nan])
