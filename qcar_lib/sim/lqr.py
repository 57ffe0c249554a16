"""LQR design (thesis Section 5.1.1, eqs. 5.3-5.4) and the derivation of the printed K.

The thesis prints ``K = [30.3 0 -2652.6 -99.3 -6530.2]`` "calculated" by LQR
with ``Q = 100 I``, ``R = 0.1``. On the 5-state model of eq. (2.24) the road
mode (eigenvalue 0) is uncontrollable, so no stabilising Riccati solution
exists. The printed gain is reproduced (to 0.05 %) by LQR on ``(A*, B)`` with
``A* = A - T H / R`` (eq. 3.21), ``H``, ``T`` of Section 5.1.1 and the same
``R = 0.1``. python-control's convention is ``u = -K x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._memo import array_memo
from ..model._validate import require_array, require_choice, require_finite_positive, require_normal_positive
from ..model.quarter_car import PlantModel, QuarterCarParams, active_matrices, as_plant
from ..model.options import OPTIONS

__all__ = ["K_PRINTED", "H_THESIS", "T_THESIS", "Q_WEIGHT", "R_WEIGHT", "MAX_WEIGHT_RATIO", "LQRDesign",
           "a_star", "design_lqr", "derivation_candidates"]

K_PRINTED = np.array([[30.3, 0.0, -2652.6, -99.3, -6530.2]])  # Section 5.1.1, "Matrix K"
H_THESIS = np.array([[100.0, 0.15, 0.4, 0.2, 0.8]])  # Section 5.1.1, H (eq. 3.22)
T_THESIS = np.array([[100.0, 0.1, 0.4, 0.1, 0.3]]).T  # Section 5.1.1, T (eq. 3.23)
Q_WEIGHT = 100.0  # Section 5.1.1: q1 = ... = q5 = 1x10^2
R_WEIGHT = 0.1  # Section 5.1.1: R = [0.1]
#: the largest q_weight / r_weight accepted (the thesis's is 1e3). The gain grows like
#: sqrt(q/r); beyond 1e12 its fastest closed-loop pole is over 1e6 times the car's modes and the
#: Riccati solver loses its accuracy (measured: 1e15 fails in the Schur reordering, 1e301 finds
#: no finite solution), so a larger ratio is refused with this name instead of a LinAlgError
MAX_WEIGHT_RATIO = 1e12


def a_star(A: np.ndarray, H=H_THESIS, T=T_THESIS, r_weight: float = R_WEIGHT) -> np.ndarray:
    """``A* = A - T H / R``, eq. (3.21) (Yoshimura et al. 2002).

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix (eq. 2.24).
    H : array_like, shape (1, n)
        Section 5.1.1 values by default.
    T : array_like, shape (n, 1)
        Section 5.1.1 values by default.
    r_weight : float
        The input weight ``R`` (> 0; Section 5.1.1: 0.1).

    Returns
    -------
    ndarray, shape (n, n)

    Examples
    --------
    The (1, 1) entry is ``-cb/mb - T1 H1 / R = -1000/290 - 100 x 100 / 0.1``:

    >>> A, _, _ = active_matrices()
    >>> round(float(a_star(A)[0, 0]), 3), round(-1000 / 290 - 100 * 100 / 0.1, 3)
    (-100003.448, -100003.448)
    """
    r = require_finite_positive("r_weight", r_weight)
    H = require_array("H", H, (1, A.shape[0]))
    T = require_array("T", T, (A.shape[0], 1))
    return A - T @ H / r


def _newton_kleinman(A, B, Q, r, S, iterations: int = 4):
    """Refine a Riccati solution by Newton-Kleinman steps (Kleinman 1968).

    ``A*`` spans five decades (an eigenvalue near -1e5, a barely controllable
    pair near 0), and the Schur-based solver leaves a relative residual near
    1e-4; each step solves ``(A - B K)' S + S (A - B K) = -(Q + K' R K)``
    and converges quadratically from a stabilising start.
    """
    best, best_res = S, _care_residual(A, B, Q, r, S)
    for _ in range(iterations):
        if best_res < 1e-13:  # already at rounding level (a well-conditioned problem)
            break
        K = B.T @ S / r
        Ak = A - B @ K
        S = sla.solve_continuous_lyapunov(Ak.T, -(Q + r * K.T @ K))
        S = (S + S.T) / 2
        res = _care_residual(A, B, Q, r, S)
        if res < best_res:
            best, best_res = S, res
    return best


def _care_residual(A, B, Q, r, S) -> float:
    R = A.T @ S + S @ A - S @ B @ B.T @ S / r + Q
    scale = np.linalg.norm(A.T @ S) + np.linalg.norm(S @ B @ B.T @ S / r) + np.linalg.norm(Q)
    return float(np.linalg.norm(R) / scale)


@dataclass(frozen=True)
class LQRDesign:
    """Result of :func:`design_lqr`.

    Attributes
    ----------
    K : ndarray, shape (1, 5)
        State feedback for ``u = -K x`` (N per state unit).
    S : ndarray
        Riccati solution of the design model (shape (5, 5), or (4, 4) for 'passive4').
    design_poles : ndarray
        Closed-loop poles of the design model, ``eig(A_d - B_d K)``, 1/s.
    closed_loop_poles : ndarray, shape (5,)
        Poles of the real plant under ``u = -K x``, ``eig(A - B K)`` (includes the
        road integrator at 0), 1/s.
    riccati_residual : float
        ``||A_d'S + S A_d - S B R^-1 B' S + Q||_F`` relative to the sum of the
        norms of its terms (after Newton-Kleinman refinement).
    design_model : str
        ``'A_star'`` or ``'passive4'`` (option ``lqr_design_model``).
    """

    K: np.ndarray
    S: np.ndarray
    design_poles: np.ndarray
    closed_loop_poles: np.ndarray
    riccati_residual: float
    design_model: str


def design_lqr(p: QuarterCarParams | PlantModel = QuarterCarParams(), q_weight: float = Q_WEIGHT,
               r_weight: float = R_WEIGHT, design_model: str = "A_star", H=H_THESIS, T=T_THESIS,
               b_matrix_choice: str | None = None, q_diag=None) -> LQRDesign:
    """LQR gain for the quarter car, eqs. (5.3)-(5.4), on a named design model.

    Parameters
    ----------
    p : QuarterCarParams or PlantModel
        Plant parameters (SI), Table 2.1 by default; or the model already built
        (:func:`qcar_lib.model.quarter_car.plant_model`), as :func:`qcar_lib.sim.design.make_design` passes it.
    q_weight : float
        State weight, ``Q = q_weight * I`` (Section 5.1.1: 100).
    r_weight : float
        Input weight ``R`` (Section 5.1.1: 0.1), also the ``R`` of ``A*`` (3.21).
    design_model : {'A_star', 'passive4'}
        See :data:`qcar_lib.model.options.OPTIONS`.
    H, T : array_like
        The matrices of eq. (3.21) (Section 5.1.1 values by default).
    b_matrix_choice : {'corrected', 'as_printed'}, optional
        See :func:`qcar_lib.model.quarter_car.b_matrix`; by default the plant model's (``'corrected'`` for parameters).
    q_diag : array_like, optional
        Per-state weights (5 values, or 4 for 'passive4'), overriding ``q_weight``
        (used by the weight tuning of appendix A1).

    Returns
    -------
    LQRDesign
        The gain ``K`` (1, 5) of ``u = -K x`` and the design's poles and residual.

    Raises
    ------
    ValueError
        A weight not finite and positive, an unknown ``design_model``, or a bad ``q_diag``.

    Examples
    --------
    The printed K of Section 5.1.1 is reproduced to 0.05 % of its largest entry:

    >>> d = design_lqr()
    >>> d.K.shape, d.K.round(1).tolist()
    ((1, 5), [[30.3, 0.0, -2652.1, -99.3, -6531.0]])
    >>> float(np.abs(d.K - K_PRINTED).max() / np.abs(K_PRINTED).max()) < 5e-4
    True
    >>> bool((d.design_poles.real < 0).all()), d.riccati_residual < 1e-9
    (True, True)
    """
    q = require_normal_positive("q_weight", q_weight)
    r = require_normal_positive("r_weight", r_weight)
    if q / r > MAX_WEIGHT_RATIO:
        raise ValueError(f"q_weight / r_weight = {q!r} / {r!r} = {q / r:.3g} is over {MAX_WEIGHT_RATIO:g} "
                         "(qcar_lib.sim.lqr.MAX_WEIGHT_RATIO says why); expected a smaller q_weight or a larger r_weight "
                         f"(the thesis's (5.3): {Q_WEIGHT!r} / {R_WEIGHT!r})")
    require_choice("design_model", design_model, OPTIONS["lqr_design_model"][0])
    plant = as_plant(p, b_matrix_choice)
    A, B = plant.A, plant.B
    if design_model == "A_star":
        Ad, Bd = a_star(A, H, T, r), B
    else:
        Ad, Bd = A[:4, :4], B[:4]
    if q_diag is None:
        Q = q * np.eye(Ad.shape[0])
    else:
        qd = require_array("q_diag", q_diag, (None,))
        if qd.size < Ad.shape[0] or np.any(qd <= 0):
            raise ValueError(f"q_diag must hold {Ad.shape[0]} positive weights; got {qd!r}")
        Q = np.diag(qd[: Ad.shape[0]])
    try:
        S, E, residual = _riccati(Ad, Bd, Q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"q_weight = {q!r}, r_weight = {r!r}: the Riccati equation (5.3) on the "
                         f"{design_model!r} model has no accurate solution ({str(exc)[:200]}); expected weights nearer "
                         f"the thesis's {Q_WEIGHT!r} / {R_WEIGHT!r}") from None
    Kd = Bd.T @ S / r
    K = np.zeros((1, 5))
    K[:, : Kd.shape[1]] = Kd
    return LQRDesign(K=K, S=S, design_poles=E, closed_loop_poles=np.linalg.eigvals(A - B @ K),
                     riccati_residual=residual, design_model=design_model)


@array_memo(maxsize=64)
def _riccati(Ad, Bd, Q, r):
    """The refined Riccati solution S of (5.3), the design poles eig(Ad - Bd K) (1/s), its residual.

    A pure function of its arguments, remembered (:func:`qcar_lib.sim._memo.array_memo`): the sweeps and
    the multiverse solve the same few equations many times.
    """
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    _, S, _ = ct.lqr(Ad, Bd, Q, r)
    S = _newton_kleinman(Ad, Bd, Q, r, np.asarray(S))
    Kd = Bd.T @ S / r
    return np.asarray(S), np.asarray(np.linalg.eigvals(Ad - Bd @ Kd)), _care_residual(Ad, Bd, Q, r, S)


def derivation_candidates(p: QuarterCarParams = QuarterCarParams(), q_weight: float = Q_WEIGHT,
                          r_weight: float = R_WEIGHT) -> list[dict]:
    """Every reading of "K calculated by LQR" tried against the printed K (Section 5.1.1).

    Returns one row per reading: ``reading``, ``K`` (or None when no
    stabilising solution exists), ``max_abs_dev`` (N per state unit) and
    ``max_rel_dev`` (relative to max |K_printed|), and ``note``.

    Parameters
    ----------
    p : QuarterCarParams
        Plant parameters (SI); Table 2.1 by default.
    q_weight : float
        State weight q of Q = q I (5.3), -.
    r_weight : float
        Input weight R (5.3), -.

    Returns
    -------
    list of dict
        One row per reading: ``reading`` (str), ``K`` (ndarray, shape (5,), or None), ``max_abs_dev``
        (N per state unit; NaN when unsolved), ``max_rel_dev`` (-) and ``note`` (str).
    """
    A, B, _ = active_matrices(p)
    scale = float(np.max(np.abs(K_PRINTED)))
    rows = []
    readings = [
        ("LQR on (A*, B), A* = A - T H / R (eq. 3.21)", "A_star", "corrected"),
        ("LQR on (A*, B) with the printed B typo (5.2)", "A_star", "as_printed"),
        ("LQR on the 4 vehicle states (A4, B4)", "passive4", "corrected"),
    ]
    for name, model, bm in readings:
        d = design_lqr(p, q_weight, r_weight, model, b_matrix_choice=bm)
        dev = np.abs(d.K - K_PRINTED)
        rows.append({"reading": name, "K": d.K[0], "max_abs_dev": float(dev.max()),
                     "max_rel_dev": float(dev.max() / scale), "note": ""})
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    try:
        ct.lqr(A, B, q_weight * np.eye(5), r_weight)
        note = "solved (unexpected)"
    except Exception as exc:  # python-control raises when no stabilising solution exists
        note = f"no stabilising solution: {type(exc).__name__}"
    rows.append({"reading": "LQR on the 5-state (A, B) of eq. (2.24)", "K": None,
                 "max_abs_dev": float("nan"), "max_rel_dev": float("nan"), "note": note})
    return rows
