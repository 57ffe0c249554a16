"""Refuse up front what cannot finish: a budget on memory and on steps, checked before any simulation.

A run of ``n_t = t_end / dt`` steps of ``n_z`` loop states over ``n_b`` scenarios keeps
about ``8 (n_t + n_t n_b (n_z + 16))`` bytes when it stores its trajectories (states plus
the output signals; ``metrics_only`` keeps O(n_b)), and takes ``n_t n_b`` scenario-steps
of work. Either above its budget raises :class:`BudgetExceeded` with the size and the
limit, before anything is allocated. Thin boundary layers (rho = -1e9, delta = 1e-9) reach
the budget through the refined step of :func:`qcar_lib.sim.simulate.resolving_step`; the
reference solver (``solve_ivp``) is bounded by ``t_end`` over the boundary layer's time
constant delta/|rho| as well.

Budgets (override with the environment variables):

- ``QCAR_MEMORY_BUDGET_GIB``: 2 GiB of trajectory memory per simulation call;
- ``QCAR_STEP_BUDGET``: 2e8 scenario-steps per call (the compiled core does about
  1e7-1e8 per second, so 2e8 is tens of seconds);
- ``QCAR_REFERENCE_STEP_BUDGET``: 2e6 steps of the reference solver (Python right-hand side).

Each must be a finite number > 0 (a typo or ``nan`` is refused with the variable's name: a
``nan`` budget compared False with every size and turned the check off).

The budget also covers the notebooks' size-like parameters, before any simulation
(:func:`notebook_problems`, called by :func:`qcar_lib.pipeline.notebook_params.check`, and the library
functions themselves): ``mc_samples`` and ``road_components`` of A2 and ``starts`` x ``maxfev``
of A1, counted as the scenario-steps they make (a harmonic of an ISO road evaluated at one
time is counted as one scenario-step).

Also here: the check that a step ``dt`` puts every road edge on the grid *and* takes 20
steps across the shortest bump, with a suggestion that passes both rules (and the budget,
when the run's size is known).
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from ..model._validate import short

__all__ = ["RoadOutsideSpan", "DIVERGENCE_BOUND", "DIVERGENCE_ROAD_FACTOR", "divergence_bound_for", "BudgetExceeded", "memory_budget",
           "step_budget", "check", "check_work", "check_search", "notebook_problems", "run_problem", "preflight_batch",
           "preflight_reference", "road_step_problem", "suggest_step", "warn_road_outside_span"]

GIB = 1024 ** 3
STEPS_PER_BUMP = 20

#: |xb|, |xw| or |w| estimate beyond this (m) is physically absurd: the loop diverged. The bound a
#: run uses scales with its road (:func:`divergence_bound_for`): the larger of this and
#: :data:`DIVERGENCE_ROAD_FACTOR` times the road's amplitude.
DIVERGENCE_BOUND = 10.0
#: a stable car's displacements stay within a few times the road's height (the passive body
#: overshoots a bump by less than 2x); 50x the amplitude is unreachable for a stable loop and
#: reached within a few time constants by an unstable one. For every road of the default build
#: (10 cm bumps; A1's ISO road, whose bound sum |a_i| is 0.105 m) the bound stays DIVERGENCE_BOUND
#: (10 m), so the default runs do not change.
DIVERGENCE_ROAD_FACTOR = 50.0


def divergence_bound_for(roads, t_end: float) -> float:
    """The divergence bound of a run on ``roads``, m: ``max(DIVERGENCE_BOUND, DIVERGENCE_ROAD_FACTOR x amplitude)``.

    Parameters
    ----------
    roads : RoadProfile or sequence of RoadProfile
        The run's roads; one without ``amplitude`` or ``height`` counts as amplitude 0.
    t_end : float
        Span, s (the amplitude of a sampled profile is taken over ``[0, t_end]``).

    Returns
    -------
    float
        m.

    Raises
    ------
    ValueError
        A road so high that no finite bound is 50 times its amplitude (naming the road, not the bound).
    """
    roads = roads if isinstance(roads, (list, tuple)) else [roads]
    amp = 0.0
    for rd in roads:
        try:
            a = float(rd.amplitude(t_end)) if callable(getattr(rd, "amplitude", None)) else 0.0
        except (TypeError, ValueError):
            a = 0.0
        if math.isfinite(a):
            amp = max(amp, a)
        if not math.isfinite(DIVERGENCE_ROAD_FACTOR * a) and not math.isnan(a):  # the road's fault, named
            raise ValueError(f"road {short(rd)}: its amplitude over [0, t_end] is {a!r} m, too large for any bound on "
                             f"the loop's states ({DIVERGENCE_ROAD_FACTOR:g} x the amplitude must be finite); expected a "
                             "road at most qcar_lib.model.road.MAX_ROAD_HEIGHT = 1e6 m high")
    return max(DIVERGENCE_BOUND, DIVERGENCE_ROAD_FACTOR * amp)


class RoadOutsideSpan(UserWarning):
    """A road that starts at or after ``t_end``: the run sees no road input and every response is 0."""


def warn_road_outside_span(roads, t_end, name: str = "road") -> None:
    """Warn (:class:`RoadOutsideSpan`, naming the road's start and ``t_end``) for each road that is flat up to
    ``t_end`` and starts at or after it (a bump at 10 s in a 5 s run gave an all-zero response, silently).

    Parameters
    ----------
    roads : sequence of RoadProfile
        The run's roads.
    t_end : float
        Span, s.
    name : str
        The roads' parameter name in the public entry point, for the message.
    """
    for rd in roads:
        edges = [float(e) for e in getattr(rd, "edges", ()) or ()]
        if not edges or min(edges) < t_end:
            continue
        ts = np.linspace(0.0, t_end, 5)  # before its first edge a road is one smooth piece: zero here is zero
        try:
            flat = not np.any(np.asarray(rd.height(ts), dtype=float)) and not np.any(np.asarray(rd.rate(ts), dtype=float))
        except (TypeError, ValueError, AttributeError, NotImplementedError):
            continue
        if flat:
            warnings.warn(RoadOutsideSpan(
                f"{name} {short(rd, 120)} starts at {min(edges)!r} s, at or after t_end = {t_end!r} s: the run sees no "
                "road input and every response is 0; expected a t_end after the road's start (or a road that starts "
                "earlier)"), stacklevel=4)


class BudgetExceeded(ValueError):
    """A simulation would exceed the memory or step budget; refused before it starts."""


def _env_number(name: str, default: float) -> float:
    """``$name`` as a finite number > 0 (``default`` if unset or blank); ValueError naming the variable."""
    raw = os.environ.get(name)
    if raw is None or not raw.strip():
        return default
    try:
        value = float(raw)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or value <= 0:
        text = repr(raw) if len(raw) <= 60 else repr(raw[:57] + "...")
        raise ValueError(f"environment variable {name} = {text}: expected a finite number > 0 (default {default:g}; "
                         "nan or inf would switch the budget off: to allow more, give a larger number)")
    return value


def memory_budget() -> float:
    """Bytes allowed for one simulation's trajectories (``$QCAR_MEMORY_BUDGET_GIB``, default 2 GiB).

    Returns
    -------
    float
        The budget, bytes.
    """
    return _env_number("QCAR_MEMORY_BUDGET_GIB", 2.0) * GIB


def step_budget(reference: bool = False) -> float:
    """Scenario-steps allowed per call (``$QCAR_STEP_BUDGET`` 2e8, reference solver 2e6).

    Parameters
    ----------
    reference : bool
        The reference solver's budget (``$QCAR_REFERENCE_STEP_BUDGET``, default 2e6) instead.

    Returns
    -------
    float
        Scenario-steps allowed (steps times scenarios), -.
    """
    if reference:
        return _env_number("QCAR_REFERENCE_STEP_BUDGET", 2e6)
    return _env_number("QCAR_STEP_BUDGET", 2e8)


def check_work(name: str, value, work_per_unit: float, what: str, span: str = "") -> None:
    """Refuse a size-like parameter ``name`` whose work (``value x work_per_unit`` scenario-steps) is over budget.

    Parameters
    ----------
    name : str
        The parameter (e.g. ``"mc_samples"``).
    value : int
        Its value.
    work_per_unit : float
        Scenario-steps per unit of ``value`` (e.g. steps per Monte Carlo run).
    what : str
        What the work is, for the message.
    span : str, optional
        The parameters that set ``work_per_unit`` (e.g. ``"road_duration = 1e9 s, dt = 0.001 s"``): named
        instead of ``name`` when a single unit is over the budget.

    Raises
    ------
    BudgetExceeded
        With the size, the budget and the largest value that fits.
    """
    limit = step_budget()
    work = float(value) * float(work_per_unit)
    if work > limit:
        most = int(limit // float(work_per_unit))
        if most < 1 and span:  # one unit alone is over: the span is to blame, not the count ("<= 0")
            raise BudgetExceeded(
                f"{span}: {what} would take {work_per_unit:.3g} scenario-steps for one unit of {name} alone, over "
                f"the step budget of {limit:.3g} (QCAR_STEP_BUDGET); refused before any simulation. Expected a "
                "shorter span or a larger step, or a larger QCAR_STEP_BUDGET")
        raise BudgetExceeded(
            f"{name} = {value!r}: {what} would take about {work:.3g} scenario-steps ({work_per_unit:.3g} per unit of "
            f"{name}), over the step budget of {limit:.3g} (QCAR_STEP_BUDGET); refused before any simulation. "
            f"Expected {name} <= {most}, or a larger QCAR_STEP_BUDGET")


def check_search(starts: int, maxfev: int, work_per_eval: float, what: str) -> None:
    """Refuse a search of ``starts x maxfev`` cost evaluations of ``work_per_eval`` scenario-steps over budget.

    Parameters
    ----------
    starts, maxfev : int
        Nelder-Mead starts and cost evaluations per start.
    work_per_eval : float
        Scenario-steps of one cost evaluation (roads x steps).
    what : str
        What the search is, for the message.

    Raises
    ------
    BudgetExceeded
        Naming both parameters, the work, the budget and the largest ``starts x maxfev`` that fits.
    """
    limit = step_budget()
    evals = float(starts) * float(maxfev)
    work = evals * float(work_per_eval)
    if work > limit:
        most = int(limit // float(work_per_eval))
        raise BudgetExceeded(
            f"starts = {starts!r}, maxfev = {maxfev!r}: {what} would make {evals:.3g} cost evaluations of "
            f"{work_per_eval:.3g} scenario-steps each, about {work:.3g}, over the step budget of {limit:.3g} "
            f"(QCAR_STEP_BUDGET); refused before any simulation. Expected starts x maxfev <= {most}, or a larger "
            "QCAR_STEP_BUDGET")


#: A1's tuning runs three Nelder-Mead searches (LQR, PISMC, PISMC with the tuned K), each of
#: ``starts`` starts of at most ``maxfev`` cost evaluations on the five tuning roads
_A1_SEARCHES, _A1_ROADS = 3, 5
#: what each run's rates sample per step (start and middle; the end is the next start)
_RATE_SAMPLES_PER_STEP = 2


def notebook_problems(stem: str, values: dict, a1_span: tuple | None = None) -> list:
    """The size-like parameters of notebook ``stem`` over the budget: a list of ``(name, message)``.

    ``values`` holds every parameter (parsed). Estimates, from the notebook's own loops:
    A2 ``mc_samples`` (one batch of ``mc_samples`` runs of ``t_end / dt`` steps per controller),
    ``road_components`` (each ISO road's rate: components x samples) and the lengths of
    ``classes``, ``psd_seeds`` and ``force_limits``; 02 the length of ``sweep_deltas``; A1
    ``starts`` and ``maxfev`` (``3 x starts x maxfev`` evaluations on 5 roads of ``t_end / dt``
    steps). Each is the work of one loop of the notebook; the simulator still checks every
    call (:func:`check`).

    Parameters
    ----------
    stem : str
        Notebook name (e.g. ``"A2_robustness"``); others have no size-like parameter here.
    values : dict
        Every parameter of the notebook, parsed (:func:`qcar_lib.pipeline.notebook_params.coerce_all`).
    a1_span : tuple of float, optional
        ``(t_end, dt)`` of A1's tuning cost, s (:class:`qcar_lib.studies.tuning.CostSpec`); without it
        A1's ``starts`` and ``maxfev`` are not checked here.

    Returns
    -------
    list of (str, str)
        The parameter and the refusal (the :class:`BudgetExceeded` message), empty if all fit.
    """
    from ..model.options import OPTIONS

    out = []

    def steps(t_end, dt):
        n = _steps(t_end, dt)
        return None if n is None else n + 1

    def attempt(name, value, per_unit, what, span=""):
        try:
            check_work(name, value, per_unit, what, span)
        except BudgetExceeded as exc:
            out.append((name, str(exc)))

    t_end, dt = values.get("t_end", OPTIONS["t_end"][1]), values.get("dt", OPTIONS["dt"][1])
    problem = run_problem(t_end, dt)  # one run of the notebook's span, before any loop over it
    if problem and ("t_end" in values or "dt" in values):
        return [("t_end", problem)]
    if stem == "A2_robustness":
        n = steps(values.get("t_end", OPTIONS["t_end"][1]), values.get("dt", OPTIONS["dt"][1]))
        if n and isinstance(values.get("mc_samples"), int):
            attempt("mc_samples", values["mc_samples"], n, "one Monte Carlo batch (per controller)")
        m = steps(values.get("road_duration"), values.get("dt", OPTIONS["dt"][1]))
        comp = values.get("road_components")
        classes, seeds = values.get("classes"), values.get("psd_seeds")
        if m and isinstance(comp, int):
            attempt("road_components", comp, m * _RATE_SAMPLES_PER_STEP,
                    f"each ISO road's rate over road_duration = {values.get('road_duration')!r} s",
                    span=f"road_duration = {values.get('road_duration')!r} s with dt = {values.get('dt', OPTIONS['dt'][1])!r} s")
        if m and isinstance(comp, int) and not out:  # the counts of roads, once one road fits
            if isinstance(classes, list) and classes:  # one batch of every class's road per controller
                attempt("len(classes)", len(classes), m * (1 + _RATE_SAMPLES_PER_STEP * comp),
                        "the ride-comfort batch (one road per class)")
            if isinstance(seeds, list) and seeds:  # the PSD check: a road per seed, per class
                attempt("len(psd_seeds)", len(seeds), m * comp, "the PSD check (one road per seed)")
        if n and isinstance(values.get("force_limits"), list):
            attempt("len(force_limits)", len(values["force_limits"]), 2 * n, "the force-limit study (2 controllers)")
    elif stem == "02_pismc":
        n = steps(values.get("t_end", OPTIONS["t_end"][1]), values.get("dt", OPTIONS["dt"][1]))
        if n and isinstance(values.get("sweep_deltas"), list):
            attempt("len(sweep_deltas)", len(values["sweep_deltas"]), n, "the boundary-layer sweep (a run per delta)")
    elif stem == "A1_tuning":
        # the tuning cost's span (t_end, dt) in s: qcar_lib.studies.tuning.CostSpec, passed in by the
        # caller (pipeline.notebook_params) so that this layer imports no study
        n = steps(*a1_span) if a1_span is not None else 0
        s, f = values.get("starts"), values.get("maxfev")
        if n and isinstance(s, int) and isinstance(f, int):
            try:
                check_search(s, f, _A1_SEARCHES * _A1_ROADS * n, f"the tuning ({_A1_SEARCHES} searches on "
                             f"{_A1_ROADS} roads)")
            except BudgetExceeded as exc:
                out.append(("starts", str(exc)))
    if not out:  # the step a thin boundary layer forces (simulate's resolving_step), before any kernel runs
        for rho_name, delta_name, scenarios in _LAYERS.get(stem, ()):
            rho, given = values.get(rho_name), values.get(delta_name)
            deltas = given if isinstance(given, list) else [given]
            if not (isinstance(rho, float) and deltas and all(isinstance(d, float) for d in deltas)):
                continue
            n_b = len(deltas) if scenarios == "each" else 1
            shown = f"min({delta_name})" if isinstance(given, list) else delta_name
            problem = run_problem(t_end, dt, n_b, layer=(rho_name, rho, shown, min(deltas)))
            if problem:
                out.append((rho_name, problem))
    return out


#: the largest loop a notebook simulates: PISMC through the observer (5 plant states, the integral
#: of sigma, 5 observer states; :func:`qcar_lib.sim.design.loop_for`)
NOTEBOOK_LOOP_STATES = 11
#: the boundary layers each notebook runs: (rho's name, delta's name, "one" run or a batch of "each" delta)
_LAYERS = {"02_pismc": (("rho", "delta", "one"), ("sweep_rho", "sweep_deltas", "each")),
           "04_simulations": (("rho", "delta", "one"),), "E1_explorer": (("rho", "delta", "one"),)}


def run_problem(t_end, dt, n_scenarios: int = 1, layer=None):
    """None if one stored run of ``t_end / dt`` steps fits the budgets; else why not, naming the parameters.

    With ``layer = (rho_name, rho, delta_name, delta)`` the step is the one the simulator takes
    (:func:`qcar_lib.sim.integrator.resolving_step`: ``dt`` divided until it is at most the boundary
    layer's time constant ``delta / |rho|``), so a thin layer (``rho = 1e300``, ``delta = 1e-12``) is
    refused here, before any kernel starts, rather than by the simulator's own check.

    Parameters
    ----------
    t_end, dt : float
        Span and requested step, s.
    n_scenarios : int
        Scenarios run at once (a batch), -.
    layer : tuple, optional
        ``(rho_name, rho, delta_name, delta)``: the sliding gain and the boundary layer, with the names
        the message gives them.

    Returns
    -------
    str or None
        The refusal, naming the parameters, their values, the budget and what would fit.
    """
    n = _steps(t_end, dt)
    if n is None:
        return None  # the parameter rules name a bad t_end or dt
    t_end, dt = float(t_end), float(dt)
    step = dt
    if layer is not None:
        rho_name, rho, delta_name, delta = layer
        if not (math.isfinite(rho) and math.isfinite(delta) and rho != 0 and delta > 0):
            return None
        tc = delta / abs(rho)
        if tc < dt:  # resolving_step's rule
            step = dt / max(1, math.ceil(dt / tc - 1e-12)) if math.isfinite(dt / tc) else tc
    m = t_end / step + 1
    limit, mem = step_budget(), memory_budget()
    nbytes = 8.0 * m * (1 + n_scenarios * (NOTEBOOK_LOOP_STATES + 16))  # check()'s estimate, stored
    if m * n_scenarios > limit:
        reason = f"step budget of {limit:.3g} scenario-steps (QCAR_STEP_BUDGET)"
    elif nbytes > mem:
        reason = (f"memory budget of {mem / GIB:.3g} GiB (QCAR_MEMORY_BUDGET_GIB): its trajectories need about "
                  f"{nbytes / GIB:.3g} GiB")
    else:
        return None
    most = max(min(limit / n_scenarios, mem / (8.0 * (1 + n_scenarios * (NOTEBOOK_LOOP_STATES + 16)))) - 1, 1.0)
    batch = f" of {n_scenarios} scenarios" if n_scenarios > 1 else ""
    if layer is None:
        return (f"t_end = {t_end!r} s with dt = {dt!r} s: one run{batch} of {m:.3g} steps is over the {reason}; "
                f"refused before any simulation. Expected t_end <= {most * dt:.6g} s (at this dt), a larger dt, "
                "or a larger QCAR_STEP_BUDGET / QCAR_MEMORY_BUDGET_GIB")
    return (f"{rho_name} = {rho!r}, {delta_name} = {delta!r}: the boundary layer's time constant "
            f"{delta_name}/|{rho_name}| = {tc:.3g} s refines the step dt = {dt!r} s to {step:.3g} s (the simulator "
            f"resolves the layer), so one run{batch} over t_end = {t_end!r} s takes {m:.3g} steps, over the "
            f"{reason}; refused before any simulation. Expected |{rho_name}| / {delta_name} <= {most / t_end:.3g} "
            f"1/s (e.g. |{rho_name}| <= {most / t_end * delta:.3g} with {delta_name} = {delta!r}), or a larger "
            "QCAR_STEP_BUDGET / QCAR_MEMORY_BUDGET_GIB")


def check(n_steps: float, n_states: int, n_scenarios: int, stored: bool = True, what: str = "simulation",
          reference: bool = False) -> None:
    """Raise :class:`BudgetExceeded` if the run is larger than the budgets; the message has size and limit.

    Parameters
    ----------
    n_steps : float
        Time steps of the run, -.
    n_states : int
        Loop states per scenario, -.
    n_scenarios : int
        Scenarios simulated at once, -.
    stored : bool
        Whether the trajectories are kept (memory grows with steps x scenarios x states).
    what : str
        The entry point's name, for the message.
    reference : bool
        Use the reference solver's step budget.

    Raises
    ------
    BudgetExceeded
        Over the step or the memory budget; the message names the size and the limit.

    Examples
    --------
    >>> check(1e3, 6, 10)                     # well within the budgets: returns None
    >>> check(1e9, 6, 10)                     # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    qcar_lib.sim.budget.BudgetExceeded: simulation: 1e+09 steps x 10 scenario(s) = 1e+10 scenario-steps exceeds ...
    """
    work = float(n_steps) * float(n_scenarios)
    if not (math.isfinite(work) and work >= 0):  # nan compared False with the budget: it passed
        raise BudgetExceeded(f"{what}: {n_steps!r} steps x {n_scenarios!r} scenario(s) is not a finite size; expected "
                             "finite, non-negative counts (a t_end or dt that is not finite, or an overflow)")
    limit = step_budget(reference)
    if work > limit:
        raise BudgetExceeded(
            f"{what}: {n_steps:.3g} steps x {n_scenarios} scenario(s) = {work:.3g} scenario-steps exceeds the "
            f"step budget of {limit:.3g} (QCAR_STEP_BUDGET{'_REFERENCE' if reference else ''}); refused before "
            "starting. Expected a shorter t_end, a larger dt, or a boundary layer delta/|rho| that is not "
            "tiny (it sets the step)")
    nbytes = 8.0 * float(n_steps) * (1 + (float(n_scenarios) * (n_states + 16) if stored else 0))
    mem = memory_budget()
    if nbytes > mem:
        raise BudgetExceeded(
            f"{what}: {n_steps:.3g} steps x {n_states} states x {n_scenarios} scenario(s) needs about "
            f"{nbytes / GIB:.3g} GiB, over the memory budget of {mem / GIB:.3g} GiB (QCAR_MEMORY_BUDGET_GIB); "
            "refused before starting. Expected fewer steps or scenarios, or metrics_only=True")


def _steps(t_end, dt):
    try:
        t_end, dt = float(t_end), float(dt)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(t_end) and math.isfinite(dt) and t_end > 0 and dt > 0):
        return None  # the simulator's own checks name the parameter
    return t_end / dt


def preflight_batch(loops, roads, t_end, dt, z0=None, metrics_only=False, divergence_bound=DIVERGENCE_BOUND,
                    what="simulate_batch") -> None:
    """Checks :func:`qcar_lib.sim.simulate.simulate_batch` runs first: roads, z0, divergence bound, budget.

    Parameters
    ----------
    loops : Loop or sequence of Loop
        As :func:`qcar_lib.sim.simulate.simulate_batch`.
    roads : RoadProfile or sequence of RoadProfile
        As :func:`qcar_lib.sim.simulate.simulate_batch`.
    t_end, dt : float
        Span and step, s.
    z0 : array_like, shape (nz,) or (n, nz), optional
        Initial loop state.
    metrics_only : bool
        Whether only metrics are kept.
    divergence_bound : float
        Bound on the plant states (m, m/s), > 0.
    what : str
        The public entry point's name, for the messages.

    Raises
    ------
    ValueError, TypeError
        A bad road, ``z0``, ``metrics_only``, ``divergence_bound`` or a step that does not fit the road.
    BudgetExceeded
        A run over the budgets (:func:`check`).
    """
    from .loop import Loop

    loops = [loops] if isinstance(loops, Loop) else list(loops) if isinstance(loops, (list, tuple)) else loops
    roads_l = list(roads) if isinstance(roads, (list, tuple)) else [roads]
    name = "road" if what == "simulate" else "roads"  # the parameter's name in the public entry point
    if not roads_l:
        raise ValueError(f"{name} must be a RoadProfile or a non-empty list or tuple of them; got {short(roads)}")
    for rd in roads_l:
        if not callable(getattr(rd, "rate", None)):
            raise TypeError(f"{name} must be a RoadProfile (e.g. qcar_lib.model.road.rp1()) or a list or tuple of them; "
                            f"got {short(rd)}")
    if not isinstance(metrics_only, (bool, np.bool_)):
        raise TypeError(f"metrics_only must be True or False; got {short(metrics_only)}")
    try:
        bound = float(divergence_bound)
    except (TypeError, ValueError):
        bound = math.nan
    if isinstance(divergence_bound, bool) or not math.isfinite(bound) or bound <= 0:
        raise ValueError(f"divergence_bound must be a finite positive number (m, m/s); got {short(divergence_bound)}")
    if not isinstance(loops, list) or not loops or not all(isinstance(lp, Loop) for lp in loops):
        return  # simulate_batch names the problem
    nz = loops[0].nz
    nb = max(len(loops), len(roads_l))
    if z0 is not None:
        try:
            z = np.asarray(z0, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"z0 must be a numeric array of shape ({nz},) or (n, {nz}); got {short(z0)}") from None
        if z.ndim not in (1, 2) or z.shape[-1] != nz:
            raise ValueError(f"z0 must have shape ({nz},) or (n, {nz}) (the loop state); got shape {z.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError("z0 must be finite")
        if z.ndim == 2:
            nb = max(nb, z.shape[0])
    n = _steps(t_end, dt)
    if n is not None:
        warn_road_outside_span(roads_l, float(t_end), name)
        edges = sorted({e for rd in roads_l for e in getattr(rd, "edges", ())})
        finest = min((rd.resolution for rd in roads_l if getattr(rd, "resolution", None)), default=None)
        # the step the run will take: refined to resolve the thinnest boundary layer (simulate's rule)
        from .integrator import resolving_step

        def fits(step):
            m = _steps(t_end, min(resolving_step(lp, float(step)) for lp in loops))
            try:
                check((m or 0) + 1, nz, nb, stored=not metrics_only, what=what)
            except BudgetExceeded:
                return False
            return True

        problem = road_step_problem(dt, float(t_end), edges, finest, fits)
        if problem:
            raise ValueError(f"dt = {float(dt)!r} s: expected {problem}")

        n = _steps(t_end, min(resolving_step(lp, float(dt)) for lp in loops)) or n
        check(n + 1, nz, nb, stored=not metrics_only, what=what)


def preflight_reference(controller, road, t_end, dt, n_states: int) -> None:
    """Checks :func:`qcar_lib.sim.simulate.simulate_reference` runs first: the road and the step budget.

    Parameters
    ----------
    controller : object
        The controller (its ``rho`` and ``delta``, if any, set the explicit solver's steps).
    road : RoadProfile
        The road.
    t_end, dt : float
        Span and output step, s.
    n_states : int
        States of the reference model, -.

    Raises
    ------
    TypeError
        ``road`` is not a road profile.
    BudgetExceeded
        A run over the reference solver's budgets.
    """
    if not callable(getattr(road, "rate", None)):
        raise TypeError(f"road must be a RoadProfile (e.g. qcar_lib.model.road.rp1()); got {short(road)}")
    n = _steps(t_end, dt)
    if n is None:
        return
    steps = n + 1
    rho, delta = getattr(controller, "rho", None), getattr(controller, "delta", None)
    try:
        tc = float(delta) / abs(float(rho))
        if tc > 0 and math.isfinite(tc):
            steps = max(steps, float(t_end) / tc)  # an explicit solver resolves the boundary layer
    except (TypeError, ValueError, ZeroDivisionError):
        pass
    check(steps, n_states, 1, stored=True, what="simulate_reference", reference=True)


def _on_grid(x, dt):
    return abs(round(x / dt) * dt - x) <= 1e-9 * max(1.0, abs(x))


def _ok(dt, t_end, edges, resolution):
    if not _on_grid(t_end, dt):
        return False
    if any(0 < e < t_end and not _on_grid(e, dt) for e in edges):
        return False
    return resolution is None or dt <= resolution / STEPS_PER_BUMP * (1 + 1e-9)


def suggest_step(dt, t_end, edges=(), resolution=None, fits=None):
    """A step that passes :func:`road_step_problem`: the largest ``dt / k`` (k <= 1000), else the
    largest round step (1, 2, 2.5 or 5 times a power of ten) below ``dt``; None if none fits.

    ``fits(step)``, if given, must also hold (the run's budget at that step): a suggestion the
    budget would refuse is no suggestion.

    Parameters
    ----------
    dt : float
        The requested step, s (> 0).
    t_end : float
        Span, s.
    edges : sequence of float
        Road edges that must be grid points, s.
    resolution : float, optional
        Shortest time scale of the road, s (at least :data:`STEPS_PER_BUMP` steps across it).
    fits : callable, optional
        ``fits(step) -> bool``: the run's budget at a candidate step.

    Returns
    -------
    float or None
        A step that fits, s; None if none does.

    Examples
    --------
    >>> suggest_step(0.003, 1.0, edges=(0.25,))   # 0.003 s does not divide 1 s: 2.5 ms is the largest that does
    0.0025
    """
    dt = float(dt)
    first = next((dt / k for k in range(1, 1001) if _ok(dt / k, t_end, edges, resolution)), None)
    rounds = [float(f"{m}e{e}") for e in range(math.floor(math.log10(dt)) + 1, -10, -1) for m in (5.0, 2.5, 2.0, 1.0)]
    cands = sorted({c for c in [first, *rounds] if c is not None and c <= dt and _ok(c, t_end, edges, resolution)},
                   reverse=True)
    if not cands:
        return None
    # the largest step; if the budget refuses it, it refuses every smaller one (they only cost more)
    return cands[0] if fits is None or fits(cands[0]) else None


def _edges_text(edges, t_end, dt):
    off = [e for e in edges if 0 < e < t_end and not _on_grid(e, dt)]
    listed = list(edges)
    if len(listed) <= 8:
        return f"every road edge {listed!r} s on the grid"
    return (f"every road edge on the grid ({len(off)} of the road's {len(listed)} edges are not, the first at "
            f"{off[0]!r} s)")


def road_step_problem(dt, t_end, edges=(), resolution=None, fits=None):
    """None if ``dt`` fits the road; else what is expected, with a step that passes the same rule.

    Parameters
    ----------
    dt : float
        The requested step, s.
    t_end : float
        Span, s.
    edges : sequence of float
        Road edges that must be grid points, s.
    resolution : float, optional
        Shortest time scale of the road, s.
    fits : callable, optional
        ``fits(step) -> bool``: the budget at a candidate step (see :func:`suggest_step`); when no
        step passes both, the message says so instead of suggesting one the budget would refuse.

    Returns
    -------
    str or None
        None if ``dt`` fits; else "a step with ..." naming what is expected and a step that fits.
    """
    given = dt
    dt = float(dt)
    if _ok(dt, t_end, edges, resolution):
        return None
    s = suggest_step(dt, t_end, edges, resolution, fits)
    if s is not None and s == dt:
        s = None
    if s is not None:
        hint = f" (e.g. dt = {s!r} s)"
    elif fits is not None and suggest_step(dt, t_end, edges, resolution) is not None:
        hint = (" (a step that fits the road, e.g. dt = "
                f"{suggest_step(dt, t_end, edges, resolution)!r} s, is over the memory or step budget: expected "
                "metrics_only=True, fewer scenarios, a shorter t_end, or a road with fewer edges)")
    else:
        hint = ""
    parts = []
    if not _on_grid(t_end, dt):
        parts.append(f"a whole number of steps in t_end = {t_end!r} s")
    if any(0 < e < t_end and not _on_grid(e, dt) for e in edges):
        parts.append(_edges_text(edges, t_end, dt))
    if resolution is not None and dt > resolution / STEPS_PER_BUMP * (1 + 1e-9):
        parts.append(f"at least {STEPS_PER_BUMP} steps across the shortest bump ({resolution!r} s), "
                     f"i.e. dt <= {resolution / STEPS_PER_BUMP!r} s")
    note = ""
    if type(given) is not float and isinstance(given, (np.floating, float)) and repr(dt) != repr(given):
        note = (f" (dt is a {type(given).__name__}: {given!r} is {dt!r} s as a float64, which is off the grid; "
                "give dt as a Python float)")
    return "a step with " + " and ".join(parts) + hint + note
