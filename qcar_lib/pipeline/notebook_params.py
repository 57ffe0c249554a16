"""The parameters of every notebook: name, type, unit, meaning and rule, in one registry.

Each notebook's ``parameters`` cell holds plain literals; the cell right after it calls
:func:`check`, which

- refuses every name that is not in the registry (a misspelt ``-p k_sgn ...`` or one
  papermill injected for another notebook) instead of running with the defaults;
- parses values strictly: ``-p quick false`` (papermill passes the string ``"false"``) is
  ``False``, ``"1e-3"`` (YAML 1.1 reads ``-y "dt: 1e-3"`` as a string) is ``0.001``, a
  string that is neither is refused; integers are whole numbers (``starts 1.5`` is refused);
- validates every value and reports every problem at once, each with the parameter's name,
  its value and what was expected;
- records the provenance of the run (reading, non-default parameters, quick or full, code
  version) for :func:`qcar_lib.publish.outputs.write_results`.

``python -m qcar_lib.pipeline.run_notebooks`` applies the same parsing and the unknown-name check
before it starts a kernel. The defaults of the interpretation options are never typed here:
they come from :data:`qcar_lib.model.options.OPTIONS` (a test holds each parameters cell's literal
to the registry's default).
"""

from __future__ import annotations

import ast

import math
import sys

import numpy as np
from dataclasses import dataclass, field
from typing import Any, Callable

from ..model._validate import clip, parse_kind, short
from ..model.options import OPTIONS
from ..model.quarter_car import VEHICLE_FACTOR, vehicle_expectation  # why 1e6: there

__all__ = ["Param", "ParameterError", "REGISTRY", "parse", "check", "defaults", "coerce_all",
           "unknown_names", "VEHICLE_FACTOR", "VEHICLE", "ISO_CLASSES"]

#: ISO 8608 road classes
ISO_CLASSES = tuple("ABCDEFGH")


class ParameterError(ValueError):
    """One or more notebook parameters are unknown or invalid; the message lists each."""


@dataclass(frozen=True)
class Param:
    """One notebook parameter.

    ``kind``: 'float', 'int', 'bool', 'str', 'floats' (list of float), 'ints', 'strs'.
    ``rule(value, ns)`` returns None when the value is acceptable, else the expectation
    (text); ``ns`` holds the other (parsed) parameters for rules that relate two of them.
    """

    name: str
    kind: str
    unit: str
    description: str
    default: Any
    rule: Callable | None = None
    choices: tuple | None = None

    def expect(self) -> str:
        if self.choices:
            return f"one of {list(self.choices)}"
        return {"float": "a real number", "int": "a whole number", "bool": "true or false",
                "str": "a string", "floats": "a list of real numbers", "ints": "a list of whole numbers",
                "strs": "a list of strings"}[self.kind]


def parse(param: Param, value):
    """``value`` (a literal, or the string papermill's ``-p`` gives) as ``param.kind``; TypeError if not
    (:func:`qcar_lib.model._validate.parse_kind`: ``"false"`` is False, ``"1e-3"`` is 0.001)."""
    return parse_kind(param.kind, value)


# ---------------------------------------------------------------- rules


def _positive(v, ns=None):
    # a subnormal (< 2.2e-308) passes > 0 and then overflows every 1/v: not a physical quantity
    if math.isfinite(v) and v >= sys.float_info.min and math.isfinite(1.0 / v):
        return None
    return "a finite number > 0" if not (math.isfinite(v) and v > 0) else \
        f"a positive normal number >= {sys.float_info.min!r} (its reciprocal must be finite)"


def _non_negative(v, ns=None):
    return None if math.isfinite(v) and v >= 0 else "a finite number >= 0"


def _nonzero(v, ns=None):
    return None if math.isfinite(v) and v != 0 else "a finite non-zero number"


def _seed(v, ns=None):
    return None if 0 <= v < 2 ** 63 else "a whole number in [0, 2**63 - 1] = [0, 9223372036854775807] (a numpy.random seed)"


def _at_least(n):
    def rule(v, ns=None):
        return None if v >= n else f"a whole number >= {n}"
    return rule


def _fraction(v, ns=None):
    return None if math.isfinite(v) and 0 <= v < 1 else "a relative half-width in [0, 1)"


