"""The closed loop as matrices: plant (2.24), optional estimator (4.1)-(4.2) and a controller.

:func:`build_loop` writes the loop, which is linear except for the
boundary-layer function ``phi(sigma) = sigma / (|sigma| + delta)`` of (3.17), as::

    z' = M z + N r(t) + Nn n(t) + E phi(sigma),   sigma = Sz z,
    z  = [x (5), x_hat (5, if observed), s (controller states)]

with ``r = w'`` the road rate (m/s), ``n`` the sensors' measurement noise and
``x`` in the state order of :mod:`qcar_lib.model.quarter_car`. What the controller takes for
the disturbance ``f`` of (3.17) is built in one place, :func:`disturbance_terms`,
for this loop and for the reference solver (:mod:`qcar_lib.sim.reference_solver`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model._validate import require_choice
from ..model.quarter_car import QuarterCarParams, active_matrices
from ..model.options import OPTIONS

__all__ = ["Loop", "build_loop", "disturbance_terms"]


@dataclass(frozen=True)
class Loop:
    """A closed loop as matrices: ``nz`` states ``z = [x, x_hat, s]``, ``p`` sensors.

    The names follow one notation: the letter says what is computed, the suffix
    from what -- ``z`` the loop state, ``r`` the road rate ``w'`` (m/s), ``phi`` the
    boundary-layer function ``phi(sigma)`` of (3.17), ``n`` the sensors' noise::

        z'     = M z    + N r    + E phi    + Nn n       (the dynamics)
        sigma  = Sz z                                    (the sliding variable, 3.4)
        y      = Yz z   + Yr r   + Yphi phi + Yn n       (y = [xb'', xb - xw, xw - w, u])
        y_hat  = Yhat_z z + Yhat_r r + Yhat_phi phi + Yhat_n n   (the estimated criteria)
        f_hat  = Fz z   + Fr r   + Fphi phi + Fn n       (the controller's disturbance estimate)

    Attributes
    ----------
    M : ndarray (nz, nz)
        State matrix of the closed loop, 1/s.
    N, E : ndarray (nz,)
        How the road rate and ``phi`` enter the state.
    Sz : ndarray (nz,)
        Row of the sliding variable: ``sigma = Sz . z``.
    delta : float
        Boundary-layer thickness of (3.17) (irrelevant when ``E == 0``: a linear loop).
    Yz, Yr, Yphi : ndarray (4, nz), (4,), (4,)
        The true outputs: body acceleration (m/s^2), suspension travel (m), wheel
        deflection (m) and the force ``u`` (N).
    Yhat_z, Yhat_r, Yhat_phi : ndarray (3, nz), (3,), (3,)
        The three criteria as the observer estimates them (from ``x_hat``).
    Fz, Fr, Fn, Fphi : ndarray (nz,), float, ndarray (p,), float
        The disturbance estimate (:func:`disturbance_terms`; m/s, m for the road-height reading).
    Nn, Yn, Yhat_n : ndarray (nz, p), (4, p), (3, p)
        How the measurement noise enters the state, the outputs and the estimated criteria.
    n_obs : int
        5 with an observer, else 0.
    n_int : int
        The controller's internal states (1 for PISMC's integral ``s``).
    label : str
        The controller's name (error messages, results).
    meta : dict
        How the loop was built (``disturbance_estimate``).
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
        Anything with ``linear_form()`` and ``n_internal`` (:mod:`qcar_lib.sim.controllers`).
    plant : QuarterCarParams
        The simulated plant (may differ from the design model: robustness studies).
    observer : qcar_lib.sim.observer.Observer or None
        None: the controller sees the true state (Chapter 3's full-state loop).
    disturbance_estimate : {'road_height', 'observer', 'observer_road_rate', 'exact', 'none'}
        What the controller takes for ``f`` in (3.17), ``f = D f_hat``: the estimated
        road height ``xhat_5`` (m, the literal reading), the input estimate ``what``
        of (4.2), the rate of the road estimate, the true ``w'`` (m/s), or nothing.
        The observer-based choices need an observer.
    B_plant : ndarray (5, 1), optional
        Plant input matrix (e.g. the printed-typo B); eq. (2.22) by default.
    label : str
        The loop's name (default: the controller's ``name``).

    Returns
    -------
    Loop
        ``nz = 5 + n_obs + n_int`` states; the matrices of :class:`Loop`.

    Notes
    -----
    The sensors read the *true* plant: ``y = Cy_true x + Dy_true u + n`` with
    ``(Cy_true, Dy_true)`` the observer's sensor set on ``plant`` and ``B_plant``
    (an accelerometer reads ``A_true[0] x + B_true[0] u``), while the observer
    predicts ``yhat = Cy xhat + Dy u`` with its design model. The innovation
    ``nu = y - yhat = Cy_true x - Cy xhat + (Dy_true - Dy) u + n`` then feeds
    back the force itself; when the disturbance estimate uses ``nu``, the force
    solves ``u = a + kf F_nu . nu`` exactly, ``u = (a + kf F_nu . (nu_0 + n)) / (1 - kf F_nu . dDy)``.

    Examples
    --------
    >>> from qcar_lib.sim.controllers import Passive
    >>> lp = build_loop(Passive(), disturbance_estimate="none")
    >>> lp.nz, lp.nonlinear, lp.label        # the plant's 5 states; no switching term
    (5, False, 'passive')
    """
    require_choice("disturbance_estimate", disturbance_estimate, OPTIONS["disturbance_estimate"][0])
    if disturbance_estimate in ("road_height", "observer", "observer_road_rate") and observer is None:
        raise ValueError(f"disturbance_estimate = {disturbance_estimate!r} needs an observer; "
                         "expected observer=design_observer(...) or 'exact'/'none'")
    A, B, D = active_matrices(plant)
    if B_plant is not None:
        B = np.asarray(B_plant, float).reshape(5, 1)
    lf = controller.linear_form()
    lay = _Layout.of(observer, int(controller.n_internal))
    Iz, dDy = _innovation(plant, B, observer, lay)
    u = _force(lf, observer, disturbance_estimate, Iz, dDy, lay)
    M, N, E, Nn = _plant_rows(A, B, D, u, lay, Iz.shape[0])
    if observer is not None:
        _estimator_rows(M, N, E, Nn, observer, Iz, dDy, u, lay)
    if lay.n_int:
        M[lay.isv] += lf.Sx @ lay.Xh  # the controller's states (PISMC's integral s)
    out = _outputs(A, B, observer, u, lay)
    return Loop(M=M, N=N, E=E, Sz=u.Sz, delta=float(lf.delta), **out, Fz=u.Fz, Fr=u.Fr, n_obs=lay.n_obs,
                n_int=lay.n_int, Nn=Nn, Fn=u.Fn, Fphi=u.Fphi, label=label or getattr(controller, "name", ""),
                meta={"disturbance_estimate": disturbance_estimate})


@dataclass(frozen=True)
class _Layout:
    """Where the parts sit in the loop state ``z = [x (5), x_hat (n_obs), s (n_int)]``.

    ``Xh`` (5, nz) reads what the controller takes for the state (``x_hat``, or ``x`` without an
    observer) and ``Sv`` (n_int, nz) the controller's states.
    """

    n_obs: int
    n_int: int
    Xh: np.ndarray
    Sv: np.ndarray

    @classmethod
    def of(cls, observer, n_int: int) -> "_Layout":
        n_obs = 5 if observer is not None else 0
        nz = 5 + n_obs + n_int
        Xh = np.zeros((5, nz))
        Xh[:, slice(5, 10) if observer is not None else slice(0, 5)] = np.eye(5)
        Sv = np.zeros((n_int, nz))
        Sv[:, 5 + n_obs:nz] = np.eye(n_int)
        return cls(n_obs, n_int, Xh, Sv)

    @property
    def nz(self) -> int:
        return 5 + self.n_obs + self.n_int

    @property
    def ix(self) -> slice:
        return slice(0, 5)

    @property
    def ih(self) -> slice:
        return slice(5, 5 + self.n_obs)

    @property
    def isv(self) -> slice:
        return slice(5 + self.n_obs, self.nz)


@dataclass(frozen=True)
class _Force:
    """The force ``u = Uz z + Ur r + Uphi phi + Un n``, the disturbance estimate ``f_hat`` in the same terms,
    and the sliding variable's row ``Sz``."""

    Uz: np.ndarray
    Ur: float
    Uphi: float
    Un: np.ndarray
    Fz: np.ndarray
    Fr: float
    Fphi: float
    Fn: np.ndarray
    Sz: np.ndarray


