"""The controllers of the thesis, one interface: passive, LQR (eq. 5.4) and PISMC (eqs. 3.4, 3.17).

PI sliding surface (3.4)::

    sigma(t) = C x(t) - s(t),   s' = (C A + C B K) x,   s(0) = 0

and control law (3.17)::

    u = K x - (CB)^-1 C f - (CB)^-1 rho sigma / (|sigma| + delta)

What the thesis proves about this law (equivalent control (3.7), sliding
dynamics (3.8), Theorems 1 and 2) is in :mod:`qcar_lib.sim.sliding_mode`.

Sign convention: here ``K`` is the gain of ``u = K x`` with ``A + B K``
stable, as in Chapter 3. The LQR gain ``K_lqr`` (``u = -K_lqr x``, eq. 5.4) is
used as printed, ``K = +K_lqr``, under the default (literal) option
``k_sign = 'as_printed'``, and maps to ``K = -K_lqr`` under the correction
``k_sign = 'lqr'``. The force ``u`` (N) acts upward on the body and downward on
the wheel (:mod:`qcar_lib.model.quarter_car`).

Names
-----
Each controller has a ``name``, the identifier used in code, options and
results (``'passive'``, ``'lqr'``, ``'pismc'``: lower case, as every option
value), and a ``label``, how a reader sees it in tables and figures
(``'passive'``, ``'LQR'``, ``'PISMC'``). :data:`CONTROLLERS` lists the names,
:data:`LABELS` maps names to labels.

Interface
---------
:class:`Passive`, :class:`LQR` and :class:`PISMC` share one interface: the
state (or its estimate) ``x_hat`` (shape (..., 5)), the disturbance estimate
``f_hat`` (shape (...)) and their internal state ``s`` (shape (..., n_internal))
in, force out (N)::

    u = controller.force(t, x_hat, f_hat, s)
    s_dot = controller.internal_rate(t, x_hat, f_hat, s)

and :meth:`linear_form` exposes the same law as matrices for the fast
simulator (:mod:`qcar_lib.sim.loop`), which tests check against ``force``.

Examples
--------
>>> from qcar_lib.sim.controllers import LQR
>>> LQR([[1.0, 0.0, 0.0, 0.0, 0.0]]).force(0.0, [0.2, 0.0, 0.0, 0.0, 0.0], 0.0, [])
np.float64(-0.2)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model._validate import require_array, require_choice, require_finite, require_finite_positive
from ..model.options import OPTIONS

__all__ = ["C_THESIS", "RHO_THESIS", "DELTA_THESIS", "CONTROLLERS", "LABELS", "label", "pismc_gain", "check_sliding_matrix",
           "controllable_poles", "LinearForm", "Passive", "LQR", "PISMC", "saturation"]

#: the controllers' names (identifiers in code, options and results), in the thesis's order of comparison
CONTROLLERS = ("passive", "lqr", "pismc")
#: how a reader sees each controller (tables, legends)
LABELS = {"passive": "passive", "lqr": "LQR", "pismc": "PISMC"}


def label(name: str) -> str:
    """How a reader sees the controller called ``name`` (itself if it is not one).

    Parameters
    ----------
    name : str
        A controller's identifier, e.g. 'pismc'.

    Returns
    -------
    str
        Its label (:data:`LABELS`), or ``name`` itself.

    Examples
    --------
    >>> label("pismc"), label("passive"), label("tuned")
    ('PISMC', 'passive', 'tuned')
    """
    return LABELS.get(name, name)

C_THESIS = np.array([[200.0, 500.0, 7500.0, 8000.0, 5000.0]])  # Section 5.1.1, "Matrix C"
RHO_THESIS = 3.0  # Section 5.1.1, rho
DELTA_THESIS = 15.0  # Section 5.1.1, delta


def pismc_gain(K_lqr, k_sign: str = OPTIONS["k_sign"][1]) -> np.ndarray:
    """The ``K`` of (3.4)/(3.17) from an LQR gain, under the named sign convention.

    Parameters
    ----------
    K_lqr : array_like, shape (1, 5)
        LQR gain of ``u = -K_lqr x`` (eq. 5.4), N per state unit.
    k_sign : {'as_printed', 'lqr'}
        ``'as_printed'``: ``K = +K_lqr`` (the literal reading); ``'lqr'``: ``K = -K_lqr``
        (option ``k_sign`` of :mod:`qcar_lib.model.options`).

    Returns
    -------
    ndarray, shape (1, 5)
        The gain of ``u = K x`` (a copy).

    Examples
    --------
    >>> pismc_gain([[30.3, 0.0, -2652.6, -99.3, -6530.2]]).tolist()
    [[30.3, 0.0, -2652.6, -99.3, -6530.2]]
    >>> pismc_gain([[30.3, 0.0, -2652.6, -99.3, -6530.2]], k_sign="lqr")[0, 0]
    np.float64(-30.3)
    """
    require_choice("k_sign", k_sign, OPTIONS["k_sign"][0])
    K_lqr = require_array("K_lqr", K_lqr, (1, 5))
    return -K_lqr if k_sign == "lqr" else K_lqr.copy()


def check_sliding_matrix(C, B, rtol: float = 1e-8) -> float:
    """Return the scalar ``CB``; raise ValueError if it is (near) singular.

    ``CB`` must be nonsingular (Section 3.2.1); near-singular means
    ``|CB| <= rtol ||C|| ||B||``.

    Parameters
    ----------
    C : array_like, shape (1, n)
        Sliding-surface matrix.
    B : array_like, shape (n, 1)
        Input matrix, 1/kg.
    rtol : float
        Relative tolerance of "near-singular".

    Returns
    -------
    float
        ``CB``, 1/kg per unit of ``C``.

    Raises
    ------
    ValueError
        If ``CB`` is (near) singular.

    Examples
    --------
    With the C of Section 5.1.1 and Table 2.1, ``CB = 200/290 - 500/59``:

    >>> from qcar_lib.model.quarter_car import active_matrices
    >>> _, B, _ = active_matrices()
    >>> round(check_sliding_matrix(C_THESIS, B), 4), round(200 / 290 - 500 / 59, 4)
    (-7.7849, -7.7849)
    >>> check_sliding_matrix([[1.0, 1.0, 0, 0, 0]], [[1.0], [-1.0], [0], [0], [0]])
    Traceback (most recent call last):
    ...
    ValueError: C gives CB = 0.0, singular or near-singular (|CB| <= 1e-08 ||C|| ||B||); expected C with CB nonsingular (Section 3.2.1)
    """
    C = require_array("C", C, (1, None))
    B = require_array("B", B, (C.shape[1], 1))
    cb = float((C @ B)[0, 0])
    if abs(cb) <= rtol * np.linalg.norm(C) * np.linalg.norm(B):
        raise ValueError(
            f"C gives CB = {cb!r}, singular or near-singular (|CB| <= {rtol} ||C|| ||B||); "
            "expected C with CB nonsingular (Section 3.2.1)"
        )
    return cb


def controllable_poles(A, B, K) -> np.ndarray:
    """Eigenvalues of ``A + B K`` on the vehicle (controllable) states.

    The road row of ``A`` and ``B`` is zero (eq. 2.24), so ``A + B K`` is block
    upper triangular and its road eigenvalue is 0 whatever ``K``; the
    controllable modes are those of the upper-left 4x4 block.

    Parameters
    ----------
    A : array_like, shape (5, 5)
    B : array_like, shape (5, 1)
    K : array_like, shape (1, 5)
        Gain of ``u = K x``.

    Returns
    -------
    ndarray, shape (4,)
        Complex eigenvalues, 1/s.

    Examples
    --------
    The printed K of Section 5.1.1 (``K = +K_lqr``) is stable on the vehicle modes:

    >>> from qcar_lib.model.quarter_car import active_matrices
    >>> A, B, _ = active_matrices()
    >>> poles = controllable_poles(A, B, [[30.3, 0.0, -2652.6, -99.3, -6530.2]])
    >>> poles.shape, bool((poles.real < 0).all())
    ((4,), True)
    >>> sorted(round(float(abs(p)), 1) for p in poles)   # |pole|, rad/s
    [7.9, 7.9, 58.8, 58.8]
    """
    Acl = np.asarray(A) + np.asarray(B) @ np.asarray(K)
    return np.linalg.eigvals(Acl[:4, :4])


def _require_stable_gain(A, B, K, name="K"):
    poles = controllable_poles(A, B, K)
    if np.any(poles.real >= 0):
        raise ValueError(
            f"{name} leaves A + B K unstable on the controllable modes (poles {np.round(poles, 4)}); "
            "expected all real parts < 0 (Section 3.2.1: lambda(A + B K) < 0)"
        )
    return poles


def saturation(sigma, delta):
    """The boundary-layer switching function of (3.17): ``sigma / (|sigma| + delta)``.

    Parameters
    ----------
    sigma : array_like, any shape
        Sliding variable (unit of ``C x``).
    delta : float
        Boundary-layer thickness, same unit, > 0.

    Returns
    -------
    ndarray, shape of ``sigma``
        In (-1, 1); ``+-1/2`` at ``|sigma| = delta``, tending to ``sign(sigma)`` outside.

    Examples
    --------
    >>> saturation(np.array([-15.0, 0.0, 15.0, 1.5e7]), 15.0).round(6).tolist()
    [-0.5, 0.0, 0.5, 0.999999]
    """
    return sigma / (np.abs(sigma) + delta)


@dataclass(frozen=True)
class LinearForm:
    """A controller's law as matrices: the contract between controllers and the fast simulator.

    ``u = Kx x_hat + kf f_hat + Ks s + e phi(sigma)``,
    ``sigma = sx x_hat + ss s``, ``s' = Sx x_hat``,
    ``phi(sigma) = sigma / (|sigma| + delta)`` (absent when ``e == 0``).
    """

    Kx: np.ndarray  # (5,)
    kf: float
    Ks: np.ndarray  # (n_internal,)
    e: float
    sx: np.ndarray  # (5,)
    ss: np.ndarray  # (n_internal,)
    Sx: np.ndarray  # (n_internal, 5)
    delta: float


class _StatelessLaw:
    """A law with no internal state (Passive, LQR): ``n_internal = 0`` and an empty ``s'``."""

    n_internal = 0

    def internal_rate(self, t, x_hat, f_hat, s):
        """No internal state: an empty last axis.

        Parameters
        ----------
        t : float
            Time, s (unused: the law is time-invariant).
        x_hat : array_like, shape (..., 5)
            State estimate ``[xb', xw', xb, xw, w]`` (m/s, m/s, m, m, m).
        f_hat : array_like, shape (...)
            What the controller takes for the disturbance of (3.17) (m/s for a rate reading, m for ``road_height``).
        s : array_like, shape (..., n_internal)
            The controller's own states.

        Returns
        -------
        ndarray, shape (..., n_internal)
            ``s'``.
        """
        return np.zeros(np.shape(x_hat)[:-1] + (0,))


