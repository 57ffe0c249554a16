"""ISO 2631-1 frequency weighting Wk: how the ride is assessed (vertical whole-body vibration).

The weighting Wk (seated/standing/recumbent z-axis) as a continuous transfer
function (:func:`wk_transfer_function`), its gain (:func:`wk_gain`), a discrete
filter for sampled accelerations (:func:`wk_filter`) and the weighted r.m.s.
value a_w (:func:`weighted_rms`). The roads that excite the car are :mod:`qcar_lib.model.iso8608`.

Units are SI throughout (m/s^2, s); frequencies ``f`` in Hz where the name says so.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ._validate import require_finite_positive

__all__ = ["WK_PARAMETERS", "wk_transfer_function", "wk_gain", "wk_filter", "weighted_rms", "unweighted_rms"]

# ISO 2631-1:1997, "Mechanical vibration and shock - Evaluation of human
# exposure to whole-body vibration - Part 1: General requirements", Annex A
# (normative), filter parameters for Wk (the same values appear in ISO 8041):
#   f1 = 0.4 Hz, Q1 = 1/sqrt(2)         band-limiting high-pass
#   f2 = 100 Hz, Q2 = 1/sqrt(2)         band-limiting low-pass
#   f3 = 12.5 Hz, f4 = 12.5 Hz, Q4 = 0.63   acceleration-velocity transition
#   f5 = 2.37 Hz, Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91   upward step
#   K = 1
# with omega_i = 2 pi f_i and p = j 2 pi f (Laplace variable s here):
#   Hh(p) = 1 / (1 + sqrt(2) w1/p + (w1/p)^2)          = p^2 / (p^2 + w1/Q1 p + w1^2)
#   Hl(p) = 1 / (1 + sqrt(2) p/w2 + (p/w2)^2)          = w2^2 / (p^2 + w2/Q2 p + w2^2)
#   Ht(p) = (1 + p/w3) / (1 + p/(Q4 w4) + (p/w4)^2)    = (w4^2/w3) (p + w3) / (p^2 + w4/Q4 p + w4^2)
#   Hs(p) = (1 + p/(Q5 w5) + (p/w5)^2) / (1 + p/(Q6 w6) + (p/w6)^2) (w5/w6)^2
#         = (p^2 + w5/Q5 p + w5^2) / (p^2 + w6/Q6 p + w6^2)
#   Wk(p) = K Hh(p) Hl(p) Ht(p) Hs(p)
WK_PARAMETERS = {
    "f1": 0.4, "Q1": 1.0 / math.sqrt(2.0),
    "f2": 100.0, "Q2": 1.0 / math.sqrt(2.0),
    "f3": 12.5, "f4": 12.5, "Q4": 0.63,
    "f5": 2.37, "Q5": 0.91, "f6": 3.35, "Q6": 0.91,
    "K": 1.0,
}


def _wk_factors():
    """Return the four factors of Wk as (num, den) polynomial pairs in s (rad/s)."""
    p = WK_PARAMETERS
    w1, w2, w3, w4, w5, w6 = (2.0 * math.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    high_pass = ([1.0, 0.0, 0.0], [1.0, w1 / p["Q1"], w1 ** 2])
    low_pass = ([w2 ** 2], [1.0, w2 / p["Q2"], w2 ** 2])
    transition = ([w4 ** 2 / w3, w4 ** 2], [1.0, w4 / p["Q4"], w4 ** 2])
    step = ([1.0, w5 / p["Q5"], w5 ** 2], [1.0, w6 / p["Q6"], w6 ** 2])
    return [high_pass, low_pass, transition, step]


def wk_transfer_function():
    """ISO 2631-1 frequency weighting Wk as a continuous transfer function.

    ``Wk(s) = K Hh(s) Hl(s) Ht(s) Hs(s)`` (ISO 2631-1:1997 Annex A), the
    product of the band-limiting high-pass (0.4 Hz) and low-pass (100 Hz),
    the acceleration-velocity transition (12.5 Hz, Q 0.63) and the upward
    step (2.37 Hz / 3.35 Hz, Q 0.91) filters.

    Returns
    -------
    control.TransferFunction
        SISO, continuous time, variable ``s`` in rad/s; input and output are
        accelerations (m/s^2, weighting dimensionless); 5 zeros, 8 poles.
    """
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    sys = ct.tf([WK_PARAMETERS["K"]], [1.0])
    for num, den in _wk_factors():
        sys = sys * ct.tf(num, den)
    return sys


def wk_gain(f):
    """Gain ``|Wk(j 2 pi f)|`` of the ISO 2631-1 Wk weighting.

    Parameters
    ----------
    f : float or array_like, shape (...)
        Frequency in Hz (finite; the gain is even in ``f``).

    Returns
    -------
    gain : float or ndarray, shape (...)
        Dimensionless weighting factor (Table 3 of ISO 2631-1 lists it
        x1000), same shape as ``f``.
    """
    f_arr = np.asarray(f, dtype=float)
    if not np.all(np.isfinite(f_arr)):
        raise ValueError(f"f (Hz) must be finite; got {f!r}")
    sys = wk_transfer_function()
    s = 1j * 2.0 * np.pi * f_arr.ravel()
    num = np.asarray(sys.num[0][0], dtype=float)
    den = np.asarray(sys.den[0][0], dtype=float)
    gain = np.abs(np.polyval(num, s) / np.polyval(den, s)).reshape(f_arr.shape)
    return float(gain) if gain.ndim == 0 else gain


def _wk_sos(dt):
    """Second-order sections of the bilinear (Tustin) discretisation of Wk."""
    fs = 1.0 / dt
    sos_list = []
    for num, den in _wk_factors():
        z, p, k = signal.tf2zpk(num, den)
        zd, pd, kd = signal.bilinear_zpk(z, p, k, fs)
        sos_list.append(signal.zpk2sos(zd, pd, kd))
    sos = np.vstack(sos_list)
    sos[0, :3] *= WK_PARAMETERS["K"]
    return sos


def wk_filter(a, dt, axis=-1):
    """Apply the ISO 2631-1 Wk weighting to a sampled acceleration.

    Each Annex A factor is discretised by the bilinear (Tustin) transform at
    ``fs = 1/dt`` (poles stay inside the unit circle, so the discrete filter
    is stable for any ``dt``) and the cascade is run with
    :func:`scipy.signal.sosfilt` from zero initial conditions.  The digital
    gain at ``f`` equals ``wk_gain`` at the warped frequency
    ``fs/pi tan(pi f/fs)``, so it is slightly low above ~10 Hz: at
    ``fs = 1 kHz`` about -0.3 % at 31.5 Hz, -1.7 % at 63 Hz and -3.4 % at
    80 Hz; at ``fs = 2 kHz`` a quarter of that (-0.8 % at 80 Hz).  Sample at
    2 kHz or more if accuracy to 1 % up to 80 Hz matters.  The 0.4 Hz
    high-pass starts with a transient lasting a few seconds.

    Parameters
    ----------
    a : array_like, shape (..., K, ...)
        Unweighted acceleration in m/s^2, uniformly sampled along ``axis``.
    dt : float
        Sampling interval in s (> 0).
    axis : int, optional
        Time axis of ``a``.

    Returns
    -------
    a_w : ndarray, same shape as ``a``
        Frequency-weighted acceleration in m/s^2.
    """
    dt = require_finite_positive("dt", dt, "s")
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0 or arr.shape[axis] == 0:
        raise ValueError(f"a must be an array with at least one sample along axis {axis}; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("a (acceleration, m/s^2) must be finite everywhere")
    return signal.sosfilt(_wk_sos(dt), arr, axis=axis)


def unweighted_rms(a, axis=None):
    """Root-mean-square value ``sqrt(mean(a^2))`` (same unit as ``a``).

    Parameters
    ----------
    a : array_like
        Signal, e.g. acceleration in m/s^2 (non-empty, finite).
    axis : int or None, optional
        Axis over which to average (``None``: all samples).

    Returns
    -------
    float or ndarray
    """
    arr = np.asarray(a, dtype=float)
    if arr.size == 0:
        raise ValueError("a must contain at least one sample; got an empty array")
    if not np.all(np.isfinite(arr)):
        raise ValueError("a must be finite everywhere")
    out = np.sqrt(np.mean(arr ** 2, axis=axis))
    return float(out) if np.ndim(out) == 0 else out


def weighted_rms(a, dt, axis=-1):
    """ISO 2631-1 frequency-weighted r.m.s. acceleration ``a_w`` (m/s^2).

    ``a_w = rms(wk_filter(a, dt))`` (ISO 2631-1:1997 eq. (1) with the Wk
    weighting), averaged over the whole record including the filter's start-up
    transient; trim the signal beforehand if that matters.

    Parameters
    ----------
    a : array_like, shape (..., K, ...)
        Unweighted acceleration in m/s^2 sampled every ``dt`` along ``axis``.
    dt : float
        Sampling interval in s (> 0).
    axis : int, optional
        Time axis of ``a``.

    Returns
    -------
    a_w : float or ndarray
        Weighted r.m.s. in m/s^2 (one value per signal along ``axis``).
    """
    return unweighted_rms(wk_filter(a, dt, axis=axis), axis=axis)
