"""Chapter 4's assumptions of the Corless-Tu estimator, checked: observability, rank conditions, bounds.

The estimator itself is :mod:`qcar_lib.sim.observer`; this module checks what the
thesis assumes of it (Section 4.2, assumptions 1-6: rank(CB) = rank B, the rank
condition on the invariant zeros, the bounded input rate, stabilisability,
observability, the bound on ||D||) and what follows (the radius of practical
stability), and the rank bound of a single measured output against the
thesis's reported 6.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..model._validate import require_array, require_finite_positive
from ..model.quarter_car import PlantModel, QuarterCarParams, active_matrices, as_plant

__all__ = ["assumption_rows", "invariant_zeros", "unobservable_modes", "uncontrollable_modes", "check_assumptions",
           "single_output_rank_bound", "practical_stability_radius"]


def _sensor_rows(p: QuarterCarParams | PlantModel, B=None) -> dict:
    """sensor name -> (row of Cy (5,), feedthrough Dy) for the plant ``p`` (and input matrix ``B``)."""
    plant = as_plant(p)
    A = plant.A
    B = plant.B if B is None else B
    return {
        "body_displacement": (np.eye(5)[2], 0.0),
        "wheel_displacement": (np.eye(5)[3], 0.0),
        "suspension_travel": (np.array([0, 0, 1.0, -1.0, 0]), 0.0),
        "body_acceleration": (A[0], B[0, 0]),
        "wheel_deflection": (np.array([0, 0, 0, 1.0, -1.0]), 0.0),
        "tyre_compression": (np.array([0, 0, 0, -1.0, 1.0]), 0.0),
        "body_velocity": (np.eye(5)[0], 0.0),
        "wheel_velocity": (np.eye(5)[1], 0.0),
        "road_height": (np.eye(5)[4], 0.0),
    }


def unobservable_modes(A, C, rtol: float = 1e-9) -> np.ndarray:
    """Eigenvalues of ``A`` that fail the PBH test ``rank [A - lI; C] = n`` (unobservable modes).

    The PBH test is used instead of the rank of the observability matrix,
    which is numerically meaningless for matrices such as ``A*`` whose
    eigenvalues span five decades.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    C : array_like, shape (p, n)
        Output matrix.
    rtol : float
        A mode fails the test when the smallest singular value is at most ``rtol`` times the largest (-).

    Returns
    -------
    ndarray, shape (k,)
        The unobservable eigenvalues (complex, 1/s for a continuous-time model); empty when observable.

    Examples
    --------
    >>> unobservable_modes(np.diag([-1.0, -2.0]), [[1.0, 0.0]]).real.tolist()
    [-2.0]
    """
    A = np.asarray(A, float)
    C = np.atleast_2d(np.asarray(C, float))
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        R = np.vstack([A - lam * np.eye(n), C])
        s = np.linalg.svd(R, compute_uv=False)
        if s[-1] <= rtol * s[0]:
            bad.append(lam)
    return np.array(bad, dtype=complex)


def uncontrollable_modes(A, B, rtol: float = 1e-9) -> np.ndarray:
    """Eigenvalues of ``A`` that fail the PBH test ``rank [A - lI, B] = n``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    B : array_like, shape (n, m)
        Input matrix.
    rtol : float
        As in :func:`unobservable_modes` (-).

    Returns
    -------
    ndarray, shape (k,)
        The uncontrollable eigenvalues (complex); empty when controllable.
    """
    return unobservable_modes(np.asarray(A, float).T, np.asarray(B, float).T, rtol)


def invariant_zeros(A, B, C) -> np.ndarray:
    """Invariant zeros of ``(A, B, C, 0)``: the finite ``lambda`` where the Rosenbrock matrix loses rank.

    Computed exactly, as the finite generalized eigenvalues of the pencil
    ``[[A, B], [C, 0]] - lambda [[I, 0], [0, 0]]`` of each square subsystem
    (one output at a time when ``B`` has one column), kept only where the
    full Rosenbrock matrix really drops below ``n + rank B``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    B : array_like, shape (n, m)
        Input matrix.
    C : array_like, shape (p, n)
        Output matrix.

    Returns
    -------
    ndarray, shape (k,)
        The invariant zeros (complex); empty when there are none.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    C = np.atleast_2d(np.asarray(C, float))
    n, m = B.shape
    full_rank = n + np.linalg.matrix_rank(B)
    cands = []
    for i in range(C.shape[0] - m + 1):
        Ci = C[i:i + m]
        M = np.block([[A, B], [Ci, np.zeros((m, m))]])
        N = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((m, n + m))]])
        ev = sla.eig(M, N, right=False)
        cands.extend(ev[np.isfinite(ev)])
    zeros = []
    for lam in cands:
        R = np.block([[A - lam * np.eye(n), B], [C, np.zeros((C.shape[0], m))]])
        s = np.linalg.svd(R, compute_uv=False)
        tol = max(R.shape) * np.finfo(float).eps * s[0] * 1e4
        if np.sum(s > tol) < full_rank and not any(abs(lam - z) < 1e-6 * (1 + abs(lam)) for z in zeros):
            zeros.append(lam)
    return np.array(zeros, dtype=complex)


