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

Global error is O(dt^3) (verified by step halving in the tests), and the
default ``dt = 1 ms`` reaches 1e-6 of each criterion's peak against a DOP853
reference (rtol 1e-10) on the RP1 loops (``make bench``).

Batches: any leading axis of loops (different parameters or gains, same
structure) and/or roads runs in one vectorised pass; ``metrics_only=True``
keeps running peaks and sums of squares instead of trajectories, so memory is
O(batch), not O(batch x steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from . import budget as _budget
from ._validate import require_choice, require_finite_positive
from .model import CRITERIA, QuarterCarParams, active_matrices
from .options import OPTIONS
from .pismc import saturation

__all__ = ["Loop", "build_loop", "max_step", "resolving_step", "simulate", "simulate_batch", "simulate_reference",
           "SimResult", "SimulationDiverged", "grid", "split", "DIVERGENCE_BOUND", "OUTPUTS"]

#: |xb|, |xw| or |w| estimate beyond this (m) is physically absurd: the loop diverged.
DIVERGENCE_BOUND = 10.0
#: signals the simulator reports besides the states.
OUTPUTS = CRITERIA + ("control_force",)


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
        f"{np.array2string(np.asarray(state), precision=4)} is non-finite or beyond {bound} m")


@dataclass(frozen=True)
class Loop:
    """A closed loop as matrices (see the module docstring). ``nz`` states.

    Attributes
    ----------
    M : (nz, nz)   N : (nz,)   E : (nz,)   Sz : (nz,)
    delta : float  (boundary layer; irrelevant when E == 0)
    Yz : (4, nz), Yr : (4,), Yphi : (4,)
        Outputs ``[xb'', xb - xw, xw - w, u] = Yz z + Yr r + Yphi phi``.
    Yhat_z, Yhat_r, Yhat_phi : estimated criteria (3 rows) from ``xhat``.
    Fz, Fr, Fn : disturbance estimate ``f_hat = Fz z + Fr r + Fn n`` (m/s).
    Nn, Yn, Yhat_n : how the measurement noise ``n`` (p sensors) enters the
        state, the outputs and the estimated criteria.
    n_obs : 0 or 5, n_int : controller states.
    """

    M: np.ndarray
    N: np.ndarray
    E: np.ndarray
    Sz: np.ndarray
    delta: float
    Yz: np.ndarray
    Yr: np.ndarray
    Yphi: np.ndarray
    Yhat_z: np.ndarray
    Yhat_r: np.ndarray
    Yhat_phi: np.ndarray
    Fz: np.ndarray
    Fr: float
    n_obs: int
    n_int: int
    Nn: np.ndarray = None  # (nz, p): measurement noise input
    Yn: np.ndarray = None  # (4, p)
    Yhat_n: np.ndarray = None  # (3, p)
    Fn: np.ndarray = None  # (p,)
    label: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def nz(self) -> int:
        return self.M.shape[0]

    @property
    def nonlinear(self) -> bool:
        return bool(np.any(self.E != 0))


