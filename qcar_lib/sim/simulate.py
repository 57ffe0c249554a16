"""The closed-loop simulation core: one entry point, single runs and batches, with a reference.

The loop (plant, optional observer, controller) is linear except for the
boundary-layer function ``phi(sigma) = sigma / (|sigma| + delta)`` of (3.17).
:func:`build_loop` writes it as::

    z' = M z + N r(t) + E phi(Sz z),     z = [x, xhat (if observed), s (controller state)]

with ``r = w'`` the road rate. The integrator (:func:`simulate`) is an
exponential Runge-Kutta scheme of order 3 on a fixed grid:

* the linear part, ``M' = M + E Sz / delta`` (phi's slope at 0 included), is
  integrated exactly by matrix exponentials (phi-functions), so stiff modes
  (fast observer poles) cost nothing and cannot go unstable;
* the forcing ``g = N r + E psi(sigma)``, ``psi = phi - sigma/delta``, is
  integrated exactly against a quadratic through its values at the start, the
  middle and the end of each step; ``r`` is sampled exactly from the road,
  ``psi`` at the middle and the end is predicted by Kutta's third-order stages;
* the road's edges (bump start and end, where ``w''`` jumps) must lie on grid
  points, so no step straddles a kink.

Global error is O(dt^3) (verified by step halving in the tests); at the default ``dt = 1 ms``
the trajectory on the grid is within 1e-6 (of each criterion's peak) of a tight DOP853 reference
on the same grid (tests/test_simulate.py; ``make bench``: the work-precision table of
docs/performance.md). A peak read on the 1 ms grid is not the continuous peak: it differs from a
finer grid's by more (:func:`qcar_lib.studies.chapter5.replication_report.peak_sampling_error`; the number is in
docs/controls.md).

Batches: any leading axis of loops (different parameters or gains, same
structure) and/or roads runs in one vectorised pass; ``metrics_only=True``
keeps running peaks and sums of squares instead of trajectories, so memory is
O(batch), not O(batch x steps).
"""

from __future__ import annotations

import reprlib
import warnings

import numpy as np

from . import _kernel
from ._memo import LRU
from . import budget as _budget
from .budget import DIVERGENCE_BOUND, DIVERGENCE_ROAD_FACTOR, divergence_bound_for
from ..model._validate import require_choice
from .integrator import LOOP_KEYS, grid, kernel_array as _c, max_step, resolving_step, stepper_cached
from .loop import Loop, bound_index
from ..model.options import OPTIONS
from .reference_solver import simulate_reference
from .sim_result import OUTPUTS, SimResult, metrics_result, outputs_at, split, squeeze, stored_result

__all__ = ["simulate", "simulate_batch", "simulate_reference", "SimResult", "SimulationDiverged", "StepRefined", "split",
           "grid", "max_step", "resolving_step", "DIVERGENCE_BOUND", "DIVERGENCE_ROAD_FACTOR", "divergence_bound_for",
           "OUTPUTS"]

class StepRefined(UserWarning):
    """The requested ``dt`` did not resolve the boundary layer; the run used a finer step (see its message)."""


class SimulationDiverged(RuntimeError):
    """Raised when a state turns non-finite or leaves :data:`DIVERGENCE_BOUND`."""

    def __init__(self, time, state, message):
        super().__init__(message)
        self.time = time
        self.state = state


def _diverged(label, time, scenario, state, bound) -> SimulationDiverged:
    """The error for a run that left the physical bound: names the loop, the time and the state."""
    return SimulationDiverged(
        time, np.array(state, copy=True),
        f"closed loop {label!r} diverged at t = {time:.4f} s (scenario {scenario}): state "
        f"{np.array2string(np.asarray(state), precision=4)} is non-finite or beyond the divergence bound {bound:g} m "
        f"(by default the larger of {DIVERGENCE_BOUND:g} m and {DIVERGENCE_ROAD_FACTOR:g} x the road's amplitude; "
        "pass divergence_bound= (m) to simulate, simulate_batch or design.run to change it)")


#: the bump columns of the road families evaluated last (:func:`_bump_columns`), keyed on their values
_BUMP_COLUMNS = LRU(16)