def _rank_condition(A, B, C, label):
    zeros = invariant_zeros(A, B, C)
    bad = zeros[zeros.real >= -1e-9]
    n = A.shape[0]
    # Rank at lambda = 0, the value the thesis reports ("= 6").
    R0 = np.block([[A, B], [C, np.zeros((C.shape[0], B.shape[1]))]])
    return {"holds": bad.size == 0, "reading": label, "invariant_zeros": zeros.tolist(),
            "rhp_zeros": bad.tolist(), "rank_at_0": int(np.linalg.matrix_rank(R0)),
            "required": int(n + np.linalg.matrix_rank(B))}


def practical_stability_radius(obs: "Observer", w_rate_max: float, Q=None) -> dict:
    """Radius of practical stability of the error dynamics (4.7).

    ``P`` solves ``(A - L Cy)' P + P (A - L Cy) = -Q`` (4.6) with the thesis's
    ``A - L C`` (poles S). ``eta`` bounds ``||D m||``; with ``m`` the input
    estimation error we take the conservative ``eta = ||D|| max|w'|`` (the
    error when ``what = 0``). Radii: the ball outside which ``V' < 0``,
    ``2 eta lmax(P) / lmin(Q)``, and the practical-stability radius
    ``2 eta lmax(P)/lmin(Q) sqrt(lmax(P)/lmin(P))`` (reconstructed, docs/thesis.md).

    Parameters
    ----------
    obs : Observer
        From :func:`qcar_lib.sim.observer.design_observer` (``A``, ``L``, ``Cy``, ``G``).
    w_rate_max : float
        Bound on the road rate ``max |w'|``, m/s (> 0).
    Q : array_like, shape (5, 5), optional
        Right-hand side of (4.6), symmetric positive definite; the identity by default.

    Returns
    -------
    dict
        ``P`` (5, 5), ``eta`` (bound on ``||D m||``), ``decrease_radius`` and ``practical_stability_radius``
        (radii in the state's SI units) and ``lyapunov_residual`` (the norm of the residual of (4.6)).
    """
    w_rate_max = require_finite_positive("w_rate_max", w_rate_max, "m/s")
    Ao = obs.A - obs.L @ obs.Cy
    Q = np.eye(5) if Q is None else require_array("Q", Q, (5, 5))
    P = sla.solve_continuous_lyapunov(Ao.T, -Q)
    lp = np.linalg.eigvalsh((P + P.T) / 2)
    eta = float(np.linalg.norm(obs.G, 2) * w_rate_max)
    ball = 2 * eta * lp.max() / np.linalg.eigvalsh(Q).min()
    return {"P": P, "eta": eta, "decrease_radius": float(ball),
            "practical_stability_radius": float(ball * np.sqrt(lp.max() / lp.min())),
            "lyapunov_residual": float(np.linalg.norm(Ao.T @ P + P @ Ao + Q))}


def assumption_rows(assumptions: dict) -> list[dict]:
    """Table rows of :func:`check_assumptions`: id, statement, verdict, and the numbers behind it.

    Parameters
    ----------
    assumptions : dict
        From :func:`check_assumptions`: id -> ``{'name', 'holds', ...numbers}``.

    Returns
    -------
    list of dict
        Per assumption ``assumption`` (id), ``statement``, ``holds (thesis reading)`` and ``numbers``
        (str, at most 300 characters).
    """
    keep = ("holds", "rank_CB", "rank_CD", "rhp_zeros", "rank_at_0", "required")
    rows = []
    for k, a in assumptions.items():
        numbers = {kk: ({x: y for x, y in vv.items() if x in keep} if isinstance(vv, dict) else vv)
                   for kk, vv in a.items() if kk not in ("name", "holds")}
        rows.append({"assumption": k, "statement": a["name"], "holds (thesis reading)": a["holds"],
                     "numbers": str(numbers)[:300]})
    return rows


