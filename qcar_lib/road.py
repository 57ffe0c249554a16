"""Road profiles (thesis Section 2.3): the bump of eq. (2.25), RP1, RP2 and general profiles.

Every profile gives the road height ``w(t)`` (m) and its exact time derivative
``w'(t)`` (m/s), the exogenous input of the active model (see
:mod:`qcar_lib.model`), and lists its ``edges``: the times where the profile
is not smooth, which the fixed-step simulator puts on grid points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ._validate import require_array, require_finite, require_finite_positive

__all__ = ["RoadProfile", "Bump", "BumpRoad", "HarmonicRoad", "SampledRoad", "rp1", "rp2",
           "RP1_HEIGHT", "RP1_T1", "RP1_T2"]

RP1_HEIGHT = 0.10  # m; "a = 10 cm", eq. (2.26)
RP1_T1 = 2.25  # s; eq. (2.26)
RP1_T2 = 2.5  # s; eq. (2.26)


class RoadProfile:
    """Base type of a road profile: ``height(t)`` in m, ``rate(t)`` in m/s.

    Subclasses implement :meth:`height` and :meth:`rate` (vectorised over
    ``t``) and set :attr:`edges`, a tuple of times (s) where the profile or
    its derivative is not smooth.
    """

    edges: tuple = ()
    #: shortest time scale of the profile (s), or None; simulators take >= 20 steps across it
    resolution = None

    def height(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def rate(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t):
        return self.height(t)

    def max_rate(self, t_end: float, n: int = 20001) -> float:
        """``max |w'(t)|`` over ``[0, t_end]`` sampled at ``n`` points, m/s (the disturbance bound beta)."""
        return float(np.max(np.abs(self.rate(np.linspace(0.0, float(t_end), int(n))))))


@dataclass(frozen=True)
class Bump:
    """One raised-cosine bump, eq. (2.25): ``w = a (1 - cos(2 pi (t - t1)/(t2 - t1))) / 2``.

    For RP1 (``t2 - t1 = 0.25 s``, ``t1 = 2.25 s``) this is exactly the thesis's
    ``a (1 - cos 8 pi t)/2``, since ``8 pi t1 = 18 pi``; written relative to
    ``t1`` it stays continuous for any timing.

    Parameters
    ----------
    height : float
        Bump height ``a``, m (>= 0).
    t1, t2 : float
        Start and end time, s (``t2 > t1 >= 0``).
    """

    height: float
    t1: float
    t2: float

    def __post_init__(self):
        a = require_finite("height", self.height, "m")
        if a < 0:
            raise ValueError(f"height must be >= 0 m (a bump, not a pothole); got {a!r}")
        t1 = require_finite("t1", self.t1, "s")
        t2 = require_finite("t2", self.t2, "s")
        if t1 < 0:
            raise ValueError(f"t1 must be >= 0 s; got {t1!r}")
        if not t2 > t1:
            raise ValueError(f"t2 must be greater than t1 = {t1!r} s; got t2 = {t2!r}")

    @property
    def omega(self) -> float:
        """Angular frequency of the cosine, rad/s (8 pi for RP1)."""
        return 2 * math.pi / (self.t2 - self.t1)


class BumpRoad(RoadProfile):
    """A road made of raised-cosine bumps (eq. 2.25), possibly several.

    Parameters
    ----------
    bumps : sequence of Bump
        Non-overlapping bumps.
    name : str
        Label used in figures and results.
    """

    def __init__(self, bumps, name: str = "bumps"):
        bumps = tuple(bumps)
        if not bumps or not all(isinstance(b, Bump) for b in bumps):
            raise TypeError(f"bumps must be a non-empty sequence of Bump; got {bumps!r}")
        ordered = sorted(bumps, key=lambda b: b.t1)
        for b0, b1 in zip(ordered, ordered[1:]):
            if b1.t1 < b0.t2:
                raise ValueError(f"bumps must not overlap; got {b0} and {b1}")
        self.bumps = tuple(ordered)
        self.name = name
        self.edges = tuple(sorted({t for b in ordered for t in (b.t1, b.t2)}))
        #: shortest feature (s): a fixed step must take at least 20 steps per bump
        self.resolution = min(b.t2 - b.t1 for b in ordered)

    def _sum(self, t, fn):
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for b in self.bumps:
            inside = (t >= b.t1) & (t <= b.t2)
            out = out + np.where(inside, fn(b, t - b.t1), 0.0)
        return out

    def height(self, t):
        """Road height w(t), m (eq. 2.25)."""
        return self._sum(t, lambda b, s: 0.5 * b.height * (1 - np.cos(b.omega * s)))

    def rate(self, t):
        """Exact road rate w'(t), m/s: ``a omega sin(omega (t - t1)) / 2``."""
        return self._sum(t, lambda b, s: 0.5 * b.height * b.omega * np.sin(b.omega * s))

    def __repr__(self):
        return f"BumpRoad({list(self.bumps)!r}, name={self.name!r})"


