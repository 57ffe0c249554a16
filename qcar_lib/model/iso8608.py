"""ISO 8608 road profiles: the classes' spectra, random roads by the sum-of-harmonics method.

:func:`iso8608_harmonics` draws the harmonics once (the spectral representation
method); :func:`harmonics_eval` evaluates the road height ``w(t)`` or its exact time
derivative ``w'(t)`` (the disturbance input of the active model) at arbitrary times;
:func:`iso8608_profile` samples ``w`` on a uniform time grid; :func:`iso_road` is an
ISO 8608 road driven at constant speed as a road profile of :mod:`qcar_lib.model.road`
(:class:`ISO8608Road`). The ISO 2631-1 weighting that assesses the ride is
:mod:`qcar_lib.model.iso2631`.

Units are SI throughout (m, s, m/s^2, rad/s); the only exceptions are stated
at the edges: spatial frequency ``n`` in cycles/m, frequencies ``f`` in Hz
where the name says so.
"""

from __future__ import annotations

import math

import numpy as np

from ._validate import require_finite_positive, require_int, require_rng
from .road import HarmonicRoad

__all__ = ["ISO8608_CLASSES", "ISO8608_N0", "ISO_N_MIN", "ISO_N_MAX", "require_road_class", "iso8608_psd",
           "iso8608_harmonics", "iso8608_profile", "harmonics_eval", "ISO8608Road", "iso_road"]

# ---------------------------------------------------------------------------
# ISO 8608
# ---------------------------------------------------------------------------

#: Reference spatial frequency n0 of ISO 8608 (cycles/m).
ISO8608_N0 = 0.1
#: ISO 8608 band of spatial frequencies of :func:`iso_road`, cycles/m (wavelengths ~91 m .. 0.35 m).
ISO_N_MIN = 0.011
ISO_N_MAX = 2.83

# ISO 8608:1995 (and 2016), "Mechanical vibration - Road surface profiles -
# Reporting of measured data", road classification table (degree of
# roughness Gd(n0), listed there in units of 1e-6 m^3; the geometric-mean
# column is used here, converted to m^3) at n0 = 0.1 cycles/m, for a fitted
# PSD Gd(n) = Gd(n0) (n/n0)^-w with waviness w = 2.  Each class has 4x the PSD (+6 dB) and hence 2x the
# r.m.s. of the previous one; the class limits are half/double these values.
ISO8608_CLASSES = {
    "A": 16e-6,
    "B": 64e-6,
    "C": 256e-6,
    "D": 1024e-6,
    "E": 4096e-6,
    "F": 16384e-6,
    "G": 65536e-6,
    "H": 262144e-6,
}

_CHUNK_ELEMENTS = 1 << 21  # max elements of the (time x harmonic) work array


def require_road_class(name: str, road_class) -> str:
    """Return ``road_class`` as its upper-case ISO 8608 letter, or raise ValueError naming ``name``.

    Parameters
    ----------
    name : str
        The parameter's name, for the message.
    road_class : str
        An ISO 8608 class letter, 'A' to 'H' (either case).

    Returns
    -------
    str
        The upper-case letter.

    Examples
    --------
    >>> require_road_class("road_class", "c")
    'C'
    """
    key = road_class.upper() if isinstance(road_class, str) else None
    if key not in ISO8608_CLASSES:
        raise ValueError(f"{name} must be one of the ISO 8608 classes {sorted(ISO8608_CLASSES)}; "
                         f"got {road_class!r}")
    return key


def _road_gd0(road_class) -> float:
    """Return Gd(n0) (m^3) for ``road_class``, raising ValueError if unknown."""
    return ISO8608_CLASSES[require_road_class("road_class", road_class)]


