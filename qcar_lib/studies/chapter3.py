"""Chapter 3 (notebook ``02_pismc``): the studies of LQR and PISMC beyond the design itself.

The design is :func:`qcar_lib.sim.design.make_design`; the controllers are in
:mod:`qcar_lib.sim.controllers` and the sliding-mode theory in
:mod:`qcar_lib.sim.sliding_mode`.
"""

from __future__ import annotations

import numpy as np

from ..sim.controllers import PISMC
from ..sim.design import Design
from ..sim.loop import build_loop
from ..sim.metrics import total_variation
from ..sim.simulate import resolving_step, simulate_batch

__all__ = ["delta_sweep", "sliding_dependence", "design_dependence", "variant_runs", "perturbed_runs", "dependence_check", "ROUNDING_TOL",
           "closest_reading", "closest_reading_text", "dependence_summary", "dependence_text",
           "boundary_layer_text", "chattering_trend", "chattering_text"]


def delta_sweep(design: Design, deltas, rho: float, road, z0=None, dt: float = 1e-3,
                t_end: float | None = None) -> dict:
    """Boundary-layer sweep (beyond the thesis): chattering against tracking, one batched run.

    Full-state PISMC with the exact disturbance, one loop per ``delta``, all
    simulated in one :func:`~qcar_lib.sim.simulate.simulate_batch` call, with the
    step ``dt`` refined until it resolves the thinnest boundary layer. ``z0``
    (loop state ``[x, s]``) starts the state off the surface so that the
    reaching phase shows.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    deltas : sequence of float
        Boundary-layer thicknesses (> 0, unit of ``sigma``).
    rho : float
        Sliding gain of (3.17).
    road : RoadProfile
        The road, e.g. :func:`qcar_lib.model.road.rp1`.
    z0 : array_like, shape (6,), optional
        Initial loop state ``[x (5), s]`` (SI); zero by default (on the surface).
    dt : float
        Largest step, s; refined by :func:`~qcar_lib.sim.simulate.resolving_step`.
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

    >>> from qcar_lib.sim.design import make_design
    >>> from qcar_lib.model.road import rp1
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


# --------------------------------------------------------------------------------------------
# Which entries of C (and which combinations of C, rho and delta) the closed loop depends on
# --------------------------------------------------------------------------------------------

def _nonzero(v, scale, rtol=1e-12) -> bool:
    return bool(np.any(np.abs(np.asarray(v, float)) > rtol * max(scale, 1e-300)))


def sliding_dependence(A, B, D, C, rho: float, delta: float, L_eff=None, A_model=None, B_model=None) -> dict:
    """Which combinations of C, rho and delta the PISMC loop (3.4), (3.17) depends on, from its structure.

    With ``s' = (C A + C B K) x_hat`` (3.4) and the law (3.17)
    ``u = K x_hat - (CB)^-1 C D f_hat - (CB)^-1 rho phi(sigma)``, write the loop in ``sigma~ = sigma / CB``.
    The state estimate obeys ``x_hat' = A_m x_hat + B_m u + L_eff nu`` (the observer, innovation ``nu``;
    without an observer ``x_hat = x`` and ``x' = A_m x + B_m u + D w'`` with ``A_m, B_m`` the plant's), so
    along the PI surface::

        sigma~' = (C D / CB) (w' - f_hat) * [no observer]  - (rho / |CB|) psi(sigma~)
                  + (C L_eff / CB) nu * [observer]  + (C (A_m - A) x_hat + C (B_m - B) u) / CB

    with ``psi(s) = s / (|s| + delta / |CB|)`` and ``(rho / CB) phi(sigma) = (rho / |CB|) psi(sigma~)``. So
    the trajectories depend on C, rho and delta only through ``CD / CB``, ``rho / |CB|``, ``delta / |CB|``,
    ``C L_eff / CB`` (observer), ``C (A_m - A) / CB`` and ``C (B_m - B) / CB`` (a model that differs from the
    controller's), and ``sigma(0) / CB``: scaling C, rho and delta together changes nothing, and an entry
    ``C_j`` enters only where B, D, L_eff or the model mismatch has a row j.

    Parameters
    ----------
    A, B, D : array_like, shapes (5, 5), (5, 1), (5, 1)
        The controller's design model (eq. 2.24); B in 1/kg, D the road-rate input.
    C : array_like, shape (1, 5)
        Sliding-surface row (Section 5.1.1: [200 500 7500 8000 5000]).
    rho, delta : float
        Sliding gain and boundary layer of (3.17) (delta > 0).
    L_eff : array_like, shape (5, p), optional
        The observer's effective gain (:attr:`qcar_lib.sim.observer.Observer.L_eff`); None: full-state loop.
    A_model, B_model : array_like, optional
        The model the state estimate follows (the observer's, or the simulated plant's without an
        observer), when it differs from ``A``, ``B``.

    Returns
    -------
    dict
        ``invariants`` (``CB``, ``CD_over_CB``, ``rho_over_abs_CB``, ``delta_over_abs_CB`` and, with an
        observer, ``CL_over_CB``, shape (p,)); ``entries``: per entry of C its ``index``, ``state``, ``value``,
        ``channels`` (of 'CB', 'CD', 'observer correction', 'model mismatch') and ``effect`` ('none',
        'observer correction only' or 'live'); ``inert``, ``observer_only`` and ``live``: the indices.

    Examples
    --------
    The thesis's C (Section 5.1.1) in the full-state loop: B and D have no rows on xb and xw, so
    C3 and C4 have no effect at all:

    >>> from qcar_lib.sim.design import make_design
    >>> d = make_design()
    >>> dep = sliding_dependence(d.A, d.B, d.D, d.pismc.C, d.pismc.rho, d.pismc.delta)
    >>> dep["inert"], dep["live"], round(dep["invariants"]["CD_over_CB"], 2)
    ([2, 3], [0, 1, 4], -642.27)
    >>> sliding_dependence(d.A, d.B, d.D, d.pismc.C, 3.0, 15.0, L_eff=d.observer.L_eff)["observer_only"]
    [2, 3]
    """
    from ..model._validate import require_array, require_finite, require_finite_positive
    from ..sim.controllers import check_sliding_matrix
    from ..model.quarter_car import STATE_NAMES

    A = require_array("A", A, (5, 5))
    B = require_array("B", B, (5, 1))
    D = require_array("D", D, (5, 1))
    C = require_array("C", C, (1, 5))
    rho, delta = require_finite("rho", rho), require_finite_positive("delta", delta)
    cb = check_sliding_matrix(C, B)
    inv = {"CB": cb, "CD_over_CB": float((C @ D)[0, 0]) / cb, "rho_over_abs_CB": rho / abs(cb),
           "delta_over_abs_CB": delta / abs(cb)}
    L = None if L_eff is None else require_array("L_eff", L_eff, (5, None))
    if L is not None:
        inv["CL_over_CB"] = (C @ L)[0] / cb
    dA = np.zeros((5, 5)) if A_model is None else require_array("A_model", A_model, (5, 5)) - A
    dB = np.zeros((5, 1)) if B_model is None else require_array("B_model", B_model, (5, 1)) - B
    entries = []
    for j in range(5):
        ch = [name for name, hit in (("CB", _nonzero(B[j], np.abs(B).max())), ("CD", _nonzero(D[j], np.abs(D).max())),
                                     ("observer correction", L is not None and _nonzero(L[j], np.abs(L).max())),
                                     ("model mismatch", _nonzero(dA[j], np.abs(A).max()) or _nonzero(dB[j], np.abs(B).max())))
              if hit]
        effect = "none" if not ch else ("observer correction only" if ch == ["observer correction"] else "live")
        entries.append({"index": j, "state": STATE_NAMES[j], "value": float(C[0, j]), "channels": ch, "effect": effect})
    return {"invariants": inv, "entries": entries, "inert": [e["index"] for e in entries if e["effect"] == "none"],
            "observer_only": [e["index"] for e in entries if e["effect"] == "observer correction only"],
            "live": [e["index"] for e in entries if e["effect"] == "live"]}


def design_dependence(design: Design, observed: bool = True) -> dict:
    """:func:`sliding_dependence` of ``design``'s PISMC, with its observer (``observed``) or full state.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    observed : bool
        With the design's observer (its effective gain and model) or the full-state loop.

    Returns
    -------
    dict
        As :func:`sliding_dependence`.
    """
    p = design.pismc
    obs = design.observer if observed else None
    return sliding_dependence(design.A, design.B, design.D, p.C, p.rho, p.delta,
                              L_eff=None if obs is None else obs.L_eff,
                              A_model=None if obs is None else obs.A, B_model=None if obs is None else obs.B)


def variant_runs(design: Design, road, variants, observed: bool = True, B=None, t_end: float | None = None,
                 dt: float | None = None) -> dict:
    """The closed loop under several ``(C, rho, delta)`` at once (one batched run), each against the first.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (K, the observer, the reading).
    road : RoadProfile
        E.g. the Fig 5.1 road.
    variants : sequence of (C, rho, delta)
        C of shape (1, 5); the first is the reference.
    observed : bool
        The design's observer and disturbance reading; else the full state with the exact road rate
        (Chapter 3's loop).
    B : array_like, shape (5, 1), optional
        Replaces the input matrix of the plant and of the controller (a case built to break the
        derivation: a B with a row where the thesis's has none).
    t_end, dt : float, optional
        s; the design's by default (the step refined to resolve the thinnest layer).

    Returns
    -------
    dict
        ``result`` (the batched SimResult), ``dt`` (s), and per variant ``peak_body_acceleration`` (m/s^2),
        ``max_abs_sigma`` and ``max_rel_change``: max over time of ``|X - X_ref|`` over max ``|X_ref|``,
        per signal, the largest over the plant states and the force (0 for the reference).
    """
    from ..model._validate import require_array

    Bm = design.B if B is None else require_array("B", B, (5, 1))
    obs = design.observer if observed else None
    dist = design.interp.disturbance_estimate if observed else "exact"
    loops = [build_loop(PISMC(design.A, Bm, design.K_pismc, C=c, rho=r, delta=dl, D=design.D), design.params,
                        obs, dist, B_plant=Bm, label=f"PISMC variant {i}") for i, (c, r, dl) in enumerate(variants)]
    step = min(resolving_step(lp, dt or design.interp.dt) for lp in loops)
    res = simulate_batch(loops, road, t_end=t_end or design.interp.t_end, dt=step)
    X = np.concatenate([res.x[..., :5], res.u[..., None]], axis=-1)  # (variants, n_t, 6): plant states and force
    scale = np.max(np.abs(X[0]), axis=0)
    scale[scale == 0] = 1.0
    acc = res.criteria["body_acceleration"]
    return {"result": res, "dt": step,
            "rows": [{"peak_body_acceleration": float(np.max(np.abs(acc[i]))),
                      "max_abs_sigma": float(np.max(np.abs(res.sigma[i]))),
                      "max_rel_change": float(np.max(np.abs(X[i] - X[0]) / scale))} for i in range(len(loops))]}


def perturbed_runs(design: Design, road, factor: float = 2.0, observed: bool = True, B=None, t_end: float | None = None,
                   dt: float | None = None) -> dict:
    """The closed loop with each entry of C multiplied by ``factor`` in turn, against the unperturbed one.

    One batched run through :func:`variant_runs` (same ``observed``, ``B``, ``t_end``, ``dt``), and the
    derivation's prediction for the same loop (:func:`sliding_dependence`).

    Returns
    -------
    dict
        ``prediction``, ``factor``, ``observed``, ``dt`` (s), ``base`` (peak body acceleration in m/s^2 and max
        |sigma| of the unperturbed loop) and ``rows``: per entry ``index``, ``state``, ``effect`` (predicted),
        ``peak_body_acceleration`` (m/s^2), ``max_abs_sigma`` and ``max_rel_change`` (see :func:`variant_runs`).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    road : RoadProfile
        E.g. :func:`qcar_lib.model.road.rp1`.
    factor : float
        Each entry of C in turn is multiplied by it (> 0), -.
    observed : bool
        With the design's observer, or the full state and the exact road rate.
    B : array_like, shape (5, 1), optional
        Replaces the input matrix of plant and controller (1/kg), see :func:`variant_runs`.
    t_end, dt : float, optional
        Horizon and step, s; the design's by default.
    """
    from ..model._validate import require_array, require_finite_positive
    from ..model.quarter_car import STATE_NAMES

    factor = require_finite_positive("factor", factor)
    Bm = design.B if B is None else require_array("B", B, (5, 1))
    p = design.pismc
    Cs = [p.C.copy()]
    for j in range(5):
        c = p.C.copy()
        c[0, j] *= factor
        Cs.append(c)
    runs = variant_runs(design, road, [(c, p.rho, p.delta) for c in Cs], observed, Bm, t_end, dt)
    obs = design.observer if observed else None
    pred = sliding_dependence(design.A, Bm, design.D, p.C, p.rho, p.delta, L_eff=None if obs is None else obs.L_eff,
                              A_model=None if obs is None else obs.A, B_model=None if obs is None else obs.B)
    rows = [{"index": j, "state": STATE_NAMES[j], "effect": pred["entries"][j]["effect"], **runs["rows"][j + 1]}
            for j in range(5)]
    return {"prediction": pred, "factor": factor, "observed": bool(observed), "dt": runs["dt"],
            "base": {k: runs["rows"][0][k] for k in ("peak_body_acceleration", "max_abs_sigma")}, "rows": rows}


#: "unchanged to rounding": the largest relative change of the plant states and the force
ROUNDING_TOL = 1e-9


def dependence_check(runs: dict, tol: float = ROUNDING_TOL) -> list[str]:
    """Where the simulation contradicts the derivation: an entry predicted without effect that changes the run
    (by more than ``tol``, relative), or one predicted live that leaves it unchanged. Empty: they agree.

    An entry that enters only through the observer's correction is not checked (its effect is real but
    bounded by the estimation error; :func:`perturbed_runs` reports its size).

    Parameters
    ----------
    runs : dict
        From :func:`perturbed_runs`.
    tol : float
        Largest relative change still "unchanged" (-); :data:`ROUNDING_TOL` by default.

    Returns
    -------
    list of str
        One sentence per contradiction, e.g. ``'C3 (xb): predicted no effect, changed the run by 0.01'``.
    """
    out = []
    for r in runs["rows"]:
        if r["effect"] == "none" and r["max_rel_change"] > tol:
            out.append(f"C{r['index'] + 1} ({r['state']}): predicted no effect, changed the run by {r['max_rel_change']:.3g}")
        if r["effect"] == "live" and r["max_rel_change"] <= tol:
            out.append(f"C{r['index'] + 1} ({r['state']}): predicted live, left the run unchanged ({r['max_rel_change']:.3g})")
    return out


# --------------------------------------------------------------------------------------------
# The notebook's verdicts, computed and worded here (issue 26: the notebook calls and shows)
# --------------------------------------------------------------------------------------------

def closest_reading(candidates, typo_K=None) -> dict:
    """Which reading of "K calculated by LQR" comes closest to the printed K, and what the B typo does.

    Parameters
    ----------
    candidates : list of dict
        Rows of :func:`qcar_lib.sim.lqr.derivation_candidates`: ``reading``, ``K`` (shape (5,), or None when
        no stabilising solution exists), ``max_abs_dev`` (N per state unit, NaN when unsolved) and
        ``max_rel_dev`` (relative to max |K_printed|).
    typo_K : array_like, shape (5,) or (1, 5), optional
        The gain designed with the printed B (5.2), e.g. ``lqr.design_lqr(p, q, r, "A_star",
        b_matrix_choice="as_printed").K``; the typo row is the candidate with this K (found by value,
        not by its name). None: no typo row.

    Returns
    -------
    dict
        ``best`` (the solved row with the smallest ``max_abs_dev``), ``typo`` (the row whose K equals
        ``typo_K``, or None), ``unsolved`` (the readings without a stabilising solution, list of str)
        and ``typo_only_in_print`` (True when the typo's gain is farther from the print than the best
        reading's, i.e. the typo is in the printing, not in the design; None without a typo row).

    Raises
    ------
    ValueError
        When no candidate has a finite deviation.

    Examples
    --------
    >>> rows = [{"reading": "a", "K": [1.0] * 5, "max_abs_dev": 2.0, "max_rel_dev": 0.2},
    ...         {"reading": "b", "K": [3.0] * 5, "max_abs_dev": 9.0, "max_rel_dev": 0.9},
    ...         {"reading": "c", "K": None, "max_abs_dev": float("nan"), "max_rel_dev": float("nan")}]
    >>> v = closest_reading(rows, typo_K=[3.0] * 5)
    >>> v["best"]["reading"], v["typo"]["reading"], v["unsolved"], v["typo_only_in_print"]
    ('a', 'b', ['c'], True)
    """
    found = [c for c in candidates if c["max_abs_dev"] is not None and np.isfinite(c["max_abs_dev"])]
    if not found:
        raise ValueError(f"candidates must hold at least one row with a finite max_abs_dev; got "
                         f"{[c.get('reading') for c in candidates]!r}"[:300])
    best = found[int(np.argmin([c["max_abs_dev"] for c in found]))]
    typo = None
    if typo_K is not None:
        tk = np.ravel(np.asarray(typo_K, float))
        typo = next((c for c in found if c["K"] is not None and np.shape(np.ravel(c["K"])) == tk.shape
                     and np.allclose(np.ravel(c["K"]), tk, rtol=1e-12, atol=0.0)), None)
    return {"best": best, "typo": typo, "unsolved": [c["reading"] for c in candidates if c not in found],
            "typo_only_in_print": None if typo is None else bool(typo["max_abs_dev"] > best["max_abs_dev"])}


def closest_reading_text(verdict: dict, q_weight: float, r_weight: float) -> str:
    """The notebook's sentence on :func:`closest_reading`.

    Parameters
    ----------
    verdict : dict
        From :func:`closest_reading`.
    q_weight, r_weight : float
        The LQR weights of (5.3) (Q = q I, R = r), for the sentence.

    Returns
    -------
    str
        Markdown, starting "**This run:**".
    """
    best, typo = verdict["best"], verdict["typo"]
    text = (f"**This run:** the closest reading is *{best['reading']}*: largest difference {best['max_abs_dev']:.3g} "
            f"({100 * best['max_rel_dev']:.3g} % of the largest printed entry), with Q = {q_weight:g} I, R = {r_weight:g}. ")
    if typo is not None:
        text += f"With the printed B(1) typo the gain is off the print by up to {typo['max_abs_dev']:.4g} "
        text += "— so the typo is in the printing only, not in the design. " if verdict["typo_only_in_print"] else ". "
    return text + "Readings without a stabilising solution: " + (", ".join(verdict["unsolved"]) or "none") + "."


def dependence_summary(full: dict, observed: dict) -> dict:
    """The numbers behind the notebook's verdict on the entries of C (:func:`perturbed_runs` twice).

    Parameters
    ----------
    full, observed : dict
        :func:`perturbed_runs` of the full-state loop and of the loop with the observer.

    Returns
    -------
    dict
        ``invariants`` (of the full-state prediction), ``base_full`` and ``base_observed`` (peak body
        acceleration of the unperturbed loops, m/s^2), ``inert`` (1-based entries predicted without
        effect in the full state), ``max_change_inert_full`` (largest relative change of those entries,
        0 if none), ``max_change_not_live_observed`` (the same for the entries not live with the
        observer), ``min_change_live_observed`` (smallest relative change of a live entry with the
        observer, NaN if none) and ``disagreements`` (:func:`dependence_check` of both, list of str).
    """
    def changes(runs, pick):
        return [r["max_rel_change"] for r in runs["rows"] if pick(r["effect"])]

    live = changes(observed, lambda e: e == "live")
    return {"invariants": full["prediction"]["invariants"],
            "base_full": full["base"]["peak_body_acceleration"],
            "base_observed": observed["base"]["peak_body_acceleration"],
            "inert": [j + 1 for j in full["prediction"]["inert"]],
            "max_change_inert_full": max(changes(full, lambda e: e == "none") or [0.0]),
            "max_change_not_live_observed": max(changes(observed, lambda e: e != "live") or [0.0]),
            "min_change_live_observed": min(live) if live else float("nan"),
            "disagreements": dependence_check(full) + dependence_check(observed)}


def dependence_text(summary: dict) -> str:
    """The notebook's sentence on :func:`dependence_summary`.

    Parameters
    ----------
    summary : dict
        From :func:`dependence_summary`.

    Returns
    -------
    str
        Markdown, starting "**This run:**", ending with the agreement or the disagreements.
    """
    inv, s = summary["invariants"], summary
    return (f"**This run:** CD/CB = {inv['CD_over_CB']:.5g}, rho/|CB| = {inv['rho_over_abs_CB']:.4g}, "
            f"delta/|CB| = {inv['delta_over_abs_CB']:.4g}. Unperturbed peak body acceleration {s['base_full']:.5g} m/s^2 "
            f"(full state) and {s['base_observed']:.5g} m/s^2 (observer). Entries predicted without effect in the "
            f"full-state loop: {', '.join(f'C{j}' for j in s['inert']) or 'none'} (largest relative change when doubled: "
            f"{s['max_change_inert_full']:.2g}); with the observer they act only through its correction (largest "
            f"relative change {s['max_change_not_live_observed']:.2g}, against at least "
            f"{s['min_change_live_observed']:.2g} for a live entry). "
            + ("Prediction and simulation agree on every entry." if not s["disagreements"]
               else "Disagreements: " + "; ".join(s["disagreements"]) + "."))


def boundary_layer_text(reach: dict, delta: float) -> str:
    """The notebook's sentence on the reaching condition of the full-state run.

    Parameters
    ----------
    reach : dict
        From :func:`qcar_lib.sim.sliding_mode.reaching_condition`: ``max_abs_sigma``, ``outside`` (samples
        with ``|sigma| > delta``) and ``violations`` (of Theorem 2 there).
    delta : float
        The boundary layer of (3.17) (unit of sigma).

    Returns
    -------
    str
        Markdown, starting "**This run:**"; says whether the state stays in the layer.

    Examples
    --------
    >>> boundary_layer_text({"max_abs_sigma": 20.0, "outside": 3, "violations": 0}, 15.0)[-36:]
    'The state leaves the boundary layer.'
    """
    return (f"**This run:** max |sigma| = {reach['max_abs_sigma']:.3g} against the boundary layer delta = {delta:g}; "
            f"samples outside the layer: {reach['outside']}; Theorem 2 violations there: {reach['violations']}. "
            + ("The state stays in the boundary layer, as Chapter 3 expects with the exact disturbance."
               if reach["outside"] == 0 else "The state leaves the boundary layer."))


def chattering_trend(rows) -> dict:
    """Total variation of u at the thinnest and the thickest boundary layer of :func:`delta_sweep`.

    Parameters
    ----------
    rows : list of dict
        ``delta_sweep(...)["rows"]``: ``delta`` and ``total_variation_u_N`` (N) at least.

    Returns
    -------
    dict
        ``thin`` and ``thick`` (the smallest and largest delta), ``tv_thin`` and ``tv_thick`` (N), and
        ``thicker_chatters_less`` (bool: ``tv_thick < tv_thin``, what Section 5.2 says).

    Examples
    --------
    >>> chattering_trend([{"delta": 1.0, "total_variation_u_N": 900.0}, {"delta": 50.0, "total_variation_u_N": 40.0}])
    {'thin': 1.0, 'thick': 50.0, 'tv_thin': 900.0, 'tv_thick': 40.0, 'thicker_chatters_less': True}
    """
    if not rows:
        raise ValueError("rows must hold at least one row of delta_sweep; got none")
    tv = {float(r["delta"]): float(r["total_variation_u_N"]) for r in rows}
    thin, thick = min(tv), max(tv)
    return {"thin": thin, "thick": thick, "tv_thin": tv[thin], "tv_thick": tv[thick],
            "thicker_chatters_less": bool(tv[thick] < tv[thin])}


def chattering_text(trend: dict) -> str:
    """The notebook's sentence on :func:`chattering_trend`.

    Parameters
    ----------
    trend : dict
        From :func:`chattering_trend`.

    Returns
    -------
    str
        Markdown, starting "**This run:**".
    """
    from ..publish.md_tables import signed_pct

    t = trend
    return (f"**This run:** total variation of u goes from {t['tv_thin']:.4g} N at delta = {t['thin']:g} to "
            f"{t['tv_thick']:.4g} N at delta = {t['thick']:g} ({signed_pct(t['tv_thick'], t['tv_thin'])}); "
            + ("a thicker layer chatters less, as Section 5.2 says." if t["thicker_chatters_less"]
               else "a thicker layer does **not** chatter less here."))