def _bump_columns(roads):
    """``(a, t1, t2, first, last)`` of a family of :class:`~qcar_lib.model.road.BumpRoad`: (n_roads, width) columns.

    ``a`` the heights (m), ``t1``/``t2`` the bumps' start and end (s), a road with fewer bumps
    than the most padded with empty bumps (height 0 at t = inf, after its real ones: the fill
    skips them); ``first``/``last`` the earliest start and latest end of a real bump. Built once
    per family, from an LRU cache keyed on every bump's values (read-only arrays).
    """
    key = tuple(tuple((b.height, b.t1, b.t2) for b in rd.bumps) for rd in roads)
    hit = _BUMP_COLUMNS.get(key)
    if hit is not None:
        return hit
    width = max(len(bumps) for bumps in key)
    a = np.array([[h for h, _, _ in bumps] + [0.0] * (width - len(bumps)) for bumps in key])
    t1 = np.array([[s for _, s, _ in bumps] + [np.inf] * (width - len(bumps)) for bumps in key])
    t2 = np.array([[e for _, _, e in bumps] + [np.inf] * (width - len(bumps)) for bumps in key])
    real = np.isfinite(t1)
    first, last = (float(t1[real].min()), float(t2[real].max())) if real.any() else (np.inf, -np.inf)
    for x in (a, t1, t2):
        x.setflags(write=False)
    return _BUMP_COLUMNS.put(key, (a, t1, t2, first, last))


def _rate_evaluator(roads):
    """A function ``t -> (n_roads, len(t))`` of every road's rate (m/s), built once per batch.

    The function takes ``time_major=True`` for the transposed, C-contiguous
    ``(len(t), n_roads)`` layout of the compiled kernels, and ``height=True`` for the
    road heights (m) instead. A family of :class:`~qcar_lib.model.road.BumpRoad` (one road included;
    roads with fewer bumps than the most padded with empty bumps at t = inf, which no time
    reaches) is evaluated by one compiled loop that visits only the times inside the bumps
    (in threads for many roads), so a road gives the same values alone as in any batch; a buffer ``out`` that it
    left all zero is not written again while the times stay clear of every bump (``out``:
    a buffer from an earlier call, unchanged since, as the chunks of :func:`_run` reuse theirs).
    """
    from ..model.road import BumpRoad

    if all(type(rd) is BumpRoad for rd in roads):
        from numba import get_num_threads

        from ._road_rates import bump_family_rates, bump_family_rates_threads

        a, t1, t2, first, last = _bump_columns(roads)
        # threads for many roads only (as the kernel's blocks): a few roads cost less than a launch
        threads = get_num_threads()
        if len(roads) >= _PARALLEL_MIN_ROADS and threads > 1:
            def fill(out, a, t1, t2, t, height):
                bump_family_rates_threads(out, a, t1, t2, t, height, threads)
        else:
            fill = bump_family_rates
        flat = []  # the buffers this evaluator left all zero (held, so that no other array takes their id)

        def family(t, time_major=False, out=None, height=False):
            t = np.ascontiguousarray(t, dtype=float)
            between = t.size == 0 or t[-1] < first or t[0] > last  # no bump at these times: all zero
            if out is None or out.shape != (t.size, a.shape[0]):
                out = np.empty((t.size, a.shape[0]))
            elif between and any(out is f for f in flat):
                return out if time_major else out.T  # a buffer it zeroed before (the chunks reuse theirs)
            flat[:] = [f for f in flat if f is not out]
            fill(out, a, t1, t2, t, height)
            if between:
                flat.append(out)
            return out if time_major else out.T
        return family

    def each(t, time_major=False, out=None, height=False):
        t = np.asarray(t, float)
        out = np.stack([np.asarray(rd.height(t) if height else rd.rate(t), float) for rd in roads])
        return _c(out.T) if time_major else out
    return each


def _step_rates(rate_of, t, k0: int, k1: int, dt: float, time_major: bool = False, out=(None, None, None)):
    """Road rate at the start, middle and end of steps ``k0..k1-1``, each (n_roads, k1 - k0).

    One-sided limits at the step's own ends: a rate that jumps at a road edge is
    taken from the side of the step being integrated. ``time_major``: each
    (k1 - k0, n_roads), C-contiguous (the compiled kernels' layout); ``out``: buffers the
    rate evaluator may reuse.
    """
    ts = t[k0:k1]
    eps = 1e-9 * dt
    return (rate_of(ts + eps, time_major=time_major, out=out[0]),
            rate_of(ts + dt / 2, time_major=time_major, out=out[1]),
            rate_of(ts + dt - eps, time_major=time_major, out=out[2]))