def build_loop(controller, plant: QuarterCarParams = QuarterCarParams(), observer=None,
               disturbance_estimate: str = "observer", B_plant=None, label: str = "") -> Loop:
    """Assemble plant (2.24), optional estimator (4.1)-(4.2) and controller into a :class:`Loop`.

    Parameters
    ----------
    controller : Passive, LQR or PISMC
        Anything with ``linear_form()`` and ``n_internal`` (:mod:`qcar_lib.pismc`).
    plant : QuarterCarParams
        The simulated plant (may differ from the design model: robustness studies).
    observer : qcar_lib.observer.Observer or None
        None: the controller sees the true state (Chapter 3's full-state loop).
    disturbance_estimate : {'observer', 'exact', 'none'}
        What the controller takes for ``f = D w'``. 'observer' needs an observer.
    B_plant : ndarray (5, 1), optional
        Plant input matrix (e.g. the printed-typo B); eq. (2.22) by default.
    """
    require_choice("disturbance_estimate", disturbance_estimate, OPTIONS["disturbance_estimate"][0])
    if disturbance_estimate.startswith("observer") and observer is None:
        raise ValueError("disturbance_estimate = 'observer' needs an observer; "
                         "expected observer=design_observer(...) or 'exact'/'none'")
    A, B, D = active_matrices(plant)
    if B_plant is not None:
        B = np.asarray(B_plant, float).reshape(5, 1)
    lf = controller.linear_form()
    n_obs = 5 if observer is not None else 0
    n_int = int(controller.n_internal)
    nz = 5 + n_obs + n_int
    ix = slice(0, 5)
    ih = slice(5, 5 + n_obs)
    isv = slice(5 + n_obs, nz)
    Xh = np.zeros((5, nz))
    if observer is not None:
        Xh[:, ih] = np.eye(5)
    else:
        Xh[:, ix] = np.eye(5)
    Sv = np.zeros((n_int, nz))
    Sv[:, isv] = np.eye(n_int)
    # Disturbance estimate f_hat = Fz z + Fr r.
    Fz = np.zeros(nz)
    Fr = 0.0
    if disturbance_estimate == "observer":
        innov = np.zeros((observer.Cy.shape[0], nz))  # y - yhat = Cy (x - xhat); Dy u cancels
        innov[:, ix] = observer.Cy
        innov[:, ih] = -observer.Cy
        Fz = observer.gamma * (observer.K_obs @ innov)[0]
    elif disturbance_estimate == "observer_road_rate":
        innov = np.zeros((observer.Cy.shape[0], nz))
        innov[:, ix] = observer.Cy
        innov[:, ih] = -observer.Cy
        Fz = observer.L_eff[4] @ innov  # xhat_5' = (G what + L (y - yhat))_5, eq. (4.1)
    elif disturbance_estimate == "exact":
        Fr = 1.0
    # Measurement noise n (p sensors) enters through the innovation: y - yhat = Cy (x - xhat) + n.
    p_n = observer.Cy.shape[0] if observer is not None else 0
    Fn = np.zeros(p_n)
    if disturbance_estimate == "observer":
        Fn = observer.gamma * observer.K_obs[0]
    elif disturbance_estimate == "observer_road_rate":
        Fn = observer.L_eff[4].copy()
    # u = Uz z + Ur r + Uphi phi + Un n
    Uz = lf.Kx @ Xh + lf.kf * Fz + lf.Ks @ Sv
    Un = lf.kf * Fn
    Ur = lf.kf * Fr
    Uphi = lf.e
    Sz = lf.sx @ Xh + lf.ss @ Sv
    M = np.zeros((nz, nz))
    N = np.zeros(nz)
    E = np.zeros(nz)
    M[ix, ix] += A
    M[ix] += np.outer(B[:, 0], Uz)
    N[ix] += D[:, 0] + B[:, 0] * Ur
    E[ix] += B[:, 0] * Uphi
    Nn = np.zeros((nz, p_n))
    Nn[ix] += np.outer(B[:, 0], Un)
    if observer is not None:
        Bo = observer.B[:, 0]
        Leff = observer.L_eff
        Nn[ih] += Leff + np.outer(Bo, Un)
        M[ih, ih] += observer.A - Leff @ observer.Cy
        M[ih, ix] += Leff @ observer.Cy
        M[ih] += np.outer(Bo, Uz)
        N[ih] += Bo * Ur
        E[ih] += Bo * Uphi
    if n_int:
        M[isv] += lf.Sx @ Xh
    # Outputs: true criteria from the plant, estimated criteria from the model and xhat.
    Yz = np.zeros((4, nz))
    Yz[0, ix] = A[0]
    Yz[0] += B[0, 0] * Uz
    Yz[1, 2], Yz[1, 3] = 1.0, -1.0
    Yz[2, 3], Yz[2, 4] = 1.0, -1.0
    Yz[3] = Uz
    Yr = np.array([B[0, 0] * Ur, 0.0, 0.0, Ur])
    Yphi = np.array([B[0, 0] * Uphi, 0.0, 0.0, Uphi])
    Am, Bm, _ = (observer.A, observer.B, None) if observer is not None else (A, B, None)
    Yhat_z = np.zeros((3, nz))
    Yhat_z[0] = Am[0] @ Xh + Bm[0, 0] * Uz
    Yhat_z[1] = Xh[2] - Xh[3]
    Yhat_z[2] = Xh[3] - Xh[4]
    Yhat_r = np.array([Bm[0, 0] * Ur, 0.0, 0.0])
    Yhat_phi = np.array([Bm[0, 0] * Uphi, 0.0, 0.0])
    Yn = np.vstack([B[0, 0] * Un, np.zeros(p_n), np.zeros(p_n), Un])
    Yhat_n = np.vstack([Bm[0, 0] * Un, np.zeros(p_n), np.zeros(p_n)])
    return Loop(M=M, N=N, E=E, Sz=Sz, delta=float(lf.delta), Yz=Yz, Yr=Yr, Yphi=Yphi,
                Yhat_z=Yhat_z, Yhat_r=Yhat_r, Yhat_phi=Yhat_phi, Fz=Fz, Fr=Fr, n_obs=n_obs,
                n_int=n_int, Nn=Nn, Yn=Yn, Yhat_n=Yhat_n, Fn=Fn, label=label or getattr(controller, "name", ""),
                meta={"disturbance_estimate": disturbance_estimate})


def max_step(loop: Loop) -> float:
    """Largest step (s) that resolves the boundary layer: ``delta / |Sz . E|``.

    Inside the layer ``sigma' = (Sz . E) sigma / delta + ...`` (for PISMC
    ``Sz . E = -rho``), so the layer's time constant is ``delta / |rho|``; the
    explicit part of the scheme needs ``dt`` at or below it. Infinite for a
    linear loop.
    """
    g = abs(float(np.dot(loop.Sz, loop.E)))
    return math.inf if g == 0 else loop.delta / g


