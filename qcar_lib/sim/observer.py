"""The Corless-Tu state and input estimator, thesis Chapter 4 (eqs. 4.1-4.7).

Estimator (4.1)-(4.2), for ``x' = A x + B u + D w'``, ``y = Cy x + Dy u``::

    xhat' = A xhat + B u + G what + L (y - yhat),   yhat = Cy xhat + Dy u
    what  = gamma K_obs (y - yhat)

with ``G = D``: ``xhat`` estimates the state, the road height ``w`` included
(fifth state), and ``what`` estimates the unknown input, the road rate ``w'``
(m/s), which the PISMC law (3.17) uses for ``f``. The error ``e = xhat - x``
obeys ``e' = (A - L_eff Cy) e - D w'`` with ``L_eff = L + gamma G K_obs``:
the placed poles ``S`` are those of ``A - L Cy`` (the thesis's (4.6)); the
error actually decays with the eigenvalues of ``A - L_eff Cy``, reported as
``effective_poles``.

The assumptions the thesis makes of this estimator are checked in
:mod:`qcar_lib.sim.observer_assumptions`. The measured outputs are not stated in the thesis; the sensor sets of
:data:`SENSOR_SETS` are named options (``sensors`` in :mod:`qcar_lib.model.options`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._memo import array_memo
from ..model._validate import require_array, require_choice, require_finite_positive
from ..model.quarter_car import PlantModel, QuarterCarParams, active_matrices, as_plant
from .observer_assumptions import _sensor_rows, unobservable_modes
from ..model.options import OPTIONS

__all__ = ["GAMMA_THESIS", "K_OBS_THESIS", "SENSOR_SETS", "SENSOR_UNITS", "noise_levels", "sensor_matrices", "Observer",
           "design_observer", "kalman_observer", "observer_poles", "literal_design_error_poles"]

GAMMA_THESIS = 1.5  # Section 5.1.1: gamma = 1.5
K_OBS_THESIS = 50.0  # Section 5.1.1: K = 50 (the observer's gain in eq. 4.2)

#: sensor-set name -> tuple of sensor names, see :func:`sensor_matrices`.
SENSOR_SETS = {
    "body_displacement": ("body_displacement",),
    "wheel_displacement": ("wheel_displacement",),
    "tyre_and_body_displacement": ("tyre_compression", "body_displacement"),
    "travel_and_body_displacement": ("suspension_travel", "body_displacement"),
    "suspension_travel": ("suspension_travel",),
    "travel_and_body_acceleration": ("suspension_travel", "body_acceleration"),
    "travel_and_wheel_deflection": ("suspension_travel", "wheel_deflection"),
    "acceleration_travel_and_body_displacement": ("body_acceleration", "suspension_travel",
                                                  "body_displacement"),
    # C = I: every state measured (Chapter 4, under Assumption 1)
    "full_state": ("body_velocity", "wheel_velocity", "body_displacement", "wheel_displacement", "road_height"),
}

#: sensor name -> the unit its noise level is given in (see :func:`noise_levels`).
SENSOR_UNITS = {"body_displacement": "m", "wheel_displacement": "m", "suspension_travel": "m",
                "wheel_deflection": "m", "tyre_compression": "m", "body_acceleration": "m/s^2",
                "body_velocity": "m/s", "wheel_velocity": "m/s", "road_height": "m"}


def noise_levels(sensors: str, displacement_std: float, acceleration_std: float) -> np.ndarray:
    """Per-sensor noise standard deviation for a sensor set: m for displacements, m/s^2 for accelerations.

    Parameters
    ----------
    sensors : str
        A sensor set of :data:`SENSOR_SETS`.
    displacement_std : float
        Noise standard deviation of each displacement (and velocity) sensor, m (>= 0).
    acceleration_std : float
        Noise standard deviation of each acceleration sensor, m/s^2 (>= 0).

    Returns
    -------
    ndarray, shape (p,)
        One standard deviation per sensor of the set, in its order (SI units of the sensor).

    Examples
    --------
    >>> noise_levels("acceleration_travel_and_body_displacement", 1e-3, 0.05).tolist()
    [0.05, 0.001, 0.001]
    """
    require_choice("sensors", sensors, SENSOR_SETS)
    d = float(displacement_std)
    a = float(acceleration_std)
    if not (np.isfinite(d) and d >= 0 and np.isfinite(a) and a >= 0):
        raise ValueError(f"noise levels must be finite and >= 0; got displacement_std={d!r}, "
                         f"acceleration_std={a!r}")
    return np.array([a if SENSOR_UNITS[n] == "m/s^2" else d for n in SENSOR_SETS[sensors]])  # m/s: as m


def sensor_matrices(p: QuarterCarParams | PlantModel, sensors: str, B=None):
    """Measurement matrices ``(Cy, Dy)`` of a named sensor set, ``y = Cy x + Dy u``.

    Sensors: ``body_displacement`` (xb, m), ``wheel_displacement`` (xw, m),
    ``suspension_travel`` (xb - xw, m), ``body_acceleration`` (xb'', m/s^2,
    with the actuator feedthrough ``B[0]``), ``wheel_deflection`` (xw - w, m), and for
    ``full_state`` (C = I) ``body_velocity``, ``wheel_velocity`` (m/s) and ``road_height`` (m).

    Only the sets with an absolute displacement make the road observable: a
    constant road offset moves the whole car up by the same amount at rest,
    which relative (travel, tyre deflection) and inertial (velocity,
    acceleration) sensors cannot see (the road mode at 0 is unobservable).

    Parameters
    ----------
    p : QuarterCarParams or PlantModel
        Plant parameters (SI), or the model already built (:func:`qcar_lib.model.quarter_car.plant_model`).
    sensors : str
        A key of :data:`SENSOR_SETS`.
    B : ndarray, shape (5, 1), optional
        Input matrix for the acceleration feedthrough (1/kg); the plant model's by default.

    Returns
    -------
    Cy : ndarray, shape (n_y, 5)
        One row per sensor, in the order of ``SENSOR_SETS[sensors]``.
    Dy : ndarray, shape (n_y, 1)
        Feedthrough of ``u`` (N), 1/kg; nonzero only for ``body_acceleration``.

    Examples
    --------
    >>> Cy, Dy = sensor_matrices(QuarterCarParams(), "acceleration_travel_and_body_displacement")
    >>> Cy.shape, Cy[1].tolist(), Cy[2].tolist()
    ((3, 5), [0.0, 0.0, 1.0, -1.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0])
    >>> round(float(Dy[0, 0]) * 290.0, 12)      # 1/mb into the body acceleration
    1.0
    """
    require_choice("sensors", sensors, SENSOR_SETS)
    rows = _sensor_rows(p, B)
    names = SENSOR_SETS[sensors]
    Cy = np.vstack([rows[n][0] for n in names])
    Dy = np.array([[rows[n][1]] for n in names])
    return Cy, Dy


def observer_poles(closed_loop_poles, scale: float) -> np.ndarray:
    """Observer poles S: ``-scale * max|closed-loop pole| * [1, 1.1, 1.2, 1.3, 1.4]`` (1/s).

    Distinct real poles (acker needs distinct ones to be well conditioned);
    the multiple ``scale`` is the option ``observer_pole_scale``.

    Parameters
    ----------
    closed_loop_poles : array_like, shape (n,)
        Poles of the controlled loop, 1/s.
    scale : float
        How many times faster than the fastest of them, > 0.

    Returns
    -------
    ndarray, shape (5,)
        Real observer poles, 1/s.

    Examples
    --------
    >>> observer_poles([-1.0, -3.0 + 4.0j], 4.0).tolist()      # 4 x |-3 + 4j| = 20
    [-20.0, -22.0, -24.0, -26.0, -28.0]
    """
    scale = require_finite_positive("observer_pole_scale", scale)
    fastest = float(np.max(np.abs(closed_loop_poles)))
    return -scale * fastest * np.array([1.0, 1.1, 1.2, 1.3, 1.4])


@dataclass(frozen=True)
class Observer:
    """A designed estimator (4.1)-(4.2). Shapes: ``L`` (5, p), ``K_obs`` (1, p), ``G`` (5, 1)."""

    A: np.ndarray
    B: np.ndarray
    Cy: np.ndarray
    Dy: np.ndarray
    L: np.ndarray
    G: np.ndarray
    K_obs: np.ndarray
    gamma: float
    poles: np.ndarray
    sensors: str

    @property
    def L_eff(self) -> np.ndarray:
        """Total innovation gain ``L + gamma G K_obs`` (5, p)."""
        return self.L + self.gamma * self.G @ self.K_obs

    @property
    def effective_poles(self) -> np.ndarray:
        """Eigenvalues of ``A - L_eff Cy``, the actual error dynamics (1/s)."""
        return np.linalg.eigvals(self.A - self.L_eff @ self.Cy)

    def input_estimate(self, y, x_hat, u):
        """``what = gamma K_obs (y - Cy xhat - Dy u)`` (4.2), m/s. ``y`` (..., p).

        Parameters
        ----------
        y : array_like, shape (..., p)
            Measurements (SI units of the sensors).
        x_hat : array_like, shape (..., 5)
            State estimate (SI).
        u : array_like, shape (...)
            Actuator force, N.

        Returns
        -------
        ndarray, shape (...)
            The input estimate ``what``, m/s.
        """
        innov = np.asarray(y) - np.asarray(x_hat) @ self.Cy.T - np.asarray(u)[..., None] * self.Dy[:, 0]
        return self.gamma * innov @ self.K_obs[0]

    def road_rate_estimate(self, res, plant: QuarterCarParams | None = None, B=None):
        """The input estimate ``what`` (4.2) of a stored observed run, m/s, shape (n_t,) (or batched).

        Recomputed from the run's plant state, estimate and force, whatever the
        controller took for its disturbance term (LQR ignores it; PISMC under the
        road-height reading uses ``xhat_5`` instead), so that every observed run
        reports the observer's road-rate estimate. Noise-free sensors of ``plant``
        (default: the design model) with input matrix ``B``.

        Parameters
        ----------
        res : SimResult
            An observed run (``res.x_hat`` not None).
        plant : QuarterCarParams, optional
            The simulated plant whose noise-free sensors give ``y``; the design model by default.
        B : array_like, shape (5, 1), optional
            Its input matrix (1/kg); the observer's by default.

        Returns
        -------
        ndarray, shape (..., n_t)
            ``what`` (4.2), m/s.

        Raises
        ------
        ValueError
            When ``res`` has no estimate.
        """
        if getattr(res, "x_hat", None) is None:
            raise ValueError("res has no estimate (x_hat is None); expected a run with the observer in the loop")
        if plant is None:
            Cy_t, Dy_t = self.Cy, self.Dy
        else:
            Cy_t, Dy_t = sensor_matrices(plant, self.sensors, self.B if B is None else B)
        y = res.x @ Cy_t.T + np.asarray(res.u)[..., None] * Dy_t[:, 0]
        return self.input_estimate(y, res.x_hat, res.u)

    def rate(self, t, x_hat, u, y):
        """Estimator right-hand side (4.1); ``(t, x, u)`` order, plus the measurement ``y``.

        Parameters
        ----------
        t : float
            Time, s (unused: time-invariant).
        x_hat : array_like, shape (..., 5)
            State estimate (SI).
        u : array_like, shape (...)
            Actuator force, N.
        y : array_like, shape (..., p)
            Measurements (SI units of the sensors).

        Returns
        -------
        ndarray, shape (..., 5)
            ``x_hat'`` (SI per s).
        """
        x_hat = np.asarray(x_hat)
        innov = np.asarray(y) - x_hat @ self.Cy.T - np.asarray(u)[..., None] * self.Dy[:, 0]
        what = self.gamma * innov @ self.K_obs[0]
        return (x_hat @ self.A.T + np.asarray(u)[..., None] * self.B[:, 0]
                + what[..., None] * self.G[:, 0] + innov @ self.L.T)


def _place_gain(Ad, Cy, poles) -> np.ndarray:
    """``L`` with ``eig(Ad - L Cy) = poles``: ``acker`` for one output (as Section 5.1), ``place`` otherwise."""
    return _placed(np.asarray(Ad), np.asarray(Cy), np.asarray(poles, dtype=complex).ravel())


#: placements remembered (:func:`_placed`): the multiverse's full factorial has 768 distinct inputs (the six
#: axes of ``OBSERVER_AXES`` in qcar_lib/studies/multiverse/readings.py decide them; a test counts them),
#: replayed in its seeded order a memo of 256 missed on 246,005 of them; each entry is one small gain
PLACE_MEMO_SIZE = 2048


@array_memo(maxsize=PLACE_MEMO_SIZE)
def _placed(Ad, Cy, poles) -> np.ndarray:
    """:func:`_place_gain`'s computation, remembered: the multiverse places the same poles many times."""
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    real_poles = poles.real if np.allclose(poles.imag, 0) else poles
    if Cy.shape[0] == 1:
        return np.asarray(ct.acker(Ad.T, Cy.T, real_poles)).T  # Section 5.1: L = acker(A*', C', S)
    with warnings.catch_warnings():
        # place's robustness iteration may stop early; the placement itself is checked by the caller
        warnings.filterwarnings("ignore", message="Convergence was not reached")
        return np.asarray(ct.place(Ad.T, Cy.T, real_poles)).T