def _shared_matrices(loop):
    """The matrices of one loop that a whole batch shares: :data:`LOOP_KEYS` and ``delta``."""
    P = {k: getattr(loop, k) for k in LOOP_KEYS}
    P["delta"] = loop.delta
    return P


def _stack_loops(loops):
    nz = {(lp.nz, lp.Nn.shape[1]) for lp in loops}
    if len(nz) != 1:
        raise ValueError(f"loops in one batch must share their structure; got (states, sensors) {sorted(nz)}")
    return {k: np.stack([getattr(lp, k) for lp in loops]) for k in
            LOOP_KEYS} | {
        "delta": np.array([lp.delta for lp in loops])}


_CHUNK_ELEMENTS = 1 << 20  # compiled engine: steps x roads of road rate per chunk (bounds memory)
_MIN_CHUNK = 512  # steps: fewer kernel calls (each a thread launch in a big batch)


def simulate_batch(loops, roads, t_end: float = OPTIONS["t_end"][1], dt: float = OPTIONS["dt"][1],
                   z0=None, metrics_only: bool = False, on_divergence: str = "raise",
                   divergence_bound: float | None = None, noise_std=None, rng=None,
                   engine: str = "numba") -> SimResult:
    """Simulate a batch of closed loops on a batch of roads in one vectorised pass.

    Parameters
    ----------
    loops : Loop or sequence of Loop
        One loop (shared by every road) or ``n`` loops of one structure.
    roads : RoadProfile or sequence of RoadProfile
        One road (shared) or ``n`` roads; if both are sequences they pair up.
    t_end, dt : float
        Span and fixed step, s. Every road edge must be a grid point (else
        ``ValueError``, with a step that would do). A ``dt`` that does not resolve
        the boundary layer (:func:`max_step`) is refined to :func:`resolving_step`
        and said so: a :class:`StepRefined` warning, and ``SimResult.dt`` (the
        step used) differs from ``SimResult.dt_requested``. Every entry point
        (this, :func:`simulate`, :func:`qcar_lib.sim.design.run`) follows this rule.
    z0 : array_like (nz,) or (n, nz), optional
        Initial loop state; zeros (static equilibrium) by default.
    metrics_only : bool
        Keep only peaks and RMS of the criteria and the force (memory O(n)).
    on_divergence : {'raise', 'truncate'}
        Raise :class:`SimulationDiverged` (default) or return the run up to the
        divergence, marked ``truncated`` (NaN afterwards).
    divergence_bound : float, optional
        A displacement ``|xb|``, ``|xw|`` or road estimate beyond this (m) is a
        divergence; by default :func:`divergence_bound_for` the roads (10 m, or
        50 x the road's amplitude on a road higher than 20 cm).
    noise_std : array_like (p,), optional
        Standard deviation of each sensor's measurement noise (SI units of the
        sensor), white and sampled once per step (held over the step, as a
        sampled sensor). Needs ``rng``.
    rng : numpy.random.Generator, optional
        Source of the noise; required with ``noise_std`` (nothing is seeded globally).
    engine : {'numba', 'interpreted'}
        The compiled inner loop (default; :mod:`qcar_lib.sim._kernel`) or the same
        source run by Python without the compiler (:func:`qcar_lib.sim._kernel.interpreted`;
        slow, for the tests).

    Returns
    -------
    SimResult
        Arrays with a leading batch axis ``n = max(len(loops), len(roads))``: ``t`` (n_t,) in s,
        ``x`` (n, n_t, 5), ``u`` and ``sigma`` (n, n_t), ``criteria[name]`` (n, n_t), SI; with
        ``metrics_only`` only ``t``, ``metrics`` (name -> ``{'peak', 'rms'}``, each (n,)) and the flags.

    Examples
    --------
    One loop on two roads in one pass, metrics only: the passive car is linear, so
    half the bump gives half the peak:

    >>> from qcar_lib.sim.controllers import Passive
    >>> from qcar_lib.sim.loop import build_loop
    >>> from qcar_lib.model.road import rp1
    >>> res = simulate_batch(build_loop(Passive(), disturbance_estimate="none"), [rp1(0.05), rp1(0.1)],
    ...                      t_end=3.0, metrics_only=True)
    >>> res.metrics["body_acceleration"]["peak"].round(3).tolist(), res.z is None
    ([4.075, 8.149], True)
    """
    return _simulate_batch(loops, roads, t_end, dt, z0, metrics_only, on_divergence, divergence_bound, noise_std,
                           rng, engine, what="simulate_batch")


