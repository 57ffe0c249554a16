"""The thesis's design steps (Section 5.1) as one function, and the scenarios of Chapter 5.

:func:`make_design` turns the parameters and one :class:`~qcar_lib.model.options.Interpretation`
into every gain the simulations need (LQR, PISMC, observer), so that each
notebook calls one function instead of repeating the design steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model._validate import short
from .lqr import K_PRINTED, Q_WEIGHT, R_WEIGHT, a_star, design_lqr
from ..model.quarter_car import VEHICLE_FACTOR, PlantModel, QuarterCarParams, b_matrix, plant_model
from .observer import GAMMA_THESIS, K_OBS_THESIS, design_observer, observer_poles
from ..model.options import OPTIONS, Interpretation
from .controllers import C_THESIS, CONTROLLERS, DELTA_THESIS, LQR, PISMC, RHO_THESIS, Passive, pismc_gain
from ..model.road import RP1_HEIGHT, RP1_T1, RP1_T2, rp1, rp2
from .loop import build_loop
from .simulate import simulate, simulate_batch, split

__all__ = ["Design", "make_design", "thesis_roads", "run", "run_roads", "loop_for", "CONTROLLERS"]


@dataclass
class Design:
    """Everything designed from one set of parameters and one interpretation.

    ``plant`` is the model (A, B, D of eq. 2.24, with the B of the option ``b_matrix``)
    that every design step used, built once; ``params``, ``A``, ``B`` and ``D`` read it.
    """

    plant: PlantModel  # built once by make_design, handed to every design step
    interp: Interpretation
    A_star: np.ndarray
    lqr_design: object  # LQRDesign of the gain derivation
    K_lqr: np.ndarray  # gain used by the LQR comparison controller (u = -K x)
    K_pismc: np.ndarray  # gain of (3.4)/(3.17) (u = K x)
    pismc: PISMC
    lqr: LQR
    passive: Passive
    observer: object

    @property
    def params(self) -> QuarterCarParams:
        """The car (SI, Table 2.1 by default)."""
        return self.plant.params

    @property
    def A(self) -> np.ndarray:
        """State matrix (5, 5) of eq. (2.24)."""
        return self.plant.A

    @property
    def B(self) -> np.ndarray:
        """Input matrix (5, 1), 1/kg: eq. (2.22), or (5.2) as printed under ``b_matrix='as_printed'``."""
        return self.plant.B

    @property
    def D(self) -> np.ndarray:
        """Road-rate input (5, 1) of eq. (2.24)."""
        return self.plant.D

    def controller(self, name: str):
        """The controller object called ``name``.

        Parameters
        ----------
        name : {'passive', 'lqr', 'pismc'}
            One of :data:`CONTROLLERS`.

        Returns
        -------
        Passive, LQR or PISMC
        """
        table = {"passive": self.passive, "lqr": self.lqr, "pismc": self.pismc}
        if name not in table:
            raise ValueError(f"controller must be one of {list(table)}; got {name!r}")
        return table[name]


def _check_inputs(params, interp) -> None:
    """make_design's arguments of the wrong type, named (a dict for params was an AttributeError)."""
    if not isinstance(params, QuarterCarParams):
        hint = (f"QuarterCarParams(**{short(params)})" if isinstance(params, dict) else "QuarterCarParams(mb=350.0)")
        raise TypeError(f"params must be a qcar_lib.model.quarter_car.QuarterCarParams (e.g. {hint}); got {short(params)} "
                        f"of type {type(params).__name__}")
    if not isinstance(interp, Interpretation):
        raise TypeError("interp must be a qcar_lib.model.options.Interpretation (e.g. Interpretation() for the literal "
                        f"reading, Interpretation(k_sign='lqr')); got {short(interp)} of type {type(interp).__name__}")