def iso8608_psd(n, road_class, waviness=2.0):
    """One-sided ISO 8608 displacement PSD of a road class.

    ``Gd(n) = Gd(n0) * (n / n0) ** -waviness`` with ``n0 = 0.1`` cycles/m.

    Parameters
    ----------
    n : float or array_like, shape (...)
        Spatial frequency in cycles/m; every entry must be finite and > 0.
    road_class : str
        ISO 8608 class letter, ``"A"`` .. ``"H"`` (case-insensitive).
    waviness : float, optional
        Exponent ``w`` of the fitted PSD (dimensionless, > 0).  ISO 8608
        classifies roads with ``w = 2``.

    Returns
    -------
    Gd : float or ndarray, shape (...)
        Displacement PSD in m^3 (m^2 per cycle/m), same shape as ``n``.

    Raises
    ------
    ValueError
        Unknown class, non-positive/non-finite ``n`` or ``waviness``.
    """
    gd0 = _road_gd0(road_class)
    waviness = require_finite_positive("waviness", waviness)
    n_arr = np.asarray(n, dtype=float)
    if not np.all(np.isfinite(n_arr)) or np.any(n_arr <= 0):
        raise ValueError(
            f"n (spatial frequency, cycles/m) must be finite and > 0 everywhere; got {n!r}"
        )
    out = gd0 * (n_arr / ISO8608_N0) ** (-waviness)
    return float(out) if out.ndim == 0 else out


def iso8608_harmonics(
    road_class,
    speed,
    rng,
    n_min=0.011,
    n_max=2.83,
    n_components=2000,
    waviness=2.0,
):
    """Draw the harmonics of an ISO 8608 random road seen at constant speed.

    Sum-of-harmonics (spectral representation) method: the band
    ``[n_min, n_max]`` is split into ``n_components`` equal bins of width
    ``dn``; bin ``i`` (centre ``n_i``) contributes
    ``A_i cos(2 pi n_i x + phi_i)`` with ``A_i = sqrt(2 Gd(n_i) dn)`` (so its
    variance ``A_i^2 / 2`` equals the PSD area of the bin) and an independent
    phase ``phi_i ~ U[0, 2 pi)``.  At speed ``v`` (``x = v t``) the temporal
    angular frequency is ``omega_i = 2 pi n_i v``, so

    ``w(t) = sum_i A_i cos(omega_i t + phi_i)``.

    Because the harmonics are equally spaced, the profile is
    quasi-periodic: after a distance ``1 / dn``
    (``= n_components / (n_max - n_min)``, about 710 m by default) every
    harmonic has advanced by the same phase, so the pattern repeats up to a
    common phase shift and longer records add little new information.

    Parameters
    ----------
    road_class : str
        ISO 8608 class letter ``"A"`` .. ``"H"`` (case-insensitive).
    speed : float
        Vehicle speed in m/s (> 0).
    rng : numpy.random.Generator
        Source of the random phases (required; nothing is seeded globally).
    n_min, n_max : float, optional
        Band of spatial frequencies in cycles/m, ``0 < n_min < n_max``.
        The defaults 0.011 .. 2.83 cycles/m are the band of ISO 8608
        (wavelengths of about 91 m down to 0.35 m).
    n_components : int, optional
        Number of harmonics (>= 1).
    waviness : float, optional
        PSD exponent ``w`` (> 0), 2 for the ISO classification.

    Returns
    -------
    amplitudes : ndarray, shape (n_components,)
        Harmonic amplitudes ``A_i`` in m.
    omegas : ndarray, shape (n_components,)
        Temporal angular frequencies ``omega_i`` in rad/s (increasing).
    phases : ndarray, shape (n_components,)
        Phases ``phi_i`` in rad, in ``[0, 2 pi)``.

    Raises
    ------
    ValueError
        Unknown class, non-positive speed, bad band or component count.
    TypeError
        ``rng`` not a ``numpy.random.Generator``; non-integer ``n_components``.
    """
    _road_gd0(road_class)  # validate the class first: clearest message
    speed = require_finite_positive("speed", speed, "m/s")
    require_rng(rng)
    n_min = require_finite_positive("n_min", n_min, "cycles/m")
    n_max = require_finite_positive("n_max", n_max, "cycles/m")
    if n_max <= n_min:
        raise ValueError(
            f"n_max must be greater than n_min (cycles/m); got n_min={n_min!r}, n_max={n_max!r}"
        )
    n_components = require_int("n_components", n_components)

    dn = (n_max - n_min) / n_components
    n_i = n_min + dn * (np.arange(n_components) + 0.5)  # bin centres, cycles/m
    gd = iso8608_psd(n_i, road_class, waviness)
    amplitudes = np.sqrt(2.0 * gd * dn)
    omegas = 2.0 * np.pi * n_i * speed
    phases = rng.uniform(0.0, 2.0 * np.pi, size=n_components)
    return amplitudes, omegas, phases


