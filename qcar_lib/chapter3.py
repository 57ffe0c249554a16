"""Chapter 3 (notebook ``02_pismc``): the studies of LQR and PISMC beyond the design itself.

The design is :func:`qcar_lib.design.make_design`; the controllers are in
:mod:`qcar_lib.controllers` and the sliding-mode theory in
:mod:`qcar_lib.sliding_mode`.
"""

from __future__ import annotations

import numpy as np

from .controllers import PISMC
from .design import Design
from .loop import build_loop
from .metrics import total_variation
from .simulate import resolving_step, simulate_batch

__all__ = ["delta_sweep"]


def delta_sweep(design: Design, deltas, rho: float, road, z0=None, dt: float = 1e-3,
                t_end: float | None = None) -> dict:
    """Boundary-layer sweep (beyond the thesis): chattering against tracking, one batched run.

    Full-state PISMC with the exact disturbance, one loop per ``delta``, all
    simulated in one :func:`~qcar_lib.simulate.simulate_batch` call, with the
    step ``dt`` refined until it resolves the thinnest boundary layer. ``z0``
    (loop state ``[x, s]``) starts the state off the surface so that the
    reaching phase shows.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.design.make_design`.
    deltas : sequence of float
        Boundary-layer thicknesses (> 0, unit of ``sigma``).
    rho : float
        Sliding gain of (3.17).
    road : RoadProfile
        The road, e.g. :func:`qcar_lib.road.rp1`.
    z0 : array_like, shape (6,), optional
        Initial loop state ``[x (5), s]`` (SI); zero by default (on the surface).
    dt : float
        Largest step, s; refined by :func:`~qcar_lib.simulate.resolving_step`.
    t_end : float, optional
        Horizon, s; the design's ``interp.t_end`` by default.

    Returns
    -------
    dict
        ``result`` (the batched SimResult, arrays of shape (len(deltas), n_t)),
        ``dt`` (the step used, s) and ``rows``: per delta the reaching
        time (first t with |sigma| <= delta, s), the total variation of u (N,
        the chattering measure), peak |u| (N), peak body acceleration (m/s^2)
        and max |sigma| after reaching.

    Examples
    --------
    Two layers, 0.5 s from rest on the surface (before the RP1 bump): the state starts
    inside both layers and the car does not move.

    >>> from qcar_lib.design import make_design
    >>> from qcar_lib.road import rp1
    >>> sweep = delta_sweep(make_design(), [5.0, 15.0], rho=3.0, road=rp1(), t_end=0.5)
    >>> sweep["result"].u.shape, sweep["dt"]                    # (deltas, samples), s
    ((2, 501), 0.001)
    >>> [(r["delta"], r["reaching_time_s"], r["peak_u_N"]) for r in sweep["rows"]]
    [(5.0, 0.0, 0.0), (15.0, 0.0, 0.0)]
    """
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