def make_design(params: QuarterCarParams = QuarterCarParams(),
                interp: Interpretation = Interpretation(), C=C_THESIS, rho: float = RHO_THESIS,
                delta: float = DELTA_THESIS, q_weight: float = Q_WEIGHT, r_weight: float = R_WEIGHT,
                gamma: float = GAMMA_THESIS, K_obs: float = K_OBS_THESIS,
                observer_poles_override=None) -> Design:
    """Run the design steps of Section 5.1 under one interpretation.

    1. K by LQR (Q = q_weight I, R = r_weight) on the design model, or the printed K;
    2. L by pole placement (acker for one output), poles from ``observer_pole_scale``;
    3. C, rho, delta of Section 5.1.1 (or the caller's);
    4. the observer's gamma and K_obs.

    Parameters
    ----------
    params : QuarterCarParams
        The car (SI; Table 2.1 by default): the design model of every step.
    interp : Interpretation
        The reading of the open points (:mod:`qcar_lib.model.options`; default: the literal one):
        ``b_matrix``, ``gain_source``, ``k_sign``, ``lqr_design_model``, ``lqr_comparison_design``,
        ``observer_pole_scale``, ``sensors``, ``observer_design_model``, ``observer_gain_structure``.
    C : array_like, shape (1, 5)
        Row of the sliding surface (3.4), ``sigma = C x - ...``, weighting
        ``x = [xb' (m/s), xw' (m/s), xb (m), xw (m), w (m)]`` (Section 5.1.1's "Matrix C").
    rho : float
        Sliding gain of the switching term of (3.17), in sigma's units per second (Section 5.1.1: 3);
        any finite value (rho < 0: the case of Section 5.1.3).
    delta : float
        Boundary-layer thickness of ``phi(sigma) = sigma / (|sigma| + delta)``, in sigma's units, > 0
        (Section 5.1.1: 15).
    q_weight, r_weight : float
        LQR weights ``Q = q_weight I`` (5, 5) and ``R = r_weight`` (Section 5.1.1: 100 and 0.1), as the
        thesis prints them (the state and force in SI).
    gamma : float
        The observer's gamma of (4.2), dimensionless (Section 5.1.1: 1.5).
    K_obs : float
        The observer's gain K of (4.2) (Section 5.1.1: 50).
    observer_poles_override : array_like, shape (5,), optional
        Observer poles (1/s) in place of those from ``interp.observer_pole_scale``.

    Returns
    -------
    Design
        The model, the gains (``K_lqr`` (1, 5), ``K_pismc`` (1, 5)), the three controllers and the
        observer (:class:`Design`).

    Examples
    --------
    The default (literal) reading: the printed K's sign for PISMC, three sensors:

    >>> d = make_design()
    >>> d.interp.k_sign, d.K_pismc.round(1).tolist(), d.observer.Cy.shape
    ('as_printed', [[30.3, 0.0, -2652.1, -99.3, -6531.0]], (3, 5))
    >>> d.plant.b_matrix, d.controller("pismc").rho      # eq. (2.22); Section 5.1.1
    ('corrected', 3.0)

    The rho < 0 case of Section 5.1.3 changes the switching gain alone:

    >>> neg = make_design(rho=-1e5)
    >>> neg.controller("pismc").rho, bool((neg.K_pismc == d.K_pismc).all())
    (-100000.0, True)
    """
    _check_inputs(params, interp)
    try:
        return _make_design(params, interp, C, rho, delta, q_weight, r_weight, gamma, K_obs, observer_poles_override)
    except (ValueError, np.linalg.LinAlgError) as exc:
        far = params.far_from_table()
        if not far:
            raise
        # the weights or the poles get the blame otherwise (mb = 1e-300 said "q_weight = 100.0, r_weight = 0.1")
        named = ", ".join(f"{n} = {v!r} (Table 2.1: {nom!r})" for n, v, nom in far)
        raise ValueError(f"{named}: more than a factor {VEHICLE_FACTOR:g} from Table 2.1 "
                         f"(qcar_lib.model.quarter_car.VEHICLE_FACTOR says why), and the design fails on it: "
                         f"{str(exc)[:300]}; expected vehicle parameters nearer Table 2.1") from None