def resolving_step(loop: Loop, dt: float) -> float:
    """``dt`` divided by the smallest whole number that makes it resolve the boundary layer.

    Keeps every grid point of ``dt`` (so road edges stay on the grid).
    """
    dt = require_finite_positive("dt", dt, "s")
    return dt / max(1, math.ceil(dt / max_step(loop) - 1e-12))


def grid(t_end: float, dt: float, edges=()) -> np.ndarray:
    """The fixed time grid ``0, dt, ..., t_end`` (s); raises unless every road edge is a grid point.

    Raises
    ------
    ValueError
        ``t_end`` or ``dt`` not finite positive, ``t_end/dt`` not an integer, or
        an edge of the road (e.g. a bump start) between grid points.
    """
    t_end = require_finite_positive("t_end", t_end, "s")
    dt = require_finite_positive("dt", dt, "s")
    n = round(t_end / dt)
    if n < 1 or abs(n * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError(f"t_end = {t_end!r} s must be a whole number of steps dt = {dt!r} s")
    for e in edges:
        if 0 < e < t_end and abs(round(e / dt) * dt - e) > 1e-9 * max(1.0, e):
            raise ValueError(
                f"dt = {dt!r} s does not resolve the road: its edge at t = {e!r} s falls between "
                f"grid points; expected dt dividing every edge time (e.g. dt = {_suggest_dt(edges, dt)!r} s)"
            )
    return np.linspace(0.0, n * dt, n + 1)


def _suggest_dt(edges, dt):
    for k in range(1, 10000):
        cand = dt / k
        if all(abs(round(e / cand) * cand - e) < 1e-9 for e in edges):
            return cand
    return dt / 10


def _phi_functions(Mh: np.ndarray):
    """``(expm(X), phi1(X), phi2(X), phi3(X))`` for stacked ``X`` (..., n, n), one expm each."""
    n = Mh.shape[-1]
    big = np.zeros(Mh.shape[:-2] + (4 * n, 4 * n))
    big[..., :n, :n] = Mh
    eye = np.eye(n)
    for k in range(3):
        big[..., k * n:(k + 1) * n, (k + 1) * n:(k + 2) * n] = eye
    ex = sla.expm(big)
    return tuple(ex[..., :n, k * n:(k + 1) * n] for k in range(4))


@dataclass
class _Stepper:
    """Precomputed step matrices for one loop (or a stack of loops with a leading axis)."""

    Phi: np.ndarray
    WN: tuple  # (a, m, b) vectors
    WE: tuple
    s_Phi: np.ndarray
    s_half: np.ndarray
    s_coef: tuple  # scalars (or per-batch arrays) for the stages
    nonlinear: bool
    WNn: np.ndarray  # (nz, p) or (nb, nz, p)
    s_noise: tuple  # sigma-stage rows for the noise, (p,) or (nb, p)


def _stepper(M, N, E, Sz, delta, dt, Nn):
    nl = bool(np.any(E != 0))
    Mp = M + (E[..., :, None] * Sz[..., None, :]) / delta if nl else M
    P0, P1, P2, P3 = _phi_functions(Mp * dt)
    H0, H1, H2, _ = _phi_functions(Mp * (dt / 2))
    # Quadratic forcing through theta = 0, 1/2, 1: weights (Section: module docstring).
    Wa = dt * (P1 - 3 * P2 + 4 * P3)
    Wm = dt * (4 * P2 - 8 * P3)
    Wb = dt * (-P2 + 4 * P3)
    mv = lambda W, v: np.einsum("...ij,...j->...i", W, v)  # noqa: E731
    WN = (mv(Wa, N), mv(Wm, N), mv(Wb, N))
    WE = (mv(Wa, E), mv(Wm, E), mv(Wb, E))
    sv = lambda W, v: np.einsum("...i,...ij,...j->...", Sz, W, v)  # noqa: E731
    s_Phi = np.einsum("...i,...ij->...j", Sz, P0)
    s_half = np.einsum("...i,...ij->...j", Sz, H0)
    h2 = dt / 2
    s_coef = (
        h2 * sv(H1, N), h2 * sv(H1, E), h2 * sv(H2, N),  # midpoint stage
        sv(Wa, N), sv(Wm, N), sv(Wb, N),  # end stage, road part (exact quadratic)
        dt * sv(P1, E), 4 * dt * sv(P2, E),  # end stage, Kutta's psi extrapolation
    )
    # measurement noise held over the step (zero-order hold): integral = dt phi1 Nn n
    WNn = dt * np.einsum("...ij,...jk->...ik", P1, Nn)
    s_noise = (h2 * np.einsum("...i,...ij,...jk->...k", Sz, H1, Nn),
               np.einsum("...i,...ik->...k", Sz, WNn))
    return _Stepper(P0, WN, WE, s_Phi, s_half, s_coef, nl, WNn, s_noise)


def _psi(sigma, delta):
    """phi(sigma) - sigma/delta, the part of (3.17)'s switching term not in the linear step."""
    return saturation(sigma, delta) - sigma / delta


@dataclass
class SimResult:
    """Output of :func:`simulate` / :func:`simulate_batch`.

    Arrays carry a leading batch axis ``(n_batch, ...)`` from :func:`simulate_batch`
    and none from :func:`simulate`. Time axis: ``t`` (n_t,), s.

    Attributes
    ----------
    t : time, s
    z : full loop state (…, n_t, nz); ``x`` (…, n_t, 5) the plant state,
        ``x_hat`` the estimate (or None), ``s`` the controller state.
    w, w_dot : road height (m) and rate (m/s).
    u : control force, N.  sigma : sliding variable (PISMC; else zeros).
    f_hat : disturbance (road-rate) estimate used by the controller, m/s.
    criteria : dict name -> (…, n_t), SI;  criteria_hat : the estimated ones.
    metrics : dict name -> {'peak': …, 'rms': …} over the run.
    truncated : bool; t_diverged : time of divergence (s) or None.
    """

    t: np.ndarray
    z: np.ndarray | None
    x: np.ndarray | None
    x_hat: np.ndarray | None
    s: np.ndarray | None
    w: np.ndarray | None
    w_dot: np.ndarray | None
    u: np.ndarray | None
    sigma: np.ndarray | None
    f_hat: np.ndarray | None
    criteria: dict | None
    criteria_hat: dict | None
    metrics: dict
    truncated: bool = False
    t_diverged: float | None = None


def _rate_evaluator(roads):
    """A function ``t -> (n_roads, len(t))`` of every road's rate (m/s), built once per batch.

    A family of :class:`~qcar_lib.road.BumpRoad` with the same number of bumps
    is evaluated by one compiled loop (batches of thousands of roads).
    """
    from .road import BumpRoad

    if len(roads) > 8 and all(type(rd) is BumpRoad for rd in roads) and len({len(rd.bumps) for rd in roads}) == 1:
        from ._kernel import bump_family_rates

        a = np.array([[b.height for b in rd.bumps] for rd in roads])
        t1 = np.array([[b.t1 for b in rd.bumps] for rd in roads])
        t2 = np.array([[b.t2 for b in rd.bumps] for rd in roads])
        return lambda t: bump_family_rates(a, t1, t2, np.ascontiguousarray(t, dtype=float))
    return lambda t: np.stack([np.asarray(rd.rate(np.asarray(t, float)), float) for rd in roads])


def _road_rates(roads, t):
    """Road rate of every road at times ``t``: (n_roads, len(t)), m/s."""
    return _rate_evaluator(roads)(t)


def _step_rates(rate_of, t, k0: int, k1: int, dt: float):
    """Road rate at the start, middle and end of steps ``k0..k1-1``, each (n_roads, k1 - k0).

    One-sided limits at the step's own ends: a rate that jumps at a road edge is
    taken from the side of the step being integrated.
    """
    ts = t[k0:k1]
    eps = 1e-9 * dt
    return rate_of(ts + eps), rate_of(ts + dt / 2), rate_of(ts + dt - eps)


def _bound_index(loop) -> list:
    """Loop-state indices checked against the divergence bound: displacements (and their estimates)."""
    return [2, 3, 4] + ([7, 8, 9] if loop.n_obs else [])


def _metrics_result(t, peak, ssq, truncated, t_div) -> SimResult:
    n_t = t.size
    metrics = {name: {"peak": peak[:, i], "rms": np.sqrt(ssq[:, i] / n_t)} for i, name in enumerate(OUTPUTS)}
    return SimResult(t=t, z=None, x=None, x_hat=None, s=None, w=None, w_dot=None, u=None, sigma=None,
                     f_hat=None, criteria=None, criteria_hat=None, metrics=metrics, truncated=truncated,
                     t_diverged=t_div)


def _stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div) -> SimResult:
    nb, n_t = Z.shape[:2]
    w = np.broadcast_to(np.stack([np.asarray(rd.height(t), float) for rd in roads]), (nb, n_t))
    r = np.broadcast_to(rate_of(t), (nb, n_t))  # the rate at the grid points themselves
    return _assemble(loops, shared, t, Z, r, w, Ns, truncated, t_div)


