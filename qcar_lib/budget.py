"""Refuse up front what cannot finish: a budget on memory and on steps, checked before any simulation.

A run of ``n_t = t_end / dt`` steps of ``n_z`` loop states over ``n_b`` scenarios keeps
about ``8 (n_t + n_t n_b (n_z + 16))`` bytes when it stores its trajectories (states plus
the output signals; ``metrics_only`` keeps O(n_b)), and takes ``n_t n_b`` scenario-steps
of work. Either above its budget raises :class:`BudgetExceeded` with the size and the
limit, before anything is allocated. Thin boundary layers (rho = -1e9, delta = 1e-9) reach
the budget through the refined step of :func:`qcar_lib.simulate.resolving_step`; the
reference solver (``solve_ivp``) is bounded by ``t_end`` over the boundary layer's time
constant delta/|rho| as well.

Budgets (override with the environment variables):

- ``QCAR_MEMORY_BUDGET_GIB``: 2 GiB of trajectory memory per simulation call;
- ``QCAR_STEP_BUDGET``: 2e8 scenario-steps per call (the compiled core does about
  1e7-1e8 per second, so 2e8 is tens of seconds);
- ``QCAR_REFERENCE_STEP_BUDGET``: 2e6 steps of the reference solver (Python right-hand side).

Also here: the check that a step ``dt`` puts every road edge on the grid *and* takes 20
steps across the shortest bump, with a suggestion that passes both rules.
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["BudgetExceeded", "memory_budget", "step_budget", "check", "preflight_batch",
           "preflight_reference", "road_step_problem", "suggest_step"]

GIB = 1024 ** 3
STEPS_PER_BUMP = 20


class BudgetExceeded(ValueError):
    """A simulation would exceed the memory or step budget; refused before it starts."""


def memory_budget() -> float:
    """Bytes allowed for one simulation's trajectories (``$QCAR_MEMORY_BUDGET_GIB``, default 2 GiB).

    Raises ValueError naming the variable when it is not a finite number > 0 (NaN turned the
    budget off silently: every comparison with it is false).
    """
    text = os.environ.get("QCAR_MEMORY_BUDGET_GIB", "2")
    try:
        gib = float(text)
    except ValueError:
        gib = math.nan
    if math.isnan(gib) or gib <= 0:
        raise ValueError(f"QCAR_MEMORY_BUDGET_GIB = {text!r:.200}: expected a number of GiB > 0 "
                         "(default 2; inf: no memory budget), e.g. QCAR_MEMORY_BUDGET_GIB=4")
    return gib * GIB


def step_budget(reference: bool = False) -> float:
    """Scenario-steps allowed per call (``$QCAR_STEP_BUDGET`` 2e8, reference solver 2e6)."""
    if reference:
        return float(os.environ.get("QCAR_REFERENCE_STEP_BUDGET", "2e6"))
    return float(os.environ.get("QCAR_STEP_BUDGET", "2e8"))


def check(n_steps: float, n_states: int, n_scenarios: int, stored: bool = True, what: str = "simulation",
          reference: bool = False) -> None:
    """Raise :class:`BudgetExceeded` if the run is larger than the budgets; the message has size and limit."""
    work = float(n_steps) * float(n_scenarios)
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


def preflight_batch(loops, roads, t_end, dt, z0=None, metrics_only=False, divergence_bound=10.0,
                    what="simulate_batch") -> None:
    """Checks :func:`qcar_lib.simulate.simulate_batch` runs first: roads, z0, divergence bound, budget."""
    from .loop import Loop

    loops = [loops] if isinstance(loops, Loop) else list(loops) if isinstance(loops, (list, tuple)) else loops
    roads_l = list(roads) if isinstance(roads, (list, tuple)) else [roads]
    name = "road" if what == "simulate" else "roads"  # the parameter's name in the public entry point
    if not roads_l:
        raise ValueError(f"{name} must be a RoadProfile or a non-empty list or tuple of them; got {roads!r}")
    for rd in roads_l:
        if not callable(getattr(rd, "rate", None)):
            raise TypeError(f"{name} must be a RoadProfile (e.g. qcar_lib.road.rp1()) or a list or tuple of them; "
                            f"got {rd!r}")
    if not isinstance(metrics_only, (bool, np.bool_)):
        raise TypeError(f"metrics_only must be True or False; got {metrics_only!r}")
    try:
        bound = float(divergence_bound)
    except (TypeError, ValueError):
        bound = math.nan
    if isinstance(divergence_bound, bool) or not math.isfinite(bound) or bound <= 0:
        raise ValueError(f"divergence_bound must be a finite positive number (m, m/s); got {divergence_bound!r}")
    if not isinstance(loops, list) or not loops or not all(isinstance(lp, Loop) for lp in loops):
        return  # simulate_batch names the problem
    nz = loops[0].nz
    nb = max(len(loops), len(roads_l))
    if z0 is not None:
        try:
            z = np.asarray(z0, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"z0 must be a numeric array of shape ({nz},) or (n, {nz}); got {z0!r}") from None
        if z.ndim not in (1, 2) or z.shape[-1] != nz:
            raise ValueError(f"z0 must have shape ({nz},) or (n, {nz}) (the loop state); got shape {z.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError("z0 must be finite")
        if z.ndim == 2:
            nb = max(nb, z.shape[0])
    n = _steps(t_end, dt)
    if n is not None:
        edges = sorted({e for rd in roads_l for e in getattr(rd, "edges", ())})
        finest = min((rd.resolution for rd in roads_l if getattr(rd, "resolution", None)), default=None)
        problem = road_step_problem(float(dt), float(t_end), edges, finest)
        if problem:
            raise ValueError(f"dt = {dt!r} s: expected {problem}")
        # the step the run will take: refined to resolve the thinnest boundary layer (simulate's rule)
        from .integrator import resolving_step

        n = _steps(t_end, min(resolving_step(lp, float(dt)) for lp in loops)) or n
        check(n + 1, nz, nb, stored=not metrics_only, what=what)


def preflight_reference(controller, road, t_end, dt, n_states: int) -> None:
    """Checks :func:`qcar_lib.simulate.simulate_reference` runs first: the road and the step budget."""
    if not callable(getattr(road, "rate", None)):
        raise TypeError(f"road must be a RoadProfile (e.g. qcar_lib.road.rp1()); got {road!r}")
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


def suggest_step(dt, t_end, edges=(), resolution=None):
    """A step that passes :func:`road_step_problem`: the largest ``dt / k`` (k <= 1000), else the
    largest round step (1, 2, 2.5 or 5 times a power of ten) below ``dt``; None if none fits."""
    for k in range(1, 1001):
        cand = dt / k
        if _ok(cand, t_end, edges, resolution):
            return cand
    for e in range(math.floor(math.log10(dt)) + 1, -10, -1):
        for m in (5.0, 2.5, 2.0, 1.0):
            cand = float(f"{m}e{e}")
            if cand <= dt and _ok(cand, t_end, edges, resolution):
                return cand
    return None


def road_step_problem(dt, t_end, edges=(), resolution=None):
    """None if ``dt`` fits the road; else what is expected, with a step that passes the same rule."""
    if _ok(dt, t_end, edges, resolution):
        return None
    s = suggest_step(dt, t_end, edges, resolution)
    hint = f" (e.g. dt = {s!r} s)" if s else ""
    parts = []
    if not _on_grid(t_end, dt):
        parts.append(f"a whole number of steps in t_end = {t_end!r} s")
    if any(0 < e < t_end and not _on_grid(e, dt) for e in edges):
        parts.append(f"every road edge {list(edges)!r} s on the grid")
    if resolution is not None and dt > resolution / STEPS_PER_BUMP * (1 + 1e-9):
        parts.append(f"at least {STEPS_PER_BUMP} steps across the shortest bump ({resolution!r} s), "
                     f"i.e. dt <= {resolution / STEPS_PER_BUMP!r} s")
    return "a step with " + " and ".join(parts) + hint
