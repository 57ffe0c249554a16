"""Robustness and ride comfort beyond the thesis (Appendix A2).

The thesis (Ahmad 2005, Sections 5.1 and 6.1) judges PISMC against LQR on
deterministic bumps (RP1, RP2) with the nominal plant of Table 2.1. This
module asks the follow-up questions with the same designs, the observer in
the loop:

* **random roads** -- ISO 8608 classes A..E driven at constant speed
  (:func:`qcar_lib.model.iso8608.iso_road`, checked against the standard's PSD by
  :func:`road_psd_check`);
* **ride comfort** -- the ISO 2631-1 Wk-weighted r.m.s. body acceleration next
  to the unweighted one, per road class and controller
  (:func:`ride_comfort_by_class`);
* **parameter uncertainty** -- Monte Carlo over body mass, tyre stiffness and
  damping, the controllers and observer designed on the nominal plant
  (:func:`monte_carlo`), optionally with sensor noise;
* **frequency response** -- the closed loops linearised inside the boundary
  layer, road height to the criteria (:func:`closed_loop_frequency_response`).

The figures and tables of these results are :mod:`qcar_lib.studies.robustness.figures`.
Units are SI throughout; frequencies in Hz where the name says so.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ...sim import budget as _budget
from ...model._validate import require_finite_positive, require_int, require_rng, short
from ...model.iso8608 import ISO8608_CLASSES, ISO_N_MAX, ISO_N_MIN, iso8608_psd, iso_road, require_road_class
from ...model.iso2631 import wk_filter
from ...model.quarter_car import CRITERIA, QuarterCarParams
from ...model.road import rp1
from ...sim.loop import Loop
from ...sim.simulate import resolving_step, simulate_batch
from ...sim.design import CONTROLLERS, loop_for, run, run_roads

__all__ = ["DEFAULT_TRANSIENT", "MAX_DIVERGED_SHARE", "TooManyDiverged", "road_variance_closed_form", "road_psd_check",
           "ride_comfort_by_class", "monte_carlo",
           "closed_loop_frequency_response", "frequency_responses", "force_limit_study"]

#: initial span discarded from ride-comfort statistics, s (see :func:`ride_comfort_by_class`).
DEFAULT_TRANSIENT = 3.0
#: metrics reported by :func:`monte_carlo`: name -> which statistics.
_MC_METRICS = {"body_acceleration": ("peak", "rms"), "suspension_travel": ("peak", "rms"),
               "wheel_deflection": ("peak", "rms"), "control_force": ("peak",)}
_PERCENTILES = (5, 50, 95)
#: the largest share of diverged Monte Carlo runs before :func:`monte_carlo` publishes nothing: 1 - 95/100,
#: the tail above the highest percentile published. With more, the population's p95 *is* a diverged
#: run (unbounded), and a finite p95 over the survivors would describe another population.
MAX_DIVERGED_SHARE = 1.0 - max(_PERCENTILES) / 100.0


class TooManyDiverged(RuntimeError):
    """More than :data:`MAX_DIVERGED_SHARE` of a Monte Carlo's runs diverged; no statistic is published."""


# ---------------------------------------------------------------------------
# validation helpers (A2's own; the shared ones are qcar_lib.model._validate's)
# ---------------------------------------------------------------------------

def _require_range(name: str, value, closed: bool = False) -> float:
    span = "[0, 1]" if closed else "[0, 1)"
    what = "a share of the runs" if closed else "a relative half-width (fraction of the nominal value)"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number in {span}; got {value!r:.200}")
    v = float(value)
    if not math.isfinite(v) or v < 0 or v > 1 or (v == 1 and not closed):
        raise ValueError(f"{name} must be {what} in {span}; got {value!r:.200}")
    return v


def _require_noise(noise_std):
    if noise_std is None:
        return None
    arr = np.asarray(noise_std, dtype=float).reshape(-1)
    if arr.size == 0 or np.any(~np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"noise_std must hold finite non-negative standard deviations (one per sensor); "
                         f"got {short(noise_std)}")
    return arr


