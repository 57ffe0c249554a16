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
from collections import OrderedDict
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
    Fz, Fr, Fn, Fphi : disturbance estimate ``f_hat = Fz z + Fr r + Fn n + Fphi phi``
        (m/s; m for the road-height reading).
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
    Fphi: float = 0.0  # phi's share in f_hat (plant and observer feedthroughs differ)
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
    disturbance_estimate : {'road_height', 'observer', 'observer_road_rate', 'exact', 'none'}
        What the controller takes for ``f`` in (3.17), ``f = D f_hat``: the estimated
        road height ``xhat_5`` (m, the literal reading), the input estimate ``what``
        of (4.2), the rate of the road estimate, the true ``w'`` (m/s), or nothing.
        The observer-based choices need an observer.
    B_plant : ndarray (5, 1), optional
        Plant input matrix (e.g. the printed-typo B); eq. (2.22) by default.

    Notes
    -----
    The sensors read the *true* plant: ``y = Cy_true x + Dy_true u + n`` with
    ``(Cy_true, Dy_true)`` the observer's sensor set on ``plant`` and ``B_plant``
    (an accelerometer reads ``A_true[0] x + B_true[0] u``), while the observer
    predicts ``yhat = Cy xhat + Dy u`` with its design model. The innovation
    ``nu = y - yhat = Cy_true x - Cy xhat + (Dy_true - Dy) u + n`` then feeds
    back the force itself; when the disturbance estimate uses ``nu``, the force
    solves ``u = a + kf F_nu . nu`` exactly, ``u = (a + kf F_nu . (nu_0 + n)) / (1 - kf F_nu . dDy)``.
    """
    require_choice("disturbance_estimate", disturbance_estimate, OPTIONS["disturbance_estimate"][0])
    if disturbance_estimate in ("road_height", "observer", "observer_road_rate") and observer is None:
        raise ValueError(f"disturbance_estimate = {disturbance_estimate!r} needs an observer; "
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
    # Innovation nu = Iz z + dDy u + n: the true plant's sensors against the observer's prediction.
    p_n = observer.Cy.shape[0] if observer is not None else 0
    Iz = np.zeros((p_n, nz))
    dDy = np.zeros(p_n)
    if observer is not None:
        from .observer import sensor_matrices

        Cy_t, Dy_t = sensor_matrices(plant, observer.sensors, B)
        Iz[:, ix] = Cy_t
        Iz[:, ih] = -observer.Cy
        dDy = Dy_t[:, 0] - observer.Dy[:, 0]
    # Disturbance estimate f_hat = F0 z + Fr r + Fnu . nu.
    F0 = np.zeros(nz)
    Fnu = np.zeros(p_n)
    Fr = 0.0
    if disturbance_estimate == "observer":
        Fnu = observer.gamma * observer.K_obs[0]  # what = gamma K_obs (y - yhat), eq. (4.2)
    elif disturbance_estimate == "observer_road_rate":
        Fnu = observer.L_eff[4].copy()  # xhat_5' = (G what + L (y - yhat))_5, eq. (4.1)
    elif disturbance_estimate == "road_height":
        F0 = Xh[4].copy()  # f = D w_hat, the estimated road height (Section 2.4)
    elif disturbance_estimate == "exact":
        Fr = 1.0
    # u = U0 z + kf Fr r + e phi + kf Fnu . (Iz z + dDy u + n), solved for u: u = Uz z + Ur r + Uphi phi + Un n
    loop_gain = float(lf.kf * (Fnu @ dDy))
    if abs(1.0 - loop_gain) < 1e-9:
        raise ValueError(f"the force feeds back on itself through the sensors with gain {loop_gain!r} "
                         "(1 - gain ~ 0: no solution); expected plant and observer feedthroughs that differ less")
    g = 1.0 / (1.0 - loop_gain)
    Uz = g * (lf.Kx @ Xh + lf.kf * F0 + lf.Ks @ Sv + lf.kf * (Fnu @ Iz))
    Ur = g * lf.kf * Fr
    Uphi = g * lf.e
    Un = g * lf.kf * Fnu
    # f_hat in the same terms (nu depends on u through dDy)
    c = float(Fnu @ dDy)
    Fz = F0 + Fnu @ Iz + c * Uz
    Fr_tot = Fr + c * Ur
    Fphi = c * Uphi
    Fn = Fnu + c * Un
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
        Leff = observer.L_eff
        Bo = observer.B[:, 0] + Leff @ dDy  # u enters the estimator directly and through nu
        M[ih, ih] += observer.A
        M[ih] += Leff @ Iz + np.outer(Bo, Uz)
        N[ih] += Bo * Ur
        E[ih] += Bo * Uphi
        Nn[ih] += Leff + np.outer(Bo, Un)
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
    Am, Bm = (observer.A, observer.B) if observer is not None else (A, B)
    Yhat_z = np.zeros((3, nz))
    Yhat_z[0] = Am[0] @ Xh + Bm[0, 0] * Uz
    Yhat_z[1] = Xh[2] - Xh[3]
    Yhat_z[2] = Xh[3] - Xh[4]
    Yhat_r = np.array([Bm[0, 0] * Ur, 0.0, 0.0])
    Yhat_phi = np.array([Bm[0, 0] * Uphi, 0.0, 0.0])
    Yn = np.vstack([B[0, 0] * Un, np.zeros(p_n), np.zeros(p_n), Un])
    Yhat_n = np.vstack([Bm[0, 0] * Un, np.zeros(p_n), np.zeros(p_n)])
    return Loop(M=M, N=N, E=E, Sz=Sz, delta=float(lf.delta), Yz=Yz, Yr=Yr, Yphi=Yphi,
                Yhat_z=Yhat_z, Yhat_r=Yhat_r, Yhat_phi=Yhat_phi, Fz=Fz, Fr=Fr_tot, n_obs=n_obs,
                n_int=n_int, Nn=Nn, Yn=Yn, Yhat_n=Yhat_n, Fn=Fn, Fphi=Fphi,
                label=label or getattr(controller, "name", ""),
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
    kernel: dict = field(default_factory=dict)  # the compiled engine's arrays, built once (cache)


_STEPPER_CACHE: "OrderedDict" = OrderedDict()
_STEPPER_CACHE_SIZE = 32  # loops: a study sweeps a few; each entry holds a few (nz, nz) matrices


def _cache_key(arrays, dt):
    """Bytes of the loop matrices (and their shapes) and the step: what a stepper is a function of."""
    parts = [float(dt)]
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        parts.append((a.shape, a.tobytes()))
    return tuple(parts)


def _stepper_cached(P, delta, dt) -> "_Stepper":
    """:func:`_stepper` for the loop matrices ``P`` (dict), from an LRU cache keyed on their bytes and ``dt``.

    The matrix exponentials (phi-functions) of a loop are what a single run spends
    most of its time on; a loop simulated again (another road, another call) reuses
    them. The cached arrays are read-only, so no caller can change a cached entry.
    """
    key = _cache_key([P[k] for k in _P_KEYS] + [delta], dt)
    st = _STEPPER_CACHE.get(key)
    if st is not None:
        _STEPPER_CACHE.move_to_end(key)
        return st
    st = _stepper(P["M"], P["N"], P["E"], P["Sz"], delta, dt, P["Nn"])
    for name in ("Phi", "s_Phi", "s_half", "WNn"):
        getattr(st, name).setflags(write=False)
    for a in st.WN + st.WE + st.s_noise + tuple(np.asarray(c) for c in st.s_coef):
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    _STEPPER_CACHE[key] = st
    while len(_STEPPER_CACHE) > _STEPPER_CACHE_SIZE:
        _STEPPER_CACHE.popitem(last=False)
    return st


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

    The function takes ``time_major=True`` for the transposed, C-contiguous
    ``(len(t), n_roads)`` layout of the compiled kernels, and ``height=True`` for the
    road heights (m) instead. A family of :class:`~qcar_lib.road.BumpRoad` with the same
    number of bumps (one road included) is evaluated by one compiled loop that visits
    only the times inside the bumps.
    """
    from .road import BumpRoad

    if all(type(rd) is BumpRoad for rd in roads) and len({len(rd.bumps) for rd in roads}) == 1:
        from ._kernel import bump_family_rates

        a = np.array([[b.height for b in rd.bumps] for rd in roads])
        t1 = np.array([[b.t1 for b in rd.bumps] for rd in roads])
        t2 = np.array([[b.t2 for b in rd.bumps] for rd in roads])

        def family(t, time_major=False, out=None, height=False):
            t = np.ascontiguousarray(t, dtype=float)
            if out is None or out.shape != (t.size, a.shape[0]):
                out = np.empty((t.size, a.shape[0]))
            bump_family_rates(out, a, t1, t2, t, height)
            return out if time_major else out.T
        return family

    def each(t, time_major=False, out=None, height=False):
        t = np.asarray(t, float)
        out = np.stack([np.asarray(rd.height(t) if height else rd.rate(t), float) for rd in roads])
        return _c(out.T) if time_major else out
    return each


