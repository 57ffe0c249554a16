"""Chapter 4 (notebook ``03_observer``): the Corless-Tu estimator's assumptions for every sensor set.

The observer design is :mod:`qcar_lib.observer`; this module holds the
chapter's comparison of the candidate sensor sets.
"""

from __future__ import annotations

from dataclasses import replace

from .design import make_design, run
from .metrics import road_estimate_error
from .model import QuarterCarParams, active_matrices, b_matrix
from .observer import SENSOR_SETS, sensor_matrices
from .observer_assumptions import check_assumptions
from .options import Interpretation

__all__ = ["sensor_comparison"]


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
        The road of the runs, e.g. :func:`qcar_lib.road.rp1`.
    sensor_sets : sequence of str, optional
        Keys of :data:`qcar_lib.observer.SENSOR_SETS`; all of them by default.

    Returns
    -------
    list of dict
        One row per sensor set: ``sensors``, ``outputs`` (count), the assumption verdicts
        (bool) and ``peak road error (m)``, ``rms road error (m)`` (NaN where unobservable).

    Examples
    --------
    Suspension travel alone cannot see the road; the body displacement can (no run needed
    for the first; 0.5 s before the bump for the second, where the estimate is exact):

    >>> from qcar_lib.options import literal_interpretation
    >>> from qcar_lib.road import rp1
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