def _stack_loops(loops):
    nz = {(lp.nz, lp.Nn.shape[1]) for lp in loops}
    if len(nz) != 1:
        raise ValueError(f"loops in one batch must share their structure; got (states, sensors) {sorted(nz)}")
    return {k: np.stack([getattr(lp, k) for lp in loops]) for k in
            ("M", "N", "E", "Sz", "Nn", "Yz", "Yr", "Yphi", "Yn")} | {
        "delta": np.array([lp.delta for lp in loops])}


_CHUNK = 512  # steps of road rate / noise sampled at a time (bounds memory for big batches)


def simulate_batch(loops, roads, t_end: float = OPTIONS["t_end"][1], dt: float = OPTIONS["dt"][1],
                   z0=None, metrics_only: bool = False, on_divergence: str = "raise",
                   divergence_bound: float = DIVERGENCE_BOUND, noise_std=None, rng=None,
                   engine: str = "numba") -> SimResult:
    """Simulate a batch of closed loops on a batch of roads in one vectorised pass.

    Parameters
    ----------
    loops : Loop or sequence of Loop
        One loop (shared by every road) or ``n`` loops of one structure.
    roads : RoadProfile or sequence of RoadProfile
        One road (shared) or ``n`` roads; if both are sequences they pair up.
    t_end, dt : float
        Span and fixed step, s. Every road edge must be a grid point, and
        ``dt`` must resolve the boundary layer (:func:`max_step`).
    z0 : array_like (nz,) or (n, nz), optional
        Initial loop state; zeros (static equilibrium) by default.
    metrics_only : bool
        Keep only peaks and RMS of the criteria and the force (memory O(n)).
    on_divergence : {'raise', 'truncate'}
        Raise :class:`SimulationDiverged` (default) or return the run up to the
        divergence, marked ``truncated`` (NaN afterwards).
    noise_std : array_like (p,), optional
        Standard deviation of each sensor's measurement noise (SI units of the
        sensor), white and sampled once per step (held over the step, as a
        sampled sensor). Needs ``rng``.
    rng : numpy.random.Generator, optional
        Source of the noise; required with ``noise_std`` (nothing is seeded globally).
    engine : {'numba', 'numpy'}
        The compiled inner loop (default; :mod:`qcar_lib._kernel`) or the same
        scheme in vectorised numpy (the reference the tests hold it to).
    """
    require_choice("on_divergence", on_divergence, ("raise", "truncate"))
    require_choice("engine", engine, ("numba", "numpy"))
    _budget.preflight_batch(loops, roads, t_end, dt, z0, metrics_only, divergence_bound)  # before any allocation
    loops = [loops] if isinstance(loops, Loop) else list(loops)
    roads = list(roads) if isinstance(roads, (list, tuple)) else [roads]
    if not loops or not all(isinstance(lp, Loop) for lp in loops):
        raise TypeError("loops must be a Loop or a non-empty sequence of Loop")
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
    for lp in loops[:1] if shared else loops:
        if dt > max_step(lp) * (1 + 1e-9):
            raise ValueError(
                f"dt = {dt!r} s does not resolve the boundary layer of loop {lp.label!r}: it needs "
                f"dt <= delta/|rho| = {max_step(lp):.3g} s (use resolving_step(loop, dt))")
    if shared:
        P = {k: getattr(lp0, k) for k in ("M", "N", "E", "Sz", "Nn", "Yz", "Yr", "Yphi", "Yn")}
        P["delta"] = lp0.delta
        dl = lp0.delta
    else:
        P = _stack_loops(loops)
        dl = P["delta"]
    # a per-loop delta enters the stepper through M' = M + E Sz / delta
    st = _stepper(P["M"], P["N"], P["E"], P["Sz"], dl if shared else dl[:, None, None], dt, P["Nn"])
    nz = lp0.nz
    z = np.zeros((nb, nz)) if z0 is None else np.broadcast_to(np.asarray(z0, float), (nb, nz)).copy()

    if engine == "numba":
        return _run_compiled(loops, roads, shared, P, st, dl, t, dt, z, nb, p, metrics_only,
                             on_divergence, divergence_bound, noise_std, rng)

    def mv(W, zk):  # (nz, nz) or (nb, nz, nz) times (nb, nz)
        return zk @ W.T if W.ndim == 2 else np.einsum("bij,bj->bi", W, zk)

    def dot(v, zk):  # (nz,) or (nb, nz) with (nb, nz)
        return zk @ v if v.ndim == 1 else np.einsum("bi,bi->b", zk, v)

    def outputs(zk, rk, phik, nk):
        y = mv(P["Yz"], zk) + rk[:, None] * P["Yr"] + phik[:, None] * P["Yphi"]
        return y + mv(P["Yn"], nk) if p else y

    one_road = len(roads) == 1
    rate_of = _rate_evaluator(roads)
    if one_road:
        r_full = _step_rates(rate_of, t, 0, n_t - 1, dt)

    def road_chunk(k0, k1):
        if one_road:
            return tuple(np.broadcast_to(a[:, k0:k1], (nb, k1 - k0)) for a in r_full)
        return _step_rates(rate_of, t, k0, k1, dt)

    bound_idx = _bound_index(lp0)
    store = not metrics_only
    if store:
        Z = np.empty((nb, n_t, nz))
        Z[:, 0] = z
        Ns = np.zeros((nb, n_t, p))
    else:
        peak = np.zeros((nb, 4))
        ssq = np.zeros((nb, 4))
    truncated = False
    t_div = None
    alive = np.ones(nb, bool)
    WNa, WNm, WNb = st.WN
    WEa, WEm, WEb = st.WE
    c = st.s_coef
    nonlin = st.nonlinear
    zeros_nb = np.zeros(nb)
    sig_k = dot(P["Sz"], z)
    nk = np.zeros((nb, p))
    for k0 in range(0, n_t - 1, _CHUNK):
        k1 = min(k0 + _CHUNK, n_t - 1)
        r_a, r_m, r_b = road_chunk(k0, k1)
        noise = (rng.standard_normal((k1 - k0, nb, p)) * noise_std) if noise_std is not None else None
        for j, k in enumerate(range(k0, k1)):
            ra, rmid, rb = r_a[:, j], r_m[:, j], r_b[:, j]
            if noise is not None:
                nk = noise[j]
            if k == 0 and not store:
                y0 = outputs(z, ra, saturation(sig_k, dl) if nonlin else zeros_nb, nk)
                peak = np.maximum(peak, np.abs(y0))
                ssq += y0 ** 2
            if store and p:
                Ns[:, k] = nk
            znew = mv(st.Phi, z) + ra[:, None] * WNa + rmid[:, None] * WNm + rb[:, None] * WNb
            if p:
                znew += mv(st.WNn, nk)
            if nonlin:
                nm = dot(st.s_noise[0], nk) if p else 0.0
                nb_ = dot(st.s_noise[1], nk) if p else 0.0
                psa = _psi(sig_k, dl)
                sm = dot(st.s_half, z) + c[0] * ra + c[1] * psa + c[2] * (rmid - ra) + nm
                psm = _psi(sm, dl)
                sb = (dot(st.s_Phi, z) + c[3] * ra + c[4] * rmid + c[5] * rb + c[6] * psa
                      + c[7] * (psm - psa) + nb_)
                psb = _psi(sb, dl)
                znew += psa[:, None] * WEa + psm[:, None] * WEm + psb[:, None] * WEb
            z = znew
            sig_k = dot(P["Sz"], z)
            if (k % 25 == 0) or k == n_t - 2:
                bad = ~np.all(np.isfinite(z), axis=1) | (np.max(np.abs(z[:, bound_idx]), axis=1) > divergence_bound)
                if np.any(bad & alive):
                    b = int(np.flatnonzero(bad & alive)[0])
                    if on_divergence == "raise":
                        raise _diverged(loops[0 if shared else b].label, float(t[k + 1]), b, z[b], divergence_bound)
                    truncated = True
                    t_div = float(t[k + 1]) if t_div is None else t_div
                    alive &= ~bad
                    z[bad] = np.nan
                    sig_k = dot(P["Sz"], z)
            if store:
                Z[:, k + 1] = z
            else:
                yk = outputs(z, rb, saturation(sig_k, dl) if nonlin else zeros_nb, nk)
                with np.errstate(invalid="ignore"):
                    peak = np.fmax(peak, np.abs(yk))
                ssq += yk ** 2
    if store and p:
        Ns[:, -1] = nk
    if not store:
        return _metrics_result(t, peak, ssq, truncated, t_div)
    return _stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div)


