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
