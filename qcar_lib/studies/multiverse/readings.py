"""The readings of the multiverse (Appendix A3): its axes, their numbering and order, one reading judged.

Below :mod:`qcar_lib.studies.multiverse.study` (the A3_multiverse notebook's study and its command line):
:func:`axes` lists every axis (each interpretation option with a list of choices, and the
numerical choices of :data:`NUMERIC_LEVELS`); :func:`reading` and :func:`reading_index` number the
readings in the mixed radix of the axes; :func:`reading_order` visits them in a seeded, stratified
order; :func:`evaluate` designs, simulates and judges one reading exactly as Chapter 5 does
(:func:`qcar_lib.studies.chapter5.study.compute`), and :func:`evaluate_chunk` is the task a Dask worker runs:
the fast engine (:func:`evaluate_rows`), which gives every reading exactly :func:`evaluate`'s row
with the runs that readings share simulated once.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..claims import CLAIMS, judge_all
from ...model.quarter_car import CRITERIA, QuarterCarParams
from ...model.options import OPTIONS, Interpretation
from ...model._validate import require_index
from ...sim._memo import LRU

__all__ = ["NUMERIC_LEVELS", "STRATA", "FIXED", "METRIC_SCENARIO", "METRIC_CONTROLLERS", "FAILED", "STATUSES",
           "TASK_FAILED", "OBSERVER_AXES", "DESIGN_FREE", "DESIGN_MEMO_SIZE", "RUN_MEMO_SIZE",
           "SWITCHING_MEMO_SIZE", "RHO_MEMO_SIZE", "axes", "sibling_key",
           "evaluate_rows", "clear_memos", "unbuildable_by_construction", "n_readings", "reading", "reading_index",
           "reading_order", "UNSTABLE_REL_TOL", "loop_eigenvalues", "unstable_loops", "evaluate", "evaluate_values", "evaluate_chunk",
           "failed_rows"]

#: numerical choices swept by the multiverse (the values, in the option's unit), beside the default
NUMERIC_LEVELS: dict[str, tuple] = {
    "observer_pole_scale": (2.0, 4.0, 6.0, 10.0),  # -, the usual 2-6x rule and beyond
    "rp2_second_bump_delay": (0.25, 0.5, 1.0, 2.0),  # s, overlapping to well apart
    "t_end": (3.0, 5.0, 10.0),  # s, before RP2's second bump ends, the default, long settling
}
#: options whose combinations stratify the order (they decide the performance claims)
STRATA = ("k_sign", "disturbance_estimate")
#: options the multiverse does not vary: the integrator's step is a numerical setting, not a reading
FIXED = ("dt",)
#: the controllers and scenario of the key metrics stored per reading
METRIC_SCENARIO = "fig5_1"
METRIC_CONTROLLERS = ("passive", "lqr", "pismc")
#: verdict stored for a reading that could not be built or simulated
FAILED = "failed"
#: status of a row of the task that the cluster lost (a worker died, after the retries): never a result
TASK_FAILED = "task failed"
#: the axes that decide the observer's gain (its sensors, its poles: the scale times the LQR loop's poles,
#: which the three LQR options decide, and the B matrix): a value kept out of the sampled space
#: because its observer cannot be built is tried in every combination of these (tests/test_multiverse.py)
OBSERVER_AXES = ("sensors", "observer_pole_scale", "b_matrix", "lqr_design_model", "gain_source",
                 "lqr_comparison_design")
#: what became of a reading, one per row (column ``status``): judged; a design or simulation that
#: raised; a closed loop with an eigenvalue in the right half-plane (not simulated, not judged); the
#: cluster lost its task. Every fraction of a verdict is over the ``built`` rows only.
STATUSES = ("built", "failed", "unstable", TASK_FAILED)


def unbuildable_by_construction() -> list[dict]:
    """Option values kept out of the sampled space: those :mod:`qcar_lib.model.options` itself marks not buildable.

    An option whose literal choice is one of its choices but not buildable
    (``Option.buildable`` False, with ``literal_note`` saying why) fails in every reading, so
    sampling it would only add rows that cannot be built. Each such value is listed with its
    reason and what it would add to the factorial.

    Returns
    -------
    list of dict
        ``option``, ``value``, ``reason`` (the option's ``literal_note``), ``readings_added``
        (readings the value would add to :func:`n_readings`, the other axes as they are) and
        ``factorial_with`` (the factorial's size with this value put back).

    Examples
    --------
    >>> [(u["option"], u["value"]) for u in unbuildable_by_construction()]
    [('observer_design_model', 'A_star')]
    """
    ax = axes()
    n = n_readings()
    out = []
    for name, value in _excluded():
        kept = len(ax[name])
        added = n // kept  # the other axes' product, once for the value put back
        out.append({"option": name, "value": value, "reason": OPTIONS[name].literal_note,
                    "readings_added": int(added), "factorial_with": int(n + added)})
    return out


def _excluded() -> list[tuple[str, object]]:
    """``(option, value)`` of every choice that cannot be built by construction (options.py's own mark)."""
    out = []
    for name, o in OPTIONS.items():
        if name in FIXED or o.choices is None:
            continue
        if o.literal is not None and o.literal in o.choices and not o.buildable:
            out.append((name, o.literal))
    return out


def axes() -> dict[str, tuple]:
    """Every axis of the multiverse: option name -> its levels, strata first.

    Interpretation options with choices take all of them (from
    :data:`~qcar_lib.model.options.OPTIONS`) but the values that cannot be built by construction
    (:func:`unbuildable_by_construction`); numerical options take :data:`NUMERIC_LEVELS`. The order of the axes fixes the numbering of
    readings (mixed radix, the first axis most significant).

    Examples
    --------
    >>> ax = axes()
    >>> list(ax)[:2]
    ['k_sign', 'disturbance_estimate']
    >>> ax["t_end"]
    (3.0, 5.0, 10.0)
    """
    out: dict[str, tuple] = {}
    excluded = set(_excluded())
    for name in STRATA:
        out[name] = tuple(c for c in OPTIONS[name][0] if (name, c) not in excluded)
    for name, (choices, _, _) in OPTIONS.items():
        if name in out or name in FIXED:
            continue
        if choices is not None:
            out[name] = tuple(c for c in choices if (name, c) not in excluded)
        elif name in NUMERIC_LEVELS:
            out[name] = tuple(float(v) for v in NUMERIC_LEVELS[name])
    return out


def n_readings() -> int:
    """The size of the full factorial (the product of the axes' level counts)."""
    return math.prod(len(v) for v in axes().values())


def reading(index: int) -> dict:
    """The reading numbered ``index`` (mixed radix over :func:`axes`): option -> value.

    Examples
    --------
    >>> r = reading(0)
    >>> r["k_sign"] == axes()["k_sign"][0]
    True
    """
    return _reading_on(index, axes())


def _reading_on(index: int, ax: dict) -> dict:
    """:func:`reading` on the axes given (the engine computes them once per chunk)."""
    index = require_index("index", index, math.prod(len(v) for v in ax.values()))
    out = {}
    for name, levels in reversed(list(ax.items())):
        index, k = divmod(index, len(levels))
        out[name] = levels[k]
    return {name: out[name] for name in ax}


def reading_index(values: dict) -> int:
    """Inverse of :func:`reading`: the number of the reading with these option values."""
    ax = axes()
    missing = [k for k in ax if k not in values]
    if missing:
        raise ValueError(f"reading needs a value for every axis; missing {missing}")
    index = 0
    for name, levels in ax.items():
        if values[name] not in levels:
            raise ValueError(f"{name} must be one of {list(levels)}; got {values[name]!r}")
        index = index * len(levels) + levels.index(values[name])
    return index


def reading_order(seed: int = 2005) -> np.ndarray:
    """Every reading number once, in the seeded, stratified order (see :mod:`qcar_lib.studies.multiverse.study`).

    Parameters
    ----------
    seed : int
        Seed of the permutations (``numpy.random.default_rng``), >= 0.

    Returns
    -------
    numpy.ndarray of int64, shape (n_readings(),)
        ``order[k]`` is the reading visited at position ``k``.

    Examples
    --------
    >>> o = reading_order(1)
    >>> len(o) == n_readings() and len(set(o[:1000].tolist())) == 1000
    True
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer; got {seed!r}")
    ax = axes()
    n_strata = math.prod(len(ax[s]) for s in STRATA)
    per = n_readings() // n_strata  # the strata axes are the most significant digits
    rng = np.random.default_rng(int(seed))
    perms = np.stack([rng.permutation(per) for _ in range(n_strata)])  # (strata, per)
    k = np.arange(n_strata * per, dtype=np.int64)
    stratum = k % n_strata
    return stratum * per + perms[stratum, k // n_strata]


def _metric_columns() -> list[str]:
    return [f"{c}/{k}/{s}" for c in METRIC_CONTROLLERS for k in CRITERIA for s in ("peak", "rms")]


#: a closed-loop eigenvalue is unstable when its real part exceeds this share of the loop's spectral
#: radius (1/s): the plant's road state is an exact integrator (eigenvalue 0, computed to ~1e-13 of the radius)
UNSTABLE_REL_TOL = 1e-9


def loop_eigenvalues(loop) -> np.ndarray:
    """Eigenvalues (1/s) of a closed loop linearised about rest, the road flat.

    A :class:`~qcar_lib.sim.loop.Loop` is ``z' = M z + N r + E phi(sigma)`` with the boundary-layer
    function ``phi(sigma) = sigma / (|sigma| + delta)`` of (3.17), whose slope at ``sigma = 0`` is
    ``1 / delta``; about rest (``z = 0``, ``r = 0``) the loop is ``z' = (M + E Sz^T / delta) z``
    (``M`` alone for a linear loop). By Lyapunov's indirect method, an eigenvalue with a positive
    real part makes rest an unstable equilibrium: every small road sets off a growing mode.

    Parameters
    ----------
    loop : qcar_lib.sim.loop.Loop
        The closed loop.

    Returns
    -------
    numpy.ndarray of complex, shape (loop.nz,)
        The eigenvalues, largest real part first.

    Examples
    --------
    >>> from qcar_lib.sim.design import loop_for, make_design
    >>> ev = loop_eigenvalues(loop_for(make_design(), "lqr"))
    >>> bool(ev[0].real <= 1e-9 * abs(ev).max())          # the default reading's LQR loop is stable
    True
    """
    A = np.array(loop.M, dtype=float)
    if loop.nonlinear:
        A = A + np.outer(loop.E, loop.Sz) / float(loop.delta)
    ev = np.linalg.eigvals(A)
    return ev[np.argsort(-ev.real, kind="stable")]


def unstable_loops(design) -> dict:
    """The judged closed loops of ``design`` (passive, LQR, PISMC, observer in the loop) that are unstable.

    Parameters
    ----------
    design : qcar_lib.sim.design.Design
        From :func:`qcar_lib.sim.design.make_design`.

    Returns
    -------
    dict
        controller -> its eigenvalue (1/s, complex) with the largest real part, for each loop whose
        largest real part exceeds :data:`UNSTABLE_REL_TOL` times its spectral radius
        (:func:`loop_eigenvalues`); empty when every loop is stable.
    """
    from ...sim.design import loop_for

    return _unstable_of({c: loop_for(design, c) for c in METRIC_CONTROLLERS})


def _unstable_of(loops: dict) -> dict:
    """:func:`unstable_loops` for the loops already built (controller -> Loop)."""
    out = {}
    for c in METRIC_CONTROLLERS:
        ev = loop_eigenvalues(loops[c])
        if ev[0].real > UNSTABLE_REL_TOL * max(float(np.abs(ev).max()), 1.0):
            out[c] = complex(ev[0])
    return out


def _unstable_message(bad: dict) -> str:
    parts = [f"loop '{c}' has eigenvalue {ev.real:.4g}{ev.imag:+.4g}j 1/s" for c, ev in bad.items()]
    return ("unstable: " + "; ".join(parts) + " (real part > 0, linearised about rest: "
            "not simulated, not judged)")


def evaluate(index: int, params: dict | None = None, all_claims: bool = False) -> dict:
    """Design, check, simulate and judge one reading; one row (never raises for a reading that fails).

    Parameters
    ----------
    index : int
        Reading number (:func:`reading`).
    params : dict, optional
        Vehicle parameters (``QuarterCarParams`` field -> SI value); default Table 2.1.
    all_claims : bool
        Also run the refined-step cases of C8 and C9 (else those two are "not testable").

    Returns
    -------
    dict
        ``index``, every axis value, ``C1`` ... ``C10`` (a verdict of
        :data:`~qcar_lib.studies.claims.VERDICTS`, or ``"failed"``), the peak and RMS of the
        three criteria for passive, LQR and PISMC on the Fig 5.1 road
        (``"<controller>/<criterion>/<peak|rms>"``, SI; NaN when not built), ``status``
        (one of :data:`STATUSES`) and ``error`` (empty, or why the reading was not judged:
        the exception's type and message, or ``"unstable: ..."`` with the eigenvalue).
    """
    return evaluate_values(reading(index), params, all_claims, index=index)


def evaluate_values(values: dict, params: dict | None = None, all_claims: bool = False, index: int = -1) -> dict:
    """:func:`evaluate` for option values given by name (any :class:`~qcar_lib.model.options.Interpretation` field).

    The loops' stability is decided before any simulation, from their eigenvalues
    (:func:`unstable_loops`): a reading with an unstable loop is recorded ``unstable`` with
    the eigenvalue, not simulated and not judged (a short ``t_end`` would otherwise end
    before the divergence detector fires, and the ledger would judge a diverging run).

    Parameters
    ----------
    values : dict
        Option name -> value (the axes of :func:`axes`, or others, e.g. a value kept out of them).
    params, all_claims
        As :func:`evaluate`.
    index : int
        The number recorded in the row (-1: not a reading of :func:`axes`).

    Returns
    -------
    dict
        The row, as :func:`evaluate`.
    """
    from ..chapter5 import study as chapter5
    from ...sim.design import make_design

    row: dict = {"index": int(index), **values, "all_claims": bool(all_claims)}
    try:
        p = QuarterCarParams(**(params or {}))
        interp = Interpretation(**values)
        bad = unstable_loops(make_design(p, interp))
        if bad:
            _not_judged(row, "unstable", _unstable_message(bad))
            return row
        res = chapter5.compute(p, interp, include_rho=all_claims, include_chattering=all_claims)
        _judged(row, res["claims"], res["inputs"])
    except Exception as exc:  # noqa: BLE001 - a reading that cannot be built is a result, recorded
        _not_judged(row, "failed", f"{type(exc).__name__}: {exc}")
    return row


def _judged(row: dict, claims: dict, inputs: dict) -> None:
    """Fill a built reading's row: each claim's verdict, the key metrics on the Fig 5.1 road, status ``built``."""
    for cid in CLAIMS:
        row[cid] = claims[cid]["verdict"]
    met = inputs["metrics"][METRIC_SCENARIO]
    for col in _metric_columns():
        c, k, s = col.split("/")
        row[col] = float(met[c][k][s])
    row["status"] = "built"
    row["error"] = ""


def _not_judged(row: dict, status: str, message: str) -> None:
    for cid in CLAIMS:
        row[cid] = FAILED
    for col in _metric_columns():
        row[col] = float("nan")
    row["status"] = status
    row["error"] = message[:300]


def evaluate_chunk(indices, params: dict | None = None, all_claims: bool = False) -> list[dict]:
    """The rows of ``indices`` (each exactly :func:`evaluate`'s) with one numba and one BLAS thread: a Dask task.

    The fast engine (:func:`evaluate_rows`) makes each row
    as :func:`evaluate` does, with the runs that readings share simulated once; :func:`evaluate`
    stays the reference (``tests/test_multiverse_engine.py`` compares the two). OpenBLAS is
    set to one thread in this process and left there (a study's LAPACK calls are on matrices of
    at most 11 x 11: a second thread only waits on a busy core; issue 28 measured 3.7x slower).

    Parameters
    ----------
    indices : sequence of int
        Reading numbers (:func:`reading`).
    params, all_claims
        As :func:`evaluate`.

    Returns
    -------
    list of dict
        One row per index, in the order given (:func:`evaluate`).
    """
    from ..explorer import limit_blas_threads

    limit_blas_threads(1)
    try:
        import numba
        saved = numba.get_num_threads()
        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - numba is a dependency
        numba, saved = None, None
    try:
        return evaluate_rows(indices, params, all_claims)
    finally:
        if numba is not None:
            numba.set_num_threads(saved)


def failed_rows(indices, message: str, all_claims: bool) -> list[dict]:
    """Rows for ``indices`` whose task the cluster lost: status ``task failed``, every claim ``failed``,
    NaN metrics, ``message`` as the error."""
    rows = []
    for i in indices:
        row = {"index": int(i), **reading(int(i)), "all_claims": bool(all_claims)}
        _not_judged(row, TASK_FAILED, message)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# The fast engine: many readings in one call, every shared run simulated once (issue 28)
# --------------------------------------------------------------------------------------------
# :func:`evaluate` is the reference: it judges one reading
# through :func:`qcar_lib.studies.chapter5.study.compute`. :func:`evaluate_rows` gives, for every
# reading, exactly that row (same keys, order and values; ``tests/test_multiverse_engine.py``
# compares the two on a fixed sample of the seeded order), by the same calls in the same order,
# with what a reading repeats taken out:
#
# * the design is made once per reading (the reference makes it twice: for the stability check
#   and in ``compute``), and its three judged loops are built once, for the eigenvalues and the runs;
# * the Fig 5.1 road *is* RP1 or RP2 (:func:`qcar_lib.sim.design.thesis_roads`: the same object),
#   so each controller runs RP1 and RP2 in one batch and the Fig 5.1 result is that road's run
#   (the batch kernel's lanes are independent: the same numbers, bit for bit);
# * readings that differ only in choices a loop does not read share its run: the passive and LQR
#   loops do not read ``k_sign`` or ``disturbance_estimate``, so the ten readings of a "sibling
#   group" (the same value of every other axis) run them once. A run is shared only when its
#   inputs are equal bit for bit (every field of the loop, the roads' bumps, ``t_end`` and ``dt``:
#   :func:`_run_key`), so sharing can never change a number; the readings are visited grouped by
#   siblings, and the shared runs of a group are dropped when the group ends (memory stays bounded);
# * the claims are judged without their tolerance margins (``judge_all(..., with_margins=False)``):
#   a row keeps the verdicts only, and the margins never change a verdict.
#
# The observer's pole placement is memoised in qcar_lib.sim.observer (PLACE_MEMO_SIZE, sized to the
# factorial's 768 distinct inputs), the Riccati solutions in qcar_lib.sim.lqr.


def sibling_key(index: int, per: int) -> int:
    """The sibling group of reading ``index``: its number without the strata digits.

    The strata (``k_sign`` x ``disturbance_estimate``) are the most significant digits of a
    reading's number (:func:`qcar_lib.studies.multiverse.readings.axes`), so ``index % per``
    (``per`` = readings per stratum) is the same for readings that differ only there.

    Parameters
    ----------
    index : int
        Reading number.
    per : int
        Readings per stratum (``n_readings() // n_strata``), >= 1.

    Returns
    -------
    int
        The group, in ``[0, per)``.
    """
    return int(index) % int(per)


def _value_key(v):
    if isinstance(v, np.ndarray):
        return ("nd", v.shape, v.dtype.str, v.tobytes())
    if isinstance(v, dict):
        return ("dict",) + tuple((k, _value_key(x)) for k, x in sorted(v.items()))
    if isinstance(v, (list, tuple)):
        return (type(v).__name__,) + tuple(_value_key(x) for x in v)
    return (type(v).__name__, v)


def _road_key(road):
    bumps = getattr(road, "bumps", None)
    if bumps is None:
        return None  # not a bump road: never shared
    return (type(road).__name__, road.name, tuple((float(b.height), float(b.t1), float(b.t2)) for b in bumps))


def _run_key(loop, roads, t_end, dt, loop_key=None):
    """Everything a run reads, exactly: every field of the loop (``loop_key``: :func:`_loop_key` of it, when
    the caller has it), the roads' bumps, the span and step."""
    rk = tuple(_road_key(r) for r in roads)
    if any(k is None for k in rk):
        return None
    return (_loop_key(loop) if loop_key is None else loop_key, rk, float(t_end), float(dt))


#: interpretation options that :func:`qcar_lib.sim.design.make_design` does not read (the roads, the span, and
#: what PISMC takes for f, which only :func:`qcar_lib.sim.design.loop_for` reads): readings that differ only in
#: these share one design (made once, its ``interp`` replaced); every other option is part of the design's key
DESIGN_FREE = ("disturbance_estimate", "fig51_road", "rp2_second_bump_delay", "t_end")
#: designs remembered across chunks in one process (the factorial has 1,536 distinct ones on one car: its
#: 184,320 readings over the 120 combinations of DESIGN_FREE's levels); each entry is a few small matrices
#: and its loops (their steppers are the simulator's own cache)
DESIGN_MEMO_SIZE = 2048
#: simulations remembered (stored runs, a few MB each at most): the engine visits a chunk's readings sorted
#: by their design, then by what the runs read, so a run's readers come one after the other
RUN_MEMO_SIZE = 64

_DESIGNS = LRU(DESIGN_MEMO_SIZE)
_RUNS = LRU(RUN_MEMO_SIZE)


def clear_memos() -> None:
    """Forget the engine's remembered designs, loops and runs (tests; a process that changes the code under it)."""
    global _DESIGNS, _RUNS, _SWITCHING, _RHO
    _DESIGNS = LRU(DESIGN_MEMO_SIZE)
    _RUNS = LRU(RUN_MEMO_SIZE)
    _SWITCHING = LRU(SWITCHING_MEMO_SIZE)
    _RHO = LRU(RHO_MEMO_SIZE)


def _design_key(p: QuarterCarParams, values: dict) -> tuple:
    """What the design reads: the car and every option but :data:`DESIGN_FREE` (as given: an unknown one too)."""
    return (tuple(sorted(p.as_dict().items())),
            tuple(sorted((k, _value_key(v)) for k, v in values.items() if k not in DESIGN_FREE)))


class _Entry:
    """One design's memo: the design (or why it failed), its loops and their stability, by disturbance reading."""

    __slots__ = ("design", "error", "loops", "measured")

    def __init__(self, design=None, error: str = ""):
        self.design, self.error, self.loops, self.measured = design, error, {}, None


def _entry(p: QuarterCarParams, values: dict, interp: Interpretation) -> _Entry:
    """The memo entry of the design of ``interp`` (made on a miss; a design that raises is remembered as its message)."""
    from ...sim.design import make_design

    key = _design_key(p, values)
    hit = _DESIGNS.get(key)
    if hit is None:
        try:
            hit = _Entry(make_design(p, interp))
        except Exception as exc:  # noqa: BLE001 - as the reference records it
            hit = _Entry(error=f"{type(exc).__name__}: {exc}")
        _DESIGNS.put(key, hit)
    return hit


def _loops_of(entry: _Entry, design, dist: str) -> tuple:
    """``(loops, run keys, unstable)`` of a design under one disturbance reading, remembered in its entry.

    The passive and LQR loops do not read ``disturbance_estimate`` (:func:`qcar_lib.sim.design.loop_for`),
    but their keys (:func:`_loop_key`) are of their own fields, so sharing them is decided by the loops
    themselves, as for PISMC's.
    """
    from ...sim.design import loop_for

    hit = entry.loops.get(dist)
    if hit is None:
        loops = {c: loop_for(design, c) for c in METRIC_CONTROLLERS}
        hit = (loops, {c: _loop_key(lp) for c, lp in loops.items()}, _unstable_of(loops))
        entry.loops[dist] = hit
    return hit


def _loop_key(loop):
    """Every field of a loop, exactly (the part of :func:`_run_key` that the loop gives)."""
    return tuple((f.name, _value_key(getattr(loop, f.name))) for f in dataclasses.fields(loop))


def _memo_run(key, make):
    """The run of ``key`` from the run memo, or ``make()`` remembered (``key`` None: never shared)."""
    if key is None:
        return make()
    hit = _RUNS.get(key)
    if hit is None:
        hit = _RUNS.put(key, make())
    return hit


def _run_scenarios(design, roads, loops, lkeys, include_rho: bool) -> dict:
    """:func:`qcar_lib.studies.chapter5.runs.run_scenarios` with the design's loops given and shared runs reused.

    Each controller runs each road alone (the batch kernel's lanes are independent: a road gives the same
    numbers alone as in the reference's batch of three; the divergence bound is the batch's, given), so a
    run is shared by every reading whose loop, road, span and step are the same (:func:`_run_key`); only
    the runs whose signals the claims read are stored (:data:`_TRAJECTORY_CONTROLLERS` on the Fig 5.1 road).
    """
    from ..chapter5.runs import SIGMA0_FACTOR, off_surface_z0
    from ...sim.budget import divergence_bound_for
    from ...sim.controllers import CONTROLLERS
    from ...sim.simulate import resolving_step, simulate, simulate_batch, split
    from ...sim.sim_result import squeeze

    scen = ("fig5_1", "RP1", "RP2")
    t_end, dt = design.interp.t_end, design.interp.dt
    bound = divergence_bound_for([roads[sc] for sc in scen], t_end)
    sims = {sc: {} for sc in scen}
    fig = design.interp.fig51_road.upper()
    for c in CONTROLLERS:
        lp = loops[c]
        for sc in ("RP1", "RP2"):
            key = _run_key(lp, [roads[sc]], t_end, dt, lkeys[c])
            stored = None if key is None else ("stored", c, bound, key)
            if c in _TRAJECTORY_CONTROLLERS and sc == fig:  # the claims read this run's signals
                sims[sc][c] = _memo_run(stored, lambda lp=lp, sc=sc: split(
                    simulate_batch(lp, [roads[sc]], t_end=t_end, dt=dt, divergence_bound=bound))[0])
                continue
            hit = None if stored is None else _RUNS.get(stored)  # a stored run has the metrics too
            sims[sc][c] = hit if hit is not None else _memo_run(
                None if key is None else ("metrics", c, bound, key), lambda lp=lp, sc=sc: squeeze(
                    simulate_batch(lp, [roads[sc]], t_end=t_end, dt=dt, divergence_bound=bound, metrics_only=True)))
        sims["fig5_1"][c] = sims[fig][c]
    delta = design.pismc.delta
    lp = loops["pismc"]
    dt_off = resolving_step(lp, dt)
    z0 = off_surface_z0(lp, SIGMA0_FACTOR * delta)
    key = _run_key(lp, [roads["fig5_1"]], t_end, dt_off, lkeys["pismc"])
    sims["fig5_1_off_surface"] = {"pismc": _memo_run(None if key is None else ("off_surface", _value_key(z0), key),
                                                     lambda: simulate(lp, roads["fig5_1"], t_end=t_end, dt=dt_off,
                                                                      z0=z0, on_divergence="truncate"))}
    if include_rho:
        rkey = _derived_key("rho", design, lkeys["pismc"], roads["fig5_1"])
        sims.update(_memo_run(rkey, lambda: _rho_cases(design, roads["fig5_1"], lkeys["pismc"])))
    return sims


class _RhoRun:
    """What C8's check reads of a rho run off the surface (:func:`qcar_lib.studies.chapter5.runs.claim_inputs`'
    ``rho``): ``t`` (s), ``sigma``, ``truncated`` and ``t_diverged`` (s or None), as the run's
    :class:`~qcar_lib.sim.sim_result.SimResult` has them."""

    __slots__ = ("t", "sigma", "truncated", "t_diverged")

    def __init__(self, t, sigma, truncated, t_diverged):
        self.t, self.sigma, self.truncated, self.t_diverged = t, sigma, truncated, t_diverged


#: C8's rho runs remembered with their span left out of the key (sigma only, a few MB each; :func:`_rho_cases`)
RHO_MEMO_SIZE = 32
_RHO = LRU(RHO_MEMO_SIZE)


def _rho_cases(design, road, pismc_key) -> dict:
    """C8's rho runs off the surface (:func:`qcar_lib.studies.chapter5.runs.rho_runs`), shared across spans.

    The batch kernel's steps before the span's end never read the span (fixed step, the road's rate at each
    grid time, the state before): a run of a longer span that no member left (not truncated) holds, in its
    first samples, the run of a shorter one, bit for bit, when the two grids agree there and the divergence
    bound (the road's amplitude over the span) is the same (tests/test_multiverse_engine.py checks it on
    designs directly). Such a run serves the shorter spans; any other is run for its own span.

    Returns
    -------
    dict
        ``<case>_off_surface`` -> ``{'pismc': _RhoRun}``.
    """
    from ..chapter5.runs import rho_runs
    from ...sim.budget import divergence_bound_for
    from ...sim.integrator import grid

    t_end = float(design.interp.t_end)
    key = _derived_key("rho", design, pismc_key, road)
    key = None if key is None else key[:-2] + (float(divergence_bound_for([road], t_end)), float(design.interp.dt))
    hit = None if key is None else _RHO.get(key)
    if hit is not None and hit[0] >= t_end and not any(r.truncated for r in hit[1].values()):
        dt = hit[2]
        t = grid(t_end, dt, sorted(getattr(road, "edges", ())))
        if t.size <= hit[1][next(iter(hit[1]))].t.size and all(np.array_equal(r.t[:t.size], t) for r in hit[1].values()):
            return {k: {"pismc": _RhoRun(r.t[:t.size], r.sigma[:t.size], False, None)} for k, r in hit[1].items()}
    res = rho_runs(design, road, starts=("off_surface",))
    runs = {k: _RhoRun(d["pismc"].t, d["pismc"].sigma, d["pismc"].truncated, d["pismc"].t_diverged)
            for k, d in res.items()}
    if key is not None and (hit is None or hit[0] < t_end):
        _RHO.put(key, (t_end, runs, float(next(iter(res.values()))["pismc"].dt)))
    return {k: {"pismc": r} for k, r in runs.items()}


#: the controllers whose run on the Fig 5.1 road the claims read beyond its metrics (C4's sigma, C5's estimates,
#: C6's road estimate): stored; every other run of the three roads is metrics only (the kernel's running peaks and
#: sums: the stored run's metrics to a few 1e-15 relative, tests/test_multiverse_engine.py)
_TRAJECTORY_CONTROLLERS = ("lqr", "pismc")


def _derived_key(kind: str, design, pismc_key, road):
    """The key of the runs made from a design's PISMC (the rho cases, C9's switching runs): its loop's every
    field, the gains and layer they are derived with, the road, the span and the step."""
    rk = _road_key(road)
    if rk is None:
        return None
    p = design.pismc
    return (kind, pismc_key, _value_key(np.asarray(design.K_pismc)), float(p.rho), float(p.delta), float(p.CB),
            rk, float(design.interp.t_end), float(design.interp.dt))


#: C9's switching runs remembered with their span left out of the key (force only, a few MB each): a shorter span's
#: runs are the first samples of a longer one's (:func:`_chattering`)
SWITCHING_MEMO_SIZE = 32
_SWITCHING = LRU(SWITCHING_MEMO_SIZE)


def _chattering(design, road, pismc_key) -> dict:
    """:func:`qcar_lib.studies.chapter5.runs.chattering_inputs` of ``design`` on ``road``, its runs shared across spans.

    The fixed-step recursion (:func:`qcar_lib.studies.chapter5.runs.simulate_switching`) never reads the span
    but for its number of steps: step ``k`` reads the road's rate at ``k dt`` and ``(k + 1/2) dt`` and the state
    before it, so the first ``n + 1`` samples of a longer run are a run of ``n`` steps, bit for bit
    (tests/test_multiverse_engine.py checks it on designs directly). The runs are keyed as the chattering values
    but without the span, made at the first span asked for (the engine visits the longest span first), and
    each span's values are computed from the prefix of its length, exactly as from runs of its own.
    """
    from ..chapter5.runs import C9_DT, chattering_from_runs, switching_runs

    t_end = float(design.interp.t_end)
    n = int(round(t_end / C9_DT))
    key = _derived_key("switching", design, pismc_key, road)
    key = None if key is None else key[:-2] + (float(C9_DT),)  # the span left out
    hit = None if key is None else _SWITCHING.get(key)
    if hit is None or hit[0] < n:
        runs = switching_runs(design, road, dt=C9_DT)
        hit = (n, {k: {"rho": d["rho"], **{sw: d[sw]["u"] for sw in ("layer", "sign")}} for k, d in runs.items()})
        if key is not None:
            _SWITCHING.put(key, hit)
    runs = {k: {"rho": d["rho"], **{sw: {"u": d[sw][:n + 1]} for sw in ("layer", "sign")}} for k, d in hit[1].items()}
    return chattering_from_runs(design, runs, C9_DT)


def _row(index: int, params, all_claims: bool, ax: dict) -> dict:
    """One reading's row, as :func:`qcar_lib.studies.multiverse.readings.evaluate_values` makes it (``ax``: :func:`axes`)."""
    from ..chapter5.runs import claim_inputs, measured_criteria
    from ...sim.design import thesis_roads

    values = _reading_on(index, ax)
    row: dict = {"index": int(index), **values, "all_claims": bool(all_claims)}
    try:
        p = QuarterCarParams(**(params or {}))
        interp = Interpretation(**values)
        entry = _entry(p, values, interp)
        if entry.error:
            _not_judged(row, "failed", entry.error)
            return row
        design = dataclasses.replace(entry.design, interp=interp)
        loops, lkeys, bad = _loops_of(entry, design, interp.disturbance_estimate)
        if bad:
            _not_judged(row, "unstable", _unstable_message(bad))
            return row
    except Exception as exc:  # noqa: BLE001 - a reading that cannot be built is a result, recorded
        _not_judged(row, "failed", f"{type(exc).__name__}: {exc}")
        return row
    try:
        roads = thesis_roads(interp)
        sims = _run_scenarios(design, roads, loops, lkeys, all_claims)
        chat = None
        if all_claims:
            ckey = _derived_key("chattering", design, lkeys["pismc"], roads["fig5_1"])
            chat = _memo_run(ckey, lambda: _chattering(design, roads["fig5_1"], lkeys["pismc"]))
        if entry.measured is None:
            entry.measured = measured_criteria(design.observer)
        inputs = claim_inputs(design, sims, roads["RP1"].bumps[0].height, roads, chat, measured=entry.measured)
        _judged(row, judge_all(inputs, with_margins=False), inputs)
    except Exception:  # noqa: BLE001 - a run that raised (a divergence): its message is the reference's batch's
        return evaluate_values(values, params, all_claims, index=index)
    return row


def _visit_key(index: int, ax: dict) -> tuple:
    """Where a reading comes in a chunk's visit: by its design, then its span, PISMC loop, Fig 5.1 road and RP2."""
    r = _reading_on(index, ax)
    lv = {k: ax[k].index(v) * (-1 if k in _VISIT_DESCENDING else 1) for k, v in r.items()}
    return (tuple(lv[k] for k in ax if k not in DESIGN_FREE),) + tuple(lv[k] for k in _VISIT_FREE)


#: the order of the options a design does not read in a chunk's visit (innermost last): the passive and
#: LQR runs read the span and the roads, PISMC's the disturbance reading too, so a span's runs are all
#: made while it lasts, and PISMC's runs on RP1 serve the Fig 5.1 road and RP2's delays one after the other
_VISIT_FREE = ("t_end", "disturbance_estimate", "fig51_road", "rp2_second_bump_delay")
#: visited from the last level down: the Fig 5.1 road RP2 first, so that its stored runs (one per delay) are
#: there when the RP1 readings need RP2's metrics (else each delay would run once metrics only, once stored)
#: and the longest span first, so that C9's switching runs made for it serve the shorter spans (:func:`_chattering`)
_VISIT_DESCENDING = ("fig51_road", "t_end")


def evaluate_rows(indices, params: dict | None = None, all_claims: bool = False) -> list[dict]:
    """The rows of ``indices``, each exactly :func:`~qcar_lib.studies.multiverse.readings.evaluate`'s, in the given order.

    The readings are visited sorted by their design (:data:`DESIGN_FREE`: the options a design does
    not read come last), so that a design, its loops and each of their runs are made once and used
    by their readers one after the other; the memos stay warm across calls in one process
    (:data:`DESIGN_MEMO_SIZE`, :data:`RUN_MEMO_SIZE`). The rows come back in the order of ``indices``.

    Parameters
    ----------
    indices : sequence of int
        Reading numbers (:func:`~qcar_lib.studies.multiverse.readings.reading`).
    params : dict, optional
        Vehicle parameters (``QuarterCarParams`` field -> SI value); default Table 2.1.
    all_claims : bool
        Also run the refined-step cases of C8 and C9.

    Returns
    -------
    list of dict
        One row per index (:func:`~qcar_lib.studies.multiverse.readings.evaluate`).
    """
    idx = [int(i) for i in indices]
    ax = axes()
    visit = sorted(range(len(idx)), key=lambda k: (_visit_key(idx[k], ax), k))
    rows: list = [None] * len(idx)
    for k in visit:
        rows[k] = _row(idx[k], params, all_claims, ax)
    return rows