class Passive(_StatelessLaw):
    """The passive suspension: no actuator force.

    Examples
    --------
    >>> Passive().force(0.0, np.zeros((3, 5)), np.zeros(3), None).tolist()   # N, one per state
    [0.0, 0.0, 0.0]
    """

    name = "passive"
    label = LABELS[name]

    def force(self, t, x_hat, f_hat, s):
        """No force: zeros.

        Parameters
        ----------
        t : float
            Time, s (unused: the law is time-invariant).
        x_hat : array_like, shape (..., 5)
            State estimate ``[xb', xw', xb, xw, w]`` (m/s, m/s, m, m, m).
        f_hat : array_like, shape (...)
            What the controller takes for the disturbance of (3.17) (m/s for a rate reading, m for ``road_height``).
        s : array_like, shape (..., n_internal)
            The controller's own states.

        Returns
        -------
        ndarray, shape (...)
            Actuator force, N: zeros.
        """
        return np.zeros(np.shape(x_hat)[:-1])

    def linear_form(self) -> LinearForm:
        """The passive law as matrices (all zero).

        Returns
        -------
        LinearForm
            ``u = Kx x_hat + kf f_hat + Ks s + e phi(sigma)``, ``sigma = sx x_hat + ss s``, ``s' = Sx x_hat``.
        """
        z = np.zeros(5)
        return LinearForm(z, 0.0, np.zeros(0), 0.0, z, np.zeros(0), np.zeros((0, 5)), 1.0)


