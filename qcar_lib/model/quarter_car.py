"""Quarter-car suspension model (thesis Chapter 2) and the project's conventions.

The chapter's checks of the printed matrices and ranks are :mod:`qcar_lib.studies.chapter2`.

Conventions (stated once, followed everywhere in qcar_lib)
-----------------------------------------------------------
* **Units**: SI throughout -- m, s, kg, N, m/s, m/s^2. Conversions (cm for bump
  heights, Hz for frequencies) happen only at the edges (plot labels, tables)
  and say so.
* **State order** of the active model (thesis eq. 2.20)::

      x = [xb', xw', xb, xw, w]^T
          [body velocity, wheel velocity, body displacement,
           wheel displacement, road displacement]

  The passive model (eq. 2.11) uses the first four, ``x_p = [xb', xw', xb, xw]``.
  Displacements are measured upward from static equilibrium.
* **Actuator force** ``u = fa`` (N) acts between body and wheel; positive ``u``
  pushes the body up and the wheel down (eqs. 2.14-2.15, ``B = [1/mb, -1/mw, 0,
  0, 0]^T``, eq. 2.22).
* **Disturbance**: in the active model the road height ``w`` is the fifth
  state; the exogenous input is the road *rate* ``w'`` entering through
  ``D = [0, 0, 0, 0, 1]^T`` (eq. 2.23/2.24, as docs/thesis.md restates it).
* **Argument order**: functions of time take ``(t, x, u)`` in that order.
* **Criteria** (thesis Sec. 1.1, 5.1.1): body acceleration ``xb''`` (ride
  comfort), suspension travel ``xb - xw``, wheel deflection ``xw - w``
  (road handling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from ._validate import require_choice, require_normal_positive

if TYPE_CHECKING:  # the annotations only; control is imported by the functions that build systems
    import control as ct

__all__ = [
    "QuarterCarParams",
    "STATE_NAMES",
    "PASSIVE_STATE_NAMES",
    "CRITERIA",
    "passive_matrices",
    "active_matrices",
    "passive_system",
    "active_system",
    "criteria_matrices",
    "b_matrix",
    "PlantModel",
    "plant_model",
    "as_plant",
    "modal_properties",
    "transmissibility",
    "VEHICLE_FACTOR",
    "vehicle_expectation",
]

#: how far (a factor either way) a vehicle parameter may be from Table 2.1: six orders of magnitude
#: cover every road vehicle, from a toy to a lorry, many times over; beyond them the ratios k/m and
#: c/m in the model's matrices (eqs. 2.19-2.24) leave 1e12 of the nominal, where the Riccati and
#: pole-placement solvers lose every digit (a subnormal mb = 1e-320 made 1/mb infinite and scipy
#: raise LinAlgError many cells after the notebooks' parameter check had passed it; a library design far outside
#: it names the parameters: QuarterCarParams.far_from_table)
VEHICLE_FACTOR = 1e6


def vehicle_expectation(value: float, nominal: float) -> str | None:
    """What a vehicle parameter must be, or None if ``value`` is one: the rule of every entry point.

    The notebooks' parameter check (``qcar_lib.pipeline.notebook_params``) and the explorer's
    ``compute`` (``qcar_lib.studies.explorer``) both call it, so a value refused by one is refused
    by the other with the same words.

    Parameters
    ----------
    value : float
        The parameter's value, SI (kg, N/m or N s/m).
    nominal : float
        Its Table 2.1 value, same unit.

    Returns
    -------
    str or None
        The expectation ("a finite number > 0", or the range within :data:`VEHICLE_FACTOR` of
        ``nominal``); None when ``value`` meets it.

    Examples
    --------
    >>> vehicle_expectation(300.0, 290.0) is None
    True
    >>> vehicle_expectation(1e9, 59.0)[:60]
    "a positive normal number within a factor 1e+06 of Table 2.1'"
    """
    lo, hi = nominal / VEHICLE_FACTOR, nominal * VEHICLE_FACTOR
    if not (math.isfinite(value) and value > 0):
        return "a finite number > 0"
    if not lo <= value <= hi:
        return (f"a positive normal number within a factor {VEHICLE_FACTOR:g} of Table 2.1's {nominal!r}, i.e. in "
                f"[{lo:.6g}, {hi:.6g}] (qcar_lib.model.quarter_car.VEHICLE_FACTOR says why)")
    return None

#: State names of the active model, eq. (2.20).
STATE_NAMES = ("xb_dot", "xw_dot", "xb", "xw", "w")
#: State names of the passive model, eq. (2.11).
PASSIVE_STATE_NAMES = STATE_NAMES[:4]
#: The three performance criteria, in the order ``criteria_matrices`` returns them.
CRITERIA = ("body_acceleration", "suspension_travel", "wheel_deflection")


@dataclass(frozen=True)
class QuarterCarParams:
    """Quarter-car parameters, thesis Table 2.1 (Hedrick et al. 1994; Alleyne and Hedrick 1995).

    Parameters
    ----------
    mb : float
        Body (sprung) mass, kg. Table 2.1: 290 kg.
    mw : float
        Wheel (unsprung) mass, kg. Table 2.1: 59 kg.
    kb : float
        Suspension spring stiffness, N/m. Table 2.1: 16812 N/m.
    kw : float
        Tyre stiffness, N/m. Table 2.1: 190000 N/m.
    cb : float
        Suspension damping, N s/m. Table 2.1: 1000 N s/m.

    Raises
    ------
    ValueError
        If any field is not a finite positive number.

    Examples
    --------
    >>> p = QuarterCarParams()
    >>> p.mb, p.mw, p.kb, p.kw, p.cb          # kg, kg, N/m, N/m, N s/m (Table 2.1)
    (290.0, 59.0, 16812.0, 190000.0, 1000.0)
    >>> QuarterCarParams(mb=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: mb must be a finite positive number in kg; got -1.0
    """

    mb: float = 290.0  # kg, Table 2.1
    mw: float = 59.0  # kg, Table 2.1
    kb: float = 16812.0  # N/m, Table 2.1
    kw: float = 190000.0  # N/m, Table 2.1
    cb: float = 1000.0  # N s/m, Table 2.1

    def __post_init__(self):
        units = {"mb": "kg", "mw": "kg", "kb": "N/m", "kw": "N/m", "cb": "N s/m"}
        for f in fields(self):
            value = getattr(self, f.name)
            require_normal_positive(f.name, value, unit=units[f.name])  # a subnormal broke the design cells later
            object.__setattr__(self, f.name, float(value))

    def far_from_table(self) -> list:
        """The parameters more than :data:`VEHICLE_FACTOR` from Table 2.1: ``[(name, value, nominal), ...]``.

        Returns
        -------
        list of (str, float, float)
            Name, value and Table 2.1's value (SI) of each; empty for every road vehicle.
        """
        table = QuarterCarParams.__dataclass_fields__
        out = []
        for name, f in table.items():
            v, nominal = getattr(self, name), f.default
            if not nominal / VEHICLE_FACTOR <= v <= nominal * VEHICLE_FACTOR:
                out.append((name, v, nominal))
        return out

    def as_dict(self) -> dict:
        """Return the parameters as a plain ``{name: value}`` dict (SI).

        Returns
        -------
        dict of str to float
            ``mb``, ``mw`` (kg), ``kb``, ``kw`` (N/m) and ``cb`` (N s/m).
        """
        return {f.name: getattr(self, f.name) for f in fields(self)}


def passive_matrices(p: QuarterCarParams = QuarterCarParams()):
    """Passive state-space matrices, eqs. (2.10)-(2.13): ``x_p' = Ap x_p + Fp w``.

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    Ap : ndarray, shape (4, 4)
        State matrix of ``x_p = [xb', xw', xb, xw]`` (entries in 1/s and 1/s^2).
    Fp : ndarray, shape (4, 1)
        Input matrix of the road displacement ``w`` (m), 1/s^2.

    Examples
    --------
    >>> Ap, Fp = passive_matrices()
    >>> Ap.shape, Fp.shape
    ((4, 4), (4, 1))
    >>> round(float(Ap[1, 3]), 2), round(float(Fp[1, 0]), 2)   # -(kb + kw)/mw, kw/mw (1/s^2)
    (-3505.29, 3220.34)
    """
    mb, mw, kb, kw, cb = p.mb, p.mw, p.kb, p.kw, p.cb
    Ap = np.array(
        [
            [-cb / mb, cb / mb, -kb / mb, kb / mb],
            [cb / mw, -cb / mw, kb / mw, -(kb + kw) / mw],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
        ]
    )
    Fp = np.array([[0.0], [kw / mw], [0.0], [0.0]])
    return Ap, Fp


def active_matrices(p: QuarterCarParams = QuarterCarParams()):
    """Active state-space matrices with the road as fifth state, eqs. (2.19)-(2.24).

    ``x' = A x + B u + D w'`` with ``x = [xb', xw', xb, xw, w]``.

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    A : ndarray, shape (5, 5)
        State matrix; its last row is zero (the road height integrates ``w'``).
    B : ndarray, shape (5, 1)
        Actuator force input (N), 1/kg; positive pushes the body up.
    D : ndarray, shape (5, 1)
        Road-rate input ``w'`` (m/s).

    Examples
    --------
    >>> A, B, D = active_matrices()
    >>> A.shape, B.shape, D.shape
    ((5, 5), (5, 1), (5, 1))
    >>> float(B[0, 0] * 290.0), float(B[1, 0] * 59.0)   # 1/mb, -1/mw (eq. 2.22)
    (1.0, -1.0)
    >>> D.ravel().tolist(), bool((A[4] == 0).all())
    ([0.0, 0.0, 0.0, 0.0, 1.0], True)
    """
    Ap, Fp = passive_matrices(p)
    A = np.zeros((5, 5))
    A[:4, :4] = Ap
    A[:4, 4:] = Fp  # kw/mw couples the road height into the wheel equation (2.15)
    B = np.array([[1.0 / p.mb], [-1.0 / p.mw], [0.0], [0.0], [0.0]])
    D = np.array([[0.0], [0.0], [0.0], [0.0], [1.0]])
    return A, B, D


def b_matrix(p: QuarterCarParams, b_matrix: str = "corrected") -> np.ndarray:
    """Actuator input matrix B (5, 1): eq. (2.22), or as printed in (5.2) with the typo.

    Parameters
    ----------
    p : QuarterCarParams
        Plant parameters (SI).
    b_matrix : {'corrected', 'as_printed'}
        ``'as_printed'`` puts the (5.2) value ``10/mb`` in the first entry.

    Returns
    -------
    ndarray, shape (5, 1)
        1/kg.

    Examples
    --------
    >>> p = QuarterCarParams()
    >>> round(float(b_matrix(p)[0, 0]), 5), round(float(b_matrix(p, "as_printed")[0, 0]), 4)  # 1/290, 0.0345
    (0.00345, 0.0345)
    """
    from .options import OPTIONS

    require_choice("b_matrix", b_matrix, OPTIONS["b_matrix"][0])
    _, B, _ = active_matrices(p)
    if b_matrix == "as_printed":
        B = B.copy()
        B[0, 0] = 10.0 / p.mb  # (5.2) prints 0.0345 for 1/290 = 0.00345
    return B


@dataclass(frozen=True)
class PlantModel:
    """The active model (2.24) of one car, built once and handed down: ``x' = A x + B u + D w'``.

    :func:`qcar_lib.sim.design.make_design` builds it once per design (:func:`plant_model`) and
    passes it to the LQR design, the observer design and the sensor matrices, which
    also accept plain :class:`QuarterCarParams` (and then build it themselves).

    Attributes
    ----------
    params : QuarterCarParams
        The car (SI).
    A : ndarray (5, 5)
        State matrix (2.24).
    B : ndarray (5, 1)
        Actuator input, 1/kg: eq. (2.22), or the printed (5.2) under ``b_matrix='as_printed'``.
    D : ndarray (5, 1)
        Road-rate input (eq. 2.24).
    b_matrix : {'corrected', 'as_printed'}
        Which B (option ``b_matrix``).
    """

    params: QuarterCarParams
    A: np.ndarray
    B: np.ndarray
    D: np.ndarray
    b_matrix: str = "corrected"


def plant_model(p: QuarterCarParams = QuarterCarParams(), b_matrix_choice: str = "corrected") -> PlantModel:
    """The :class:`PlantModel` of ``p`` with the named B (:func:`b_matrix`), its matrices read-only.

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.
    b_matrix_choice : {'corrected', 'as_printed'}
        Which B (:func:`b_matrix`): the one derived from (2.14), or the printed (5.2) with its typo.

    Returns
    -------
    PlantModel
        ``params``, ``A`` (5, 5), ``B`` (5, 1) in 1/kg, ``D`` (5, 1) and ``b_matrix``; the arrays read-only.

    Examples
    --------
    >>> m = plant_model(QuarterCarParams(), "as_printed")
    >>> round(float(m.B[0, 0]), 4), m.A.shape, m.A.flags.writeable   # the (5.2) typo 10/mb
    (0.0345, (5, 5), False)
    """
    A, _, D = active_matrices(p)
    B = b_matrix(p, b_matrix_choice)
    for a in (A, B, D):
        a.setflags(write=False)
    return PlantModel(params=p, A=A, B=B, D=D, b_matrix=b_matrix_choice)


def as_plant(p, b_matrix_choice: str | None = None) -> PlantModel:
    """``p`` as a :class:`PlantModel`: itself, or built from :class:`QuarterCarParams`.

    Parameters
    ----------
    p : QuarterCarParams or PlantModel
        The plant.
    b_matrix_choice : {'corrected', 'as_printed'}, optional
        The B asked for; None: the plant model's own (``'corrected'`` for parameters).

    Returns
    -------
    PlantModel
        ``p`` itself, or :func:`plant_model` of it.

    Raises
    ------
    ValueError
        A :class:`PlantModel` with another ``b_matrix`` than the one asked for.
    TypeError
        Anything else than the two types.
    """
    if isinstance(p, PlantModel):
        if b_matrix_choice is not None and b_matrix_choice != p.b_matrix:
            raise ValueError(f"b_matrix = {b_matrix_choice!r} asked for a plant model built with b_matrix = "
                             f"{p.b_matrix!r}; expected the same, or None")
        return p
    if isinstance(p, QuarterCarParams):
        return plant_model(p, b_matrix_choice or "corrected")
    raise TypeError(f"expected QuarterCarParams or PlantModel; got {type(p).__name__}")


def criteria_matrices(p: QuarterCarParams = QuarterCarParams()):
    """Output maps of the three criteria for the active model.

    ``y = Cy x + Dy u`` with ``y = [xb'', xb - xw, xw - w]`` (m/s^2, m, m).
    Body acceleration is row 0 of ``A x + B u`` (eq. 2.14).

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    Cy : ndarray, shape (3, 5)
        Rows: body acceleration (1/s^2, 1/s), travel ``xb - xw`` and wheel deflection ``xw - w`` (1).
    Dy : ndarray, shape (3, 1)
        Feedthrough of ``u`` (N): ``1/mb`` into the body acceleration, 1/kg.

    Examples
    --------
    >>> Cy, Dy = criteria_matrices()
    >>> Cy[1].tolist(), Cy[2].tolist()
    ([0.0, 0.0, 1.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0, -1.0])
    >>> round(float(Dy[0, 0]), 6)     # 1/290 kg
    0.003448
    """
    A, B, _ = active_matrices(p)
    Cy = np.vstack([A[0], [0, 0, 1, -1, 0], [0, 0, 0, 1, -1]]).astype(float)
    Dy = np.array([[B[0, 0]], [0.0], [0.0]])
    return Cy, Dy


def passive_system(p: QuarterCarParams = QuarterCarParams()) -> ct.StateSpace:
    """Passive model as a python-control system, road height ``w`` in, criteria out.

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    control.StateSpace
        4 states (:data:`PASSIVE_STATE_NAMES`), input ``w`` (m), outputs :data:`CRITERIA`
        (m/s^2, m, m).

    Examples
    --------
    >>> sys = passive_system()
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (4, 1, 3)
    """
    Ap, Fp = passive_matrices(p)
    Cy, _ = criteria_matrices(p)
    # Criteria of the 4-state model: drop the road column and feed w through.
    C = Cy[:, :4]
    Dw = Cy[:, 4:5]
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    return ct.ss(Ap, Fp, C, Dw, inputs=["w"], outputs=list(CRITERIA),
                 states=list(PASSIVE_STATE_NAMES), name="passive")


def active_system(p: QuarterCarParams = QuarterCarParams()) -> ct.StateSpace:
    """Active model as a python-control system, inputs ``[u, w']``, criteria out.

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    control.StateSpace
        5 states (:data:`STATE_NAMES`), inputs ``u`` (N) and ``w_dot`` (m/s), outputs
        :data:`CRITERIA` (m/s^2, m, m).

    Examples
    --------
    >>> sys = active_system()
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (5, 2, 3)
    """
    A, B, D = active_matrices(p)
    Cy, Dy = criteria_matrices(p)
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    return ct.ss(A, np.hstack([B, D]), Cy, np.hstack([Dy, np.zeros((3, 1))]),
                 inputs=["u", "w_dot"], outputs=list(CRITERIA),
                 states=list(STATE_NAMES), name="active")


def modal_properties(p: QuarterCarParams = QuarterCarParams()) -> dict:
    """Eigenvalues, natural frequencies (Hz) and damping ratios of the passive modes.

    The mode whose eigenvector moves the body more than the wheel is the body
    (sprung-mass) mode; the other is the wheel-hop mode.

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    dict
        ``eigenvalues`` (complex, 1/s), ``natural_frequencies_hz`` and
        ``damping_ratios``, each a dict with keys ``body`` and ``wheel``.

    Raises
    ------
    ValueError
        If the parameters do not give two underdamped modes.

    Examples
    --------
    >>> m = modal_properties()
    >>> f = m["natural_frequencies_hz"]
    >>> round(float(f["body"]), 2), round(float(f["wheel"]), 2)  # Hz
    (1.17, 9.36)
    >>> round(float(m["damping_ratios"]["body"]), 3)
    0.2
    """
    Ap, _ = passive_matrices(p)
    lam, vec = np.linalg.eig(Ap)
    upper = [k for k in range(4) if lam[k].imag > 0]
    if len(upper) != 2:
        raise ValueError(
            f"parameters {p.as_dict()} give {len(upper)} oscillatory modes; expected 2 "
            "(an underdamped body mode and wheel mode)"
        )
    out = {"eigenvalues": {}, "natural_frequencies_hz": {}, "damping_ratios": {}}
    body_first = sorted(upper, key=lambda k: -abs(vec[2, k]) / (abs(vec[3, k]) + 1e-300))
    for name, k in zip(("body", "wheel"), body_first):
        wn = abs(lam[k])
        out["eigenvalues"][name] = complex(lam[k])
        out["natural_frequencies_hz"][name] = wn / (2 * math.pi)
        out["damping_ratios"][name] = -lam[k].real / wn
    return out


def transmissibility(p: QuarterCarParams, f_hz) -> dict:
    """Passive transmissibility from road height to each criterion, ``|G(j 2 pi f)|``.

    Exact, from :func:`passive_system` by python-control's ``frequency_response``.

    Parameters
    ----------
    p : QuarterCarParams
        Plant parameters (SI).
    f_hz : array_like, shape (n,)
        Frequencies, Hz, finite and positive.

    Returns
    -------
    dict
        criterion -> magnitude array of shape (n,): body acceleration in (m/s^2)/m,
        travel and wheel deflection in m/m.

    Raises
    ------
    ValueError
        If ``f_hz`` is not a 1-D array of finite positive frequencies.

    Examples
    --------
    Far below the body mode the car follows the road: the body acceleration is
    ``(2 pi f)^2`` per metre of road and the wheel deflection vanishes (as ``f^2``).

    >>> T = transmissibility(QuarterCarParams(), [0.01, 1.0])
    >>> T["body_acceleration"].shape
    (2,)
    >>> round(float(T["body_acceleration"][0]), 5), round((2 * math.pi * 0.01) ** 2, 5)
    (0.00395, 0.00395)
    >>> float(T["wheel_deflection"][0]) < 1e-4
    True
    """
    f = np.asarray(f_hz, dtype=float)
    if f.ndim != 1 or np.any(~np.isfinite(f)) or np.any(f <= 0):
        raise ValueError("f_hz must be a 1-D array of finite positive frequencies (Hz)")
    resp = passive_system(p).frequency_response(2 * np.pi * f)
    mag = np.abs(np.asarray(resp.complex))  # (outputs, inputs, freqs)
    return {name: mag[i, 0] for i, name in enumerate(CRITERIA)}


