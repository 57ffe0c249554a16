"""The thesis's design steps (Section 5.1) as one function, and the scenarios of Chapter 5.

:func:`make_design` turns the parameters and one :class:`~qcar_lib.options.Interpretation`
into every gain the simulations need (LQR, PISMC, observer), so that each
notebook calls one function instead of repeating the design steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lqr import K_PRINTED, Q_WEIGHT, R_WEIGHT, a_star, b_matrix, design_lqr
from .model import QuarterCarParams, active_matrices
from .observer import GAMMA_THESIS, K_OBS_THESIS, design_observer, observer_poles
from .options import Interpretation
from .pismc import C_THESIS, DELTA_THESIS, LQR, PISMC, RHO_THESIS, Passive, pismc_gain
from .road import RP1_HEIGHT, RP1_T1, RP1_T2, rp1, rp2
from .simulate import build_loop, resolving_step, simulate, simulate_batch, split

__all__ = ["Design", "make_design", "thesis_roads", "run", "run_roads", "loop_for", "delta_sweep", "sensor_comparison", "CONTROLLERS"]

CONTROLLERS = ("passive", "LQR", "PISMC")


@dataclass
class Design:
    """Everything designed from one set of parameters and one interpretation."""

    params: QuarterCarParams
    interp: Interpretation
    A: np.ndarray
    B: np.ndarray
    D: np.ndarray
    A_star: np.ndarray
    lqr_design: object  # LQRDesign of the gain derivation
    K_lqr: np.ndarray  # gain used by the LQR comparison controller (u = -K x)
    K_pismc: np.ndarray  # gain of (3.4)/(3.17) (u = K x)
    pismc: PISMC
    lqr: LQR
    passive: Passive
    observer: object

    def controller(self, name: str):
        """The controller object called ``name`` (one of :data:`CONTROLLERS`)."""
        table = {"passive": self.passive, "LQR": self.lqr, "PISMC": self.pismc}
        if name not in table:
            raise ValueError(f"controller must be one of {list(table)}; got {name!r}")
        return table[name]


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
    """
    A, _, D = active_matrices(params)
    B = b_matrix(params, interp.b_matrix)
    As = a_star(A, r_weight=r_weight)
    des = design_lqr(params, q_weight, r_weight, interp.lqr_design_model, b_matrix_choice=interp.b_matrix)
    K = K_PRINTED.copy() if interp.gain_source == "printed" else des.K
    if interp.lqr_comparison_design == "same_as_pismc":
        K_cmp = K
    else:
        K_cmp = design_lqr(params, q_weight, r_weight, "passive4", b_matrix_choice=interp.b_matrix).K
    K_p = pismc_gain(K, interp.k_sign)
    pismc = PISMC(A, B, K_p, C=C, rho=rho, delta=delta, D=D)
    lqr = LQR(K_cmp)
    cl_poles = np.linalg.eigvals(A - B @ K_cmp)
    poles = (observer_poles(cl_poles, interp.observer_pole_scale)
             if observer_poles_override is None else observer_poles_override)
    obs = design_observer(params, poles, sensors=interp.sensors, gamma=gamma, K_obs=K_obs,
                          design_model=interp.observer_design_model,
                          gain_structure=interp.observer_gain_structure, A_design=As, B=B)
    return Design(params=params, interp=interp, A=A, B=B, D=D, A_star=As, lqr_design=des,
                  K_lqr=K_cmp, K_pismc=K_p, pismc=pismc, lqr=lqr, passive=Passive(), observer=obs)


def thesis_roads(interp: Interpretation = Interpretation(), height: float = RP1_HEIGHT,
                 t1: float = RP1_T1, t2: float = RP1_T2) -> dict:
    """The roads of Chapter 5: ``fig5_1`` (the option ``fig51_road``), ``RP1`` and ``RP2``."""
    roads = {"RP1": rp1(height, t1, t2),
             "RP2": rp2(height, t1, t2, second_bump_delay=interp.rp2_second_bump_delay)}
    roads["fig5_1"] = roads[interp.fig51_road.upper()]
    return roads


def loop_for(design: Design, controller: str, observed: bool = True, plant=None,
             disturbance_estimate: str | None = None):
    """The :class:`~qcar_lib.simulate.Loop` of one controller of ``design`` (see :func:`run`)."""
    ctrl = design.controller(controller)
    if disturbance_estimate is None:
        disturbance_estimate = design.interp.disturbance_estimate if observed else "exact"
    if controller != "PISMC":  # no disturbance term in the law; the observer still estimates w' (f_hat)
        disturbance_estimate = "observer" if observed else "none"
    B_plant = design.B if plant is None else b_matrix(plant, design.interp.b_matrix)
    return build_loop(ctrl, plant or design.params, design.observer if observed else None,
                      disturbance_estimate, B_plant=B_plant, label=controller)


