"""Road profiles (thesis Section 2.3): the bump of eq. (2.25), RP1, RP2 and general profiles.

Every profile gives the road height ``w(t)`` (m) and its exact time derivative
``w'(t)`` (m/s), the exogenous input of the active model (see
:mod:`qcar_lib.model.quarter_car`), and lists its ``edges``: the times where the profile
is not smooth, which the fixed-step simulator puts on grid points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from ._validate import require_array, require_finite, require_finite_positive, require_int, short

__all__ = ["INTERPOLATIONS", "RoadProfile", "Bump", "BumpRoad", "HarmonicRoad", "SampledRoad", "rp1", "rp2", "pothole",
           "RP1_HEIGHT", "RP1_T1", "RP1_T2", "MAX_ROAD_HEIGHT"]

RP1_HEIGHT = 0.10  # m; "a = 10 cm", eq. (2.26)
#: the largest road height (m) any road may reach: seven orders of magnitude above any real road (RP1
#: is 0.1 m), and far enough below float overflow that the linear loop's signals, their squares (RMS)
#: and the bounds derived from the road (its rate, Theorem 1's w_rate_max, the divergence bound of
#: qcar_lib.sim.budget: 50 x the amplitude) stay finite; a 1e308 m bump passed every check and then
#: failed many cells later naming w_rate_max or divergence_bound
MAX_ROAD_HEIGHT = 1e6
RP1_T1 = 2.25  # s; eq. (2.26)
RP1_T2 = 2.5  # s; eq. (2.26)
#: how :class:`SampledRoad` joins its samples; the first is the default (shape-preserving, cannot overshoot)
INTERPOLATIONS = ("pchip", "cubic", "linear")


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
        """Road height w(t), m (subclasses implement it).

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Height, m, the shape of ``t``.
        """
        raise NotImplementedError

    def rate(self, t):  # pragma: no cover - abstract
        """Road rate w'(t), m/s (subclasses implement it).

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Rate, m/s, the shape of ``t``.
        """
        raise NotImplementedError

    def __call__(self, t):
        return self.height(t)

    def max_rate(self, t_end: float, n: int = 20001) -> float:
        """``max |w'(t)|`` over ``[0, t_end]`` sampled at ``n`` points, m/s (the disturbance bound beta).

        Parameters
        ----------
        t_end : float
            End of the span, s.
        n : int
            Number of sample points (the span's ends included).

        Returns
        -------
        float
            The largest |rate| sampled, m/s.

        Examples
        --------
        >>> round(rp1().max_rate(5.0), 4)   # a 4 pi for the RP1 bump (eq. 2.26), m/s
        1.2566
        """
        t_end = require_finite_positive("t_end", t_end, "s")  # NaN or t_end <= 0 gave beta = 0 silently
        n = require_int("n", n, 2)
        return float(np.max(np.abs(self.rate(np.linspace(0.0, float(t_end), int(n))))))

    def amplitude(self, t_end: float, n: int = 20001) -> float:
        """An upper bound of ``max |w(t)|`` over ``[0, t_end]``, m (sampled at ``n`` points here;
        exact in the subclasses). The simulator's divergence bound scales with it.

        Parameters
        ----------
        t_end : float
            End of the span, s.
        n : int
            Number of samples on [0, t_end].

        Returns
        -------
        float
            The bound, m (>= 0).
        """
        return float(np.max(np.abs(self.height(np.linspace(0.0, float(t_end), int(n))))))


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
        if abs(height) > MAX_ROAD_HEIGHT:
            raise ValueError(f"height must be at most {MAX_ROAD_HEIGHT:g} m in size (qcar_lib.model.road.MAX_ROAD_HEIGHT "
                             f"says why; RP1 is {RP1_HEIGHT!r} m); got {height!r}")
        if not math.isfinite(math.pi * height / (t2 - t1)):  # the bump's peak rate, m/s
            raise ValueError(f"t1 = {t1!r} s, t2 = {t2!r} s: a bump of height {height!r} m this short has an infinite "
                             "rate (m/s); expected a longer bump")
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
            raise TypeError(f"bumps must be a non-empty sequence of Bump; got {short(bumps)}")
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
        """Road height w(t), m (eq. 2.25).

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Height, m, the shape of ``t``: the sum of the bumps, 0 outside them.
        """
        return self._sum(t, lambda b, s: 0.5 * b.height * (1 - np.cos(b.omega * s)))

    def rate(self, t):
        """Exact road rate w'(t), m/s: ``a omega sin(omega (t - t1)) / 2`` inside each bump.

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Rate, m/s, the shape of ``t``.
        """
        return self._sum(t, lambda b, s: 0.5 * b.height * b.omega * np.sin(b.omega * s))

    def amplitude(self, t_end: float = math.inf, n: int = 0) -> float:
        """``max |a|`` over the bumps, m (the bumps do not overlap).

        Parameters
        ----------
        t_end : float
            End of the span, s (unused: the bound holds at every time).
        n : int
            Number of samples (unused).

        Returns
        -------
        float
            The bound, m (>= 0).
        """
        return max(abs(b.height) for b in self.bumps)

    def __repr__(self):
        return f"BumpRoad({list(self.bumps)!r}, name={self.name!r})"


class HarmonicRoad(RoadProfile):
    """A sum of sinusoids ``w = sum_i a_i sin(omega_i t + phi_i)`` with its exact rate.

    Used for random roads (ISO 8608, :mod:`qcar_lib.model.iso8608`).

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
        bound = float(np.sum(np.abs(self.amplitudes)))  # the largest height the sum can reach, m
        if not bound <= MAX_ROAD_HEIGHT or not math.isfinite(float(np.sum(np.abs(self.amplitudes * self.omegas)))):
            raise ValueError(f"amplitudes: their sum {bound!r} m (the road's largest height) must be at most "
                             f"{MAX_ROAD_HEIGHT:g} m, and the rate bound sum |a omega| finite (qcar_lib.model.road."
                             f"MAX_ROAD_HEIGHT says why); got {short(self.amplitudes.tolist())}")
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
        """Road height ``w(t) = sum_i a_i sin(omega_i t + phi_i)``, m.

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Height, m, the shape of ``t``.
        """
        return self._eval(t, 0)

    def amplitude(self, t_end: float = math.inf, n: int = 0) -> float:
        """``sum |a_i|``, m: a bound of ``|w|`` at every time.

        Parameters
        ----------
        t_end : float
            End of the span, s (unused: the bound holds at every time).
        n : int
            Number of samples (unused).

        Returns
        -------
        float
            The bound, m (>= 0).
        """
        return float(np.sum(np.abs(self.amplitudes)))

    def rate(self, t):
        """Exact road rate ``w'(t) = sum_i a_i omega_i cos(omega_i t + phi_i)``, m/s.

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Rate, m/s, the shape of ``t``.
        """
        return self._eval(t, 1)


class SampledRoad(RoadProfile):
    """A measured or generated profile given at sample times, with an interpolant and its exact rate.

    The simulator needs the road rate ``w'`` (the model's input, see
    :mod:`qcar_lib.model.quarter_car`). A measured profile has no rate of its own: the one
    used is the derivative of the interpolant, which is what a reader must know
    when the samples are noisy.

    ``interpolation="pchip"`` (default): the shape-preserving piecewise cubic Hermite
    interpolant (:class:`scipy.interpolate.PchipInterpolator`) stays between the
    heights of every two neighbouring samples, so the road never leaves the range of
    its samples; it is C1 (continuous rate, only the end samples are edges, so an
    irregular sampling puts no sample time on the grid). It is the default because a
    road that overshoots its own samples is a silently wrong input: the natural spline
    turns ``[0, 0, 0.02, 0, 0]`` at ``t = [0, 1, 1.01, 1.02, 5]`` s into a 2.30 m road.
    ``interpolation="cubic"`` (C2 natural spline, the explicit alternative) is smoother
    on smooth, regular data but may overshoot near an abrupt change; its rate
    amplifies sample noise by about ``1/h`` (h the spacing): smooth noisy data first.
    ``interpolation="linear"``: straight segments, the rate constant between samples,
    every sample time an edge (the fixed-step simulator puts them on its grid).

    Parameters
    ----------
    t : array_like, shape (k,)
        Strictly increasing sample times, s.
    w : array_like, shape (k,)
        Road height at those times, m. Outside ``[t[0], t[-1]]`` the road is
        held at the end values with zero rate.
    name : str
        Label used in figures and results.
    interpolation : {"pchip", "cubic", "linear"}
        How the samples are joined (see above): ``"pchip"`` (default, never
        overshoots the samples, C1), ``"cubic"`` (natural C2 spline, may
        overshoot) or ``"linear"`` (every sample an edge).

    Examples
    --------
    >>> r = SampledRoad([0.0, 1.0, 2.0], [0.0, 0.02, 0.0], interpolation="linear")
    >>> float(r.height(0.5)), float(r.rate(0.5)), r.edges
    (0.01, 0.02, (0.0, 1.0, 2.0))
    """

    def __init__(self, t, w, name: str = "sampled", interpolation: str = "pchip"):
        from ._validate import require_choice

        t = require_array("t", t, (None,))
        w = require_array("w", w, (t.size,))
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("t must hold at least two strictly increasing sample times (s)")
        self.interpolation = require_choice("interpolation", interpolation, INTERPOLATIONS)
        if np.max(np.abs(w)) > MAX_ROAD_HEIGHT:
            k = int(np.argmax(np.abs(w)))
            raise ValueError(f"w must be at most {MAX_ROAD_HEIGHT:g} m in size (qcar_lib.model.road.MAX_ROAD_HEIGHT says "
                             f"why); got w[{k}] = {float(w[k])!r} m at t = {float(t[k])!r} s")
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            slopes = np.diff(w) / np.diff(t)
        if not np.all(np.isfinite(slopes)):
            k = int(np.flatnonzero(~np.isfinite(slopes))[0])
            raise ValueError(f"t: the samples t[{k}] = {float(t[k])!r} s and t[{k + 1}] = {float(t[k + 1])!r} s are so close "
                             "that the road's rate between them is infinite; expected samples further apart")
        self._t, self._w = t.copy(), w.copy()
        if interpolation == "cubic":
            self._spline = CubicSpline(t, w, bc_type="natural")
        elif interpolation == "pchip":
            self._spline = PchipInterpolator(t, w, extrapolate=False)
        else:
            self._spline = None
        self._t0, self._t1 = t[0], t[-1]
        self._w0, self._w1 = w[0], w[-1]
        self.name = name
        if self._spline is not None:
            self.edges = (float(t[0]), float(t[-1]))
        else:
            self.edges = tuple(float(v) for v in t)

    @classmethod
    def from_distance(cls, x, w, speed: float, name: str = "sampled", interpolation: str = "pchip"):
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
                 interpolation: str = "pchip"):
        """Read a profile from a CSV file with a header row.

        Columns: ``t`` (s) and ``w`` (m) for a profile in time, or ``x`` (m) and
        ``w`` (m) for a profile along the road (then ``speed`` in m/s is required).
        Fields separated by commas, every row as many as the header; a UTF-8 BOM, blank
        lines and ``#`` comment lines are accepted (:func:`qcar_lib.model._validate.read_csv`).
        Refused: ``t`` with ``x`` (which is the time?), a ``speed`` column (the speed is
        one number, the argument) and a ``speed`` argument with ``t`` (it would be
        ignored); other columns (notes, channels) are ignored. Every refusal is a
        ValueError naming the file and, for a bad field, its line and column.

        Parameters
        ----------
        path : str or path-like
            The CSV file.
        speed : float, optional
            Vehicle speed, m/s; required with column ``x``, refused with column ``t``.
        name : str, optional
            Label; the file's stem by default.
        interpolation : {"pchip", "cubic", "linear"}
            As for :class:`SampledRoad` (default ``"pchip"``: never overshoots the samples).

        Returns
        -------
        SampledRoad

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

        from ._validate import csv_numbers, read_csv

        path = Path(path)
        header, rows = read_csv(path, "columns 't,w' (s, m) or 'x,w' (m, m)")
        cols = set(header)
        if "w" not in cols or not ({"t", "x"} & cols) or {"t", "x"} <= cols:
            raise ValueError(f"{path}: a road CSV needs a header with columns 'w' (m) and one of 't' (s) or 'x' (m); "
                             f"got columns {short(header)}")
        if "speed" in cols or ("t" in cols and speed is not None):
            raise ValueError(f"{path}: a speed (a 'speed' column, or speed = {short(speed)} with times in column 't') "
                             "would be ignored; expected columns 'x,w' with the argument speed=... (m/s), or 't,w'")
        label = name or path.stem
        try:
            w = csv_numbers(path, header, rows, "w")
            if "t" in cols:
                return cls(csv_numbers(path, header, rows, "t"), w, name=label, interpolation=interpolation)
            if speed is None:
                raise ValueError("the profile is given along the road (column 'x'); speed (m/s) is required")
            return cls.from_distance(csv_numbers(path, header, rows, "x"), w, speed, name=label,
                                     interpolation=interpolation)
        except ValueError as exc:
            raise ValueError(exc if str(exc).startswith(str(path)) else f"{path}: {exc}") from None

    def amplitude(self, t_end: float = math.inf, n: int = 0) -> float:
        """``max |w|`` over the samples, m (exact for "pchip" and "linear"; the "cubic" spline may overshoot
        it, so it is sampled too).

        Parameters
        ----------
        t_end : float
            End of the span, s (unused: the samples' span is used).
        n : int
            Number of samples (unused; the cubic spline is sampled at 20001 points).

        Returns
        -------
        float
            The bound, m (>= 0).
        """
        top = float(np.max(np.abs(self._w)))
        if self.interpolation == "cubic":
            top = max(top, float(np.max(np.abs(self.height(np.linspace(self._t0, self._t1, 20001))))))
        return top

    def height(self, t):
        """Road height from the interpolant, m; the first (last) sample's height before (after) the samples.

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Height, m, the shape of ``t``.
        """
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self._t0, self._t1)
        inside = self._spline(tc) if self._spline is not None else np.interp(tc, self._t, self._w)
        return np.where(t < self._t0, self._w0, np.where(t > self._t1, self._w1, inside))

    def rate(self, t):
        """The interpolant's exact rate, m/s; 0 outside the samples.

        Parameters
        ----------
        t : float or array_like
            Time, s, any shape.

        Returns
        -------
        ndarray
            Rate, m/s, the shape of ``t``.
        """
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

    Parameters
    ----------
    depth : float
        Depth, m (> 0).
    t1, t2 : float
        Start and end of the pothole, s.

    Returns
    -------
    Bump
        ``Bump(-depth, t1, t2)``, for :class:`BumpRoad`.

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
    ``rp2_second_bump_delay`` of :mod:`qcar_lib.model.options` says why 1 s).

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