def _length(n):
    def rule(v, ns=None):
        if len(v) != n:
            return f"{n} values (got {len(v)})"
        return None if all(math.isfinite(x) for x in v) else f"{n} finite values"
    return rule


def _nonempty(elem_rule, what):
    def rule(v, ns=None):
        if not v:
            return f"a non-empty list of {what}"
        bad = [x for x in v if elem_rule(x) is not None]
        return f"a non-empty list of {what}; {short(bad)} are not" if bad else None
    return rule


def _iso_classes(v, ns=None):
    if not v:
        return f"a non-empty list of ISO 8608 classes from {list(ISO_CLASSES)}"
    bad = [c for c in v if c not in ISO_CLASSES]
    if bad or len(set(v)) != len(v):
        what = f"{short(sorted(set(bad)))} are not classes" if bad else \
            f"{short(sorted({c for c in v if v.count(c) > 1}))} are repeated"
        return f"distinct ISO 8608 classes from {list(ISO_CLASSES)}; {what}"
    return None


def _above(other, unit):
    def rule(v, ns):
        lo = ns.get(other)
        if not math.isfinite(v) or v <= 0:
            return "a finite number > 0"
        if isinstance(lo, float) and v <= lo:
            return f"a number > {other} = {lo!r} {unit} (an ordered range)"
        return None
    return rule


def _transient(v, ns):
    if not math.isfinite(v) or v < 0:
        return "a finite number >= 0"
    dur = ns.get("road_duration")
    if isinstance(dur, float) and v >= dur:
        return f"a span < road_duration = {dur!r} s (statistics need samples after it)"
    return None


def _weights(v, ns):
    if not math.isfinite(v) or v < 0:
        return "a finite weight >= 0"
    if ns.get("w_acc") == 0 and ns.get("w_wheel") == 0:
        return "at least one of w_acc, w_wheel > 0 (else the cost is 0 for every design)"
    return None


def _step(v, ns):
    """dt: positive, a whole number of steps in t_end, on every RP1 edge, 20 steps per bump."""
    from ..sim.budget import road_step_problem

    if not math.isfinite(v) or v <= 0:
        return "a finite step > 0 s"
    t_end = ns.get("t_end", OPTIONS["t_end"][1])
    t1, t2 = ns.get("bump_t1", 2.25), ns.get("bump_t2", 2.5)
    if not all(isinstance(x, float) and math.isfinite(x) for x in (t_end, t1, t2)) or t2 <= t1:
        return None  # reported under those names
    return road_step_problem(v, t_end, edges=(t1, t2), resolution=t2 - t1)


def _horizon(v, ns):
    """t_end of a notebook built on the RP1 bump: it must contain the bump."""
    if not math.isfinite(v) or v <= 0:
        return "a finite span > 0 s"
    t2 = ns.get("bump_t2", 2.5)
    if isinstance(t2, float) and v <= t2:
        return (f"a span > {t2!r} s: the RP1 bump ends at {t2!r} s, so a shorter run sees no road "
                "input and every peak would be 0")
    return None


def _second_bump(v, ns):
    """rp2_second_bump_delay: RP2's second bump may not overlap the first, and its edges are on the step's grid."""
    from ..model.road import RP1_T1, RP1_T2
    from ..sim.budget import road_step_problem

    if not math.isfinite(v) or v <= 0:
        return "a finite delay > 0 s"
    if v < RP1_T2 - RP1_T1:  # rp2 refused it only in a cell, many cells after this check
        return f"a delay >= the bump's duration {RP1_T2 - RP1_T1!r} s (RP2's two bumps may not overlap)"
    t_end, dt = ns.get("t_end", OPTIONS["t_end"][1]), ns.get("dt", OPTIONS["dt"][1])
    if not all(isinstance(x, float) and math.isfinite(x) and x > 0 for x in (t_end, dt)):
        return None  # reported under those names
    edges = (RP1_T1, RP1_T2, RP1_T1 + v, RP1_T2 + v)
    if road_step_problem(dt, t_end, edges=edges, resolution=RP1_T2 - RP1_T1) and \
            not road_step_problem(dt, t_end, edges=edges[:2], resolution=RP1_T2 - RP1_T1):
        return f"a delay that puts the second bump's edges {edges[2:]!r} s on the grid of dt = {dt!r} s"
    return None