def harmonics_eval(t, amplitudes, omegas, phases, derivative=0):
    """Evaluate a sum of harmonics or its exact time derivative.

    ``derivative=0``: ``w(t) = sum_i A_i cos(omega_i t + phi_i)``;
    ``derivative=1``: ``w'(t) = -sum_i A_i omega_i sin(omega_i t + phi_i)``.

    The work is done in chunks so that no temporary array exceeds about
    2 million elements, whatever the length of ``t``.  A 1-D ``t`` that is a
    uniform grid ``t0 + k dt`` (to a few ulps, at least 512 points) takes a
    faster route: blocks of 128 steps are obtained by rotating
    ``exp(i omega_i t)`` with a matrix product, each block's base phase
    computed directly, so results agree with the direct sum to rounding
    (both are limited by the rounding of ``omega_i t``; about 1e-13
    relative for t of order 10 s, 1e-11 for t of order 1000 s).

    Parameters
    ----------
    t : float or array_like, shape (...)
        Times in s (any shape, any order, finite).
    amplitudes : array_like, shape (N,)
        Amplitudes ``A_i`` (m for a road profile).
    omegas : array_like, shape (N,)
        Angular frequencies ``omega_i`` in rad/s.
    phases : array_like, shape (N,)
        Phases ``phi_i`` in rad.
    derivative : {0, 1}, optional
        Order of the time derivative.

    Returns
    -------
    y : float or ndarray, shape (...)
        ``w(t)`` (m) or ``w'(t)`` (m/s), same shape as ``t`` (a float for a
        scalar ``t``).

    Raises
    ------
    ValueError
        Mismatched or non-1-D harmonic arrays, non-finite values, bad
        ``derivative``.
    """
    if isinstance(derivative, bool) or derivative not in (0, 1):
        raise ValueError(f"derivative must be 0 (w) or 1 (w'); got {derivative!r}")
    arrays = {}
    for name, value in (("amplitudes", amplitudes), ("omegas", omegas), ("phases", phases)):
        arr = np.asarray(value, dtype=float)
        if arr.ndim != 1:
            raise ValueError(f"{name} must be a 1-D array; got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite; got {value!r}")
        arrays[name] = arr
    amp, om, ph = arrays["amplitudes"], arrays["omegas"], arrays["phases"]
    if not (amp.shape == om.shape == ph.shape):
        raise ValueError(
            "amplitudes, omegas and phases must have the same length; got "
            f"{amp.shape[0]}, {om.shape[0]}, {ph.shape[0]}"
        )
    t_arr = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t_arr)):
        raise ValueError(f"t (s) must be finite; got {t!r}")
    flat = t_arr.ravel()
    if amp.size == 0:
        out = np.zeros(flat.shape)
    elif _is_uniform_grid(flat):
        out = _eval_uniform(flat[0], (flat[-1] - flat[0]) / (flat.size - 1), flat.size,
                            amp, om, ph, derivative)
    else:
        out = _eval_direct(flat, amp, om, ph, derivative)
    out = out.reshape(t_arr.shape)
    return float(out) if out.ndim == 0 else out


def _dot(a, b):
    """``a @ b`` summed in a fixed order: numpy's own loop, not BLAS.

    A threaded BLAS splits these long sums differently for 1 and 2 threads, so the ISO
    roads (and A2's PSD check) changed in the last digits with the thread count
    (``make figures JOBS=1`` against ``JOBS=2``); the einsum loop does not depend on it.
    """
    return np.einsum("ij,j->i" if b.ndim == 1 else "ij,jk->ik", a, b, optimize=False)