class LQR(_StatelessLaw):
    """Linear quadratic regulator, ``u = -K x`` (eq. 5.4).

    Parameters
    ----------
    K : array_like, shape (1, 5)
        LQR gain (N per state unit).

    Examples
    --------
    ``u = -K x``: a body displaced 1 cm up under the printed K (Section 5.1.1):

    >>> ctrl = LQR([[30.3, 0.0, -2652.6, -99.3, -6530.2]])
    >>> round(float(ctrl.force(0.0, [0.0, 0.0, 0.01, 0.0, 0.0], 0.0, [])), 6)     # N
    26.526
    >>> ctrl.name, ctrl.label, ctrl.n_internal
    ('lqr', 'LQR', 0)
    """

    name = "lqr"
    label = LABELS[name]

    def __init__(self, K):
        self.K = require_array("K", K, (1, 5))

    def force(self, t, x_hat, f_hat, s):
        """Control law (5.4), ``u = -K x_hat``.

        Parameters
        ----------
        t : float
            Time, s (unused: the law is time-invariant).
        x_hat : array_like, shape (..., 5)
            State estimate ``[xb', xw', xb, xw, w]`` (m/s, m/s, m, m, m).
        f_hat : array_like, shape (...)
            What the controller takes for the disturbance of (3.17) (m/s for a rate reading, m for ``road_height``).
        s : array_like, shape (..., n_internal)
            The controller's own states.

        Returns
        -------
        ndarray, shape (...)
            Actuator force, N.
        """
        return -(np.asarray(x_hat) @ self.K[0])

    def linear_form(self) -> LinearForm:
        """The law (5.4) as matrices: ``Kx = -K``.

        Returns
        -------
        LinearForm
            ``u = Kx x_hat + kf f_hat + Ks s + e phi(sigma)``, ``sigma = sx x_hat + ss s``, ``s' = Sx x_hat``.
        """
        z = np.zeros(5)
        return LinearForm(-self.K[0], 0.0, np.zeros(0), 0.0, z, np.zeros(0), np.zeros((0, 5)), 1.0)