def _road_height(v, ns=None):
    """A bump height or pothole depth, m: > 0 and at most MAX_ROAD_HEIGHT (a 1e308 bump failed cells later)."""
    from ..model.road import MAX_ROAD_HEIGHT

    problem = _positive(v)
    if problem is None and v > MAX_ROAD_HEIGHT:
        return (f"a height in m > 0 and at most {MAX_ROAD_HEIGHT:g} m (qcar_lib.model.road.MAX_ROAD_HEIGHT says why; "
                "RP1 is 0.1 m)")
    return problem


def _iso_speed(v, ns):
    """A2's speed on the ISO roads, m/s: the road's top frequency n_max x speed below the step's Nyquist."""
    from ..model.iso8608 import ISO_N_MAX

    problem = _positive(v)
    dt = ns.get("dt", OPTIONS["dt"][1])
    if problem is None and isinstance(dt, float) and dt > 0 and not dt < 1.0 / (2.0 * ISO_N_MAX * v):
        return (f"a speed < {1.0 / (2.0 * ISO_N_MAX * dt):.6g} m/s: the ISO road's highest frequency n_max x speed "
                f"(n_max = {ISO_N_MAX!r} cycles/m) must be below the Nyquist frequency 1/(2 dt) of dt = {dt!r} s")
    return problem


def _kalman_noise(v, ns):
    """noise_displacement_std of 03: >= 0, and the Kalman comparison (qcar_lib.sim.observer.kalman_observer) can be
    designed with the sensor noise levels (0 made its R singular: a raw scipy error in a late cell)."""
    problem = _non_negative(v)
    if problem is not None:
        return problem
    from ..model.quarter_car import QuarterCarParams
    from ..sim import observer

    try:
        vehicle = QuarterCarParams(**{p.name: ns[p.name] for p in VEHICLE})
        std = observer.noise_levels(ns["sensors"], v, ns["noise_acceleration_std"])
        q, dt = float(ns["kalman_q"]), float(ns.get("dt", OPTIONS["dt"][1]))
    except (KeyError, TypeError, ValueError):
        return None  # reported under those names
    if _positive(q) is not None or _positive(dt) is not None:
        return None  # kalman_q = 0 (or a bad dt) is reported under its own name, not as this default's fault
    try:
        observer.kalman_observer(vehicle, ns["sensors"], np.maximum(std, 1e-12), q, dt)
    except ValueError as exc:
        why = str(exc).split(": ", 1)[-1]
        return (f"sensor noise levels the Kalman comparison can be designed with, together with noise_acceleration_std "
                f"= {ns['noise_acceleration_std']!r} m/s^2 and kalman_q = {q!r} m^2/s (a noise-free sensor, 0, has no "
                f"Kalman filter): {clip(why, 240)}")
    return None


def _displacement(v, ns=None):
    """An initial displacement, m: finite and at most MAX_ROAD_HEIGHT in size (1e308 failed in a cell)."""
    from ..model.road import MAX_ROAD_HEIGHT

    if math.isfinite(v) and abs(v) <= MAX_ROAD_HEIGHT:
        return None
    return f"a finite displacement in m of at most {MAX_ROAD_HEIGHT:g} m in size (qcar_lib.model.road.MAX_ROAD_HEIGHT)"


