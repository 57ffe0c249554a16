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

from ._validate import require_array, require_finite, require_finite_positive, require_int

__all__ = ["RoadProfile", "Bump", "BumpRoad", "HarmonicRoad", "SampledRoad", "rp1", "rp2", "pothole",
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
        t_end = require_finite_positive("t_end", t_end, "s")  # NaN or t_end <= 0 gave beta = 0 silently
        n = require_int("n", n, 2)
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
        Bump height ``a``, m; negative for a pothole of depth ``-a`` (see :func:`pothole`).
    t1, t2 : float
        Start and end time, s (``t2 > t1 >= 0``).

    Examples
    --------
    >>> b = Bump(0.10, 2.25, 2.5)      # RP1's bump, eq. (2.26)
    >>> round(b.omega / 3.141592653589793, 12)   # 8 pi rad/s
    8.0
    """

    height: float
    t1: float
    t2: float

    def __post_init__(self):
        height = require_finite("height", self.height, "m")  # negative: a pothole
        t1 = require_finite("t1", self.t1, "s")
        t2 = require_finite("t2", self.t2, "s")
        if t1 < 0:
            raise ValueError(f"t1 must be >= 0 s; got {t1!r}")
        if not t2 > t1:
            raise ValueError(f"t2 must be greater than t1 = {t1!r} s; got t2 = {t2!r}")
        # stored as the floats that were checked: a float32 or a Fraction given here is evaluated in
        # float64 by every path (BumpRoad.rate and the compiled family of simulate alike)
        for name, value in (("height", height), ("t1", t1), ("t2", t2)):
            object.__setattr__(self, name, value)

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

    Raises
    ------
    TypeError
        If ``bumps`` is empty or holds something other than :class:`Bump`.
    ValueError
        If two bumps overlap.

    Examples
    --------
    >>> road = BumpRoad([Bump(0.10, 2.25, 2.5)], name="RP1")
    >>> float(road.height(2.375)), float(road.rate(2.3125))   # the crest a = 0.1 m; a omega / 2 = 0.4 pi m/s
    (0.1, 1.2566370614359172)
    >>> road.edges, road.resolution                            # s
    ((2.25, 2.5), 0.25)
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
        """Road height w(t), m (eq. 2.25); ``t`` (s) of any shape, the result has the same shape."""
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
    name : str
        Label used in figures and results.

    Examples
    --------
    >>> import math
    >>> road = HarmonicRoad([0.01], [2 * math.pi], [0.0])       # 1 cm at 1 Hz
    >>> round(float(road.height(0.25)), 12), round(float(road.rate(0.0)), 12)   # m, a omega m/s
    (0.01, 0.062831853072)
    >>> road.edges
    ()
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
    """A measured or generated profile given at sample times, with an interpolant and its exact rate.

    The simulator needs the road rate ``w'`` (the model's input, see
    :mod:`qcar_lib.model`). A measured profile has no rate of its own: the one
    used is the derivative of the interpolant, which is what a reader must know
    when the samples are noisy. ``interpolation="cubic"`` (a C2 natural spline)
    gives a continuous rate; its derivative amplifies sample noise by about
    ``1/h`` (h the sample spacing), so smooth or decimate noisy data first.
    ``interpolation="linear"`` joins the samples by straight lines: the rate is
    the slope of each segment, constant between samples, and every sample time
    is an edge (the fixed-step simulator needs them on its grid).

    Parameters
    ----------
    t : array_like, shape (k,)
        Strictly increasing sample times, s.
    w : array_like, shape (k,)
        Road height at those times, m. Outside ``[t[0], t[-1]]`` the road is
        held at the end values with zero rate.
    name : str
        Label used in figures and results.
    interpolation : {"cubic", "linear"}
        How the samples are joined (see above).

    Examples
    --------
    >>> r = SampledRoad([0.0, 1.0, 2.0], [0.0, 0.02, 0.0], interpolation="linear")
    >>> float(r.height(0.5)), float(r.rate(0.5)), r.edges
    (0.01, 0.02, (0.0, 1.0, 2.0))
    """

    def __init__(self, t, w, name: str = "sampled", interpolation: str = "cubic"):
        from ._validate import require_choice

        t = require_array("t", t, (None,))
        w = require_array("w", w, (t.size,))
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("t must hold at least two strictly increasing sample times (s)")
        self.interpolation = require_choice("interpolation", interpolation, ("cubic", "linear"))
        self._t, self._w = t.copy(), w.copy()
        self._spline = CubicSpline(t, w, bc_type="natural") if interpolation == "cubic" else None
        self._t0, self._t1 = t[0], t[-1]
        self._w0, self._w1 = w[0], w[-1]
        self.name = name
        if interpolation == "cubic":
            self.edges = (float(t[0]), float(t[-1]))
        else:
            self.edges = tuple(float(v) for v in t)

    @classmethod
    def from_distance(cls, x, w, speed: float, name: str = "sampled", interpolation: str = "cubic"):
        """A profile sampled along the road: positions ``x`` (m), heights ``w`` (m), at ``speed`` (m/s).

        The wheel passes position ``x`` at ``t = x / speed``.

        Parameters
        ----------
        x : array_like, shape (k,)
            Strictly increasing positions along the road, m.
        w : array_like, shape (k,)
            Road height at those positions, m.
        speed : float
            Vehicle speed, m/s (> 0).
        name, interpolation
            As for :class:`SampledRoad`.

        Returns
        -------
        SampledRoad
            The profile in time, samples at ``x / speed`` s.

        Examples
        --------
        >>> r = SampledRoad.from_distance([0.0, 10.0, 20.0], [0.0, 0.02, 0.0], speed=20.0, interpolation="linear")
        >>> r.edges                                  # s
        (0.0, 0.5, 1.0)
        >>> float(r.rate(0.25))                      # 0.02 m over 0.5 s, m/s
        0.04
        """
        v = require_finite_positive("speed", speed, "m/s")
        x = require_array("x", x, (None,))
        return cls(x / v, w, name=name, interpolation=interpolation)

    @classmethod
    def from_csv(cls, path, speed: float | None = None, name: str | None = None,
                 interpolation: str = "cubic"):
        """Read a profile from a CSV file with a header row.

        Columns: ``t`` (s) and ``w`` (m) for a profile in time, or ``x`` (m) and
        ``w`` (m) for a profile along the road (then ``speed`` in m/s is required).
        Other columns are ignored. SI units, as everywhere in this library.

        Parameters
        ----------
        path : str or path-like
            The CSV file.
        speed : float, optional
            Vehicle speed, m/s; required for a profile along the road (column ``x``).
        name : str, optional
            Label; the file's stem by default.
        interpolation : {"cubic", "linear"}
            As for :class:`SampledRoad`.

        Returns
        -------
        SampledRoad

        Raises
        ------
        ValueError
            Missing columns, a non-finite entry (named by column and row), or no ``speed``
            for a profile along the road.

        Examples
        --------
        >>> import tempfile
        >>> from pathlib import Path
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     csv = Path(folder) / "lane.csv"
        ...     _ = csv.write_text("x,w\\n0,0\\n5,0.01\\n10,0\\n")
        ...     road = SampledRoad.from_csv(csv, speed=10.0, interpolation="linear")
        >>> road.name, road.edges, float(road.height(0.5))          # the stem; s; m
        ('lane', (0.0, 0.5, 1.0), 0.01)
        """
        from pathlib import Path

        path = Path(path)
        data = np.genfromtxt(path, delimiter=",", names=True, dtype=float, encoding="utf-8")
        cols = data.dtype.names or ()
        if "w" not in cols or not ({"t", "x"} & set(cols)):
            raise ValueError(f"{path}: a road CSV needs a header with columns 'w' (m) and 't' (s) or 'x' (m); "
                             f"got columns {list(cols)}")
        for col in cols:
            bad = np.flatnonzero(~np.isfinite(np.atleast_1d(data[col])))
            if col in ("t", "x", "w") and bad.size:
                raise ValueError(f"{path}: column {col!r} is not a finite number in data row {bad[0] + 1} "
                                 f"(after the header); expected SI numbers")
        label = name or path.stem
        if "t" in cols:
            return cls(data["t"], data["w"], name=label, interpolation=interpolation)
        if speed is None:
            raise ValueError(f"{path}: the profile is given along the road (column 'x'); speed (m/s) is required")
        return cls.from_distance(data["x"], data["w"], speed, name=label, interpolation=interpolation)

    def height(self, t):
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self._t0, self._t1)
        inside = self._spline(tc) if self._spline is not None else np.interp(tc, self._t, self._w)
        return np.where(t < self._t0, self._w0, np.where(t > self._t1, self._w1, inside))

    def rate(self, t):
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self._t0, self._t1)
        if self._spline is not None:
            d = self._spline(tc, 1)
        else:  # the slope of the segment holding t (the right one at a sample time)
            k = np.clip(np.searchsorted(self._t, tc, side="right") - 1, 0, self._t.size - 2)
            d = (self._w[k + 1] - self._w[k]) / (self._t[k + 1] - self._t[k])
        return np.where((t < self._t0) | (t > self._t1), 0.0, d)


def pothole(depth: float, t1: float, t2: float) -> Bump:
    """A raised-cosine pothole of ``depth`` m (> 0) between ``t1`` and ``t2`` s: eq. (2.25) with ``a = -depth``.

    Examples
    --------
    >>> road = BumpRoad([Bump(0.05, 1.0, 1.2), pothole(0.03, 2.0, 2.1)], name="bump, then a pothole")
    >>> float(road.height(2.05))
    -0.03
    """
    d = require_finite_positive("depth", depth, "m")
    return Bump(-d, t1, t2)


def rp1(height: float = RP1_HEIGHT, t1: float = RP1_T1, t2: float = RP1_T2) -> BumpRoad:
    """Road profile 1, eq. (2.26): one 10 cm bump from 2.25 s to 2.5 s.

    Parameters
    ----------
    height : float
        Bump height, m (eq. 2.26: 0.10 m).
    t1, t2 : float
        Start and end of the bump, s (eq. 2.26: 2.25 s and 2.5 s).

    Returns
    -------
    BumpRoad
        Named ``"RP1"``.

    Examples
    --------
    >>> road = rp1()
    >>> road.name, road.edges
    ('RP1', (2.25, 2.5))
    >>> float(road.height(2.375))                   # the crest, m
    0.1
    >>> round(road.max_rate(5.0) / math.pi, 4)      # a omega / 2 = 0.4 pi m/s (the beta of RP1)
    0.4
    """
    return BumpRoad([Bump(height, t1, t2)], name="RP1")


def rp2(height: float = RP1_HEIGHT, t1: float = RP1_T1, t2: float = RP1_T2,
        second_bump_delay: float = 1.0) -> BumpRoad:
    """Road profile 2, "the double disturbance 10 cm bump height" (Section 5.1.2).

    The thesis does not time the second bump; it is the RP1 bump repeated
    ``second_bump_delay`` seconds after the first starts (the option
    ``rp2_second_bump_delay`` of :mod:`qcar_lib.options` says why 1 s).

    Parameters
    ----------
    height : float
        Height of each bump, m.
    t1, t2 : float
        Start and end of the first bump, s.
    second_bump_delay : float
        Time from the start of the first bump to the start of the second, s
        (>= ``t2 - t1``, so that the bumps do not overlap).

    Returns
    -------
    BumpRoad
        Named ``"RP2"``.

    Raises
    ------
    ValueError
        If ``second_bump_delay`` is not positive or makes the bumps overlap.

    Examples
    --------
    >>> rp2().edges                                  # s
    (2.25, 2.5, 3.25, 3.5)
    >>> float(rp2().height(3.375))                   # the second crest, m
    0.1
    >>> rp2(second_bump_delay=0.1)
    Traceback (most recent call last):
    ...
    ValueError: second_bump_delay must be >= the bump duration t2 - t1 = 0.25 s (bumps may not overlap); got 0.1
    """
    delay = require_finite_positive("second_bump_delay", second_bump_delay, "s")
    if delay < t2 - t1:
        raise ValueError(
            f"second_bump_delay must be >= the bump duration t2 - t1 = {t2 - t1!r} s "
            f"(bumps may not overlap); got {delay!r}"
        )
    return BumpRoad([Bump(height, t1, t2), Bump(height, t1 + delay, t2 + delay)], name="RP2")