def _has_rate(roads) -> bool:
    rs = roads if isinstance(roads, (list, tuple)) else [roads]
    return bool(rs) and all(callable(getattr(r, "rate", None)) for r in rs)


def _bound_for_start(loops, z0, bound: float) -> float:
    """The default divergence bound widened to a start off the road: 50 x the largest initial displacement.

    A stable loop started at ``xb = 20 m`` (the sweep's ``z0``) stays within a few times it, as it
    stays within a few times the road's height; with the road's bound alone it "diverged" at the
    first step (``sweep_x0 = 1e308`` failed in a cell naming nothing). A start too large for any
    finite bound is refused naming ``z0``.
    """
    first = loops if isinstance(loops, Loop) else (loops[0] if isinstance(loops, (list, tuple)) and loops else None)
    if z0 is None or not isinstance(first, Loop):
        return bound
    try:
        z = np.asarray(z0, dtype=float)
        start = float(np.max(np.abs(z[..., bound_index(first)])))
    except (TypeError, ValueError, IndexError):
        return bound  # preflight_batch names a z0 of the wrong shape or kind
    if not np.isfinite(start):
        return bound
    if not np.isfinite(DIVERGENCE_ROAD_FACTOR * start):
        raise ValueError(f"z0: an initial displacement of {start!r} m is too large for any bound on the loop's "
                         f"states ({DIVERGENCE_ROAD_FACTOR:g} x it must be finite); expected displacements of at most "
                         "qcar_lib.model.road.MAX_ROAD_HEIGHT = 1e6 m")
    return max(bound, DIVERGENCE_ROAD_FACTOR * start)


def _simulate_batch(loops, roads, t_end, dt, z0, metrics_only, on_divergence, divergence_bound, noise_std, rng,
                    engine, what) -> SimResult:
    """:func:`simulate_batch`'s work; ``what`` names the public entry point in the budget's messages."""
    require_choice("on_divergence", on_divergence, ("raise", "truncate"))
    require_choice("engine", engine, ("numba", "interpreted"))
    if divergence_bound is None:
        divergence_bound = divergence_bound_for(roads if isinstance(roads, (list, tuple)) else [roads],
                                                t_end) if _has_rate(roads) else DIVERGENCE_BOUND
        divergence_bound = _bound_for_start(loops, z0, divergence_bound)
    _budget.preflight_batch(loops, roads, t_end, dt, z0, metrics_only, divergence_bound, what=what)  # before any allocation
    given = loops
    if isinstance(loops, Loop):
        loops = [loops]
    else:
        try:
            loops = [] if isinstance(loops, (str, bytes)) else list(loops)
        except TypeError:  # not a sequence at all
            loops = []
    roads = list(roads) if isinstance(roads, (list, tuple)) else [roads]
    if not loops or not all(isinstance(lp, Loop) for lp in loops):
        raise TypeError("loops must be a Loop or a non-empty sequence of Loop (from build_loop()); "
                        f"got {reprlib.repr(given)}")  # reprlib: a long batch shown by its head
    if len(loops) > 1 and len(roads) > 1 and len(loops) != len(roads):
        raise ValueError(f"batch shapes do not match: {len(loops)} loops and {len(roads)} roads; "
                         "expected equal lengths, or one of them of length 1")
    nb = max(len(loops), len(roads))
    if z0 is not None and np.ndim(z0) == 2:
        n0 = np.shape(z0)[0]
        if nb > 1 and n0 not in (1, nb):
            raise ValueError(f"z0 holds {n0} initial states for a batch of {nb}; expected 1 or {nb}")
        nb = max(nb, n0)
    edges = sorted({e for rd in roads for e in getattr(rd, "edges", ())})
    t = grid(t_end, dt, edges)
    finest = min((rd.resolution for rd in roads if getattr(rd, "resolution", None)), default=None)
    if finest is not None and dt > finest / 20 * (1 + 1e-9):
        raise ValueError(f"dt = {dt!r} s does not resolve the road: its shortest bump lasts {finest!r} s; "
                         f"expected dt <= {finest / 20!r} s (20 steps per bump)")
    n_t = t.size
    shared = len(loops) == 1
    lp0 = loops[0]
    p = lp0.Nn.shape[1]
    if noise_std is not None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator when noise_std is given; got {rng!r}")
        noise_std = np.asarray(noise_std, float).reshape(-1)
        if noise_std.size != p or np.any(~np.isfinite(noise_std)) or np.any(noise_std < 0):
            raise ValueError(f"noise_std must hold {p} finite non-negative values (one per sensor); "
                             f"got {noise_std!r}")
    # the boundary-layer rule, the same for every entry point: refine and say so
    dt_requested = dt
    thinnest = min(loops[:1] if shared else loops, key=max_step)
    if dt > max_step(thinnest) * (1 + 1e-9):
        dt = resolving_step(thinnest, dt)
        warnings.warn(StepRefined(
            f"dt = {dt_requested!r} s does not resolve the boundary layer of loop {thinnest.label!r} "
            f"(delta/|rho| = {max_step(thinnest):.3g} s): simulated at dt = {dt!r} s = dt/{round(dt_requested / dt)}, "
            "which keeps every grid point of the requested step; pass dt=resolving_step(loop, dt) to choose it "
            "yourself and silence this"), stacklevel=3)
        t = grid(t_end, dt, edges)
    if shared:
        P = _shared_matrices(lp0)
        dl = lp0.delta
    else:
        P = _stack_loops(loops)
        dl = P["delta"]
    # a per-loop delta enters the stepper through M' = M + E Sz / delta
    st = stepper_cached(P, dl if shared else dl[:, None, None], dt)
    nz = lp0.nz
    z = np.zeros((nb, nz)) if z0 is None else np.broadcast_to(np.asarray(z0, float), (nb, nz)).copy()

    kernel = _kernel if engine == "numba" else _kernel.interpreted()
    res = _run(kernel, loops, roads, shared, P, st, dl, t, dt, z, nb, p, metrics_only,
               on_divergence, divergence_bound, noise_std, rng)
    res.dt, res.dt_requested = dt, dt_requested
    return res


