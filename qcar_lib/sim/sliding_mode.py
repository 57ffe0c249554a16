"""Chapter 3's theory of the sliding mode, as computations: (3.7), (3.8), Theorem 1, Theorem 2.

The controllers themselves (the law (3.17) and its linear form) are in
:mod:`qcar_lib.sim.controllers`; this module holds what the thesis proves about
them: the equivalent control (3.7), the sliding dynamics (3.8), the ball of
bounded stability of Theorem 1 (Section 3.2.2) and the reaching condition of
Theorem 2 checked on a trajectory.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..model._validate import require_array, require_finite
from .controllers import _require_stable_gain, check_sliding_matrix

__all__ = ["equivalent_control", "sliding_dynamics", "theorem1", "reaching_condition"]


def equivalent_control(x, f, K, C, B):
    """Equivalent control (3.7): ``u_eq = K x - (CB)^-1 C f``. ``x, f`` shape (..., 5).

    Parameters
    ----------
    x : array_like, shape (..., 5)
        State ``[xb', xw', xb, xw, w]`` (m/s, m/s, m, m, m).
    f : array_like, shape (..., 5)
        Disturbance vector ``f = D w'`` (``w'`` in m/s in the last entry).
    K : array_like, shape (1, 5)
        Gain of ``u = K x``.
    C : array_like, shape (1, 5)
        Sliding-surface matrix.
    B : array_like, shape (5, 1)
        Input matrix, 1/kg.

    Returns
    -------
    ndarray, shape (...)
        Force, N.

    Examples
    --------
    Closed form: ``30.3 x 0.1 - 5000 x 1 / CB`` with ``CB = 200/290 - 500/59``:

    >>> from qcar_lib.sim.controllers import C_THESIS
    >>> from qcar_lib.model.quarter_car import active_matrices
    >>> _, B, _ = active_matrices()
    >>> K = np.array([[30.3, 0.0, -2652.6, -99.3, -6530.2]])
    >>> u = equivalent_control([0.1, 0, 0, 0, 0], [0, 0, 0, 0, 1.0], K, C_THESIS, B)
    >>> round(float(u), 6), round(30.3 * 0.1 - 5000 / (200 / 290 - 500 / 59), 6)
    (645.297267, 645.297267)
    """
    cb = check_sliding_matrix(C, B)
    return np.asarray(x) @ np.asarray(K)[0] - (np.asarray(f) @ np.asarray(C)[0]) / cb


def sliding_dynamics(A, B, C, K):
    """Sliding-mode dynamics (3.8): returns ``(A + B K, I - B (CB)^-1 C)``.

    On ``sigma = 0``: ``x' = (A + B K) x + (I - B (CB)^-1 C) f``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    C : array_like, shape (1, n)
    K : ndarray, shape (1, n)

    Returns
    -------
    A_tilde : ndarray, shape (n, n)
        ``A + B K``, 1/s and 1/s^2 entries as ``A``.
    projector : ndarray, shape (n, n)
        ``I - B (CB)^-1 C``; ``C`` times it is zero (the disturbance left on the surface
        is the part ``C`` cannot see).

    Examples
    --------
    >>> from qcar_lib.sim.controllers import C_THESIS
    >>> from qcar_lib.model.quarter_car import active_matrices
    >>> A, B, _ = active_matrices()
    >>> K = np.array([[30.3, 0.0, -2652.6, -99.3, -6530.2]])
    >>> A_tilde, proj = sliding_dynamics(A, B, C_THESIS, K)
    >>> A_tilde.shape, bool(np.allclose(C_THESIS @ proj, 0.0, atol=1e-9))
    ((5, 5), True)
    """
    cb = check_sliding_matrix(C, B)
    n = A.shape[0]
    return A + B @ K, np.eye(n) - B @ C / cb


def theorem1(A, B, C, K, w_max: float, w_rate_max: float, Q=None) -> dict:
    """Theorem 1 (Section 3.2.2) as a computation: the radius of the ball of bounded stability.

    On the 5-state model ``A + B K`` keeps the road integrator at 0, so the
    Lyapunov equation ``A~' P + P A~ = -Q`` of (3.14) has no solution there.
    The theorem is applied to the 4 vehicle states, where the road enters
    as a bounded disturbance: on ``sigma = 0``,
    ``x4' = A~4 x4 + a_w w + b_f w'`` with ``A~4 = (A + B K)[:4, :4]``,
    ``a_w = (A + B K)[:4, 4]`` and ``b_f = [(I - B (CB)^-1 C) D][:4]``, so
    ``||F~|| <= beta1 = ||a_w|| w_max + ||b_f|| w_rate_max`` and
    ``eta = 2 beta1 ||P|| / lambda_min(Q)`` (eq. 3.15 ff.).

    Parameters
    ----------
    A : ndarray, shape (5, 5)
    B : ndarray, shape (5, 1)
    C : array_like, shape (1, 5)
        Sliding-surface matrix.
    K : ndarray, shape (1, 5)
        Gain of ``u = K x``, stable on the vehicle modes.
    w_max : float
        Bound on the road height |w|, m.
    w_rate_max : float
        Bound on the road rate |w'|, m/s (the beta of Assumption ii).
    Q : ndarray (4, 4), optional
        Positive definite; identity by default.

    Returns
    -------
    dict
        ``P`` (4, 4), ``beta1`` (bound on the disturbance on the surface), ``eta`` (radius of
        the ball, in the norm of the SI vehicle state), ``poles`` (4,) of ``A + B K`` (1/s)
        and ``lyapunov_residual``.

    Raises
    ------
    ValueError
        ``K`` not stabilising, or ``Q`` not symmetric positive definite.

    Examples
    --------
    RP1 (``w_max = 0.1 m``, ``max |w'| = 0.4 pi m/s``) under the thesis's C and printed K:

    >>> import math
    >>> from qcar_lib.sim.controllers import C_THESIS
    >>> from qcar_lib.model.quarter_car import active_matrices
    >>> A, B, _ = active_matrices()
    >>> K = np.array([[30.3, 0.0, -2652.6, -99.3, -6530.2]])
    >>> t1 = theorem1(A, B, C_THESIS, K, w_max=0.1, w_rate_max=0.4 * math.pi)
    >>> t1["P"].shape, t1["lyapunov_residual"] < 1e-8, t1["eta"] > 0
    ((4, 4), True, True)
    """
    w_max = require_finite("w_max", w_max, "m")
    w_rate_max = require_finite("w_rate_max", w_rate_max, "m/s")
    Atil, Ip = sliding_dynamics(A, B, C, K)
    poles = _require_stable_gain(A, B, K)
    A4 = Atil[:4, :4]
    Q = np.eye(4) if Q is None else require_array("Q", Q, (4, 4))
    if np.any(np.linalg.eigvalsh((Q + Q.T) / 2) <= 0):
        raise ValueError("Q must be symmetric positive definite")
    P = sla.solve_continuous_lyapunov(A4.T, -Q)
    D = np.zeros((5, 1))
    D[4, 0] = 1.0
    a_w = Atil[:4, 4]
    b_f = (Ip @ D)[:4, 0]
    beta1 = np.linalg.norm(a_w) * abs(w_max) + np.linalg.norm(b_f) * abs(w_rate_max)
    eta = 2 * beta1 * np.linalg.norm(P, 2) / np.linalg.eigvalsh(Q).min()
    return {"P": P, "beta1": float(beta1), "eta": float(eta), "poles": poles,
            "lyapunov_residual": float(np.linalg.norm(A4.T @ P + P @ A4 + Q))}


def reaching_condition(sigma, sigma_dot, delta) -> dict:
    """Theorem 2 checked on a trajectory: ``sigma sigma' < 0`` wherever ``|sigma| > delta``.

    Parameters
    ----------
    sigma, sigma_dot : array_like, shape (n_t,)
        Sliding variable and its rate (per s) along a trajectory.
    delta : float
        Boundary-layer thickness (unit of ``sigma``).

    Returns
    -------
    dict
        ``outside`` (samples with ``|sigma| > delta``), ``violations`` (of
        those, how many have ``sigma sigma' >= 0``), ``holds`` (bool) and
        ``max_abs_sigma``.

    Examples
    --------
    >>> reaching_condition([40.0, 20.0, -20.0, 5.0], [-1.0, -1.0, 1.0, 1.0], 15.0)
    {'outside': 3, 'violations': 0, 'holds': True, 'max_abs_sigma': 40.0}
    >>> reaching_condition([40.0, 20.0], [-1.0, 2.0], 15.0)["violations"]   # moving away at 20
    1
    """
    sigma = np.asarray(sigma, dtype=float)
    prod = sigma * np.asarray(sigma_dot, dtype=float)
    outside = np.abs(sigma) > delta
    viol = int(np.count_nonzero(outside & (prod >= 0)))
    return {"outside": int(np.count_nonzero(outside)), "violations": viol,
            "holds": viol == 0, "max_abs_sigma": float(np.max(np.abs(sigma)))}