def _road_rates(roads, t):
    """Road rate of every road at times ``t``: (n_roads, len(t)), m/s."""
    return _rate_evaluator(roads)(t)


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


def _bound_index(loop) -> list:
    """Loop-state indices checked against the divergence bound: displacements (and their estimates)."""
    return [2, 3, 4] + ([7, 8, 9] if loop.n_obs else [])


def _outputs_at(P, z, r, nk, dl, nonlinear):
    """Outputs ``[xb'', xb - xw, xw - w, u]`` (nb, 4) of loop states ``z`` (nb, nz) at road rate ``r`` (nb,)."""
    def mv(W, zk):
        return zk @ W.T if W.ndim == 2 else np.einsum("bij,bj->bi", W, zk)

    sig = z @ P["Sz"] if P["Sz"].ndim == 1 else np.einsum("bi,bi->b", z, P["Sz"])
    phi = saturation(sig, dl) if nonlinear else np.zeros_like(sig)
    y = mv(P["Yz"], z) + r[:, None] * P["Yr"] + phi[:, None] * P["Yphi"]
    return y + mv(P["Yn"], nk) if nk.shape[-1] else y


def _metrics_result(t, peak, ssq, truncated, t_div, y_first, y_last) -> SimResult:
    from .metrics import rms_from_sums

    n_t = t.size
    metrics = {name: {"peak": peak[:, i], "rms": rms_from_sums(ssq[:, i], y_first[:, i], y_last[:, i], n_t)}
               for i, name in enumerate(OUTPUTS)}
    return SimResult(t=t, z=None, x=None, x_hat=None, s=None, w=None, w_dot=None, u=None, sigma=None,
                     f_hat=None, criteria=None, criteria_hat=None, metrics=metrics, truncated=truncated,
                     t_diverged=t_div)