# ---------------------------------------------------------------------------
# ISO 8608 roads (qcar_lib.model.iso8608.iso_road) against the standard
# ---------------------------------------------------------------------------

def road_variance_closed_form(road_class, n_min: float = ISO_N_MIN, n_max: float = ISO_N_MAX) -> float:
    """Variance of an ISO 8608 road (waviness 2) over ``[n_min, n_max]``, m^2.

    ``integral Gd(n0) (n/n0)^-2 dn = Gd(n0) n0^2 (1/n_min - 1/n_max)``; independent of speed.

    Parameters
    ----------
    road_class : str
        ISO 8608 class, 'A' to 'H'.
    n_min, n_max : float
        Spatial-frequency band, cycles/m (0 < n_min < n_max).

    Returns
    -------
    float
        The variance, m^2.

    Examples
    --------
    >>> round(road_variance_closed_form("C", 0.01, 10.0) * 1e6, 1)   # mm^2, Gd(n0) = 256e-6 m^3
    255.7
    """
    key = require_road_class("road_class", road_class)
    n_min = require_finite_positive("n_min", n_min, "cycles/m")
    n_max = require_finite_positive("n_max", n_max, "cycles/m")
    if n_max <= n_min:
        raise ValueError(f"n_max must be greater than n_min; got n_min={n_min!r}, n_max={n_max!r}")
    return ISO8608_CLASSES[key] * 0.1 ** 2 * (1.0 / n_min - 1.0 / n_max)


