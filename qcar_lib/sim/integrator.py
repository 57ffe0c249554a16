"""The fixed-step integrator's rules and matrices: grid, step-size rules, phi-functions.

The scheme is an exponential Runge-Kutta method of order 3 on a fixed grid
(the module docstring of :mod:`qcar_lib.sim.simulate` states it). This module
holds what a loop and a step determine, computed once and cached: the matrix
exponential of the step and its phi-functions, the weights of the forcing
quadrature and the stages of the sliding variable (:class:`Stepper`); and the
rules every entry point applies to ``dt`` (:func:`grid`, :func:`max_step`,
:func:`resolving_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.linalg as sla

from ._memo import LRU
from ..model._validate import require_finite_positive
from .loop import Loop

__all__ = ["grid", "max_step", "resolving_step", "Stepper", "SigmaStages", "stepper_cached", "kernel_array"]

#: the loop matrices the stepper and the kernels read (:class:`~qcar_lib.sim.loop.Loop` fields)
LOOP_KEYS = ("M", "N", "E", "Sz", "Nn", "Yz", "Yr", "Yphi", "Yn")


def max_step(loop: Loop) -> float:
    """Largest step (s) that resolves the boundary layer: ``delta / |Sz . E|``.

    Inside the layer ``sigma' = (Sz . E) sigma / delta + ...`` (for PISMC
    ``Sz . E = -rho``), so the layer's time constant is ``delta / |rho|``; the
    explicit part of the scheme needs ``dt`` at or below it. Infinite for a
    linear loop.

    Parameters
    ----------
    loop : Loop
        From :func:`qcar_lib.sim.loop.build_loop`.

    Returns
    -------
    float
        The step, s; ``inf`` for a linear loop.
    """
    g = abs(float(np.dot(loop.Sz, loop.E)))
    return math.inf if g == 0 else loop.delta / g


def resolving_step(loop: Loop, dt: float) -> float:
    """``dt`` divided by the smallest whole number that makes it resolve the boundary layer.

    Keeps every grid point of ``dt`` (so road edges stay on the grid).

    Parameters
    ----------
    loop : Loop
        From :func:`qcar_lib.sim.loop.build_loop`.
    dt : float
        The requested step, s (> 0).

    Returns
    -------
    float
        ``dt / n``, s, with the smallest whole ``n >= 1`` such that the step is at most :func:`max_step`.
    """
    dt = require_finite_positive("dt", dt, "s")
    return dt / max(1, math.ceil(dt / max_step(loop) - 1e-12))


def grid(t_end: float, dt: float, edges=()) -> np.ndarray:
    """The fixed time grid ``0, dt, ..., t_end`` (s); raises unless every road edge is a grid point.

    Parameters
    ----------
    t_end : float
        End of the grid, s (> 0, a whole multiple of ``dt``).
    dt : float
        Step, s (> 0).
    edges : sequence of float
        Times, s, that must be grid points (a road's :attr:`~qcar_lib.model.road.RoadProfile.edges`).

    Returns
    -------
    ndarray, shape (round(t_end / dt) + 1,)
        The grid, s.

    Raises
    ------
    ValueError
        ``t_end`` or ``dt`` not finite positive, ``t_end/dt`` not an integer, or
        an edge of the road (e.g. a bump start) between grid points.

    Examples
    --------
    >>> grid(1.0, 0.25, edges=(0.5,)).tolist()
    [0.0, 0.25, 0.5, 0.75, 1.0]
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
class Stepper:
    """What one step of the scheme needs, precomputed for one loop (or a stack of loops, leading axis).

    With ``M' = M + E Sz / delta`` (phi's slope at 0 in the linear part) and the
    phi-functions ``phi_k(M' dt)`` (:func:`_phi_functions`), one step from ``z0`` is::

        z1 = Phi z0 + sum_j road_weights[j] r_j + sum_j psi_weights[j] psi_j + noise_weights n

    with ``r_j``, ``psi_j`` the road rate and ``psi = phi - sigma/delta`` at the step's
    start, middle and end (j = 0, 1, 2: the exact integral of the forcing against the
    quadratic through them), and ``psi`` at the middle and the end predicted by Kutta's
    third-order stages from the sliding variable's rows ``sigma_Phi_half``,
    ``sigma_Phi`` and the scalar :class:`SigmaStages`.
    """

    Phi: np.ndarray  # (nz, nz): e^{M' dt}
    road_weights: tuple  # 3 x (nz,): the road rate at the step's start, middle, end
    psi_weights: tuple  # 3 x (nz,): psi at the step's start, middle, end
    sigma_Phi: np.ndarray  # (nz,): Sz e^{M' dt}, sigma at the end from the start state
    sigma_Phi_half: np.ndarray  # (nz,): Sz e^{M' dt/2}, sigma at the middle
    sigma_stages: "SigmaStages"  # scalars (or per-loop arrays) of the two stages
    nonlinear: bool
    noise_weights: np.ndarray  # (nz, p): the noise held over the step (zero-order hold)
    sigma_noise: tuple  # (p,) x 2: the noise's share in sigma at the middle and at the end
    kernel: dict = field(default_factory=dict)  # the kernels' arrays, built once (cache)


class SigmaStages(NamedTuple):
    """The scalar weights of Kutta's stages for the sliding variable (:class:`Stepper`).

    ``sigma_mid = sigma_Phi_half . z0 + mid_road0 r0 + mid_psi0 psi0 + mid_road_slope (r_mid - r0)``;
    ``sigma_end = sigma_Phi . z0 + end_road0 r0 + end_road_mid r_mid + end_road1 r1 + end_psi0 psi0
    + end_psi_slope (psi_mid - psi0)``; plus the noise rows ``sigma_noise``.
    """

    mid_road0: object
    mid_psi0: object
    mid_road_slope: object
    end_road0: object
    end_road_mid: object
    end_road1: object
    end_psi0: object
    end_psi_slope: object


_STEPPER_CACHE = LRU(32)  # loops: a study sweeps a few; each entry holds a few (nz, nz) matrices


def _cache_key(arrays, dt):
    """Bytes of the loop matrices (and their shapes) and the step: what a stepper is a function of."""
    parts = [float(dt)]
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        parts.append((a.shape, a.tobytes()))
    return tuple(parts)


def stepper_cached(P, delta, dt) -> "Stepper":
    """:func:`_stepper` for the loop matrices ``P`` (dict), from an LRU cache keyed on their bytes and ``dt``.

    The matrix exponentials (phi-functions) of a loop are what a single run spends
    most of its time on; a loop simulated again (another road, another call) reuses
    them. The cached arrays are read-only, so no caller can change a cached entry.

    Parameters
    ----------
    P : dict of str to ndarray
        The loop matrices named in :data:`LOOP_KEYS` (:class:`~qcar_lib.sim.loop.Loop` fields; a batch
        axis allowed in front).
    delta : float or ndarray
        Boundary layer of the loop (unit of sigma).
    dt : float
        Step, s.

    Returns
    -------
    Stepper
        The step's matrix exponentials and weights, read-only.
    """
    key = _cache_key([P[k] for k in LOOP_KEYS] + [delta], dt)
    st = _STEPPER_CACHE.get(key)
    if st is not None:
        return st
    st = _stepper(P["M"], P["N"], P["E"], P["Sz"], delta, dt, P["Nn"])
    for name in ("Phi", "sigma_Phi", "sigma_Phi_half", "noise_weights"):
        getattr(st, name).setflags(write=False)
    for a in st.road_weights + st.psi_weights + st.sigma_noise + tuple(np.asarray(c) for c in st.sigma_stages):
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    return _STEPPER_CACHE.put(key, st)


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
    stages = SigmaStages(
        h2 * sv(H1, N), h2 * sv(H1, E), h2 * sv(H2, N),  # midpoint stage
        sv(Wa, N), sv(Wm, N), sv(Wb, N),  # end stage, road part (exact quadratic)
        dt * sv(P1, E), 4 * dt * sv(P2, E),  # end stage, Kutta's psi extrapolation
    )
    # measurement noise held over the step (zero-order hold): integral = dt phi1 Nn n
    WNn = dt * np.einsum("...ij,...jk->...ik", P1, Nn)
    s_noise = (h2 * np.einsum("...i,...ij,...jk->...k", Sz, H1, Nn),
               np.einsum("...i,...ik->...k", Sz, WNn))
    return Stepper(P0, WN, WE, s_Phi, s_half, stages, nl, WNn, s_noise)


def kernel_array(a):
    """A C-contiguous, writeable float64 array (one compiled signature for every call).

    Parameters
    ----------
    a : array_like
        Any shape.

    Returns
    -------
    ndarray
        ``a`` as C-contiguous, writeable float64 (a copy only when needed).
    """
    return np.require(a, dtype=float, requirements=["C", "W"])