def _c(a):
    """A C-contiguous, writeable float64 array (one compiled signature for every call)."""
    return np.require(a, dtype=float, requirements=["C", "W"])


def _lead(a, shared):
    """Give ``a`` the leading scenario axis the kernel expects (length 1 when shared)."""
    a = np.asarray(a, dtype=float)
    return _c(a[None] if shared else a)


def _run_compiled(loops, roads, shared, P, st, dl, t, dt, z, nb, p, metrics_only, on_divergence,
                  divergence_bound, noise_std, rng):
    from ._kernel import run_chunk, run_chunk_shared

    n_t = t.size
    nz = z.shape[1]
    L = lambda a: _lead(a, shared)  # noqa: E731
    Phi, Sz, Y, Yr, Yp, Yn = L(st.Phi), L(P["Sz"]), L(P["Yz"]), L(P["Yr"]), L(P["Yphi"]), L(P["Yn"])
    WNa, WNm, WNb = (L(a) for a in st.WN)
    WEa, WEm, WEb = (L(a) for a in st.WE)
    WNn = _c(L(st.WNn).reshape((Phi.shape[0], nz, p)))
    coef = _c(np.stack(np.broadcast_arrays(*[np.asarray(c, float) for c in st.s_coef]), -1)
              .reshape(Phi.shape[0], 8))
    sn0 = _c(L(st.s_noise[0]).reshape(Phi.shape[0], p))
    sn1 = _c(L(st.s_noise[1]).reshape(Phi.shape[0], p))
    delta = np.array(np.broadcast_to(np.asarray(dl, float), (Phi.shape[0],)), dtype=float)
    bound_idx = np.array(_bound_index(loops[0]), dtype=np.int64)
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
    for k0 in range(0, n_t - 1, _CHUNK):
        k1 = min(k0 + _CHUNK, n_t - 1)
        ra, rm, rb = (_c(a) for a in _step_rates(rate_of, t, k0, k1, dt))
        if noise_std is not None:
            noise = _c(rng.standard_normal((k1 - k0, nb, p)) * noise_std)
            if store:
                Ns[:, k0:k1] = noise.transpose(1, 0, 2)
        else:
            noise = np.zeros((0, nb, max(p, 1)))
        div_step = np.full(nb, -1, dtype=np.int64)
        if shared:  # one loop for the whole batch: the block kernel vectorises across scenarios
            run_chunk_shared(z, Phi[0], WNa[0], WNm[0], WNb[0], WEa[0], WEm[0], WEb[0], WNn[0],
                             L(st.s_Phi)[0], L(st.s_half)[0], coef[0], sn0[0], sn1[0], Sz[0], float(delta[0]),
                             bool(st.nonlinear), Y[0], Yr[0], Yp[0], Yn[0], _c(ra.T), _c(rm.T), _c(rb.T),
                             noise, k0 == 0, store, Z,
                             k0, peak, ssq, alive, div_step, bound_idx, float(divergence_bound))
        else:
            run_chunk(z, Phi, WNa, WNm, WNb, WEa, WEm, WEb, WNn, L(st.s_Phi), L(st.s_half),
                      coef, sn0, sn1, Sz, delta, bool(st.nonlinear), Y, Yr, Yp, Yn, ra, rm, rb, noise, k0 == 0,
                      store, Z, k0, peak, ssq, alive, div_step, bound_idx, float(divergence_bound))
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
        ssq[~alive] = np.nan  # as the numpy engine: no RMS for a scenario that diverged
        return _metrics_result(t, peak, ssq, truncated, t_div)
    return _stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div)