def _stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div) -> SimResult:
    nb, n_t = Z.shape[:2]
    w = np.broadcast_to(rate_of(t, height=True), (nb, n_t))
    r = np.broadcast_to(rate_of(t), (nb, n_t))  # the rate at the grid points themselves
    return _assemble(loops, shared, t, Z, r, w, Ns, truncated, t_div)


def _stack_loops(loops):
    nz = {(lp.nz, lp.Nn.shape[1]) for lp in loops}
    if len(nz) != 1:
        raise ValueError(f"loops in one batch must share their structure; got (states, sensors) {sorted(nz)}")
    return {k: np.stack([getattr(lp, k) for lp in loops]) for k in
            _P_KEYS} | {
        "delta": np.array([lp.delta for lp in loops])}


_CHUNK = 512  # steps of road rate / noise sampled at a time by the numpy engine
_CHUNK_ELEMENTS = 1 << 20  # compiled engine: steps x roads of road rate per chunk (bounds memory)
_MIN_CHUNK = 512  # steps: fewer kernel calls (each a thread launch in a big batch)
_P_KEYS = ("M", "N", "E", "Sz", "Nn", "Yz", "Yr", "Yphi", "Yn")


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
        P = {k: getattr(lp0, k) for k in _P_KEYS}
        P["delta"] = lp0.delta
        dl = lp0.delta
    else:
        P = _stack_loops(loops)
        dl = P["delta"]
    # a per-loop delta enters the stepper through M' = M + E Sz / delta
    st = _stepper_cached(P, dl if shared else dl[:, None, None], dt)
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
        return _metrics_result(t, peak, ssq, truncated, t_div, y0, yk)
    return _stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div)