def _e1_bump_length(v, ns):
    """E1_explorer's bump_length, s: > 0, shorter than RP2's delay (and the pothole's, on that road), inside t_end,
    and resolved by dt (the dt and t_end rules see RP1's 0.25 s: a 1.5 s or 0.01 s bump failed in a cell)."""
    from ..model.road import RP1_T1, RP1_T2
    from ..sim.budget import road_step_problem

    if not math.isfinite(v) or v <= 0 or RP1_T1 + v <= RP1_T1:
        return "a finite duration > 0 s"
    delay = ns.get("rp2_second_bump_delay")
    if isinstance(delay, float) and v > delay:
        return f"a duration <= rp2_second_bump_delay = {delay!r} s (RP2 repeats the bump after that delay)"
    if ns.get("road") == "bump_then_pothole":
        from ..studies.explorer import POTHOLE_DELAY  # only then: the explorer's imports cost the runner ~1 s
    if ns.get("road") == "bump_then_pothole" and v > POTHOLE_DELAY:
        return (f"a duration <= {POTHOLE_DELAY!r} s on the road 'bump_then_pothole' (its pothole starts "
                f"{POTHOLE_DELAY!r} s after the bump; qcar_lib.studies.explorer.POTHOLE_DELAY)")
    t_end, dt = ns.get("t_end", OPTIONS["t_end"][1]), ns.get("dt", OPTIONS["dt"][1])
    if v == RP1_T2 - RP1_T1 or not all(isinstance(x, float) and math.isfinite(x) and x > 0 for x in (t_end, dt)):
        return None  # RP1's own length: the t_end and dt rules judge it; else reported under those names
    if t_end <= RP1_T1 + v:
        return f"a bump that ends, at {RP1_T1!r} s + bump_length, before t_end = {t_end!r} s"
    problem = road_step_problem(dt, t_end, edges=(RP1_T1, RP1_T1 + v), resolution=v)
    return f"a bump that dt = {dt!r} s resolves: {problem}" if problem else None


def _a3_readings(v, ns=None):
    """A3's n_readings: >= 1 and at most the whole factorial (1e12 was taken as the full factorial, for hours)."""
    from ..studies.multiverse.readings import n_readings

    if v < 1:
        return "a whole number >= 1"
    total = n_readings()
    return (f"at most {total} (the whole factorial, which full = true runs; it takes hours on two cores)"
            if v > total else None)


def _a3_scheduler(v, ns=None):
    """A3's scheduler: empty (a local run) or a Dask address (a typo was refused only in a cell)."""
    from ..studies.multiverse.study import check_scheduler

    if v == "":
        return None
    try:
        check_scheduler(v, "scheduler")
    except ValueError as exc:
        return "an empty string (a local run) or " + str(exc).split("expected ", 1)[-1]
    return None


def _bump_end(v, ns):
    if not math.isfinite(v) or v <= 0:
        return "a finite time > 0 s"
    t1 = ns.get("bump_t1")
    return f"a time > bump_t1 = {t1!r} s" if isinstance(t1, float) and v <= t1 else None


# ---------------------------------------------------------------- the registry


_p = Param  # _p(name, kind, unit, description, default, rule=None, choices=None): the registry's rows


def option(name: str, rule=None) -> Param:
    """An interpretation option of :data:`~qcar_lib.model.options.OPTIONS` as a parameter (default from there)."""
    choices, default, reason = OPTIONS[name]
    unit = "s" if name in ("t_end", "dt", "rp2_second_bump_delay") else "-"
    desc = "interpretation option: " + reason.split(". ")[0].rstrip(".") + "."
    if choices is None:
        return Param(name, "float", unit, desc, default, rule or _positive)
    return Param(name, "str", unit, desc, default, None, tuple(choices))




def _vehicle(nominal):
    def rule(v, ns=None):
        return vehicle_expectation(v, nominal)  # the explorer's compute() uses the same rule
    return rule


#: Table 2.1 (qcar_lib.model.quarter_car.QuarterCarParams)
VEHICLE = (
    _p("mb", "float", "kg", "body (sprung) mass, Table 2.1", 290.0, _vehicle(290.0)),
    _p("mw", "float", "kg", "wheel (unsprung) mass, Table 2.1", 59.0, _vehicle(59.0)),
    _p("kb", "float", "N/m", "suspension spring stiffness, Table 2.1", 16812.0, _vehicle(16812.0)),
    _p("kw", "float", "N/m", "tyre stiffness, Table 2.1", 190000.0, _vehicle(190000.0)),
    _p("cb", "float", "N s/m", "suspension damping, Table 2.1", 1000.0, _vehicle(1000.0)),
)

_DESIGN_OPTIONS = ("k_sign", "lqr_design_model", "gain_source", "lqr_comparison_design",
                   "disturbance_estimate", "sensors", "observer_design_model", "observer_gain_structure",
                   "b_matrix", "observer_pole_scale")

_QUICK = _p("quick", "bool", "-", "shorter run for tests (also set by the environment variable QCAR_QUICK); published as quick", False)
_BUMP = _p("bump_height", "float", "m", "RP1 bump height, eq. (2.26)", 0.10, _road_height)
_C = _p("C", "floats", "-", "sliding-surface row of (3.4), Section 5.1.1", [200.0, 500.0, 7500.0, 8000.0, 5000.0],
        _length(5))