def literal_design_error_poles(p: QuarterCarParams, poles, sensors: str, A_design, B=None) -> np.ndarray:
    """Eigenvalues (1/s) of ``A - L Cy`` on the plant when ``L`` is placed on ``A_design`` (the literal A*).

    The number behind the option ``observer_design_model``: with ``A_design = A*``
    (eq. 3.21) an eigenvalue lies far in the right half plane, so that observer cannot be built.

    Parameters
    ----------
    p : QuarterCarParams
        Plant parameters (SI).
    poles : array_like, shape (5,)
        Observer poles placed on ``A_design``, 1/s.
    sensors : str
        A sensor set of :data:`SENSOR_SETS`.
    A_design : array_like, shape (5, 5)
        The design model the gain is placed on (e.g. A* of eq. 3.21).
    B : array_like, shape (5, 1), optional
        Input matrix (1/kg) for the sensors' feedthrough; the corrected B by default.

    Returns
    -------
    ndarray, shape (5,)
        Eigenvalues of ``A - L Cy`` on the plant, 1/s (complex).
    """
    A, B0, _ = active_matrices(p)
    Cy, _ = sensor_matrices(p, sensors, B0 if B is None else B)
    L = _place_gain(np.asarray(A_design, float), Cy, poles).reshape(5, -1)
    return np.linalg.eigvals(A - L @ Cy)