def _lead(a, shared):
    """Give ``a`` the leading scenario axis the kernel expects (length 1 when shared)."""
    a = np.asarray(a, dtype=float)
    return _c(a[None] if shared else a)


def _kernel_arrays(st, P, dl, shared):
    """The compiled kernels' arguments that depend only on the loop and ``dt`` (built once per stepper)."""
    if st.kernel:
        return st.kernel
    nz = P["M"].shape[-1]
    p = P["Nn"].shape[-1]
    L = lambda a: _lead(a, shared)  # noqa: E731
    Phi = L(st.Phi)
    nm = Phi.shape[0]
    k = dict(PhiT=_c(Phi.transpose(0, 2, 1)),
             road0=L(st.road_weights[0]), road_mid=L(st.road_weights[1]), road1=L(st.road_weights[2]),
             psi0=L(st.psi_weights[0]), psi_mid=L(st.psi_weights[1]), psi1=L(st.psi_weights[2]),
             noiseT=_c(L(st.noise_weights).reshape((nm, nz, p)).transpose(0, 2, 1)),
             sigma_end=L(st.sigma_Phi), sigma_mid=L(st.sigma_Phi_half),
             stages=_c(np.stack(np.broadcast_arrays(*[np.asarray(c, float) for c in st.sigma_stages]), -1).reshape(nm, 8)),
             sigma_noise_mid=_c(L(st.sigma_noise[0]).reshape(nm, p)), sigma_noise_end=_c(L(st.sigma_noise[1]).reshape(nm, p)),
             Sz=L(P["Sz"]), delta=np.array(np.broadcast_to(np.asarray(dl, float), (nm,)), dtype=float),
             nonlin=bool(st.nonlinear), Y=L(P["Yz"]), Yr=L(P["Yr"]), Yp=L(P["Yphi"]), Yn=L(P["Yn"]))
    k.update(_padded_arrays(k, nm, nz))
    st.kernel.update(k)
    return st.kernel