class HarmonicRoad(RoadProfile):
    """A sum of sinusoids ``w = sum_i a_i sin(omega_i t + phi_i)`` with its exact rate.

    Used for random roads (ISO 8608, :mod:`qcar_lib.iso`).

    Parameters
    ----------
    amplitudes : array_like, shape (k,)
        m.
    omegas : array_like, shape (k,)
        rad/s.
    phases : array_like, shape (k,)
        rad.
    """

    def __init__(self, amplitudes, omegas, phases, name: str = "harmonic"):
        a = np.asarray(amplitudes, dtype=float)
        self.amplitudes = require_array("amplitudes", a, (None,))
        self.omegas = require_array("omegas", omegas, (a.size,))
        self.phases = require_array("phases", phases, (a.size,))
        self.name = name
        self.edges = ()
        self._cache = {}

    def _eval(self, t, deriv):
        t = np.asarray(t, dtype=float)
        # The simulator asks for the same time grids again and again (tuning, sweeps):
        # remember the last few evaluations, keyed by the exact times.
        key = (deriv, t.shape, t.tobytes()) if t.size <= 8192 else None
        if key is not None and key in self._cache:
            return self._cache[key].copy()
        out = self._eval_uncached(t, deriv)
        if key is not None:
            if len(self._cache) >= 256:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = out.copy()
        return out

    def _eval_uncached(self, t, deriv):
        flat = t.reshape(-1)
        out = np.empty_like(flat)
        step = max(1, 2_000_000 // max(1, self.amplitudes.size))  # bound the temporary
        for i in range(0, flat.size, step):
            arg = np.outer(flat[i:i + step], self.omegas) + self.phases
            if deriv:
                out[i:i + step] = (np.cos(arg) * (self.amplitudes * self.omegas)).sum(axis=1)
            else:
                out[i:i + step] = (np.sin(arg) * self.amplitudes).sum(axis=1)
        return out.reshape(t.shape)

    def height(self, t):
        return self._eval(t, 0)

    def rate(self, t):
        return self._eval(t, 1)


class SampledRoad(RoadProfile):
    """A measured or generated profile given at sample times, interpolated by a C2 cubic spline.

    Parameters
    ----------
    t : array_like, shape (k,)
        Strictly increasing sample times, s.
    w : array_like, shape (k,)
        Road height at those times, m. Outside ``[t[0], t[-1]]`` the road is
        held at the end values with zero rate.
    """

    def __init__(self, t, w, name: str = "sampled"):
        t = require_array("t", t, (None,))
        w = require_array("w", w, (t.size,))
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("t must hold at least two strictly increasing sample times (s)")
        self._spline = CubicSpline(t, w, bc_type="natural")
        self._t0, self._t1 = t[0], t[-1]
        self._w0, self._w1 = w[0], w[-1]
        self.name = name
        self.edges = (float(t[0]), float(t[-1]))

    def height(self, t):
        t = np.asarray(t, dtype=float)
        inside = self._spline(np.clip(t, self._t0, self._t1))
        return np.where(t < self._t0, self._w0, np.where(t > self._t1, self._w1, inside))

    def rate(self, t):
        t = np.asarray(t, dtype=float)
        d = self._spline(np.clip(t, self._t0, self._t1), 1)
        return np.where((t < self._t0) | (t > self._t1), 0.0, d)


def rp1(height: float = RP1_HEIGHT, t1: float = RP1_T1, t2: float = RP1_T2) -> BumpRoad:
    """Road profile 1, eq. (2.26): one 10 cm bump from 2.25 s to 2.5 s."""
    return BumpRoad([Bump(height, t1, t2)], name="RP1")


def rp2(height: float = RP1_HEIGHT, t1: float = RP1_T1, t2: float = RP1_T2,
        second_bump_delay: float = 1.0) -> BumpRoad:
    """Road profile 2, "the double disturbance 10 cm bump height" (Section 5.1.2).

    The thesis does not time the second bump; it is the RP1 bump repeated
    ``second_bump_delay`` seconds after the first starts (the option
    ``rp2_second_bump_delay`` of :mod:`qcar_lib.options` says why 1 s).
    """
    delay = require_finite_positive("second_bump_delay", second_bump_delay, "s")
    if delay < t2 - t1:
        raise ValueError(
            f"second_bump_delay must be >= the bump duration t2 - t1 = {t2 - t1!r} s "
            f"(bumps may not overlap); got {delay!r}"
        )
    return BumpRoad([Bump(height, t1, t2), Bump(height, t1 + delay, t2 + delay)], name="RP2")