def _innovation(plant, B, observer, lay: _Layout):
    """The innovation ``nu = Iz z + dDy u + n``: the true plant's sensors against the observer's prediction."""
    p_n = observer.Cy.shape[0] if observer is not None else 0
    Iz = np.zeros((p_n, lay.nz))
    dDy = np.zeros(p_n)
    if observer is not None:
        from .observer import sensor_matrices

        Cy_t, Dy_t = sensor_matrices(plant, observer.sensors, B)
        Iz[:, lay.ix] = Cy_t
        Iz[:, lay.ih] = -observer.Cy
        dDy = Dy_t[:, 0] - observer.Dy[:, 0]
    return Iz, dDy


def _force(lf, observer, disturbance_estimate: str, Iz, dDy, lay: _Layout) -> _Force:
    """The controller's part: its force solved for ``u`` (it feeds back on itself through ``dDy``), and ``f_hat``."""
    Xh, Sv = lay.Xh, lay.Sv
    # Disturbance estimate f_hat = F0 z + Fr r + Fnu . nu (disturbance_terms, in terms of x_hat)
    fx, Fnu, Fr = disturbance_terms(observer, disturbance_estimate)
    F0 = fx @ Xh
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
    return _Force(Uz=Uz, Ur=Ur, Uphi=Uphi, Un=Un, Fz=F0 + Fnu @ Iz + c * Uz, Fr=Fr + c * Ur, Fphi=c * Uphi,
                  Fn=Fnu + c * Un, Sz=lf.sx @ Xh + lf.ss @ Sv)