def _make_design(params, interp, C, rho, delta, q_weight, r_weight, gamma, K_obs, observer_poles_override) -> Design:
    plant = plant_model(params, interp.b_matrix)  # built once, handed down
    A, B, D = plant.A, plant.B, plant.D
    As = a_star(A, r_weight=r_weight)
    des = design_lqr(plant, q_weight, r_weight, interp.lqr_design_model)
    K = K_PRINTED.copy() if interp.gain_source == "printed" else des.K
    if interp.lqr_comparison_design == "same_as_pismc":
        K_cmp = K
    else:
        K_cmp = design_lqr(plant, q_weight, r_weight, "passive4").K
    K_p = pismc_gain(K, interp.k_sign)
    pismc = PISMC(A, B, K_p, C=C, rho=rho, delta=delta, D=D)
    lqr = LQR(K_cmp)
    cl_poles = np.linalg.eigvals(A - B @ K_cmp)
    poles = (observer_poles(cl_poles, interp.observer_pole_scale)
             if observer_poles_override is None else observer_poles_override)
    try:
        obs = design_observer(plant, poles, sensors=interp.sensors, gamma=gamma, K_obs=K_obs,
                              design_model=interp.observer_design_model,
                              gain_structure=interp.observer_gain_structure, A_design=As)
    except (TypeError, ValueError) as exc:
        if observer_poles_override is None:  # the poles come from the option: name it (it named only the poles)
            default = OPTIONS["observer_pole_scale"][1]
            if interp.observer_pole_scale == default:  # the scale is the thesis's: the car is what is unusual
                changed = {k: v for k, v in params.as_dict().items() if v != getattr(QuarterCarParams(), k)}
                if not changed:
                    raise
                raise type(exc)(f"{short(changed)} (Table 2.1: {short(QuarterCarParams().as_dict())}): the observer's "
                                f"poles (observer_pole_scale = {default!r} times the closed loop's) cannot be placed "
                                f"for this vehicle: {str(exc)[:300]}; expected vehicle parameters nearer Table 2.1, or "
                                "another observer_pole_scale") from None
            raise type(exc)(f"observer_pole_scale = {interp.observer_pole_scale!r} (the observer's poles are that "
                            f"times the closed loop's): {str(exc)[:300]}; expected a scale nearer the default "
                            f"{default!r}") from None
        raise type(exc)(f"observer_poles_override = {short(observer_poles_override)}: {exc}") from None
    return Design(plant=plant, interp=interp, A_star=As, lqr_design=des,
                  K_lqr=K_cmp, K_pismc=K_p, pismc=pismc, lqr=lqr, passive=Passive(), observer=obs)


def thesis_roads(interp: Interpretation = Interpretation(), height: float = RP1_HEIGHT,
                 t1: float = RP1_T1, t2: float = RP1_T2) -> dict:
    """The roads of Chapter 5: ``fig5_1`` (the option ``fig51_road``), ``RP1`` and ``RP2``.

    Parameters
    ----------
    interp : Interpretation
        Its ``fig51_road`` (which road Fig 5.1 shows) and ``rp2_second_bump_delay`` (s).
    height : float
        Bump height of RP1 and RP2, m (eq. 2.26: 0.1 m).
    t1, t2 : float
        Start and end of RP1's bump, s (eq. 2.26).

    Returns
    -------
    dict
        ``{'RP1', 'RP2', 'fig5_1'}`` -> :class:`~qcar_lib.model.road.BumpRoad` (``fig5_1`` is one of the two).

    Examples
    --------
    >>> r = thesis_roads()
    >>> sorted(r), r["RP1"].bumps[0].height
    (['RP1', 'RP2', 'fig5_1'], 0.1)
    """
    roads = {"RP1": rp1(height, t1, t2),
             "RP2": rp2(height, t1, t2, second_bump_delay=interp.rp2_second_bump_delay)}
    roads["fig5_1"] = roads[interp.fig51_road.upper()]
    return roads