_RHO = _p("rho", "float", "-", "sliding gain of (3.17), Section 5.1.1 (negative: Section 5.1.3)", 3.0, _nonzero)
_DELTA = _p("delta", "float", "-", "boundary layer of (3.17), Section 5.1.1", 15.0, _positive)
_GAMMA = _p("gamma", "float", "-", "positive scalar of the observer (4.2), Section 5.1.1", 1.5, _positive)
_KOBS = _p("K_obs", "float", "-", "observer input-estimate gain of (4.2), Section 5.1.1", 50.0, _positive)


def _opts(*names, horizon=False):
    rules = {"rp2_second_bump_delay": _second_bump, **({"t_end": _horizon, "dt": _step} if horizon else {})}
    return tuple(option(n, rules.get(n)) for n in names)


REGISTRY: dict[str, tuple[Param, ...]] = {
    "01_model": VEHICLE + (
        _BUMP,
        _p("bump_t1", "float", "s", "RP1 bump start, eq. (2.26)", 2.25, _positive),
        _p("bump_t2", "float", "s", "RP1 bump end, eq. (2.26)", 2.5, _bump_end),
        *_opts("t_end", "dt", horizon=True),
        _p("f_min_hz", "float", "Hz", "lowest frequency of the transmissibility band", 0.1, _positive),
        _p("f_max_hz", "float", "Hz", "highest frequency of the transmissibility band", 30.0,
           _above("f_min_hz", "Hz")),
        _QUICK,
    ),
    "02_pismc": VEHICLE + (
        _C, _RHO, _DELTA,
        _p("q_weight", "float", "-", "LQR state weight q of Q, q times the identity (5.3)", 100.0, _positive),
        _p("r_weight", "float", "-", "LQR input weight R (5.3)", 0.1, _positive),
        *_opts(*_DESIGN_OPTIONS),
        _BUMP,
        *_opts("t_end", "dt", horizon=True),
        _p("sweep_rho", "float", "-", "sliding gain of the boundary-layer sweep", 10000.0, _nonzero),
        _p("sweep_deltas", "floats", "-", "boundary layers swept", [1.0, 5.0, 15.0, 50.0, 200.0],
           _nonempty(_positive, "numbers > 0")),
        _p("sweep_x0", "float", "m", "initial body displacement of the sweep (starts off the surface)", 0.02, _displacement),
        _QUICK,
    ),
    "03_observer": VEHICLE + (
        *_opts(*_DESIGN_OPTIONS),
        _GAMMA, _KOBS,
        _p("noise_displacement_std", "float", "m", "displacement-sensor noise per sample (> 0: the Kalman comparison's R)",
           0.0005, _kalman_noise),
        _p("noise_acceleration_std", "float", "m/s^2", "accelerometer noise per sample (> 0: the Kalman comparison's R)",
           0.05, _non_negative),
        _p("noise_seed", "int", "-", "seed of the noise Generator", 2005, _seed),
        _p("kalman_q", "float", "m^2/s", "intensity of w' in the Kalman comparison's model", 0.2, _positive),
        _BUMP,
        *_opts("t_end", "dt", horizon=True),
        _QUICK,
    ),
    "04_simulations": VEHICLE + (
        _C, _RHO, _DELTA, _GAMMA, _KOBS, _BUMP,
        *_opts(*OPTIONS),
        _p("run_sweep", "bool", "-", "run the sensitivity sweep over readings", True),
        _QUICK,
    ),
    "A1_tuning": VEHICLE + (
        *_opts(*_DESIGN_OPTIONS),
        _p("w_acc", "float", "-", "weight of RMS body acceleration (normalised by passive)", 1.0, _weights),
        _p("w_wheel", "float", "-", "weight of RMS wheel deflection (normalised by passive)", 1.0, _weights),
        _p("travel_limit", "float", "m", "suspension working space", 0.10, _positive),
        _p("force_limit", "float", "N", "actuator rating", 2000.0, _positive),
        _p("penalty", "float", "-", "weight of the constraint violations", 10.0, _non_negative),
        _p("starts", "int", "-", "Nelder-Mead starts (the first is the thesis's design)", 2, _at_least(1)),
        _p("maxfev", "int", "-", "cost evaluations per start", 60, _at_least(1)),
        _p("seed", "int", "-", "seed of the other starts", 0, _seed),
        _p("road_seed", "int", "-", "seed of the ISO 8608 road", 62, _seed),
        _QUICK,
    ),
    "A2_robustness": VEHICLE + (
        *_opts(*_DESIGN_OPTIONS),
        _p("speed", "float", "m/s", "vehicle speed on the ISO roads", 20.0, _iso_speed),
        _p("road_duration", "float", "s", "simulated span on each ISO road", 20.0, _positive),
        _p("transient", "float", "s", "initial span left out of every statistic", 3.0, _transient),
        _p("classes", "strs", "-", "ISO 8608 road classes (A smoothest)", ["A", "B", "C", "D", "E"], _iso_classes),
        _p("road_components", "int", "-", "harmonics per road", 400, _at_least(1)),
        _p("road_seed", "int", "-", "seed of the ride-comfort roads", 8608, _seed),
        _p("psd_seeds", "ints", "-", "seeds of the PSD check", [1, 2, 3, 4], _nonempty(_seed, "seeds >= 0")),
        _p("mc_samples", "int", "-", "Monte Carlo scenarios", 500, _at_least(2)),
        _p("mc_seed", "int", "-", "seed of the Monte Carlo Generator", 8608, _seed),
        _p("mb_range", "float", "-", "relative half-width of the mb draws (0.2 means +-20 %)", 0.2, _fraction),
        _p("kw_range", "float", "-", "relative half-width of the kw draws", 0.1, _fraction),
        _p("cb_range", "float", "-", "relative half-width of the cb draws", 0.2, _fraction),
        _BUMP,
        _p("noise_displacement_std", "float", "m", "displacement-sensor noise per sample (0: off)", 0.0,
           _non_negative),
        _p("noise_seed", "int", "-", "seed of the sensor noise", 2631, _seed),
        _p("force_limits", "floats", "N", "actuator force limits studied on RP1; 0 means unlimited", [0.0, 400.0],
           _nonempty(_non_negative, "limits >= 0 N")),
        _p("f_min_hz", "float", "Hz", "lowest frequency of the frequency response", 0.1, _positive),
        _p("f_max_hz", "float", "Hz", "highest frequency of the frequency response", 100.0, _above("f_min_hz", "Hz")),
        _QUICK,
    ),
    "A3_multiverse": VEHICLE + (
        _p("n_readings", "int", "readings", "how many readings to run, from the start of the seeded, stratified "
           "order (a fair sample of the full factorial)", 2000, _a3_readings),
        _p("full", "bool", "-", "run the whole factorial instead (tens of minutes on two cores, docs/multiverse.md; minutes on a cluster)", False),
        _p("seed", "int", "-", "seed of the order of the readings", 2005, _seed),
        _p("local_workers", "int", "processes", "Dask worker processes on this machine (a LocalCluster); 0 runs in "
           "this process without Dask (the default: make figures already runs two notebooks on the two cores)", 0,
           _at_least(0)),
        _p("scheduler", "str", "-", "address of an existing Dask scheduler (tcp://host:8786); empty for a local run",
           "", _a3_scheduler),
        _p("chunk_size", "int", "readings", "readings per Dask task", 8, _at_least(1)),
        _p("all_claims", "bool", "-", "also run the refined-step cases of C8 (the rho cases of Section 5.1.3) and "
           "C9 (the switching-function runs at rho 1e5), about 3x the time; without them both are not testable",
           False),
        _QUICK,
    ),
    "E1_explorer": VEHICLE + (  # the explorer's start state (qcar_lib.studies.explorer.THESIS)
        _p("rho", "float", "-", "start value of the sliding gain of (3.17), Section 5.1.1 (log slider: > 0)", 3.0, _positive),
        _DELTA, _C, _p("C_scale", "float", "-", "factor on the whole sliding-surface row C", 1.0, _positive),
        _p("q_weight", "float", "-", "LQR state weight q of Q, q times the identity (5.3)", 100.0, _positive),
        _p("r_weight", "float", "-", "LQR input weight R (5.3)", 0.1, _positive), _GAMMA, _KOBS,
        _p("road", "str", "-", "the judged road (scenario fig5_1): the thesis's (option fig51_road), the bump then a "
           "pothole, or an ISO 8608 random road", "thesis", None, ("thesis", "bump_then_pothole", "iso8608")), _BUMP,
        _p("bump_length", "float", "s", "duration of the bump, eq. (2.26): 2.25 s to 2.5 s", 0.25, _e1_bump_length),
        _p("pothole_depth", "float", "m", "depth of the pothole of the road bump_then_pothole", 0.05,
           _road_height),
        _p("iso_class", "str", "-", "ISO 8608 class of the road iso8608 (A smoothest)", "C", None, ISO_CLASSES),
        *_opts("k_sign", "lqr_design_model", "gain_source", "lqr_comparison_design", "disturbance_estimate", "sensors",
               "observer_gain_structure", "fig51_road", "b_matrix", "observer_pole_scale", "rp2_second_bump_delay"),
        *_opts("t_end", "dt", horizon=True), _QUICK),
}