def design_observer(p: QuarterCarParams | PlantModel, poles, sensors: str = "acceleration_travel_and_body_displacement",
                    gamma: float = GAMMA_THESIS, K_obs: float = K_OBS_THESIS,
                    design_model: str = "A", gain_structure: str = "first_output",
                    A_design=None, B=None) -> Observer:
    """Design the estimator: ``L`` by ``acker`` (one output, as the thesis) or ``place``.

    Parameters
    ----------
    p : QuarterCarParams or PlantModel
        Plant parameters (SI), or the model already built (:func:`qcar_lib.model.quarter_car.plant_model`).
    poles : array_like, shape (5,)
        Desired eigenvalues S of ``A_d - L Cy``, all with negative real part.
    sensors : str
        A key of :data:`SENSOR_SETS`.
    gamma : float
        The positive scalar of (4.2) (Section 5.1.1: 1.5).
    K_obs : float
        Observer gain magnitude of (4.2) (Section 5.1.1: 50).
    design_model : {'A', 'A_star'}
        Model the poles are placed on (option ``observer_design_model``).
    gain_structure : {'first_output', 'all_outputs'}
        How the scalar ``K_obs`` maps onto several outputs.
    A_design : ndarray (5, 5), optional
        The A* matrix, required when ``design_model == 'A_star'``.
    B : ndarray, shape (5, 1), optional
        Input matrix of the model (1/kg); the plant model's by default.

    Returns
    -------
    Observer
        ``L`` (5, n_y), ``K_obs`` (1, n_y), ``G = D`` (5, 1), the placed ``poles`` (1/s).

    Raises
    ------
    ValueError
        Unobservable sensor set, poles not in the open left half plane,
        gamma <= 0, or effective error dynamics not stable.

    Examples
    --------
    One sensor (the body displacement), poles placed exactly by ``acker``:

    >>> obs = design_observer(QuarterCarParams(), [-20, -22, -24, -26, -28], "body_displacement")
    >>> obs.L.shape, obs.K_obs.tolist()
    ((5, 1), [[50.0]])
    >>> np.sort(np.linalg.eigvals(obs.A - obs.L @ obs.Cy).real).round(6).tolist()   # 1/s
    [-28.0, -26.0, -24.0, -22.0, -20.0]
    >>> bool((obs.effective_poles.real < 0).all())
    True

    Relative sensors cannot see a constant road offset:

    >>> design_observer(QuarterCarParams(), [-20, -22, -24, -26, -28], "suspension_travel")
    Traceback (most recent call last):
    ...
    ValueError: sensors = 'suspension_travel' is unobservable (modes [0.+0.j] of A are invisible to y); expected a set with an absolute displacement, e.g. 'body_displacement'
    """
    gamma = require_finite_positive("gamma", gamma)
    if not np.isfinite(K_obs):
        raise ValueError(f"K_obs must be finite; got {K_obs!r}")
    require_choice("design_model", design_model, OPTIONS["observer_design_model"][0])
    require_choice("gain_structure", gain_structure, OPTIONS["observer_gain_structure"][0])
    poles = np.asarray(poles, dtype=complex).ravel()
    if poles.size != 5 or not np.all(np.isfinite(poles)):
        raise ValueError(f"poles must be 5 finite values; got {poles!r}")
    if np.any(poles.real >= 0):
        raise ValueError(f"poles must all have negative real part (stable observer); got {poles!r}")
    count = lambda z: int(np.sum(np.isclose(poles, z, rtol=1e-12, atol=0)))  # noqa: E731
    unpaired = [z for z in poles if z.imag != 0 and count(z.conjugate()) != count(z)]
    if unpaired:
        raise ValueError(f"poles must come in complex-conjugate pairs (a real gain L places them); "
                         f"{complex(unpaired[0])!r} has no conjugate in {poles!r}")
    plant = as_plant(p)
    A, D = plant.A, plant.D
    B = plant.B if B is None else B
    Cy, Dy = sensor_matrices(plant, sensors, B)
    unobs = unobservable_modes(A, Cy)
    if unobs.size:
        raise ValueError(f"sensors = {sensors!r} is unobservable (modes {np.round(unobs, 4)} of A "
                         "are invisible to y); expected a set with an absolute displacement, e.g. "
                         "'body_displacement'")
    if design_model == "A_star":
        if A_design is None:
            raise ValueError("design_model = 'A_star' needs A_design (the A* of eq. 3.21)")
        Ad = require_array("A_design", A_design, (5, 5))
    else:
        Ad = A
    n_out = Cy.shape[0]
    if n_out > 1:  # place (robust placement) puts a pole at most rank(Cy) times
        worst = max(poles, key=lambda z: int(np.sum(np.isclose(poles, z, rtol=1e-9, atol=0))))
        times = int(np.sum(np.isclose(poles, worst, rtol=1e-9, atol=0)))
        if times > n_out:
            raise ValueError(f"poles: {complex(worst)!r} is repeated {times} times, more than the {n_out} outputs of sensors = "
                             f"{sensors!r} allow (pole placement with several outputs puts a pole at most once per "
                             f"output); expected distinct poles, e.g. spread them by a few per cent; got {poles!r}")
    try:
        L = _place_gain(Ad, Cy, poles)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"poles = {poles!r}: pole placement on the {design_model!r} model failed ({exc}); "
                         "expected distinct, stable poles in conjugate pairs") from None
    placed = np.sort_complex(np.linalg.eigvals(Ad - L.reshape(5, -1) @ Cy))
    if not np.allclose(placed, np.sort_complex(poles.astype(complex)), rtol=1e-6, atol=1e-6):
        raise ValueError(f"pole placement failed: got {placed}, asked for poles = {poles}")
    n_y = Cy.shape[0]
    Kob = np.zeros((1, n_y))
    if gain_structure == "first_output":
        Kob[0, 0] = K_obs
    else:
        Kob[0, :] = K_obs
    obs = Observer(A=A, B=B, Cy=Cy, Dy=Dy, L=L.reshape(5, n_y), G=D, K_obs=Kob, gamma=gamma,
                   poles=np.sort_complex(poles), sensors=sensors)
    on_plant = np.linalg.eigvals(A - obs.L @ Cy)
    if np.any(on_plant.real >= 0):
        raise ValueError(
            f"design_model = {design_model!r}: the gain placed on that model leaves the estimation "
            f"error on the plant unstable (eig(A - L Cy) = {np.round(on_plant, 3)}); expected "
            "design_model = 'A' (poles placed on the plant the observer runs on)"
        )
    eff = obs.effective_poles
    if np.any(eff.real >= 0):
        raise ValueError(
            f"gamma * K_obs = {gamma * K_obs!r} makes the estimation error unstable (eig(A - L_eff Cy) = "
            f"{np.round(eff, 3)}); expected a smaller observer gain or faster poles"
        )
    return obs