def road_psd_check(road_class, speed, duration, dt, seeds, n_components: int = 400,
                   nperseg: int | None = None) -> dict:
    """Welch PSD of generated ISO 8608 roads against the standard's PSD, in time frequency.

    For each seed a road is drawn by :func:`qcar_lib.model.iso8608.iso_road` (``numpy.random.default_rng(seed)``),
    its height sampled every ``dt`` over ``duration`` and its one-sided PSD
    estimated by :func:`scipy.signal.welch` (Hann window, 50 % overlap); the
    estimates are averaged over the seeds. The ISO PSD ``Gd(n)`` (m^3) seen at
    speed ``v`` is ``G(f) = Gd(f / v) / v`` (m^2/Hz), ``n = f / v``.

    Parameters
    ----------
    road_class : str
        ISO 8608 class.
    speed : float
        m/s (> 0).
    duration : float
        Record length, s (> 0).
    dt : float
        Sampling step, s (> 0, below the Nyquist limit ``1 / (2 n_max v)``).
    seeds : sequence of int
        One road per seed (at least one).
    n_components : int, optional
        Harmonics per road.
    nperseg : int, optional
        Welch segment length (samples); default half the record (at most
        2**15), which resolves ``2 / duration`` Hz (3 segments per record).

    Returns
    -------
    dict
        ``f_hz`` (k,), ``psd_welch`` (k,) m^2/Hz averaged over seeds,
        ``psd_iso`` (k,) m^2/Hz (NaN at f = 0), ``in_band`` (k,) bool (inside
        ``[n_min v, n_max v]``), ``band_hz`` (2,), ``variance`` (per seed, m^2),
        ``variance_closed_form`` (m^2), ``median_ratio_in_band`` (Welch / ISO
        over the band above two Welch bins), and the inputs.
    """
    key = require_road_class("road_class", road_class)
    speed = require_finite_positive("speed", speed, "m/s")
    duration = require_finite_positive("duration", duration, "s")
    dt = require_finite_positive("dt", dt, "s")
    if not dt < 1.0 / (2.0 * ISO_N_MAX * speed):
        raise ValueError(f"dt must be < 1/(2 n_max speed) = {1.0 / (2.0 * ISO_N_MAX * speed):.4g} s "
                         f"(Nyquist of the highest road frequency); got {dt!r}")
    seeds = list(seeds)
    if not seeds:
        raise ValueError("seeds must hold at least one integer seed; got an empty sequence")
    _budget.check_work("n_components", require_int("n_components", n_components), (duration / dt + 1) * len(seeds),
                       "road_psd_check: the heights of every road (components x samples)")
    t = np.arange(int(round(duration / dt)) + 1) * dt
    if nperseg is None:
        nperseg = int(min(2 ** 15, max(16, t.size // 2)))
    nperseg = require_int("nperseg", nperseg, 8)
    psds, variances = [], []
    for s in seeds:
        road = iso_road(key, speed, np.random.default_rng(s), n_components=n_components)
        w = road.height(t)
        f, pxx = signal.welch(w, fs=1.0 / dt, nperseg=min(nperseg, t.size))
        psds.append(pxx)
        variances.append(float(np.var(w)))
    psd = np.mean(psds, axis=0)
    iso = np.full(f.shape, np.nan)
    pos = f > 0
    iso[pos] = iso8608_psd(f[pos] / speed, key) / speed
    band = (ISO_N_MIN * speed, ISO_N_MAX * speed)
    in_band = (f >= band[0]) & (f <= band[1])
    df = f[1] - f[0]
    sel = in_band & (f >= band[0] + 2 * df)
    ratio = float(np.median(psd[sel] / iso[sel])) if np.any(sel) else float("nan")
    return {"road_class": key, "speed": speed, "duration": duration, "dt": dt, "seeds": seeds,
            "f_hz": f, "psd_welch": psd, "psd_iso": iso, "in_band": in_band, "band_hz": band,
            "variance": variances, "variance_closed_form": road_variance_closed_form(key),
            "median_ratio_in_band": ratio}


# ---------------------------------------------------------------------------
# ISO 2631-1 ride comfort on ISO 8608 roads
# ---------------------------------------------------------------------------

def ride_comfort_by_class(design, classes=("A", "B", "C", "D", "E"), speed: float = 20.0,
                          duration: float = 20.0, dt: float | None = None, seed: int = 8608,
                          transient: float = DEFAULT_TRANSIENT, controllers=CONTROLLERS,
                          n_components: int = 400, noise_std=None, noise_seed: int = 2631) -> dict:
    """ISO 2631-1 ride comfort and handling per ISO 8608 road class and controller.

    One road realisation per class, all from the same seed (the same phases,
    so class k+1 is exactly twice class k), shared by every controller. Each
    controller runs once over all classes in one batched
    :func:`qcar_lib.sim.design.run_roads` call with the observer in the loop. The
    ISO 2631-1 value is :func:`qcar_lib.model.iso2631.weighted_rms`'s ``rms(wk_filter(a))``
    with the Wk filter run over the whole record; the statistics then discard the first ``transient`` seconds: the loop starts at
    rest while the road already moves (its rate at t = 0 is not zero), and the
    0.4 Hz band-limit of Wk needs a few seconds to settle.

    Parameters
    ----------
    design : qcar_lib.sim.design.Design
        Controllers and observer (designed on the nominal plant).
    classes : sequence of str
        ISO 8608 classes.
    speed : float
        m/s (> 0).
    duration : float
        Simulated span, s (> ``transient``, a whole number of ``dt``).
    dt : float, optional
        Step, s; ``design.interp.dt`` by default (1 ms).
    seed : int
        Seed of the road phases (``numpy.random.default_rng(seed)`` per class).
    transient : float
        Initial span excluded from every statistic, s (>= 0).
    controllers : sequence of str
        Names from :data:`qcar_lib.sim.design.CONTROLLERS`.
    n_components : int
        Harmonics per road.
    noise_std : array_like (p,), optional
        Sensor noise standard deviations (one per sensor, SI), passed to the
        simulator with ``numpy.random.default_rng(noise_seed)`` per controller.
    noise_seed : int
        Seed of the sensor noise (with ``noise_std``).

    Returns
    -------
    dict
        class -> controller -> ``iso2631_weighted_rms`` (m/s^2, a_w),
        ``unweighted_rms`` (m/s^2), ``rms_suspension_travel`` (m),
        ``rms_wheel_deflection`` (m), ``rms_control_force`` (N) and
        ``fraction_inside_boundary_layer`` (share of the retained samples with
        ``|sigma| <= delta``; 1 for the linear loops, whose sigma is 0).
    """
    classes = [require_road_class("classes", c) for c in classes]
    if not classes:
        raise ValueError("classes must hold at least one ISO 8608 class; got an empty sequence")
    speed = require_finite_positive("speed", speed, "m/s")
    duration = require_finite_positive("duration", duration, "s")
    dt = require_finite_positive("dt", design.interp.dt if dt is None else dt, "s")
    if isinstance(transient, bool) or not np.isfinite(transient) or transient < 0:
        raise ValueError(f"transient must be a finite number of seconds >= 0; got {transient!r}")
    if transient >= duration - 10 * dt:
        raise ValueError(f"transient = {transient!r} s must be shorter than duration = {duration!r} s")
    f_top = ISO_N_MAX * speed  # the road's highest temporal frequency, Hz
    if not dt < 1.0 / (2.0 * f_top):  # beyond Nyquist the run aliases the road (speed 1e300: the passive car "diverged")
        raise ValueError(f"speed = {speed!r} m/s: the ISO road's highest frequency n_max x speed = {f_top:.6g} Hz is "
                         f"beyond what dt = {dt!r} s resolves (Nyquist: 1/(2 dt) = {1.0 / (2.0 * dt):.6g} Hz); expected "
                         f"speed < {1.0 / (2.0 * ISO_N_MAX * dt):.6g} m/s, or a smaller dt")
    noise_std = _require_noise(noise_std)
    for c in controllers:
        design.controller(c)  # validates the name
    _budget.check_work("n_components", require_int("n_components", n_components), 2 * (duration / dt + 1),
                       "ride_comfort_by_class: each ISO road's rate (components x samples)")
    roads = [iso_road(c, speed, np.random.default_rng(seed), n_components=n_components) for c in classes]
    out = {c: {} for c in classes}
    for name in controllers:
        kw = {}
        if noise_std is not None:
            kw = dict(noise_std=noise_std, rng=np.random.default_rng(noise_seed))
        results = run_roads(design, name, roads, observed=True, t_end=duration, dt=dt, **kw)
        for c, res in zip(classes, results):
            step = float(res.t[1] - res.t[0])
            keep = res.t >= transient - 1e-12
            acc = res.criteria["body_acceleration"]
            acc_w = wk_filter(acc, step)
            delta = design.controller(name).delta if name == "pismc" else np.inf
            out[c][name] = {
                "iso2631_weighted_rms": float(np.sqrt(np.mean(acc_w[keep] ** 2))),
                "unweighted_rms": float(np.sqrt(np.mean(acc[keep] ** 2))),
                "rms_suspension_travel": float(np.sqrt(np.mean(res.criteria["suspension_travel"][keep] ** 2))),
                "rms_wheel_deflection": float(np.sqrt(np.mean(res.criteria["wheel_deflection"][keep] ** 2))),
                "rms_control_force": float(np.sqrt(np.mean(res.u[keep] ** 2))),
                "fraction_inside_boundary_layer": float(np.mean(np.abs(res.sigma[keep]) <= delta)),
            }
    return out


# ---------------------------------------------------------------------------
# Monte Carlo over plant parameters
# ---------------------------------------------------------------------------

def monte_carlo(design, n, rng, mb_range: float = 0.2, kw_range: float = 0.1, cb_range: float = 0.2,
                road=None, noise_std=None, controllers=CONTROLLERS, t_end: float | None = None,
                dt: float | None = None, max_diverged_share: float = MAX_DIVERGED_SHARE) -> dict:
    """Monte Carlo over body mass, tyre stiffness and damping; designs fixed at nominal.

    ``n`` plants are drawn once (shared by every controller, so the
    controllers meet the same plants): ``mb``, ``kw``, ``cb`` independently
    uniform on ``nominal * [1 - range, 1 + range]``; ``mw`` and ``kb`` nominal.
    Controllers and observer stay as designed on ``design.params``
    (:func:`qcar_lib.sim.design.loop_for` with ``plant=``). For each controller all
    buildable loops run in ONE :func:`qcar_lib.sim.simulate.simulate_batch` call
    with ``metrics_only=True`` (divergence truncates, it does not raise). A
    loop that cannot be built (ValueError) is counted in ``n_build_failed``
    and its metrics are NaN. A diverged run is counted in ``n_diverged`` (indices
    ``diverged_index``) and *every* metric of it is NaN, peaks too, so it is in no
    statistic: the percentiles are over the ``n_valid`` runs. Above ``max_diverged_share``
    of a controller's built runs diverged, :class:`TooManyDiverged` is raised.

    Parameters
    ----------
    design : qcar_lib.sim.design.Design
    n : int
        Number of scenarios (>= 1).
    rng : numpy.random.Generator
        Source of the parameter draws (and of the sensor noise).
    mb_range, kw_range, cb_range : float
        Relative half-widths in [0, 1) of the uniform draws (0.2 = +-20 %).
    road : RoadProfile, optional
        The road (default RP1, eq. 2.26).
    noise_std : array_like (p,), optional
        Sensor noise standard deviations (SI), white, one draw per step.
    controllers : sequence of str
    t_end, dt : float, optional
        Span and step, s (``design.interp`` by default).
    max_diverged_share : float
        Largest share in [0, 1] of a controller's built runs that may diverge (:data:`MAX_DIVERGED_SHARE`).

    Returns
    -------
    dict
        ``parameters``: ``mb`` (kg), ``kw`` (N/m), ``cb`` (N s/m), arrays (n,);
        ``nominal``: the nominal parameters; ``ranges``; ``controllers``:
        name -> ``metrics`` (metric -> statistic -> array (n,), SI: m/s^2, m,
        N), ``percentiles`` (metric -> statistic -> {"p5", "p50", "p95"}),
        ``n_build_failed``, ``build_failed_index``, ``build_errors`` (first
        few messages), ``n_diverged``, ``diverged_index``, ``n_valid``.

    Raises
    ------
    TooManyDiverged
        More than ``max_diverged_share`` of a controller's runs diverged.
    """
    n = require_int("n", n)
    share = _require_range("max_diverged_share", max_diverged_share, closed=True)
    require_rng(rng)
    ranges = {"mb": _require_range("mb_range", mb_range), "kw": _require_range("kw_range", kw_range),
              "cb": _require_range("cb_range", cb_range)}
    noise_std = _require_noise(noise_std)
    road = rp1() if road is None else road
    t_end = require_finite_positive("t_end", design.interp.t_end if t_end is None else t_end, "s")
    dt0 = require_finite_positive("dt", design.interp.dt if dt is None else dt, "s")
    for c in controllers:
        design.controller(c)
    _budget.check_work("n", n, t_end / dt0 + 1, "monte_carlo: one batch of n runs (per controller)")
    nominal = design.params.as_dict()
    draws = {k: nominal[k] * (1.0 + ranges[k] * rng.uniform(-1.0, 1.0, size=n)) for k in ("mb", "kw", "cb")}
    out = {"parameters": draws, "nominal": nominal, "ranges": ranges, "n": n, "controllers": {}}
    for name in controllers:
        loops, idx, errors = [], [], []
        for i in range(n):
            try:
                plant = QuarterCarParams(mw=nominal["mw"], kb=nominal["kb"], mb=float(draws["mb"][i]),
                                         kw=float(draws["kw"][i]), cb=float(draws["cb"][i]))
                loops.append(loop_for(design, name, True, plant=plant))
                idx.append(i)
            except ValueError as exc:
                errors.append((i, str(exc)))
        metrics = {m: {s: np.full(n, np.nan) for s in stats} for m, stats in _MC_METRICS.items()}
        if loops:
            step = min(resolving_step(lp, dt0) for lp in loops)
            kw = dict(noise_std=noise_std, rng=rng) if noise_std is not None else {}
            res = simulate_batch(loops if len(loops) > 1 else loops[0], road, t_end=t_end, dt=step,
                                 metrics_only=True, on_divergence="truncate", **kw)
            for m, stats in _MC_METRICS.items():
                for s in stats:
                    metrics[m][s][idx] = np.asarray(res.metrics[m][s], float).reshape(-1)
        bad = ~np.isfinite(metrics["body_acceleration"]["rms"])
        failed = np.array([i for i, _ in errors], dtype=int)
        diverged = np.setdiff1d(np.flatnonzero(bad), failed)
        for m, st in ((m, st) for m, stats in _MC_METRICS.items() for st in stats):
            metrics[m][st][diverged] = np.nan  # a diverged run is in no statistic: its peaks go too
        built = n - failed.size
        if built and diverged.size > share * built:
            raise TooManyDiverged(f"monte_carlo: {diverged.size} of {built} {name!r} runs diverged "
                                  f"({diverged.size / built:.1%}), more than max_diverged_share = {share:.3g}: the "
                                  "p95 of the population would be a diverged run, so no statistic is published. "
                                  f"Expected narrower ranges ({ranges}) or a larger max_diverged_share")
        percentiles = {}
        for m, stats in _MC_METRICS.items():
            percentiles[m] = {}
            for s in stats:
                v = metrics[m][s]
                ok = np.isfinite(v)
                percentiles[m][s] = ({f"p{q}": float(np.percentile(v[ok], q)) for q in _PERCENTILES}
                                     if np.any(ok) else {f"p{q}": float("nan") for q in _PERCENTILES})
        out["controllers"][name] = {
            "metrics": metrics, "percentiles": percentiles,
            "n_build_failed": int(failed.size), "build_failed_index": failed,
            "build_errors": [msg for _, msg in errors[:5]],
            "n_diverged": int(diverged.size), "diverged_index": diverged, "n_valid": int(np.sum(~bad)),
        }
    return out


# ---------------------------------------------------------------------------
# frequency response of the loops inside the boundary layer
# ---------------------------------------------------------------------------

def closed_loop_frequency_response(loop: Loop, f_hz, include_force: bool = False) -> dict:
    """Road-height-to-criteria magnitude of a closed loop linearised inside the boundary layer.

    Inside the layer ``phi(sigma) = sigma / (|sigma| + delta)`` has slope
    ``1/delta`` at 0, so the loop of :mod:`qcar_lib.sim.simulate` becomes
    ``z' = (M + E Sz / delta) z + N w'`` with outputs
    ``(Yz + Yphi Sz / delta) z + Yr w'`` (exact for the linear loops, where
    ``E = 0``). Its input is the road rate; multiplying by ``j 2 pi f`` gives
    the response per metre of road height, comparable with
    :func:`qcar_lib.model.quarter_car.transmissibility`. Built with ``control.ss`` and
    ``frequency_response``.

    Parameters
    ----------
    loop : qcar_lib.sim.loop.Loop
    f_hz : array_like, shape (k,)
        Frequencies, Hz (finite, > 0).
    include_force : bool
        Also return ``control_force`` (N/m).

    Returns
    -------
    dict
        criterion -> magnitude (k,): body acceleration in (m/s^2)/m, travel and
        wheel deflection in m/m (and the force in N/m).
    """
    if not isinstance(loop, Loop):
        raise TypeError(f"loop must be a Loop from build_loop()/loop_for(); got {type(loop).__name__}")
    f = np.asarray(f_hz, dtype=float)
    if f.ndim != 1 or f.size == 0 or np.any(~np.isfinite(f)) or np.any(f <= 0):
        raise ValueError("f_hz must be a non-empty 1-D array of finite positive frequencies (Hz)")
    rows = 4 if include_force else 3
    A = np.array(loop.M, dtype=float)
    C = np.array(loop.Yz[:rows], dtype=float)
    if loop.nonlinear:
        A = A + np.outer(loop.E, loop.Sz) / loop.delta
        C = C + np.outer(loop.Yphi[:rows], loop.Sz) / loop.delta
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    sys = ct.ss(A, loop.N.reshape(-1, 1), C, loop.Yr[:rows].reshape(-1, 1))
    omega = 2.0 * np.pi * f
    resp = sys.frequency_response(omega)
    # per m/s of road rate -> per m of road height: |G(j w) * j w| = |G(j w)| w
    mag = np.asarray(resp.magnitude, dtype=float).reshape(rows, f.size) * omega
    names = list(CRITERIA) + (["control_force"] if include_force else [])
    return {name: mag[i] for i, name in enumerate(names)}


def frequency_responses(design, f_hz, controllers=CONTROLLERS) -> dict:
    """Every controller's loop (observer in) linearised inside the layer, next to the passive model.

    Returns
    -------
    dict
        ``mags``: criterion -> series -> magnitude (k,) (the shape
        :func:`qcar_lib.publish.plotting.transmissibility_figure` overlays), with the
        series ``"passive"`` from :func:`qcar_lib.model.quarter_car.transmissibility` and
        one per controller other than passive from
        :func:`closed_loop_frequency_response`; ``passive_loop_max_rel_diff``:
        max relative difference between the passive loop's response and the
        transmissibility (a check; ~1e-13); ``static_body_gain``: controller ->
        quasi-static body displacement per metre of road (1 for passive);
        ``peaks``: criterion -> series -> (peak magnitude, its frequency in Hz).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    f_hz : array_like, shape (k,)
        Frequencies, Hz.
    controllers : sequence of str
        Controllers of :data:`qcar_lib.sim.controllers.CONTROLLERS`.
    """
    from ...model.quarter_car import transmissibility

    f = np.asarray(f_hz, dtype=float)
    trans = transmissibility(design.params, f)
    mags = {c: {"passive": trans[c]} for c in CRITERIA}
    rel = 0.0
    static = {}
    f0 = np.array([1e-4])
    for name in controllers:
        lp = loop_for(design, name, True)
        r = closed_loop_frequency_response(lp, f)
        static[name] = float(closed_loop_frequency_response(lp, f0)["body_acceleration"][0]
                             / (2 * np.pi * f0[0]) ** 2)
        if name == "passive":
            rel = max(float(np.max(np.abs(r[c] / trans[c] - 1))) for c in CRITERIA)
            continue
        for c in CRITERIA:
            mags[c][name] = r[c]
    peaks = {c: {k: (float(np.max(v)), float(f[int(np.argmax(v))])) for k, v in series.items()}
             for c, series in mags.items()}
    return {"f_hz": f, "mags": mags, "passive_loop_max_rel_diff": rel, "static_body_gain": static,
            "peaks": peaks}


def force_limit_study(design, limits, road=None, controllers=("lqr", "pismc"), t_end: float | None = None) -> dict:
    """Actuator force limits (beyond the thesis): each controller with ``|u| <= limit`` on ``road``.

    Saturation is a second nonlinearity, outside the fast core's linear-plus-switching
    form, so these runs use :func:`qcar_lib.sim.simulate.simulate_reference` (DOP853,
    rtol 1e-7) with the observer in the loop. A limit of 0 means unlimited (run on the fast core).

    Returns
    -------
    dict
        ``rows`` (controller, limit in N, peak/RMS of the criteria, peak |u|, fraction of
        time saturated) and ``runs`` (controller -> limit -> reference result).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    limits : sequence of float
        Force limits, N (>= 0; 0: unlimited).
    road : RoadProfile, optional
        The road; RP1 by default.
    controllers : sequence of str
        The active controllers studied.
    t_end : float, optional
        Span, s; the design's by default.
    """
    from ...sim.metrics import peak, rms
    from ...sim.simulate import simulate_reference

    road = road or rp1()
    t_end = t_end or design.interp.t_end
    rows, runs = [], {}
    for name in controllers:
        ctrl = design.controller(name)
        est = design.interp.disturbance_estimate if name == "pismc" else "none"
        runs[name] = {}
        for lim in limits:
            lim = float(lim)
            if not np.isfinite(lim) or lim < 0:
                raise ValueError(f"limits must be finite and >= 0 N (0 = unlimited); got {lim!r}")
            if lim:
                r = simulate_reference(ctrl, road, design.params, design.observer, est, t_end=t_end,
                                       dt=design.interp.dt, rtol=1e-7, atol=1e-9, B_plant=design.B,
                                       force_limit=lim)
            else:  # unlimited: the fast core computes the same loop (to 1e-6, make bench)
                f = run(design, name, road, t_end=t_end)
                r = {"t": f.t, "u": f.u, "criteria": f.criteria}
            runs[name][lim] = r
            row = {"controller": name, "force limit (N)": lim or "none"}
            for c in CRITERIA:
                row[f"peak {c}"] = float(peak(r["criteria"][c]))
                row[f"rms {c}"] = float(rms(r["criteria"][c]))
            row["peak |u| (N)"] = float(peak(r["u"]))
            row["time saturated (fraction)"] = float(np.mean(np.abs(r["u"]) >= lim * (1 - 1e-9))) if lim else 0.0
            rows.append(row)
    return {"rows": rows, "runs": runs}


# --------------------------------------------------------------------------------------------
# The notebook's sentences, worded here (issue 26: the notebook calls and shows)
# --------------------------------------------------------------------------------------------

__all__ += ["force_limit_text"]


def force_limit_text(study: dict, controller: str = "pismc") -> str:
    """The notebook's sentence on :func:`force_limit_study` for one controller: each limit's numbers.

    Parameters
    ----------
    study : dict
        :func:`force_limit_study` (its ``rows``).
    controller : str
        The controller described (a ``controller`` of the rows).

    Returns
    -------
    str
        Markdown, starting "**This run (<label>):**": per limit the peak body acceleration (m/s²), the
        peak |u| (N) and the share of time saturated (%).

    Raises
    ------
    ValueError
        When the study has no row of ``controller``.

    Examples
    --------
    >>> rows = [{"controller": "pismc", "force limit (N)": 500.0, "peak body_acceleration": 3.2,
    ...          "peak |u| (N)": 500.0, "time saturated (fraction)": 0.012},
    ...         {"controller": "lqr", "force limit (N)": 500.0, "peak body_acceleration": 3.0,
    ...          "peak |u| (N)": 480.0, "time saturated (fraction)": 0.0}]
    >>> force_limit_text({"rows": rows})
    '**This run (PISMC):** limit 500.0: peak body acceleration 3.2 m/s², peak |u| 500 N, saturated 1.2 % of the time.'
    """
    from ...sim.controllers import label

    rows = [r for r in study["rows"] if r["controller"] == controller]
    if not rows:
        raise ValueError(f"controller must be one of the study's {sorted({r['controller'] for r in study['rows']})}; "
                         f"got {controller!r}")
    return f"**This run ({label(controller)}):** " + "; ".join(
        f"limit {r['force limit (N)']}: peak body acceleration {r['peak body_acceleration']:.4g} m/s², peak |u| "
        f"{r['peak |u| (N)']:.4g} N, saturated {100 * r['time saturated (fraction)']:.3g} % of the time" for r in rows) + "."
