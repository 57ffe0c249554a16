"""Metrics helpers against closed forms."""

import numpy as np
import pytest

from qcar_lib.sim import metrics


def test_rms_of_a_sine_is_amplitude_over_sqrt2():
    # a sin(2 pi f t) over whole periods, both ends sampled (t = 0 .. 2 s): the time average
    # (1/T) int y^2 dt = a^2 / 2 exactly, and the trapezoid is exact for it.
    t = np.linspace(0, 2.0, 20001)
    y = 3.0 * np.sin(2 * np.pi * 5.0 * t)
    assert metrics.rms(y) == pytest.approx(3.0 / np.sqrt(2), rel=1e-12)


def test_rms_is_a_time_average_not_a_sample_mean():
    # cos(2 pi t) on 9 samples over one whole period: the time average of cos^2 is 1/2 (closed form)
    # and the trapezoid gets it exactly; the mean over samples that counts both ends (each = 1) gives
    # 5/9 (the old rule), which this test rejects.
    t = np.linspace(0, 1.0, 9)
    y = np.cos(2 * np.pi * t)
    assert metrics.rms(y) == pytest.approx(np.sqrt(0.5), rel=1e-12)
    assert np.sqrt(np.mean(y ** 2)) == pytest.approx(np.sqrt(5 / 9), rel=1e-12)  # the rejected rule
    assert abs(metrics.rms(y) - np.sqrt(np.mean(y ** 2))) > 0.02
    # a ramp y = t on [0, 1]: int t^2 = 1/3; the trapezoid's error is h^2 / 6 (closed form)
    t = np.linspace(0, 1.0, 101)
    assert metrics.rms(t) ** 2 == pytest.approx(1 / 3 + 0.01 ** 2 / 6, rel=1e-12)
    # batched along the last axis, and a run that diverged is averaged over its finite part
    yy = np.vstack([np.cos(2 * np.pi * np.linspace(0, 1, 9)), np.r_[np.cos(2 * np.pi * np.linspace(0, 1, 9)), np.nan]
                    [:9]])
    np.testing.assert_allclose(metrics.rms(yy), np.sqrt(0.5), rtol=1e-12)
    y_div = np.r_[np.cos(2 * np.pi * np.linspace(0, 1, 9)), np.nan, np.nan]
    assert metrics.rms(y_div) == pytest.approx(np.sqrt(0.5), rel=1e-12)


def test_rms_from_sums_equals_rms():
    y = np.random.default_rng(1).normal(size=(3, 500))
    r = metrics.rms_from_sums((y ** 2).sum(-1), y[:, 0], y[:, -1], y.shape[-1])
    np.testing.assert_allclose(r, metrics.rms(y), rtol=1e-12)


def test_peak_of_a_known_signal():
    t = np.linspace(0, 1, 1001)
    y = -4.0 * np.exp(-((t - 0.3) / 0.05) ** 2)  # min -4 at t = 0.3, a grid point
    assert metrics.peak(y) == pytest.approx(4.0, rel=1e-12)


def test_total_variation_of_a_ramp_and_of_a_square_wave():
    assert metrics.total_variation(np.linspace(0, 5, 11)) == pytest.approx(5.0)
    assert metrics.total_variation(np.array([0, 1, 0, 1, 0.0])) == pytest.approx(4.0)


def test_high_frequency_fraction_separates_tones():
    dt = 1e-3
    t = np.arange(0, 4.0, dt)
    low = np.sin(2 * np.pi * 2 * t)  # 2 Hz, energy 1/2
    high = 0.5 * np.sin(2 * np.pi * 100 * t)  # 100 Hz, energy 1/8
    # energy fraction above 30 Hz: (1/8) / (1/2 + 1/8) = 0.2
    assert metrics.high_frequency_fraction(low + high, dt, 30.0) == pytest.approx(0.2, rel=1e-3)
    assert metrics.high_frequency_fraction(low, dt, 30.0) < 1e-6


def test_pct_change():
    assert metrics.pct_change(1.5, 1.0) == pytest.approx(50.0)
    assert metrics.pct_change(0.5, -1.0) == pytest.approx(150.0)
    assert np.isnan(metrics.pct_change(1.0, 0.0))


def test_extrema_count():
    t = np.linspace(0, 1, 10001)
    assert metrics.extrema_count(np.sin(2 * np.pi * 3 * t)) == 6  # 3 periods: 3 maxima, 3 minima
    assert metrics.extrema_count(np.zeros(10)) == 0


@pytest.mark.parametrize("fn", [metrics.peak, metrics.rms, metrics.total_variation, metrics.extrema_count])
def test_empty_or_non_numeric_signals_are_refused(fn):
    with pytest.raises(ValueError, match="samples"):
        fn(np.array([]))
    with pytest.raises(TypeError, match="numeric"):
        fn(["a", "b"])


def test_high_frequency_fraction_checks_its_arguments():
    with pytest.raises(ValueError, match="dt"):
        metrics.high_frequency_fraction(np.ones(10), -1.0, 30.0)
    with pytest.raises(ValueError, match="f_cut"):
        metrics.high_frequency_fraction(np.ones(10), 1e-3, 0.0)


def test_high_frequency_fraction_takes_the_same_spectrum_as_numpy_on_c9_lengths():
    """scipy's rfft (the faster one on lengths with a large prime factor) gives numpy's numbers, to 1e-12."""
    rng = np.random.default_rng(9)
    for n in (30001, 100001, 1000):
        y = np.cumsum(rng.standard_normal(n)) + 50.0 * np.sign(np.sin(np.arange(n) * 0.37))  # a chattering force
        y = y - y.mean()
        got = np.abs(metrics._rfft(y)) ** 2
        want = np.abs(np.fft.rfft(y)) ** 2
        assert np.max(np.abs(got - want)) <= 1e-12 * np.max(want), n
        f = np.fft.rfftfreq(n, 1e-4)
        ref = float(want[f > 30.0].sum() / want.sum())
        assert metrics.high_frequency_fraction(y, 1e-4, 30.0) == pytest.approx(ref, rel=1e-12, abs=0)