def _assemble(loops, shared, t, Z, r, w, Ns, truncated, t_div):
    """Signals of a stored run from the loop state, road rate and noise on the grid."""
    lp0 = loops[0]

    def per(attr):
        return getattr(lp0, attr) if shared else np.stack([getattr(lp, attr) for lp in loops])

    def lin(X, W):  # X (nb, n_t, k) times W (m, k) or (nb, m, k) -> (nb, n_t, m); W (k,) -> (nb, n_t)
        if W.ndim == 1 or (not shared and W.ndim == 2):
            return np.einsum("btk,k->bt", X, W) if W.ndim == 1 else np.einsum("btk,bk->bt", X, W)
        return X @ W.T if W.ndim == 2 else np.einsum("btk,bmk->btm", X, W)

    def vec(v):  # per-output row (m,) or (nb, m) broadcast over time
        return v if shared else v[:, None, :]

    delta = lp0.delta if shared else np.array([lp.delta for lp in loops])[:, None]
    sigma = lin(Z, per("Sz"))
    phi = saturation(sigma, delta) if lp0.nonlinear else np.zeros_like(sigma)
    Y = lin(Z, per("Yz")) + r[..., None] * vec(per("Yr")) + phi[..., None] * vec(per("Yphi"))
    Yh = lin(Z, per("Yhat_z")) + r[..., None] * vec(per("Yhat_r")) + phi[..., None] * vec(per("Yhat_phi"))
    f_hat = lin(Z, per("Fz")) + lp0.Fr * r
    if Ns.shape[-1]:
        Y = Y + lin(Ns, per("Yn"))
        Yh = Yh + lin(Ns, per("Yhat_n"))
        f_hat = f_hat + lin(Ns, per("Fn"))
    crit = {name: Y[..., i] for i, name in enumerate(CRITERIA)}
    crit_hat = {name: Yh[..., i] for i, name in enumerate(CRITERIA)} if lp0.n_obs else None
    u = Y[..., 3]
    metrics = {name: {"peak": np.nanmax(np.abs(sig), axis=-1), "rms": np.sqrt(np.nanmean(sig ** 2, axis=-1))}
               for name, sig in list(crit.items()) + [("control_force", u)]}
    no = lp0.n_obs
    return SimResult(t=t, z=Z, x=Z[..., :5], x_hat=Z[..., 5:10] if no else None,
                     s=Z[..., 5 + no:], w=np.asarray(w), w_dot=np.asarray(r), u=u,
                     sigma=sigma if lp0.nonlinear else np.zeros_like(sigma), f_hat=f_hat,
                     criteria=crit, criteria_hat=crit_hat, metrics=metrics,
                     truncated=truncated, t_diverged=t_div)