def _c(a):
    """A C-contiguous, writeable float64 array (one compiled signature for every call)."""
    return np.require(a, dtype=float, requirements=["C", "W"])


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
    k = dict(PhiT=_c(Phi.transpose(0, 2, 1)), WNa=L(st.WN[0]), WNm=L(st.WN[1]), WNb=L(st.WN[2]), WEa=L(st.WE[0]), WEm=L(st.WE[1]),
             WEb=L(st.WE[2]), WNnT=_c(L(st.WNn).reshape((nm, nz, p)).transpose(0, 2, 1)), s_Phi=L(st.s_Phi), s_half=L(st.s_half),
             coef=_c(np.stack(np.broadcast_arrays(*[np.asarray(c, float) for c in st.s_coef]), -1).reshape(nm, 8)),
             sn0=_c(L(st.s_noise[0]).reshape(nm, p)), sn1=_c(L(st.s_noise[1]).reshape(nm, p)), Sz=L(P["Sz"]),
             delta=np.array(np.broadcast_to(np.asarray(dl, float), (nm,)), dtype=float), nonlin=bool(st.nonlinear),
             Y=L(P["Yz"]), Yr=L(P["Yr"]), Yp=L(P["Yphi"]), Yn=L(P["Yn"]))
    st.kernel.update(k)
    return st.kernel


#: blocks (of ``_kernel._BS`` scenarios sharing one loop) from which threads pay for themselves
_PARALLEL_MIN_BLOCKS = 4
#: scenarios of one shared loop from which blocks (padded to ``_kernel._BS``) beat one at a time
_MIN_BLOCK_FILL = 8
#: loops (one scenario each) from which threads pay for themselves
_PARALLEL_MIN_LOOPS = 64


def _run_compiled(loops, roads, shared, P, st, dl, t, dt, z, nb, p, metrics_only, on_divergence,
                  divergence_bound, noise_std, rng):
    from . import _kernel
    from numba import get_num_threads

    n_t = t.size
    nz = z.shape[1]
    K = _kernel_arrays(st, P, dl, shared)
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
    z_first = z.copy()
    n_first = n_last = np.zeros((nb, p))
    threads = get_num_threads() > 1
    if shared and nb >= _MIN_BLOCK_FILL:
        # one loop for the whole batch: blocks of scenarios vectorise across the batch;
        # threads only when there are enough blocks to share out
        par = threads and nb >= _PARALLEL_MIN_BLOCKS * _kernel._BS
        runs = [(_kernel.run_blocks if par else _kernel.run_blocks_serial, ())]
    elif threads and nb >= _PARALLEL_MIN_LOOPS:
        runs = [(_kernel.run_loops, ())]
    else:  # a few loops (or one scenario): each on the calling thread
        runs = [(_kernel.run_single, (np.int64(b), np.int64(b if K["PhiT"].shape[0] > 1 else 0))) for b in range(nb)]
    n_roads = len(roads)
    chunk = max(_MIN_CHUNK, _CHUNK_ELEMENTS // max(n_roads, 1))  # rate buffers stay in cache
    M = tuple(K[k] for k in ("PhiT", "WNa", "WNm", "WNb", "WEa", "WEm", "WEb", "WNnT", "s_Phi", "s_half", "coef",
                             "sn0", "sn1", "Sz", "delta", "nonlin", "Y", "Yr", "Yp", "Yn"))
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
        ssq[~alive] = np.nan  # as the numpy engine: no RMS for a scenario that diverged
        r_end = rate_of(np.array([t[0] + 1e-9 * dt, t[-1] - 1e-9 * dt]))
        r_end = np.broadcast_to(r_end, (nb, 2)) if r_end.shape[0] == 1 else r_end
        y_first = _outputs_at(P, z_first, np.ascontiguousarray(r_end[:, 0]), n_first, dl, st.nonlinear)
        y_last = _outputs_at(P, z, np.ascontiguousarray(r_end[:, 1]), n_last, dl, st.nonlinear)
        return _metrics_result(t, peak, ssq, truncated, t_div, y_first, y_last)
    return _stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div)


