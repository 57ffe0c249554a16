"""Metrics helpers against closed forms."""

import numpy as np
import pytest

from qcar_lib import metrics


def test_rms_of_a_sine_is_amplitude_over_sqrt2():
    # a sin(2 pi f t) over whole periods: RMS = a / sqrt(2) exactly (up to the sampling of whole periods)
    t = np.arange(0, 2.0, 1e-4)
    y = 3.0 * np.sin(2 * np.pi * 5.0 * t)
    assert metrics.rms(y) == pytest.approx(3.0 / np.sqrt(2), rel=1e-6)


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