def _plant_rows(A, B, D, u: _Force, lay: _Layout, p_n: int):
    """The loop's matrices ``M, N, E, Nn`` with the plant's rows (2.24) under the force ``u``; the rest zero."""
    nz, ix = lay.nz, lay.ix
    M = np.zeros((nz, nz))
    N = np.zeros(nz)
    E = np.zeros(nz)
    M[ix, ix] += A
    M[ix] += np.outer(B[:, 0], u.Uz)
    N[ix] += D[:, 0] + B[:, 0] * u.Ur
    E[ix] += B[:, 0] * u.Uphi
    Nn = np.zeros((nz, p_n))
    Nn[ix] += np.outer(B[:, 0], u.Un)
    return M, N, E, Nn


def _estimator_rows(M, N, E, Nn, observer, Iz, dDy, u: _Force, lay: _Layout) -> None:
    """Write the estimator's rows (4.1)-(4.2) into ``M, N, E, Nn``: its model, the innovation and the force."""
    ih = lay.ih
    Leff = observer.L_eff
    Bo = observer.B[:, 0] + Leff @ dDy  # u enters the estimator directly and through nu
    M[ih, ih] += observer.A
    M[ih] += Leff @ Iz + np.outer(Bo, u.Uz)
    N[ih] += Bo * u.Ur
    E[ih] += Bo * u.Uphi
    Nn[ih] += Leff + np.outer(Bo, u.Un)