def split(res: SimResult) -> list[SimResult]:
    """The items of a stored batch result as single-run results (no batch axis)."""
    if res.z is None:
        raise ValueError("split needs stored trajectories; got a metrics_only result")
    return [_squeeze(res, i) for i in range(res.z.shape[0])]


def _squeeze(res: SimResult, i: int = 0) -> SimResult:
    def sq(a):
        if a is None:
            return None
        if isinstance(a, dict):
            return {k: sq(v) for k, v in a.items()}
        return a[i]

    return SimResult(t=res.t, z=sq(res.z), x=sq(res.x), x_hat=sq(res.x_hat), s=sq(res.s),
                     w=sq(res.w), w_dot=sq(res.w_dot), u=sq(res.u), sigma=sq(res.sigma),
                     f_hat=sq(res.f_hat), criteria=sq(res.criteria),
                     criteria_hat=sq(res.criteria_hat),
                     metrics={k: {m: float(v[i]) for m, v in d.items()} for k, d in res.metrics.items()},
                     truncated=res.truncated, t_diverged=res.t_diverged)


def simulate(loop: Loop, road, t_end: float = OPTIONS["t_end"][1], dt: float = OPTIONS["dt"][1],
             z0=None, on_divergence: str = "raise", noise_std=None, rng=None,
             engine: str = "numba") -> SimResult:
    """Simulate one closed loop on one road; arrays without a batch axis. See :func:`simulate_batch`."""
    if not isinstance(loop, Loop):
        raise TypeError(f"loop must be a Loop from build_loop(); got {type(loop).__name__}")
    _budget.preflight_batch(loop, road, t_end, dt, z0, what="simulate")  # before any allocation
    return _squeeze(simulate_batch(loop, road, t_end, dt, z0=z0, on_divergence=on_divergence,
                                   noise_std=noise_std, rng=rng, engine=engine))