def run_roads(design: Design, controller: str, roads, observed: bool = True, **sim_kwargs) -> list:
    """One controller on several roads in one batched run; a list of single-run results."""
    loop = loop_for(design, controller, observed)
    dt = resolving_step(loop, sim_kwargs.pop("dt", design.interp.dt))
    res = simulate_batch(loop, list(roads), t_end=sim_kwargs.pop("t_end", design.interp.t_end), dt=dt,
                         **sim_kwargs)
    return split(res)


def run(design: Design, controller: str, road, observed: bool = True, plant=None,
        disturbance_estimate: str | None = None, **sim_kwargs):
    """Simulate one controller of ``design`` on ``road``.

    ``observed=True`` runs the estimator in the loop (Chapter 5); ``False``
    gives the controller the true state and, for PISMC, the exact disturbance
    (Chapter 3's full-state study). ``plant`` (QuarterCarParams) may differ
    from the design model.
    """
    interp = design.interp
    loop = loop_for(design, controller, observed, plant, disturbance_estimate)
    sim_kwargs.setdefault("t_end", interp.t_end)
    sim_kwargs["dt"] = resolving_step(loop, sim_kwargs.get("dt", interp.dt))
    return simulate(loop, road, **sim_kwargs)


def delta_sweep(design: Design, deltas, rho: float, road, z0=None, dt: float = 1e-3,
                t_end: float | None = None) -> dict:
    """Boundary-layer sweep (beyond the thesis): chattering against tracking, one batched run.

    Full-state PISMC with the exact disturbance, one loop per ``delta``, all
    simulated in one :func:`~qcar_lib.simulate.simulate_batch` call, with the
    step ``dt`` refined until it resolves the thinnest boundary layer. ``z0``
    (loop state ``[x, s]``) starts the state off the surface so that the
    reaching phase shows.

    Returns
    -------
    dict
        ``result`` (the batched SimResult) and ``rows``: per delta the reaching
        time (first t with |sigma| <= delta, s), the total variation of u (N,
        the chattering measure), peak |u| (N), peak body acceleration (m/s^2)
        and max |sigma| after reaching.
    """
    from .metrics import total_variation
    from .simulate import simulate_batch

    deltas = [float(d) for d in deltas]
    loops = [build_loop(PISMC(design.A, design.B, design.K_pismc, C=design.pismc.C, rho=rho, delta=d,
                              D=design.D), design.params, None, "exact", B_plant=design.B,
                        label=f"PISMC delta={d:g}") for d in deltas]
    dt = min(resolving_step(lp, dt) for lp in loops)  # the thinnest layer sets the step
    res = simulate_batch(loops, road, t_end=t_end or design.interp.t_end, dt=dt, z0=z0)
    rows = []
    for i, d in enumerate(deltas):
        inside = np.flatnonzero(np.abs(res.sigma[i]) <= d)
        k = int(inside[0]) if inside.size else None
        rows.append({
            "delta": d,
            "reaching_time_s": float(res.t[k]) if k is not None else float("nan"),
            "total_variation_u_N": float(total_variation(res.u[i])),
            "peak_u_N": float(np.max(np.abs(res.u[i]))),
            "peak_body_acceleration": float(np.max(np.abs(res.criteria["body_acceleration"][i]))),
            "max_abs_sigma_after_reaching": float(np.max(np.abs(res.sigma[i, k:]))) if k is not None else float("nan"),
        })
    return {"result": res, "rows": rows, "dt": dt}


def sensor_comparison(params: QuarterCarParams, interp: Interpretation, road, sensor_sets=None) -> list[dict]:
    """Every candidate sensor set: the thesis's assumptions, and the RP1 road-estimate error.

    For each set: observability (assumption 5), rank(CB) = rank B and its
    Corless-Tu reading rank(CD) = rank D (assumption 1), the rank condition
    (assumption 2) in both readings, and, where observable, the peak and RMS
    road-estimate error (m) with the LQR controller on ``road``.
    """
    from dataclasses import replace

    from .metrics import road_estimate_error
    from .observer import SENSOR_SETS, check_assumptions, sensor_matrices

    A, _, D = active_matrices(params)
    B = b_matrix(params, interp.b_matrix)
    w_rate_max = road.max_rate(interp.t_end)
    rows = []
    for name in sensor_sets or SENSOR_SETS:
        Cy, _ = sensor_matrices(params, name, B)
        a = check_assumptions(A, B, Cy, D, w_rate_max)
        row = {"sensors": name, "outputs": Cy.shape[0],
               "A1 rank(CB)=rank B": a["1"]["holds"], "A1 (D reading)": a["1"]["corless_tu_D"]["holds"],
               "A2 (B reading)": a["2"]["holds"], "A2 (D reading)": a["2"]["corless_tu_D"]["holds"],
               "A5 observable": a["5"]["holds"], "peak road error (m)": float("nan"),
               "rms road error (m)": float("nan")}
        if a["5"]["holds"]:
            des = make_design(params, replace(interp, sensors=name))
            res = run(des, "LQR", road)
            err = road_estimate_error(res)
            row["peak road error (m)"] = err["peak"]
            row["rms road error (m)"] = err["rms"]
        rows.append(row)
    return rows