def _eval_direct(t, amp, om, ph, derivative):
    """sum_i c_i cos/sin(om_i t + ph_i), chunked over t (1-D float array)."""
    out = np.empty(t.shape, dtype=float)
    weights = amp if derivative == 0 else -amp * om
    func = np.cos if derivative == 0 else np.sin
    chunk = max(1, _CHUNK_ELEMENTS // amp.size)
    for start in range(0, t.size, chunk):
        arg = np.outer(t[start:start + chunk], om)
        arg += ph
        out[start:start + chunk] = _dot(func(arg, out=arg), weights)
    return out


_BLOCK = 128  # time steps per block of the uniform-grid evaluation


def _is_uniform_grid(t):
    """True if the 1-D array ``t`` is ``t0 + k dt`` to within a few ulps."""
    if t.size < 4 * _BLOCK:
        return False
    dt = (t[-1] - t[0]) / (t.size - 1)
    if not dt > 0:
        return False
    k = np.arange(t.size)
    tol = 8.0 * np.finfo(float).eps * max(abs(t[0]), abs(t[-1]))
    return bool(np.max(np.abs(t - (t[0] + k * dt))) <= tol)


def _eval_uniform(t0, dt, n, amp, om, ph, derivative):
    """Same sums on the grid t_k = t0 + k dt, k = 0..n-1, by block rotation.

    With k = b*B + j: exp(i(om (t0 + k dt) + ph)) = E[j] * Z[b], where
    E[j] = exp(i om j dt) (B x N) and Z[b] = exp(i(om (t0 + b B dt) + ph)), so
    the sum is Re(E @ (c * Z[b])) with c = A (w) or i A om (w', since
    Re(i e^{i theta}) = -sin theta).  Z is computed directly for every block
    (no error accumulation); the work is two real matrix products.
    """
    size = min(_BLOCK, _CHUNK_ELEMENTS // amp.size)  # keeps E within the memory bound
    if size < 8:  # very many harmonics: rotation buys nothing
        return _eval_direct(t0 + dt * np.arange(n), amp, om, ph, derivative)
    coeff = amp.astype(complex) if derivative == 0 else 1j * amp * om
    e_arg = np.outer(np.arange(size) * dt, om)  # B x N
    e_re, e_im = np.cos(e_arg), np.sin(e_arg)
    n_blocks = -(-n // size)
    out = np.empty(n_blocks * size, dtype=float)
    blocks_per_chunk = max(1, _CHUNK_ELEMENTS // amp.size)
    for b0 in range(0, n_blocks, blocks_per_chunk):
        b = np.arange(b0, min(n_blocks, b0 + blocks_per_chunk))
        z_arg = np.outer(om, t0 + b * (size * dt)) + ph[:, None]  # N x nb
        zc = coeff[:, None] * np.exp(1j * z_arg)
        block = _dot(e_re, zc.real) - _dot(e_im, zc.imag)  # B x nb
        out[b0 * size:(b0 + b.size) * size] = block.T.ravel()
    return out[:n]


def iso8608_profile(
    road_class,
    speed,
    duration,
    dt,
    rng,
    n_min=0.011,
    n_max=2.83,
    n_components=2000,
    waviness=2.0,
):
    """Sample an ISO 8608 random road profile on a uniform time grid.

    Built on :func:`iso8608_harmonics` and :func:`harmonics_eval`; see
    there for the method.  The time grid is ``t_k = k dt`` for
    ``k = 0 .. floor(duration / dt)``.

    Parameters
    ----------
    road_class : str
        ISO 8608 class letter ``"A"`` .. ``"H"``.
    speed : float
        Vehicle speed in m/s (> 0).
    duration : float
        Length of the record in s (> 0).
    dt : float
        Sampling interval in s (> 0); must resolve the highest temporal
        frequency ``n_max * speed`` (Hz), i.e. ``dt < 1 / (2 n_max speed)``.
    rng : numpy.random.Generator
        Source of the random phases (required).
    n_min, n_max, n_components, waviness
        As in :func:`iso8608_harmonics`.

    Returns
    -------
    t : ndarray, shape (K,)
        Times in s, starting at 0.
    w : ndarray, shape (K,)
        Road height in m.

    Raises
    ------
    ValueError, TypeError
        Invalid arguments (the message names the parameter).
    """
    _road_gd0(road_class)
    speed = require_finite_positive("speed", speed, "m/s")
    duration = require_finite_positive("duration", duration, "s")
    dt = require_finite_positive("dt", dt, "s")
    require_rng(rng)
    n_max_f = require_finite_positive("n_max", n_max, "cycles/m")
    f_top = n_max_f * speed  # highest temporal frequency, Hz
    if not dt < 1.0 / (2.0 * f_top):
        raise ValueError(
            f"dt must be < 1/(2 n_max speed) = {1.0 / (2.0 * f_top):.6g} s to resolve the highest "
            f"road frequency n_max*speed = {f_top:.6g} Hz (Nyquist); got dt={dt!r}"
        )
    if dt > duration:
        raise ValueError(f"dt must not exceed duration={duration!r} s; got dt={dt!r}")
    amps, omegas, phases = iso8608_harmonics(
        road_class, speed, rng, n_min=n_min, n_max=n_max,
        n_components=n_components, waviness=waviness,
    )
    n_steps = int(math.floor(duration / dt * (1.0 + 1e-12)))
    t = dt * np.arange(n_steps + 1)
    w = harmonics_eval(t, amps, omegas, phases, derivative=0)
    return t, np.atleast_1d(w)


# ---------------------------------------------------------------------------
# ISO 8608 roads driven at constant speed
# ---------------------------------------------------------------------------

class ISO8608Road(HarmonicRoad):
    """A :class:`~qcar_lib.model.road.HarmonicRoad` from ISO 8608 harmonics, evaluated by :func:`harmonics_eval`.

    Same values as ``HarmonicRoad`` (sine phases ``phi_i + pi/2``) to rounding;
    the ISO evaluator's uniform-grid route (block rotation by matrix products)
    is several times faster on the 512-step chunks the simulator asks for.
    Attributes ``cos_phases`` (rad, the ISO ``phi_i``) and ``iso`` (the
    generation settings) are added.
    """

    def __init__(self, amplitudes, omegas, cos_phases, name: str, iso: dict):
        super().__init__(amplitudes, omegas, np.asarray(cos_phases, float) + 0.5 * np.pi, name=name)
        self.cos_phases = np.asarray(cos_phases, float)
        self.iso = dict(iso)

    def _eval_uncached(self, t, deriv):
        # HarmonicRoad's cache calls this: ``w(t) = sum_i A_i cos(omega_i t + phi_i)`` (m) or its rate (m/s)
        return np.asarray(harmonics_eval(t, self.amplitudes, self.omegas, self.cos_phases, deriv), dtype=float)


def iso_road(road_class, speed, rng, n_components: int = 400, n_min: float = ISO_N_MIN,
             n_max: float = ISO_N_MAX, waviness: float = 2.0) -> HarmonicRoad:
    """An ISO 8608 random road driven at constant speed, as a :class:`~qcar_lib.model.road.HarmonicRoad`.

    The harmonics come from :func:`iso8608_harmonics`
    (``w(t) = sum_i A_i cos(omega_i t + phi_i)``, ``A_i = sqrt(2 Gd(n_i) dn)``);
    ``HarmonicRoad`` is written with sines, so its phases are ``phi_i + pi/2``
    and the road equals the ISO sum (evaluated by :func:`harmonics_eval`,
    see :class:`ISO8608Road`). The exact rate ``w'(t)`` is the
    disturbance input of the loop.

    Parameters
    ----------
    road_class : str
        ISO 8608 class ``"A"`` .. ``"H"`` (case-insensitive).
    speed : float
        Vehicle speed, m/s (> 0).
    rng : numpy.random.Generator
        Source of the random phases (nothing is seeded globally).
    n_components : int, optional
        Number of harmonics (>= 1). With the default band, 400 harmonics
        repeat after ``n_components / (n_max - n_min)`` = 142 m (7.1 s at 20 m/s).
    n_min, n_max : float, optional
        Band of spatial frequencies, cycles/m.
    waviness : float, optional
        PSD exponent (2 for the ISO classification).

    Returns
    -------
    ISO8608Road
        A ``HarmonicRoad``: ``height(t)`` in m, ``rate(t)`` in m/s; ``name`` like ``"ISO 8608 class C, 20 m/s"``.

    Raises
    ------
    ValueError
        Unknown ``road_class``, non-positive ``speed``, bad band or ``n_components``.
    TypeError
        ``rng`` not a Generator.
    """
    key = require_road_class("road_class", road_class)
    speed = require_finite_positive("speed", speed, "m/s")
    require_rng(rng)
    n_components = require_int("n_components", n_components)
    amp, om, ph = iso8608_harmonics(key, speed, rng, n_min=n_min, n_max=n_max,
                                    n_components=n_components, waviness=waviness)
    iso = {"road_class": key, "speed": speed, "n_min": float(n_min), "n_max": float(n_max),
           "n_components": n_components, "waviness": float(waviness)}
    return ISO8608Road(amp, om, ph, name=f"ISO 8608 class {key}, {speed:g} m/s", iso=iso)