def simulate_reference(controller, road, plant: QuarterCarParams = QuarterCarParams(), observer=None,
                       disturbance_estimate: str = "observer", t_end: float = OPTIONS["t_end"][1],
                       dt: float = OPTIONS["dt"][1], rtol: float = 1e-10, atol: float = 1e-12,
                       B_plant=None, force_limit: float | None = None) -> dict:
    """Reference solution by ``solve_ivp`` (DOP853), built from the objects, not from :class:`Loop`.

    The right-hand side calls the plant matrices, ``observer.rate`` and
    ``controller.force``/``internal_rate`` directly, so it checks the loop
    assembly as well as the integrator. Integration restarts at each road
    edge. Returns ``t``, ``x``, ``x_hat``, ``s``, ``u``, ``sigma`` and ``criteria``.

    ``force_limit`` (N) saturates the actuator, ``|u| <= force_limit``: a second
    nonlinearity that the fast core does not model, so studies of actuator
    limits (appendix A2) run here. The estimator is given the applied force.
    """
    _budget.preflight_reference(controller, road, t_end, dt, 5 + (5 if observer is not None else 0))
    if force_limit is not None:
        force_limit = require_finite_positive("force_limit", force_limit, "N")
    A, B, D = active_matrices(plant)
    if B_plant is not None:
        B = np.asarray(B_plant, float).reshape(5, 1)
    n_int = controller.n_internal
    n_obs = 5 if observer is not None else 0

    def signals(t, z):
        x = z[:5]
        xh = z[5:5 + n_obs] if n_obs else x
        s = z[5 + n_obs:]
        rt = float(road.rate(t))
        if disturbance_estimate == "observer":
            y = observer.Cy @ x  # Dy u cancels in the innovation
            f_hat = observer.gamma * float(observer.K_obs[0] @ (y - observer.Cy @ xh))
        elif disturbance_estimate == "observer_road_rate":
            y = observer.Cy @ x
            f_hat = float(observer.L_eff[4] @ (y - observer.Cy @ xh))
        elif disturbance_estimate == "exact":
            f_hat = rt
        else:
            f_hat = 0.0
        u = float(controller.force(t, xh, f_hat, s))
        if force_limit is not None:
            u = min(max(u, -force_limit), force_limit)
        return x, xh, s, rt, f_hat, u

    def rhs(t, z):
        x, xh, s, rt, f_hat, u = signals(t, z)
        dx = A @ x + B[:, 0] * u + D[:, 0] * rt
        parts = [dx]
        if n_obs:
            y = observer.Cy @ x + observer.Dy[:, 0] * u
            parts.append(observer.rate(t, xh, u, y))
        if n_int:
            parts.append(np.atleast_1d(controller.internal_rate(t, xh, f_hat, s)))
        return np.concatenate(parts)

    edges = [e for e in getattr(road, "edges", ()) if 0 < e < t_end]
    t = grid(t_end, dt, edges)
    knots = [0.0] + edges + [t[-1]]
    z = np.zeros(5 + n_obs + n_int)
    Z = np.empty((t.size, z.size))
    for a, b in zip(knots[:-1], knots[1:]):
        sol = solve_ivp(rhs, (a, b), z, method="DOP853", rtol=rtol, atol=atol, dense_output=True)
        if not sol.success:
            raise RuntimeError(f"reference solver failed on [{a}, {b}] s: {sol.message}")
        sel = (t >= a - 1e-12) & (t <= b + 1e-12)
        Z[sel] = sol.sol(t[sel]).T
        z = sol.y[:, -1]
    us, sig = [], []
    for k in range(t.size):
        x, xh, s, rt, f_hat, u = signals(t[k], Z[k])
        us.append(u)
        sig.append(float(controller.sigma(xh, s)) if hasattr(controller, "sigma") else 0.0)
    u = np.array(us)
    X = Z[:, :5]
    crit = {
        "body_acceleration": X @ A[0] + B[0, 0] * u,
        "suspension_travel": X[:, 2] - X[:, 3],
        "wheel_deflection": X[:, 3] - X[:, 4],
    }
    return {"t": t, "x": X, "x_hat": Z[:, 5:5 + n_obs] if n_obs else None, "s": Z[:, 5 + n_obs:],
            "u": u, "sigma": np.array(sig), "criteria": crit}