def loop_for(design: Design, controller: str, observed: bool = True, plant=None,
             disturbance_estimate: str | None = None):
    """The :class:`~qcar_lib.sim.loop.Loop` of one controller of ``design``.

    Parameters
    ----------
    design : Design
        From :func:`make_design`.
    controller : {'passive', 'lqr', 'pismc'}
        A name of :data:`~qcar_lib.sim.controllers.CONTROLLERS`.
    observed : bool
        True: the estimator (4.1)-(4.2) in the loop (Chapter 5). False: the
        controller sees the true state (Chapter 3's full-state study).
    plant : QuarterCarParams, optional
        The simulated plant, when it differs from the design model (robustness).
    disturbance_estimate : str, optional
        What the controller takes for ``f`` in (3.17)
        (:func:`qcar_lib.sim.loop.disturbance_terms`). By default: for PISMC the
        design's reading (``design.interp.disturbance_estimate``) when observed,
        the true road rate (``'exact'``) in the full-state loop; for passive and
        LQR, whose laws have no disturbance term, ``'observer'`` when observed
        (so that ``SimResult.f_hat`` reports the estimator's road-rate estimate)
        and ``'none'`` otherwise. A value given is used as given, for every
        controller (for passive and LQR it changes only ``f_hat``, never the force).

    Returns
    -------
    Loop
        The closed loop's matrices (state ``[x, x_hat, s]`` observed, ``[x]`` or ``[x, s]`` full-state).

    Examples
    --------
    >>> from qcar_lib.sim.design import loop_for, make_design
    >>> d = make_design()
    >>> loop_for(d, "pismc").nz, loop_for(d, "lqr", observed=False).nz   # [x, x_hat, s] and [x]
    (11, 5)
    >>> loop_for(d, "lqr").meta["disturbance_estimate"]
    'observer'
    """
    if plant is not None and not isinstance(plant, QuarterCarParams):
        raise TypeError(f"plant must be a qcar_lib.model.quarter_car.QuarterCarParams (the simulated plant) or None "
                        f"(the design model); got {plant!r:.200}")
    ctrl = design.controller(controller)
    if not isinstance(observed, (bool, np.bool_)):  # observed="no" is truthy: an observed run, silently
        raise TypeError(f"observed must be True (through the observer) or False (the true state); got {observed!r:.200}")
    if disturbance_estimate is None:
        if controller == "pismc":
            disturbance_estimate = design.interp.disturbance_estimate if observed else "exact"
        else:  # no disturbance term in the law; f_hat reports the observer's estimate of w'
            disturbance_estimate = "observer" if observed else "none"
    B_plant = design.B if plant is None else b_matrix(plant, design.interp.b_matrix)
    return build_loop(ctrl, plant or design.params, design.observer if observed else None,
                      disturbance_estimate, B_plant=B_plant, label=controller)


def run(design: Design, controller: str, road, observed: bool = True, plant=None,
        disturbance_estimate: str | None = None, **sim_kwargs):
    """Simulate one controller of ``design`` on ``road``: the researcher's entry point.

    Parameters
    ----------
    design, controller, observed, plant, disturbance_estimate
        As :func:`loop_for`.
    road : RoadProfile
        Any road of :mod:`qcar_lib.model.road` (or anything with ``height``, ``rate``,
        ``edges``).
    **sim_kwargs
        Passed to :func:`qcar_lib.sim.simulate.simulate` (``t_end``, ``dt``, ``z0``,
        ``noise_std``, ``rng``, ...); ``t_end`` and ``dt`` default to the design's
        reading (``design.interp``). The ``dt`` rule is simulate's: a step that
        does not resolve the boundary layer is refined and said so.

    Returns
    -------
    SimResult
        Without a batch axis.

    Examples
    --------
    >>> from qcar_lib.sim.design import make_design, run
    >>> from qcar_lib.model.road import rp1
    >>> res = run(make_design(), "passive", rp1(), t_end=3.0)
    >>> round(res.metrics["body_acceleration"]["peak"], 2)   # m/s^2, the passive car on RP1
    8.15
    """
    interp = design.interp
    loop = loop_for(design, controller, observed, plant, disturbance_estimate)
    sim_kwargs.setdefault("t_end", interp.t_end)
    sim_kwargs.setdefault("dt", interp.dt)
    return simulate(loop, road, **sim_kwargs)


def run_roads(design: Design, controller: str, roads, observed: bool = True, **sim_kwargs) -> list:
    """:func:`run` on several roads in one batched pass (:func:`~qcar_lib.sim.simulate.simulate_batch`).

    Parameters
    ----------
    design, controller, observed
        As :func:`loop_for`.
    roads : iterable of RoadProfile
        The roads (any of :mod:`qcar_lib.model.road`), one simulation each.
    **sim_kwargs
        Passed to :func:`qcar_lib.sim.simulate.simulate_batch`; ``t_end`` (s) and ``dt`` (s) default
        to the design's reading.

    Returns
    -------
    list of SimResult
        One single-run result per road, in order; the same as :func:`run` on each.
    """
    loop = loop_for(design, controller, observed)
    sim_kwargs.setdefault("t_end", design.interp.t_end)
    sim_kwargs.setdefault("dt", design.interp.dt)
    return split(simulate_batch(loop, list(roads), **sim_kwargs))