def _outputs(A, B, observer, u: _Force, lay: _Layout) -> dict:
    """The output rows of :class:`Loop`: true criteria from the plant, estimated ones from the model and ``x_hat``."""
    Xh, ix, nz = lay.Xh, lay.ix, lay.nz
    p_n = u.Un.shape[0]
    Yz = np.zeros((4, nz))
    Yz[0, ix] = A[0]
    Yz[0] += B[0, 0] * u.Uz
    Yz[1, 2], Yz[1, 3] = 1.0, -1.0
    Yz[2, 3], Yz[2, 4] = 1.0, -1.0
    Yz[3] = u.Uz
    Am, Bm = (observer.A, observer.B) if observer is not None else (A, B)
    Yhat_z = np.zeros((3, nz))
    Yhat_z[0] = Am[0] @ Xh + Bm[0, 0] * u.Uz
    Yhat_z[1] = Xh[2] - Xh[3]
    Yhat_z[2] = Xh[3] - Xh[4]
    return {"Yz": Yz, "Yr": np.array([B[0, 0] * u.Ur, 0.0, 0.0, u.Ur]),
            "Yphi": np.array([B[0, 0] * u.Uphi, 0.0, 0.0, u.Uphi]), "Yhat_z": Yhat_z,
            "Yhat_r": np.array([Bm[0, 0] * u.Ur, 0.0, 0.0]), "Yhat_phi": np.array([Bm[0, 0] * u.Uphi, 0.0, 0.0]),
            "Yn": np.vstack([B[0, 0] * u.Un, np.zeros(p_n), np.zeros(p_n), u.Un]),
            "Yhat_n": np.vstack([Bm[0, 0] * u.Un, np.zeros(p_n), np.zeros(p_n)])}


def bound_index(loop) -> list:
    """Loop-state indices checked against the divergence bound: displacements (and their estimates).

    Parameters
    ----------
    loop : Loop
        The closed loop (its ``n_obs``).

    Returns
    -------
    list of int
        ``xb, xw, w`` (2, 3, 4) and, with an observer, their estimates (7, 8, 9).
    """
    return [2, 3, 4] + ([7, 8, 9] if loop.n_obs else [])


def disturbance_terms(observer, disturbance_estimate: str):
    """What the controller takes for ``f`` in (3.17): ``f_hat = fx . x_hat + Fnu . nu + Fr r``.

    The one definition of the option ``disturbance_estimate``, used by
    :func:`build_loop` and by the reference solver.

    Parameters
    ----------
    observer : qcar_lib.sim.observer.Observer or None
        The estimator (None: the controller sees the true state, ``x_hat = x``).
    disturbance_estimate : {'road_height', 'observer', 'observer_road_rate', 'exact', 'none'}
        See :data:`qcar_lib.model.options.OPTIONS`.

    Returns
    -------
    fx : ndarray (5,)
        Weights of the state estimate (the road-height reading takes ``x_hat_5``, m).
    Fnu : ndarray (p,)
        Weights of the innovation ``nu = y - y_hat`` (p sensors; length 0 without an observer).
    Fr : float
        Weight of the true road rate ``w'`` (1 for ``'exact'``).

    Examples
    --------
    >>> from qcar_lib.sim.loop import disturbance_terms
    >>> fx, Fnu, Fr = disturbance_terms(None, "exact")
    >>> fx.tolist(), Fnu.shape, Fr
    ([0.0, 0.0, 0.0, 0.0, 0.0], (0,), 1.0)
    """
    require_choice("disturbance_estimate", disturbance_estimate, OPTIONS["disturbance_estimate"][0])
    p = observer.Cy.shape[0] if observer is not None else 0
    fx = np.zeros(5)
    Fnu = np.zeros(p)
    Fr = 0.0
    if disturbance_estimate in ("road_height", "observer", "observer_road_rate") and observer is None:
        raise ValueError(f"disturbance_estimate = {disturbance_estimate!r} needs an observer; "
                         "expected observer=design_observer(...) or 'exact'/'none'")
    if disturbance_estimate == "observer":
        Fnu = observer.gamma * observer.K_obs[0]  # what = gamma K_obs (y - yhat), eq. (4.2)
    elif disturbance_estimate == "observer_road_rate":
        Fnu = observer.L_eff[4].copy()  # xhat_5' = (G what + L (y - yhat))_5, eq. (4.1)
    elif disturbance_estimate == "road_height":
        fx[4] = 1.0  # f = D w_hat, the estimated road height (Section 2.4)
    elif disturbance_estimate == "exact":
        Fr = 1.0
    return fx, Fnu, Fr