def _assemble(loops, shared, t, Z, r, w, Ns, truncated, t_div):
    """Signals of a stored run from the loop state, road rate and noise on the grid.

    Every linear signal (sliding variable, true and estimated outputs, disturbance
    estimate) is one row of a single matrix applied to the stored states in one
    product, then the road-rate and switching terms are added.
    """
    from ._kernel import stored_signals

    lp0 = loops[0]
    no = lp0.n_obs
    nz = lp0.nz
    p = Ns.shape[-1]
    # signals: sigma, the 4 outputs, the 3 estimated criteria (observed loops), f_hat
    z_rows = ("Sz", "Yz") + (("Yhat_z",) if no else ()) + ("Fz",)
    n_rows = (("Yn", 4),) + ((("Yhat_n", 3),) if no else ()) + (("Fn", 1),)

    def mats(lp):
        W = np.vstack([np.reshape(getattr(lp, k), (-1, nz)) for k in z_rows])
        Wn = np.vstack([np.zeros((1, p))] + [np.reshape(getattr(lp, k), (n, p)) for k, n in n_rows])
        zero = np.zeros(3) if no else np.zeros(0)
        cr = np.concatenate([[0.0], lp.Yr, lp.Yhat_r if no else zero, [lp.Fr]])
        cp = np.concatenate([[0.0], lp.Yphi, lp.Yhat_phi if no else zero, [lp.Fphi]])  # f_hat's phi share (Loop.Fphi)
        return W, Wn, cr, cp

    per = [mats(lp) for lp in (loops[:1] if shared else loops)]
    W, Wn, cr, cp = (_c(np.stack([q[i] for q in per])) for i in range(4))
    delta = _c(np.array([lp.delta for lp in (loops[:1] if shared else loops)]))
    nb, n_t = Z.shape[:2]
    r = np.broadcast_to(np.asarray(r, dtype=float), (nb, n_t))
    G = stored_signals(_c(Z), _c(Ns), W, Wn, _c(r[:1] if r.strides[0] == 0 else r),
                       cr, cp, delta, bool(lp0.nonlinear), np.empty((nb, W.shape[1], n_t)))
    o = np.cumsum([0, 1, 4, 3 if no else 0, 1])
    sigma = G[:, 0]
    Y = G[:, o[1]:o[2]]  # (nb, 4, n_t)
    Yh = G[:, o[2]:o[3]]
    f_hat = G[:, o[3]]
    crit = {name: Y[:, i] for i, name in enumerate(CRITERIA)}
    crit_hat = {name: Yh[:, i] for i, name in enumerate(CRITERIA)} if no else None
    u = Y[:, 3]
    from .metrics import rms as _rms  # trapezoidal time average over the run (finite leading part)

    peak = np.nanmax(np.abs(Y), axis=-1) if truncated else np.max(np.abs(Y), axis=-1)
    rms = _rms(Y)
    metrics = {name: {"peak": peak[:, i], "rms": rms[:, i]} for i, name in enumerate(OUTPUTS)}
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
    if n_obs:  # the sensors read the true plant (build_loop's notes); the reference keeps dDy = 0
        from .observer import sensor_matrices

        Cy_t, Dy_t = sensor_matrices(plant, observer.sensors, B)
        if not np.allclose(Dy_t, observer.Dy, rtol=1e-12, atol=0):
            raise ValueError("simulate_reference needs the plant's sensor feedthrough equal to the observer's "
                             f"(Dy {Dy_t[:, 0]} against {observer.Dy[:, 0]}); expected the same B in both")

    def signals(t, z):
        x = z[:5]
        xh = z[5:5 + n_obs] if n_obs else x
        s = z[5 + n_obs:]
        rt = float(road.rate(t))
        if disturbance_estimate == "observer":
            y = Cy_t @ x  # Dy u cancels in the innovation (same feedthrough)
            f_hat = observer.gamma * float(observer.K_obs[0] @ (y - observer.Cy @ xh))
        elif disturbance_estimate == "observer_road_rate":
            y = Cy_t @ x
            f_hat = float(observer.L_eff[4] @ (y - observer.Cy @ xh))
        elif disturbance_estimate == "road_height":
            f_hat = float(xh[4])  # f = D w_hat (Section 2.4)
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
            y = Cy_t @ x + Dy_t[:, 0] * u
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
