"""Scalar measures of a signal: peak, RMS, total variation, and the percentage change between two values."""

from __future__ import annotations

import numpy as np

from ..model._validate import require_finite_positive, short

__all__ = ["peak", "rms", "rms_from_sums", "total_variation", "extrema_count", "high_frequency_fraction", "pct_change",
           "road_estimate_error", "summary"]


def _signal(y, name: str = "y", min_size: int = 1) -> np.ndarray:
    """``y`` as a float array of at least ``min_size`` samples, or a clear error."""
    try:
        arr = np.asarray(y, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of samples; got {type(y).__name__}") from exc
    if arr.ndim == 0 or arr.shape[-1] < min_size:
        raise ValueError(f"{name} must hold at least {min_size} samples along its last axis; got shape {arr.shape}")
    return arr


def peak(y, axis=-1):
    """Largest absolute value, ``max |y|`` (same unit as ``y``).

    Parameters
    ----------
    y : array_like, shape (..., n_t)
        Samples, any unit.
    axis : int
        Time axis.

    Returns
    -------
    ndarray or float, shape of ``y`` without ``axis``

    Examples
    --------
    >>> float(peak([0.5, -2.0, 1.0]))
    2.0
    """
    return np.max(np.abs(_signal(y)), axis=axis)


def rms(y, axis=-1):
    """Root mean square as a time average over the run, by the trapezoidal rule.

    For samples ``y_0 .. y_N`` on a uniform grid of step ``h`` over ``T = N h``:
    ``sqrt((1/T) int_0^T y^2 dt)`` with the trapezoid,
    ``sqrt((sum y_k^2 - (y_0^2 + y_N^2) / 2) / N)`` (the step cancels). A run that
    diverged (NaN after some sample) is averaged over its finite leading part.
    A single sample gives ``|y_0|``.

    Parameters
    ----------
    y : array_like, shape (..., n_t)
        Samples on a uniform grid, any unit.
    axis : int
        Time axis.

    Returns
    -------
    ndarray or float, shape of ``y`` without ``axis``
        Same unit as ``y``.

    Examples
    --------
    A whole period of a unit sine has RMS ``1/sqrt(2)``; the trapezoid makes it exact:

    >>> round(float(rms(np.sin(np.linspace(0.0, 2 * np.pi, 1001)))), 12)
    0.707106781187
    >>> rms(np.array([[1.0, 1.0, 1.0], [3.0, 4.0, np.nan]])).tolist()   # batched; NaN tail dropped
    [1.0, 3.5355339059327378]
    """
    y = np.moveaxis(_signal(y), axis, -1)
    finite = np.isfinite(y)
    if y.shape[-1] > 1 and finite.all():  # the common case, the same arithmetic without the masks
        y2 = y ** 2
        return np.sqrt(np.maximum((y2.sum(axis=-1) - 0.5 * (y2[..., 0] + y2[..., -1])) / (y.shape[-1] - 1), 0.0))
    n = np.sum(np.cumprod(finite, axis=-1), axis=-1)  # length of the finite leading part
    y2 = np.where(finite, y, 0.0) ** 2
    idx = np.arange(y.shape[-1])
    y2 = np.where(idx < n[..., None], y2, 0.0)
    first = y2[..., 0]
    last = np.take_along_axis(y2, np.maximum(n - 1, 0)[..., None], axis=-1)[..., 0]
    intervals = n - 1
    with np.errstate(invalid="ignore", divide="ignore"):
        ms = np.where(intervals > 0, (y2.sum(axis=-1) - 0.5 * (first + last)) / np.maximum(intervals, 1), first)
    ms = np.where(n > 0, np.maximum(ms, 0.0), np.nan)
    return np.sqrt(ms)


def rms_from_sums(ssq, y_first, y_last, n_t):
    """The trapezoidal RMS of :func:`rms` from a running sum of squares and the end samples.

    ``ssq = sum_k y_k^2`` over ``n_t`` uniform samples, ``y_first``/``y_last`` the
    first and last samples; same shapes (broadcast). For running metrics that keep no trajectory.

    Parameters
    ----------
    ssq : array_like, shape (...)
        Sum of the squared samples (unit of ``y`` squared).
    y_first, y_last : array_like, shape (...)
        The first and last samples (unit of ``y``), broadcast with ``ssq``.
    n_t : int
        Number of samples; below 2 the result is ``sqrt(ssq)``.

    Returns
    -------
    ndarray, shape (...)
        The trapezoidal RMS (unit of ``y``), as :func:`rms` of the samples.

    Examples
    --------
    >>> y = np.array([0.0, 1.0, 2.0, 1.0, 0.0])
    >>> float(rms_from_sums(np.sum(y ** 2), y[0], y[-1], y.size)), float(rms(y))
    (1.224744871391589, 1.224744871391589)
    """
    ssq = np.asarray(ssq, float)
    if n_t < 2:
        return np.sqrt(ssq)
    ms = (ssq - 0.5 * (np.asarray(y_first, float) ** 2 + np.asarray(y_last, float) ** 2)) / (n_t - 1)
    return np.sqrt(np.maximum(ms, 0.0))


def total_variation(y, axis=-1):
    """``sum |y[k+1] - y[k]|``: a chattering measure (same unit as ``y``).

    Parameters
    ----------
    y : array_like, shape (..., n_t)
        At least two samples along ``axis``.
    axis : int
        Time axis.

    Returns
    -------
    ndarray, shape (...)
        ``sum |y[k+1] - y[k]|`` along ``axis`` (unit of ``y``).

    Examples
    --------
    >>> float(total_variation([0.0, 1.0, -1.0, 0.0]))
    4.0
    """
    return np.sum(np.abs(np.diff(_signal(y, min_size=2), axis=axis)), axis=axis)


def extrema_count(y, rel_tol: float = 1e-6) -> int:
    """Number of local extrema of a sampled signal (sign changes of its increments).

    Increments smaller than ``rel_tol`` times the signal's peak are ignored, so
    round-off on a flat signal does not count. A chattering signal has many
    extrema; a smooth response to one bump has a handful.

    Parameters
    ----------
    y : array_like, shape (n_t,)
        The sampled signal, at least two samples (any unit).
    rel_tol : float
        Increments below ``rel_tol`` times ``max |y|`` are ignored (-).

    Returns
    -------
    int
        Number of local extrema.

    Examples
    --------
    >>> extrema_count([0.0, 1.0, 0.0, 1.0, 0.0]), extrema_count([0.0, 1.0, 1.0 + 1e-12, 2.0])
    (3, 0)
    """
    y = _signal(y, min_size=2)
    d = np.diff(y)
    scale = np.max(np.abs(y)) if y.size else 0.0
    d = d[np.abs(d) > rel_tol * scale]
    return int(np.count_nonzero(np.sign(d[1:]) != np.sign(d[:-1])))


def _rfft(y):
    """The real FFT of ``y``: scipy's pocketfft (the same numbers as numpy's, about twice as fast on the C9 runs'
    lengths of a prime factor above 1,000, e.g. 100,001 samples; tests/test_metrics.py compares the two)."""
    import scipy.fft

    return scipy.fft.rfft(y)


def high_frequency_fraction(y, dt: float, f_cut: float) -> float:
    """Fraction of the signal's energy above ``f_cut`` (Hz), from its discrete Fourier transform.

    A chattering force puts its energy at high frequency; a smooth response to
    a bump keeps it below the suspension's modes. The mean is removed first.

    Parameters
    ----------
    y : array_like, shape (n_t,)
        Uniformly sampled signal.
    dt : float
        Sample spacing, s.
    f_cut : float
        Cut-off frequency, Hz.

    Returns
    -------
    float
        In [0, 1].

    Examples
    --------
    A 5 Hz sine with a 100 Hz ripple of a tenth its amplitude: 0.01 / 1.01 of the energy is above 30 Hz.

    >>> t = np.arange(1000) * 1e-3
    >>> f = high_frequency_fraction(np.sin(2 * np.pi * 5 * t) + 0.1 * np.sin(2 * np.pi * 100 * t), 1e-3, 30.0)
    >>> round(f, 6), round(0.01 / 1.01, 6)
    (0.009901, 0.009901)
    """
    y = _signal(y, min_size=2)
    dt = require_finite_positive("dt", dt, "s")
    f_cut = require_finite_positive("f_cut", f_cut, "Hz")
    y = y - y.mean()
    spec = np.abs(_rfft(y)) ** 2
    f = np.fft.rfftfreq(y.size, dt)
    total = spec.sum()
    return float(spec[f > f_cut].sum() / total) if total > 0 else 0.0


def pct_change(value, reference):
    """``100 (value - reference) / |reference|`` in %; NaN when the reference is 0.

    Parameters
    ----------
    value, reference : array_like
        Same unit, broadcast together.

    Returns
    -------
    ndarray
        Percent; negative when ``value`` is smaller.

    Examples
    --------
    >>> float(pct_change(90.0, 100.0)), float(pct_change(1.0, 0.0))
    (-10.0, nan)
    """
    value = np.asarray(value, float)
    reference = np.asarray(reference, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 100.0 * (value - reference) / np.abs(reference)
    return np.where(reference == 0, np.nan, out)


def road_estimate_error(res) -> dict:
    """Peak and RMS of the road-height estimation error ``w_hat - w`` (m) of an observed run.

    Parameters
    ----------
    res : SimResult
        A run with the observer in the loop (``res.x_hat`` not None), from :func:`qcar_lib.sim.simulate.simulate`.

    Returns
    -------
    dict
        ``peak`` (m), ``rms`` (m) and ``error`` (``w_hat - w``, m, shape (..., n_t)).

    Raises
    ------
    ValueError
        When ``res`` has no estimate.

    Examples
    --------
    Any object with the run's ``x`` and ``x_hat`` (n_t, 5) will do; here two samples, the road (state 5)
    estimated 1 mm high at the second:

    >>> from types import SimpleNamespace
    >>> x = np.zeros((2, 5))
    >>> x_hat = x.copy()
    >>> x_hat[1, 4] = 0.001
    >>> e = road_estimate_error(SimpleNamespace(x=x, x_hat=x_hat))
    >>> e["peak"], round(e["rms"], 6), e["error"].tolist()     # m
    (0.001, 0.000707, [0.0, 0.001])
    """
    if res.x_hat is None:
        raise ValueError("res has no estimate (x_hat is None); expected a run with the observer in the loop")
    err = res.x_hat[..., 4] - res.x[..., 4]
    return {"peak": float(np.max(np.abs(err))), "rms": float(rms(err)), "error": err}


def summary(res) -> dict:
    """Peak and RMS of the three criteria and the force of a :class:`~qcar_lib.sim.simulate.SimResult`.

    Parameters
    ----------
    res : SimResult
        From :func:`qcar_lib.sim.simulate.simulate` (one run: the metrics are floats).

    Returns
    -------
    dict
        Output name (the three criteria and ``control_force``) -> ``{'peak': float, 'rms': float}``, SI
        (m/s^2, m, m, N).

    Examples
    --------
    >>> from qcar_lib.sim.controllers import Passive
    >>> from qcar_lib.sim.loop import build_loop
    >>> from qcar_lib.model.road import rp1
    >>> from qcar_lib.sim.simulate import simulate
    >>> s = summary(simulate(build_loop(Passive(), disturbance_estimate="none"), rp1(), t_end=3.0))
    >>> sorted(s), round(s["body_acceleration"]["peak"], 2)   # m/s^2
    (['body_acceleration', 'control_force', 'suspension_travel', 'wheel_deflection'], 8.15)
    """
    if not isinstance(getattr(res, "metrics", None), dict):  # None gave "'NoneType' object has no attribute"
        raise TypeError(f"res must be a SimResult of one run (from qcar_lib.sim.simulate.simulate or "
                        f"qcar_lib.sim.design.run); got {short(res)} of type {type(res).__name__}")
    return {k: {"peak": float(v["peak"]), "rms": float(v["rms"])} for k, v in res.metrics.items()}