def kalman_observer(p: QuarterCarParams, sensors: str, noise_std, w_rate_intensity: float,
                    dt: float, B=None) -> Observer:
    """Steady-state Kalman filter (python-control ``lqe``) in the estimator's form, for comparison.

    The road rate ``w'`` is modelled as white process noise of intensity
    ``w_rate_intensity`` (m^2/s) entering through ``D``; each sensor's noise,
    of standard deviation ``noise_std`` sampled once per step ``dt``, has the
    intensity ``noise_std^2 dt``. The result is an :class:`Observer` with
    ``L`` the Kalman gain and no input-estimate term (``K_obs = 0``).

    Parameters
    ----------
    p : QuarterCarParams
        Plant parameters (SI).
    sensors : str
        A sensor set of :data:`SENSOR_SETS`.
    noise_std : array_like, shape (p,)
        Each sensor's noise standard deviation (SI units of the sensor, > 0).
    w_rate_intensity : float
        Intensity of the road rate as white process noise, m^2/s (> 0).
    dt : float
        Sampling step of the noise, s (> 0).
    B : array_like, shape (5, 1), optional
        Input matrix (1/kg); the corrected B by default.

    Returns
    -------
    Observer
        ``L`` the Kalman gain, shape (5, p), and ``K_obs = 0``.
    """
    A, B0, D = active_matrices(p)
    B = B0 if B is None else B
    Cy, Dy = sensor_matrices(p, sensors, B)
    std = np.asarray(noise_std, float).reshape(-1)
    if std.size != Cy.shape[0] or np.any(~np.isfinite(std)) or np.any(std <= 0):
        raise ValueError(f"noise_std must hold {Cy.shape[0]} finite positive values for sensors = "
                         f"{sensors!r}; got {noise_std!r}")
    q = require_finite_positive("w_rate_intensity", w_rate_intensity, "m^2/s")
    dt = require_finite_positive("dt", dt, "s")
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    L, _, E = ct.lqe(A, D, Cy, np.array([[q]]), np.diag(std ** 2 * dt))
    L = np.asarray(L)
    return Observer(A=A, B=B, Cy=Cy, Dy=Dy, L=L, G=D, K_obs=np.zeros((1, Cy.shape[0])), gamma=1.0,
                    poles=np.sort_complex(np.asarray(E, dtype=complex)), sensors=sensors)