def check_assumptions(A, B, Cy, D, w_rate_max: float, eta: float | None = None) -> dict:
    """Assumptions 1-6 of Section 4.3, each with whether it holds and the numbers behind it.

    Where the thesis states an assumption with ``B`` (the control input) while
    Corless and Tu (1998) state it for the unknown-input matrix (here ``D``),
    both readings are returned (keys ``thesis_B`` and ``corless_tu_D``), and
    ``holds`` is the thesis's reading.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
        Control input matrix, 1/kg.
    Cy : array_like, shape (n_y, n)
        Measurement matrix (:func:`sensor_matrices`).
    D : array_like, shape (n, 1)
        Unknown-input matrix (the road rate).
    w_rate_max : float
        Bound on the road rate ``|w'|``, m/s (assumption 3).
    eta : float, optional
        Bound of assumption 6; ``||D||`` by default.

    Returns
    -------
    dict
        ``'1'`` .. ``'6'`` -> dict with ``name`` (the statement), ``holds`` (bool) and the
        ranks, zeros or norms behind it.

    Examples
    --------
    >>> from qcar_lib.sim.observer import sensor_matrices
    >>> A, B, D = active_matrices()
    >>> Cy, _ = sensor_matrices(QuarterCarParams(), "body_displacement")
    >>> a = check_assumptions(A, B, Cy, D, w_rate_max=0.4 * np.pi)
    >>> {k: v["holds"] for k, v in a.items()}
    {'1': False, '2': False, '3': True, '4': False, '5': True, '6': True}
    >>> a["5"]["rank_obsv"], a["4"]["rank_ctrb"]      # the road mode: observable, not controllable
    (5, 4)
    """
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Cy, D))
    out = {}
    r = lambda M: int(np.linalg.matrix_rank(M))  # noqa: E731
    a1b = {"rank_CB": r(C @ B), "rank_B": r(B)}
    a1b["holds"] = a1b["rank_CB"] == a1b["rank_B"]
    a1d = {"rank_CD": r(C @ D), "rank_D": r(D)}
    a1d["holds"] = a1d["rank_CD"] == a1d["rank_D"]
    out["1"] = {"name": "rank(CB) = rank B", "holds": a1b["holds"], "thesis_B": a1b,
                "corless_tu_D": a1d}
    a2b = _rank_condition(A, B, C, "B")
    a2d = _rank_condition(A, D, C, "D")
    out["2"] = {"name": "rank [[A - lI, B], [C, 0]] = n + rank B for Re l >= 0",
                "holds": a2b["holds"], "thesis_B": a2b, "corless_tu_D": a2d}
    out["3"] = {"name": "w bounded", "holds": bool(np.isfinite(w_rate_max)),
                "bound_w_rate": float(w_rate_max)}
    unc = uncontrollable_modes(A, B)
    out["4"] = {"name": "(A, B) controllable", "holds": unc.size == 0,
                "rank_ctrb": r(ct.ctrb(A, B)), "n": A.shape[0],
                "uncontrollable_modes": unc.tolist()}
    uno = unobservable_modes(A, C)
    out["5"] = {"name": "(A, C) observable", "holds": uno.size == 0,
                "rank_obsv": r(ct.obsv(A, C)), "n": A.shape[0],
                "unobservable_modes": uno.tolist()}
    nd = float(np.linalg.norm(D, 2))
    eta = nd if eta is None else float(eta)
    out["6"] = {"name": "||D|| <= eta", "holds": nd <= eta, "norm_D": nd, "eta": eta}
    return out


def single_output_rank_bound(p: QuarterCarParams = QuarterCarParams(), B=None) -> dict:
    """The rank condition at ``lambda = 0`` for every single-output sensor, against the thesis's 6.

    ``acker(A*', C', S)`` (Section 5.1) and the scalar observer gain ``K = 50``
    imply one measured output. The road row of ``A`` and ``B`` is zero (eq. 2.24),
    so ``[A, B]`` has rank at most 4 and ``rank [[A, B], [C, 0]] <= 4 + p`` at
    ``lambda = 0``: one output gives at most 5, the thesis reports 6.

    Returns
    -------
    dict
        ``bound`` (4 + 1), ``reported`` (6, Chapter 4), ``rank_top`` (rank of ``[A, B]``)
        and ``ranks``: sensor name -> computed rank at 0 with that sensor alone.

    Parameters
    ----------
    p : QuarterCarParams
        Plant parameters (SI); Table 2.1 by default.
    B : array_like, shape (5, 1), optional
        Input matrix (1/kg); the corrected B by default.
    """
    A, B0, _ = active_matrices(p)
    B = B0 if B is None else B
    ranks = {}
    for name, (row, _) in sorted(_sensor_rows(p, B).items()):
        R0 = np.block([[A, B], [row[None, :], np.zeros((1, 1))]])
        ranks[name] = int(np.linalg.matrix_rank(R0))
    top = int(np.linalg.matrix_rank(np.hstack([A, B])))
    return {"bound": top + 1, "reported": 6, "rank_top": top, "ranks": ranks}
