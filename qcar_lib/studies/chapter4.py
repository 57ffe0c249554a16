"""Chapter 4 (notebook ``03_observer``): the Corless-Tu estimator's assumptions for every sensor set.

The observer design is :mod:`qcar_lib.sim.observer`; this module holds the
chapter's comparison of the candidate sensor sets, and :func:`estimate_lag`: why measuring
every state (``full_state``, C = I) still gives a wheel-deflection estimate that lags the plant.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..sim.design import make_design, run
from ..sim.metrics import road_estimate_error
from ..model.quarter_car import QuarterCarParams, active_matrices, b_matrix
from ..sim.observer import SENSOR_SETS, sensor_matrices
from ..sim.observer_assumptions import check_assumptions
from ..model.options import Interpretation

__all__ = ["sensor_comparison", "estimate_lag", "estimate_lag_markdown", "LAG_SENSORS", "LAG_SCALES"]

#: the sensor sets compared by :func:`estimate_lag`: the default and C = I
LAG_SENSORS = ("acceleration_travel_and_body_displacement", "full_state")
#: multiples of the reading's observer_pole_scale run by :func:`estimate_lag`
LAG_SCALES = (1.0, 2.0, 4.0)
#: the wheel deflection xw - w as a row on the state [xb', xw', xb, xw, w]
_WD_ROW = np.array([0.0, 0.0, 0.0, 1.0, -1.0])


def sensor_comparison(params: QuarterCarParams, interp: Interpretation, road, sensor_sets=None) -> list[dict]:
    """Every candidate sensor set: the thesis's assumptions, and the RP1 road-estimate error.

    For each set: observability (assumption 5), rank(CB) = rank B and its
    Corless-Tu reading rank(CD) = rank D (assumption 1), the rank condition
    (assumption 2) in both readings, and, where observable, the peak and RMS
    road-estimate error (m) with the LQR controller on ``road``.

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI).
    interp : Interpretation
        The reading (its ``t_end`` (s) sets the horizon of the runs and of ``max |w'|``).
    road : RoadProfile
        The road of the runs, e.g. :func:`qcar_lib.model.road.rp1`.
    sensor_sets : sequence of str, optional
        Keys of :data:`qcar_lib.sim.observer.SENSOR_SETS`; all of them by default.

    Returns
    -------
    list of dict
        One row per sensor set: ``sensors``, ``outputs`` (count), the assumption verdicts
        (bool) and ``peak road error (m)``, ``rms road error (m)`` (NaN where unobservable).

    Examples
    --------
    Suspension travel alone cannot see the road; the body displacement can (no run needed
    for the first; 0.5 s before the bump for the second, where the estimate is exact):

    >>> from qcar_lib.model.options import literal_interpretation
    >>> from qcar_lib.model.road import rp1
    >>> rows = sensor_comparison(QuarterCarParams(), literal_interpretation(t_end=0.5), rp1(),
    ...                          sensor_sets=["suspension_travel", "body_displacement"])
    >>> [(r["sensors"], r["outputs"], r["A5 observable"]) for r in rows]
    [('suspension_travel', 1, False), ('body_displacement', 1, True)]
    >>> rows[0]["peak road error (m)"], rows[1]["peak road error (m)"]
    (nan, 0.0)
    """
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
            res = run(des, "lqr", road)
            err = road_estimate_error(res)
            row["peak road error (m)"] = err["peak"]
            row["rms road error (m)"] = err["rms"]
        rows.append(row)
    return rows


def estimate_lag(params: QuarterCarParams, interp: Interpretation, road, sensors=LAG_SENSORS, scales=LAG_SCALES,
                 controllers=("lqr", "pismc"), **design_kwargs) -> list[dict]:
    """The wheel-deflection estimate error of each sensor set, measured and predicted from the error dynamics.

    With noise-free sensors the estimation error ``e = x - x_hat`` of (4.1)-(4.2) obeys
    ``e' = (A - L_eff Cy) e + D w'`` whatever the controller (``L_eff = L + gamma G K_obs``):
    the observer does not know the road rate ``w'``, so its estimate lags. A slowly varying
    ``w'`` gives ``e = (L_eff Cy - A)^-1 D w'``; its wheel-deflection entry per unit ``w'`` is
    the lag gain (s). Each row compares the error the closed loop produces with that
    prediction (``lag gain x max |w'|``) and with the error model's response to the run's own
    ``w'(t)`` (``scipy.signal.lsim``), at the reading's observer poles and faster ones.

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI).
    interp : Interpretation
        The reading (its ``observer_pole_scale`` is multiplied by each of ``scales``).
    road : RoadProfile
        The road of the runs (e.g. the Fig 5.1 road).
    sensors : sequence of str
        Sensor sets (keys of :data:`qcar_lib.sim.observer.SENSOR_SETS`).
    scales : sequence of float
        Multiples of ``interp.observer_pole_scale``.
    controllers : sequence of str
        Controllers of :func:`qcar_lib.sim.design.run`.
    **design_kwargs
        Passed to :func:`qcar_lib.sim.design.make_design` (C, rho, delta, gamma, K_obs).

    Returns
    -------
    list of dict
        One row per sensor set, scale and controller: ``sensors``, ``observer_pole_scale``,
        ``controller``, ``wd_error_m`` (max |wheel-deflection estimate error|, m), ``wd_peak_m``
        (m), ``wd_rel_error`` (C5's statistic), ``road_error_m`` (max |w_hat - w|, m),
        ``lag_gain_s`` (s), ``slowest_pole`` (1/s, of A - L_eff Cy), ``w_rate_max`` (m/s),
        ``predicted_m`` (lag gain x max |w'|, m) and ``model_mismatch_m`` (max |e - e_model|
        on the wheel deflection, m).
    """
    from scipy.signal import lsim

    rows = []
    for name in sensors:
        for k in scales:
            des = make_design(params, replace(interp, sensors=name,
                                              observer_pole_scale=float(interp.observer_pole_scale) * float(k)),
                              **design_kwargs)
            obs = des.observer
            Ae = obs.A - obs.L_eff @ obs.Cy
            gain = float(_WD_ROW @ np.linalg.solve(-Ae, obs.G)[:, 0])
            slowest = float(np.max(obs.effective_poles.real))
            for c in controllers:
                r = run(des, c, road)
                e = r.x - r.x_hat
                _, e_model, _ = lsim((Ae, obs.G, np.eye(5), np.zeros((5, 1))), r.w_dot, r.t)
                wd_err = float(np.max(np.abs(e @ _WD_ROW)))
                wd_peak = float(np.max(np.abs(r.x @ _WD_ROW)))
                w_max = float(np.max(np.abs(r.w_dot)))
                rows.append({"sensors": name, "observer_pole_scale": float(interp.observer_pole_scale) * float(k),
                             "controller": c, "wd_error_m": wd_err, "wd_peak_m": wd_peak,
                             "wd_rel_error": wd_err / wd_peak, "road_error_m": float(np.max(np.abs(e[:, 4]))),
                             "lag_gain_s": gain, "slowest_pole": slowest, "w_rate_max": w_max,
                             "predicted_m": abs(gain) * w_max,
                             "model_mismatch_m": float(np.max(np.abs((e - e_model) @ _WD_ROW)))})
    return rows


def estimate_lag_markdown(rows: list[dict]) -> str:
    """:func:`estimate_lag`'s finding as a paragraph and a table (every number from ``rows``).

    Parameters
    ----------
    rows : list of dict
        :func:`estimate_lag`'s rows; they must include ``full_state`` at two or more scales.

    Returns
    -------
    str
        Markdown.
    """
    from ..publish.md_tables import markdown_table

    full = [r for r in rows if r["sensors"] == "full_state"]
    if not full:
        raise ValueError("rows must include the sensor set 'full_state'; got "
                         f"{sorted({r['sensors'] for r in rows})}")
    base_scale = min(r["observer_pole_scale"] for r in full)
    f0 = [r for r in full if r["observer_pole_scale"] == base_scale]
    lq = next(r for r in f0 if r["controller"] == f0[0]["controller"])
    same = max(abs(a["wd_error_m"] - b["wd_error_m"]) for a in f0 for b in f0)
    faster = sorted({r["observer_pole_scale"] for r in full if r["observer_pole_scale"] > base_scale})
    ratios, proportional = [], True
    for sc in faster:
        r = next(x for x in full if x["observer_pole_scale"] == sc and x["controller"] == lq["controller"])
        shrink = lq["wd_error_m"] / r["wd_error_m"]
        proportional &= abs(shrink / (sc / base_scale) - 1.0) < 0.05
        ratios.append(f"x{sc / base_scale:g} faster: {1e3 * r['wd_error_m']:.3g} mm ({100 * r['wd_rel_error']:.3g} %, "
                      f"{shrink:.3g} times smaller)")
    one_pole = abs(abs(lq["lag_gain_s"] * lq["slowest_pole"]) - 1.0) < 0.01
    explained = lq["model_mismatch_m"] < 0.01 * lq["wd_error_m"]
    default = [r for r in rows if r["sensors"] != "full_state" and r["observer_pole_scale"] == base_scale
               and r["controller"] == lq["controller"]]
    text = (f"**Why measuring every state (`full_state`, C = I) gives a {100 * lq['wd_rel_error']:.3g} % "
            f"wheel-deflection estimate error.** The estimate is the observer's state, not the measurement: "
            f"with noise-free sensors the error e = x - x_hat obeys e' = (A - L_eff C) e + D w' whatever the "
            f"controller (LQR and PISMC give the same error to {same:.1e} m), and the observer does not know the "
            f"road rate w'. Its wheel-deflection entry per unit w' (the lag gain, (L_eff C - A)^-1 D) is "
            f"{1e3 * abs(lq['lag_gain_s']):.4g} ms, against 1/|slowest observer pole| = "
            f"{1e3 / abs(lq['slowest_pole']):.4g} ms"
            + (": the road state lags the road like a first-order filter at that pole, and the estimate "
               "x_hat_w - x_hat_5 carries the lag whole" if one_pole else " (not a single pole's lag)")
            + f". Times max |w'| = {lq['w_rate_max']:.4g} m/s it predicts {1e3 * lq['predicted_m']:.4g} mm; the run "
            f"gives {1e3 * lq['wd_error_m']:.4g} mm ({100 * lq['wd_rel_error']:.3g} % of the "
            f"{1e3 * lq['wd_peak_m']:.3g} mm peak, {lq['controller'].upper()}), and the error model driven by the "
            f"run's own w'(t) reproduces it to {lq['model_mismatch_m']:.1e} m. Faster observer poles shrink it"
            + (" in proportion" if proportional and ratios else "") + ": " + "; ".join(ratios) + ". "
            + ("So the error is the observer's road state lagging w', not a defect of the code"
               if explained else "The error model does not explain the run's error: look for a defect")
            + ("; under the default sensors (K_obs acting on the first output, the body acceleration) the lag gain "
               "is " + ", ".join(f"{1e3 * abs(r['lag_gain_s']):.3g} ms ({1e3 * r['wd_error_m']:.3g} mm)" for r in default)
               if default else "") + ".")
    table = markdown_table([{"sensors": r["sensors"], "observer_pole_scale": r["observer_pole_scale"],
                             "controller": r["controller"], "wheel-defl. est. error (mm)": 1e3 * r["wd_error_m"],
                             "of peak (%)": 100 * r["wd_rel_error"], "lag gain (ms)": 1e3 * abs(r["lag_gain_s"]),
                             "predicted (mm)": 1e3 * r["predicted_m"], "road error (mm)": 1e3 * r["road_error_m"],
                             "model mismatch (m)": r["model_mismatch_m"]} for r in rows], digits=4)
    return text + "\n\n" + table


# --------------------------------------------------------------------------------------------
# The notebook's verdicts, computed and worded here (issue 26: the notebook calls and shows)
# --------------------------------------------------------------------------------------------

__all__ += ["road_estimate_errors", "road_estimate_text"]


def road_estimate_errors(design, res, bump_height: float) -> dict:
    """How well the observer of ``design`` estimates the road height and the road rate in one run.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (its observer gives the input estimate (4.2)).
    res : SimResult
        One observed run of ``design`` (``res.x_hat`` not None).
    bump_height : float
        Height of the road's bump, m (> 0), the scale of the road error.

    Returns
    -------
    dict
        ``max_abs_road_error`` and ``rms_road_error`` (m), ``max_abs_road_error_pct_of_bump`` (%),
        ``max_abs_input_estimate_error`` (largest ``|what - w'|``, m/s) and ``uses_input_estimate``
        (bool: the run's disturbance estimate ``f_hat`` is not identically zero, i.e. the loop feeds
        an estimate to the controller; False under ``disturbance_estimate='none'``).
    """
    from ..model._validate import require_finite_positive

    bump_height = require_finite_positive("bump_height", bump_height, "m")
    err = road_estimate_error(res)
    w_rate_hat = design.observer.road_rate_estimate(res)  # what (4.2), also for LQR, which does not use it
    return {"max_abs_road_error": err["peak"], "rms_road_error": err["rms"],
            "max_abs_road_error_pct_of_bump": 100 * err["peak"] / bump_height,
            "max_abs_input_estimate_error": float(np.max(np.abs(w_rate_hat - res.w_dot))),
            "uses_input_estimate": bool(np.any(res.f_hat))}


def road_estimate_text(name: str, errors: dict, bump_height: float, w_rate_max: float) -> str:
    """The notebook's sentence on :func:`road_estimate_errors` of one controller.

    Parameters
    ----------
    name : str
        The controller (:data:`qcar_lib.sim.controllers.CONTROLLERS`).
    errors : dict
        :func:`road_estimate_errors` of its run.
    bump_height : float
        Height of the bump, m.
    w_rate_max : float
        Largest road rate of the road, m/s.

    Returns
    -------
    str
        Markdown, starting "**This run (<label>):**"; the road-rate error is quoted only for a loop that
        uses the input estimate.

    Examples
    --------
    >>> e = {"max_abs_road_error": 0.002, "rms_road_error": 0.0005, "max_abs_road_error_pct_of_bump": 2.0,
    ...      "max_abs_input_estimate_error": 0.3, "uses_input_estimate": False}
    >>> road_estimate_text("lqr", e, 0.1, 1.26).endswith("not applicable: this loop does not use the input estimate.")
    True
    >>> road_estimate_text("pismc", {**e, "uses_input_estimate": True}, 0.1, 1.26)[-64:]
    'road-rate error 0.3 m/s against a largest road rate of 1.26 m/s.'
    """
    from ..sim.controllers import label
    from ..publish.md_tables import quantity

    e = errors
    return (f"**This run ({label(name)}):** peak road-estimate error {quantity('road_error', e['max_abs_road_error'])} "
            f"= {e['max_abs_road_error_pct_of_bump']:.3g} % of the {100 * bump_height:g} cm bump (RMS "
            f"{quantity('road_error', e['rms_road_error'])}); peak road-rate error "
            + (f"{e['max_abs_input_estimate_error']:.3g} m/s against a largest road rate of {w_rate_max:.3g} m/s."
               if e["uses_input_estimate"] else "not applicable: this loop does not use the input estimate."))


__all__ += ["ROAD_ERROR_TARGET", "road_error_within_target", "sensor_sets_text", "assumptions_record"]

#: the road estimate's target (beyond the thesis, the reason for ``observer_pole_scale``): a peak error
#: below this fraction of the bump height
ROAD_ERROR_TARGET = 0.05


def road_error_within_target(errors: dict, bump_height: float, fraction: float = ROAD_ERROR_TARGET) -> bool:
    """Whether every run's peak road-estimate error is below ``fraction`` of the bump height.

    Parameters
    ----------
    errors : dict
        Controller -> :func:`road_estimate_errors` (``max_abs_road_error``, m).
    bump_height : float
        Height of the bump, m (> 0).
    fraction : float
        The target, - (default :data:`ROAD_ERROR_TARGET`, 5 %).

    Returns
    -------
    bool
        True when every error is below the target (and there is at least one run).

    Examples
    --------
    >>> road_error_within_target({"lqr": {"max_abs_road_error": 0.004}, "pismc": {"max_abs_road_error": 0.001}}, 0.1)
    True
    >>> road_error_within_target({"lqr": {"max_abs_road_error": 0.006}, "pismc": {"max_abs_road_error": 0.001}}, 0.1)
    False
    """
    from ..model._validate import require_finite_positive

    bump_height = require_finite_positive("bump_height", bump_height, "m")
    if not errors:
        raise ValueError("errors must hold at least one run; got none")
    return all(v["max_abs_road_error"] < fraction * bump_height for v in errors.values())


def sensor_sets_text(comparison: list[dict], chosen: str) -> str:
    """The notebook's sentence on :func:`sensor_comparison`: which sets are observable (assumption 5).

    Parameters
    ----------
    comparison : list of dict
        :func:`sensor_comparison` (``sensors`` and ``A5 observable``, True, False or a reason).
    chosen : str
        The sensor set of the run.

    Returns
    -------
    str
        Markdown, starting "**This run:**".

    Examples
    --------
    >>> sensor_sets_text([{"sensors": "a", "A5 observable": True}, {"sensors": "b", "A5 observable": "n/a"}], "a")
    '**This run:** 2 sensor sets compared; observable (A5): `a`; chosen: `a`.'
    """
    ok = [r["sensors"] for r in comparison if r["A5 observable"] is True]
    return (f"**This run:** {len(comparison)} sensor sets compared; observable (A5): "
            + (", ".join(f"`{s}`" for s in ok) or "none") + f"; chosen: `{chosen}`.")


def assumptions_record(assumptions: dict) -> dict:
    """The results' record of :func:`qcar_lib.sim.observer_assumptions.check_assumptions`.

    Parameters
    ----------
    assumptions : dict
        Id -> ``{'name', 'holds', ...}``; an assumption read also with Corless and Tu's D carries
        ``corless_tu_D`` (``{'holds', ...}``).

    Returns
    -------
    dict
        Id -> ``{'name', 'holds'}``, plus ``holds_corless_tu_D_reading`` where that reading exists.

    Examples
    --------
    >>> assumptions_record({"1": {"name": "rank CB", "holds": True, "rank_CB": 1},
    ...                     "3": {"name": "zeros", "holds": False, "corless_tu_D": {"holds": True}}})
    {'1': {'name': 'rank CB', 'holds': True}, '3': {'name': 'zeros', 'holds': False, 'holds_corless_tu_D_reading': True}}
    """
    out = {}
    for k, a in assumptions.items():
        out[k] = {"name": a["name"], "holds": a["holds"]}
        if "corless_tu_D" in a:
            out[k]["holds_corless_tu_D_reading"] = a["corless_tu_D"]["holds"]
    return out