def _padded_arrays(k, nm, nz):
    """The single-run step's padded copies (:func:`qcar_lib.sim._kernel._step_padded`): zeros beyond the loop's states.

    ``PhiT_pad`` (nm, NP, NP), ``forcing_pad`` (nm, 6, NP) (the road's and psi's weights) and
    ``Y_pad`` (nm, NP, 4) (the outputs' rows, transposed); all empty (size 0) for a loop of
    more than ``NP`` states, which steps on the general layout.
    """
    n_p = _kernel._NP
    if nz > n_p:
        return {"PhiT_pad": np.zeros((nm, 0, 0)), "forcing_pad": np.zeros((nm, 6, 0)), "Y_pad": np.zeros((nm, 0, 4))}
    PhiT = np.zeros((nm, n_p, n_p))
    PhiT[:, :nz, :nz] = k["PhiT"]
    F = np.zeros((nm, 6, n_p))
    for j, name in enumerate(("road0", "road_mid", "road1", "psi0", "psi_mid", "psi1")):
        F[:, j, :nz] = k[name]
    Y = np.zeros((nm, n_p, 4))
    Y[:, :nz, :] = k["Y"].transpose(0, 2, 1)
    return {"PhiT_pad": PhiT, "forcing_pad": F, "Y_pad": Y}


#: blocks (of ``_kernel._BS`` scenarios sharing one loop) from which threads pay for themselves
_PARALLEL_MIN_BLOCKS = 4
#: roads from which their rates are evaluated in threads: as many as the kernel's threaded blocks
_PARALLEL_MIN_ROADS = _PARALLEL_MIN_BLOCKS * _kernel._BS
#: scenarios of one shared loop from which blocks (padded to ``_kernel._BS``) beat one at a time
_MIN_BLOCK_FILL = 8
#: loops (one scenario each) from which threads pay for themselves
_PARALLEL_MIN_LOOPS = 64


def _run(_kernel, loops, roads, shared, P, st, dl, t, dt, z, nb, p, metrics_only, on_divergence,
         divergence_bound, noise_std, rng):
    """Drive one build of the kernel (:mod:`qcar_lib.sim._kernel`, compiled or interpreted) over the chunks of the grid."""
    from numba import get_num_threads

    n_t = t.size
    nz = z.shape[1]
    K = _kernel_arrays(st, P, dl, shared)
    bound_idx = np.array(bound_index(loops[0]), dtype=np.int64)
    store = not metrics_only
    Z = np.full((nb, n_t, nz), np.nan) if store else np.zeros((1, 1, nz))
    if store:
        Z[:, 0] = z
    peak = np.zeros((nb, 4))
    ssq = np.zeros((nb, 4))
    alive = np.ones(nb, dtype=np.bool_)
    Ns = np.zeros((nb, n_t, p)) if store else None
    truncated, t_div = False, None
    z = _c(np.array(z, dtype=float))
    rate_of = _rate_evaluator(roads)
    z_first = z.copy()
    n_first = n_last = np.zeros((nb, p))
    threads = get_num_threads() > 1 and not _kernel._INTERPRETED
    if shared and nb >= _MIN_BLOCK_FILL:
        # one loop for the whole batch: blocks of scenarios vectorise across the batch;
        # threads only when there are enough blocks to share out
        par = threads and nb >= _PARALLEL_MIN_BLOCKS * _kernel._BS
        runs = [(_kernel.run_blocks if par else _kernel.run_blocks_serial, ())]
    elif threads and nb >= _PARALLEL_MIN_LOOPS:
        runs = [(_kernel.run_loops, ())]
    else:  # a few loops (or one scenario): each on the calling thread
        runs = [(_kernel.run_one, (np.int64(b), np.int64(b if K["PhiT"].shape[0] > 1 else 0))) for b in range(nb)]
    n_roads = len(roads)
    chunk = max(_MIN_CHUNK, _CHUNK_ELEMENTS // max(n_roads, 1))  # rate buffers stay in cache
    M = tuple(K[k] for k in _kernel.ARRAYS)
    empty_noise = np.zeros((0, nb, max(p, 1)))
    bufs = (None, None, None)
    for k0 in range(0, n_t - 1, chunk):
        k1 = min(k0 + chunk, n_t - 1)
        bufs = _step_rates(rate_of, t, k0, k1, dt, time_major=True, out=bufs)
        raT, rmT, rbT = bufs
        if noise_std is not None:
            noise = _c(rng.standard_normal((k1 - k0, nb, p)) * noise_std)
            if store:
                Ns[:, k0:k1] = noise.transpose(1, 0, 2)
        else:
            noise = empty_noise
        if noise_std is not None:  # the end samples' noise, for the trapezoidal RMS
            n_first = noise[0] if k0 == 0 else n_first
            n_last = noise[-1]
        div_step = np.full(nb, -1, dtype=np.int64)
        for fn, head in runs:
            fn(*head, z, M, (raT, rmT, rbT), noise, k0 == 0, store, Z, k0, (peak, ssq, alive, div_step),
               bound_idx, float(divergence_bound))
        dead = np.flatnonzero(div_step >= 0)
        if dead.size:
            b = int(dead[0])
            tb = float(t[k0 + div_step[b] + 1])
            if on_divergence == "raise":
                raise _diverged(loops[0 if shared else b].label, tb, b, z[b], divergence_bound)
            truncated = True
            t_div = tb if t_div is None else min(t_div, tb)
            z[dead] = np.nan
    if store and p:
        Ns[:, -1] = Ns[:, -2] if n_t > 1 else 0.0
    if not store:
        ssq[~alive] = np.nan  # no RMS for a scenario that diverged
        r_end = rate_of(np.array([t[0] + 1e-9 * dt, t[-1] - 1e-9 * dt]))
        r_end = np.broadcast_to(r_end, (nb, 2)) if r_end.shape[0] == 1 else r_end
        y_first = outputs_at(P, z_first, np.ascontiguousarray(r_end[:, 0]), n_first, dl, st.nonlinear)
        y_last = outputs_at(P, z, np.ascontiguousarray(r_end[:, 1]), n_last, dl, st.nonlinear)
        return metrics_result(t, peak, ssq, truncated, t_div, y_first, y_last)
    return stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div)