class PISMC:
    """Proportional-integral sliding mode controller, eqs. (3.4) and (3.17).

    Parameters
    ----------
    A, B : ndarray, shapes (5, 5), (5, 1)
        Design model (the plant of eq. 2.24).
    K : array_like, shape (1, 5)
        Gain of ``u = K x`` with ``A + B K`` stable on the controllable modes.
    C : array_like, shape (1, 5)
        Sliding-surface matrix (Section 5.1.1: [200 500 7500 8000 5000]).
    rho : float
        Sliding gain (Section 5.1.1: 3). Any finite value is accepted, so that
        the rho < 0 case of Section 5.1.3 can be simulated.
    delta : float
        Boundary-layer thickness, > 0 (Section 5.1.1: 15).
    D : ndarray, shape (5, 1)
        Disturbance input matrix: ``f = D w'``.

    Raises
    ------
    ValueError
        A matrix of the wrong shape, ``CB`` singular, ``delta <= 0``, or ``A + B K``
        unstable on the controllable modes.

    Examples
    --------
    The thesis's controller (Section 5.1.1) at rest on the surface gives no force; the
    disturbance term of (3.17) is ``-(CB)^-1 C D w'`` = 5000 / 7.785 N per m/s of road rate:

    >>> from qcar_lib.model.quarter_car import active_matrices
    >>> A, B, _ = active_matrices()
    >>> ctrl = PISMC(A, B, pismc_gain([[30.3, 0.0, -2652.6, -99.3, -6530.2]]))
    >>> round(ctrl.CB, 4), float(ctrl.force(0.0, np.zeros(5), 0.0, np.zeros(1)))
    (-7.7849, 0.0)
    >>> round(float(ctrl.force(0.0, np.zeros(5), 1.0, np.zeros(1))), 2)          # N
    642.27
    >>> float(ctrl.sigma(np.array([0.0, 0.0, 0.01, 0.0, 0.0]), np.zeros(1)))     # 7500 x 0.01 m
    75.0
    """

    name = "pismc"
    label = LABELS[name]
    n_internal = 1

    def __init__(self, A, B, K, C=C_THESIS, rho: float = RHO_THESIS, delta: float = DELTA_THESIS,
                 D=None):
        self.A = require_array("A", A, (5, 5))
        self.B = require_array("B", B, (5, 1))
        self.K = require_array("K", K, (1, 5))
        self.C = require_array("C", C, (1, 5))
        self.rho = require_finite("rho", rho)
        self.delta = require_finite_positive("delta", delta)
        self.D = np.eye(5)[:, 4:] if D is None else require_array("D", D, (5, 1))
        self.CB = check_sliding_matrix(self.C, self.B)
        self.poles = _require_stable_gain(self.A, self.B, self.K)
        self.CD = float((self.C @ self.D)[0, 0])
        self.integral_row = (self.C @ self.A + self.CB * self.K)[0]  # C A + C B K, eq. (3.4)

    def sigma(self, x_hat, s):
        """Sliding variable (3.4), ``C x - s``; shape (...).

        Parameters
        ----------
        x_hat : array_like, shape (..., 5)
            State estimate (SI, the order of :mod:`qcar_lib.model.quarter_car`).
        s : array_like, shape (..., 1)
            The integral state of (3.4).

        Returns
        -------
        ndarray, shape (...)
            sigma (unit of ``C x``).
        """
        return np.asarray(x_hat) @ self.C[0] - np.asarray(s)[..., 0]

    def force(self, t, x_hat, f_hat, s):
        """Control law (3.17); ``f_hat`` is the road-rate estimate (m/s), ``f = D f_hat``.

        Parameters
        ----------
        t : float
            Time, s (unused: the law is time-invariant).
        x_hat : array_like, shape (..., 5)
            State estimate ``[xb', xw', xb, xw, w]`` (m/s, m/s, m, m, m).
        f_hat : array_like, shape (...)
            What the controller takes for the disturbance of (3.17) (m/s for a rate reading, m for ``road_height``).
        s : array_like, shape (..., n_internal)
            The controller's own states.

        Returns
        -------
        ndarray, shape (...)
            Actuator force, N.
        """
        sig = self.sigma(x_hat, s)
        return (np.asarray(x_hat) @ self.K[0] - self.CD * np.asarray(f_hat) / self.CB
                - self.rho * saturation(sig, self.delta) / self.CB)

    def internal_rate(self, t, x_hat, f_hat, s):
        """The integral state's rate of (3.4), ``s' = (C A + C B K) x_hat``.

        Parameters
        ----------
        t : float
            Time, s (unused: the law is time-invariant).
        x_hat : array_like, shape (..., 5)
            State estimate ``[xb', xw', xb, xw, w]`` (m/s, m/s, m, m, m).
        f_hat : array_like, shape (...)
            What the controller takes for the disturbance of (3.17) (m/s for a rate reading, m for ``road_height``).
        s : array_like, shape (..., n_internal)
            The controller's own states.

        Returns
        -------
        ndarray, shape (..., n_internal)
            ``s'``.
        """
        return (np.asarray(x_hat) @ self.integral_row)[..., None]

    def linear_form(self) -> LinearForm:
        """The law (3.17) and the surface (3.4) as matrices.

        Returns
        -------
        LinearForm
            ``u = Kx x_hat + kf f_hat + Ks s + e phi(sigma)``, ``sigma = sx x_hat + ss s``, ``s' = Sx x_hat``.
        """
        return LinearForm(self.K[0].copy(), -self.CD / self.CB, np.zeros(1), -self.rho / self.CB,
                          self.C[0].copy(), -np.ones(1), self.integral_row[None, :].copy(),
                          self.delta)