def _table(stem: str) -> dict[str, Param]:
    if stem not in REGISTRY:
        raise KeyError(f"notebook {stem!r} has no parameter registry; expected one of {sorted(REGISTRY)}")
    return {p.name: p for p in REGISTRY[stem]}


def defaults(stem: str) -> dict:
    """Default value of every parameter of notebook ``stem``."""
    return {n: p.default for n, p in _table(stem).items()}


# names IPython and the kernel put into a notebook's globals
_KERNEL_NAMES = {"In", "Out", "get_ipython", "exit", "quit", "open"}


def unknown_names(stem: str, names) -> list[str]:
    """Names (e.g. of ``-p`` arguments or a kernel's globals) that are not parameters of ``stem``."""
    table = _table(stem)
    return sorted(n for n in names if n not in table and not n.startswith("_") and n not in _KERNEL_NAMES)


def coerce_all(stem: str, values: dict, complete: bool = False) -> dict:
    """Parse and validate ``values`` for notebook ``stem``; raises ParameterError listing every problem.

    With ``complete`` the defaults fill the names not given (the rules that relate two
    parameters then see both).
    """
    table = _table(stem)
    problems = [f"unknown parameter {n!r} = {short(values[n])} for {stem}; expected one of {sorted(table)}"
                for n in unknown_names(stem, values)]
    parsed = {}
    for name, value in values.items():
        p = table.get(name)
        if p is None:
            continue
        try:
            parsed[name] = parse(p, value)
        except (TypeError, ValueError, OverflowError):
            problems.append(f"{name} = {short(value)}: expected {p.expect()}" + (f" ({p.unit})" if p.unit != "-" else ""))
    ns = {**defaults(stem), **parsed} if complete else dict(parsed)
    bad = {n for n in values if n in table and n not in parsed}  # not parsed: reported above
    # with ``complete``, a default is checked too: a rule relating two parameters (transient <
    # road_duration, bump_t2 > bump_t1, t_end > bump_t2, f_max_hz > f_min_hz) is broken by the one
    # given (road_duration 0.01 with the default transient 3 s was accepted, then failed in a cell)
    checked = {**({n: ns[n] for n in table if n not in values} if complete and not bad else {}), **parsed}
    for name, v in checked.items():
        p = table[name]
        msg = None
        if p.choices and v not in p.choices:
            msg = f"one of {list(p.choices)}"
        elif p.rule is not None:
            msg = p.rule(v, ns)
        if msg:
            shown = short(values[name]) if name in values else f"{short(v)} (the default)"
            problems.append(f"{name} = {shown}" + (f" {p.unit}" if p.unit not in ("-", "") else "")
                            + f": expected {clip(msg)}")
    if complete and not problems:  # the size-like parameters against the budget, before any simulation
        from ..sim.budget import notebook_problems

        from ..studies.tuning import CostSpec

        spec = CostSpec()
        try:
            problems.extend(msg for _, msg in notebook_problems(stem, ns, a1_span=(spec.t_end, spec.dt)))
        except ValueError as exc:  # a budget variable that is not a number: one line, not a traceback
            problems.append(str(exc))
    if problems:
        raise ParameterError(f"{len(problems)} invalid parameter(s) of {stem}:\n  " + "\n  ".join(problems))
    return parsed