def simulate(loop: Loop, road, t_end: float = OPTIONS["t_end"][1], dt: float = OPTIONS["dt"][1],
             z0=None, on_divergence: str = "raise", noise_std=None, rng=None,
             engine: str = "numba", divergence_bound: float | None = None) -> SimResult:
    """Simulate one closed loop on one road; arrays without a batch axis. See :func:`simulate_batch`
    (``divergence_bound``, m: by default :func:`divergence_bound_for` the road).

    Parameters
    ----------
    loop : Loop
        One closed loop from :func:`qcar_lib.sim.loop.build_loop`.
    road : RoadProfile
        The road, e.g. :func:`qcar_lib.model.road.rp1`.
    t_end, dt : float
        Span and fixed step, s (the step refined to resolve a boundary layer, as in
        :func:`simulate_batch`).
    z0 : array_like, shape (nz,), optional
        Initial loop state; zeros (static equilibrium) by default.
    divergence_bound : float, optional
        A displacement ``|xb|``, ``|xw|`` or road estimate beyond this (m) is a divergence; by
        default :func:`divergence_bound_for` the road (10 m, or 50 x the road's amplitude on a
        road higher than 20 cm).
    on_divergence : {'raise', 'truncate'}
        Raise :class:`SimulationDiverged` or return the run cut at the divergence.
    noise_std : array_like, shape (p,), optional
        Standard deviation of each sensor's noise (SI units of the sensor); needs ``rng``.
    rng : numpy.random.Generator, optional
        Source of the noise.
    engine : {'numba', 'interpreted'}
        The compiled inner loop or the same source run by Python.

    Returns
    -------
    SimResult
        Without a batch axis: ``t`` (n_t,) in s, ``x`` (n_t, 5) (m/s, m), ``u`` (n_t,) in N,
        ``criteria[name]`` (n_t,), SI, ``metrics[name]`` ``{'peak', 'rms'}`` floats.

    Examples
    --------
    The passive car on RP1 (eq. 2.26), 3 s at the default 1 ms step:

    >>> from qcar_lib.sim.controllers import Passive
    >>> from qcar_lib.sim.loop import build_loop
    >>> from qcar_lib.model.road import rp1
    >>> res = simulate(build_loop(Passive(), disturbance_estimate="none"), rp1(), t_end=3.0)
    >>> res.t.shape, res.x.shape, res.dt                  # s; [xb', xw', xb, xw, w]
    ((3001,), (3001, 5), 0.001)
    >>> round(res.metrics["body_acceleration"]["peak"], 2)   # m/s^2
    8.15
    """
    if not isinstance(loop, Loop):
        raise TypeError(f"loop must be a Loop from build_loop(); got {type(loop).__name__}")
    return squeeze(_simulate_batch(loop, road, t_end, dt, z0, False, on_divergence, divergence_bound, noise_std,
                                   rng, engine, what="simulate"))