@dataclass
class Checked:
    """What :func:`check` returns: the parsed values and the provenance recorded for this run."""

    values: dict
    provenance: dict = field(default_factory=dict)

    @property
    def vehicle(self):
        """:class:`~qcar_lib.model.quarter_car.QuarterCarParams` of the vehicle parameters (Table 2.1 by default)."""
        from ..model.quarter_car import QuarterCarParams

        return QuarterCarParams(**{p.name: self.values[p.name] for p in VEHICLE if p.name in self.values})

    @property
    def interp(self):
        """:class:`~qcar_lib.model.options.Interpretation` of the options (the rest at their defaults)."""
        from ..model.options import Interpretation

        return Interpretation(**{k: v for k, v in self.values.items() if k in OPTIONS})


def check(stem: str, namespace: dict) -> Checked:
    """Validate the parameters of notebook ``stem`` in ``namespace`` (a notebook's ``globals()``).

    Only the registry's names are read and validated (the parameters cell defines every one).
    An unknown name (a misspelt ``-p`` that papermill injected) is looked for among the names the
    parameters cell and the cells right after it assign (:func:`cell_names`, from the kernel's
    input history), not among every global: a second Run All in the same kernel, with the first
    run's arrays and objects still defined, is checked like the first. Without an input history
    (a plain dict), the other public names holding plain literals are taken for parameters.
    Records the provenance of the run for :func:`qcar_lib.publish.outputs.write_results` and returns the
    parsed values.
    """
    from ..publish import outputs, provenance

    table = _table(stem)
    missing = [n for n in table if n not in namespace]
    if missing:
        raise ParameterError(f"the parameters cell of {stem} does not define {missing}")

    names = cell_names(stem, namespace)
    if names is None:
        names = [n for n, v in namespace.items() if n not in table and plain_literal(v)]
    given = {n: namespace[n] for n in table}
    given.update({n: namespace[n] for n in unknown_names(stem, names) if n in namespace})
    values = coerce_all(stem, given, complete=True)
    quick = outputs.quick_mode(values.get("quick", False))
    prov = provenance.record(stem, values, defaults(stem), quick)
    return Checked(values, prov)


# the names a parameters cell assigned, read from the kernel's input history (issue 29, item 11)

def _literal_names(source: str):
    """Names a cell assigns if it holds only ``name = literal`` lines (a parameters cell, papermill's
    injected one); None for any other cell."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return None
    names = []
    for node in tree.body:
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)):
            return None
        try:
            ast.literal_eval(node.value)
        except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
            return None
        names.append(node.targets[0].id)
    return names


def cell_names(stem: str, namespace: dict):
    """The names the parameters cell and the cells injected after it assigned, or None if unknown.

    Read from IPython's input history ``In`` (the kernel's, in ``namespace``): walking back from
    the current cell (the check) over the cells of plain literals up to the parameters cell itself
    (the one that assigns every parameter of ``stem``). A global left by an earlier run in the
    same kernel is in none of them, so a second Run All is checked like the first. ``[]`` when the
    check runs on its own (the cell before it is not the parameters cell); None without ``In``.

    Parameters
    ----------
    stem : str
        Notebook name (a key of :data:`qcar_lib.pipeline.notebook_params.REGISTRY`).
    namespace : dict
        The notebook's ``globals()`` (with IPython's ``In``).

    Returns
    -------
    list of str or None
    """
    hist = namespace.get("In")
    if not isinstance(hist, list):
        return None
    table = {p.name for p in REGISTRY[stem]}
    names = []
    for source in reversed(hist[:-1]):
        got = _literal_names(source if isinstance(source, str) else "")
        if got is None:
            break
        names.extend(got)
        if set(table) <= set(got):
            return names
    # the check run on its own (not right after the parameters cell): nothing was injected
    # before it that it could see, and the parameters themselves are read by their names
    return []


def plain_literal(v) -> bool:
    """A value a parameters cell could hold: a number, string, bool, None, or a list or tuple of them."""
    if isinstance(v, (bool, int, float, str)) or v is None:
        return True
    return isinstance(v, (list, tuple)) and len(v) < 10_000 and all(plain_literal(x) for x in v)
