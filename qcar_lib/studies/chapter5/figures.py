"""Chapter 5's figures: Figs 5.1-5.26 of the thesis redrawn from the runs, and PISMC's force in its terms.

Below :mod:`qcar_lib.studies.chapter5.study` (the 04_simulations notebook's study); the runs come from
:func:`qcar_lib.studies.chapter5.runs.run_scenarios`.
"""

from __future__ import annotations

import numpy as np

from .runs import RHO_CASES, force_decomposition
from ...sim.design import CONTROLLERS

__all__ = ["FIGURES", "make_figures", "decomposition_figure", "c9_step_figure", "MARGIN_FIGURE",
           "tolerance_margin_figure", "verdict_against_tolerance"]

#: thesis figure number -> (slug, caption as listed in the thesis)
FIGURES = {
    1: ("road_profile", "Road profile that generated to the system"),
    2: ("road_estimate_pismc", "Estimated road profile for the system using PISMC"),
    3: ("road_estimate_lqr", "Estimated road profile for the system using LQR controller"),
    4: ("wheel_deflection", "Wheel deflection for active suspension system"),
    5: ("body_acceleration", "Body acceleration for active suspension system"),
    6: ("suspension_travel", "Suspension travel of active suspension"),
    7: ("sliding_surface", "Sliding surface"),
    8: ("control_input", "Control input of the active suspension"),
    9: ("wheel_deflection_observer_lqr", "Wheel deflection between plant and observer using LQR controller"),
    10: ("wheel_deflection_observer_pismc", "Wheel deflection between plant and observer using PISMC"),
    11: ("body_acceleration_observer_lqr", "Body acceleration between plant and observer using LQR controller"),
    12: ("body_acceleration_observer_pismc", "Body acceleration between plant and observer using PISMC"),
    13: ("suspension_travel_observer_lqr", "Suspension travel between plant and observer using LQR controller"),
    14: ("suspension_travel_observer_pismc", "Suspension travel between plant and observer using PISMC"),
    15: ("body_acceleration_rp1", "Body acceleration for active suspension system for road profile 1"),
    16: ("suspension_travel_rp1", "Suspension travel of active suspension for road profile 1"),
    17: ("wheel_deflection_rp1", "Wheel deflection of active suspension for road profile 1"),
    18: ("body_acceleration_rp2", "Body acceleration for active suspension system for road profile 2"),
    19: ("wheel_deflection_rp2", "Wheel deflection of active suspension for road profile 2"),
    20: ("suspension_travel_rp2", "Suspension travel of active suspension for road profile 2"),
    21: ("body_acceleration_rho_positive", "Body acceleration for varying the parameter rho (positive sliding gain)"),
    22: ("body_acceleration_rho_negative", "Body acceleration for varying the parameter rho (negative sliding gain)"),
    23: ("suspension_travel_rho_positive", "Suspension travel for varying the parameter rho (positive sliding gain)"),
    24: ("suspension_travel_rho_negative", "Suspension travel for varying the parameter rho (negative sliding gain)"),
    25: ("wheel_deflection_rho_positive", "Wheel deflection for varying the parameter rho (positive sliding gain)"),
    26: ("wheel_deflection_rho_negative", "Wheel deflection for varying the parameter rho (negative sliding gain)"),
}


def _note(design) -> str:
    return "options: " + ", ".join(f"{k}={v}" for k, v in design.interp.as_dict().items()
                                   if k in ("k_sign", "disturbance_estimate", "sensors", "fig51_road"))


def make_figures(design, sims: dict, window=None) -> dict:
    """Every Chapter 5 figure (5.1-5.26) as a new Figure, titled with its thesis number and caption.

    Comparison figures carry the passive suspension as a baseline (the thesis
    leaves it out). The rho < 0 figures show the run up to its divergence, if any.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (its options are noted on each figure).
    sims : dict
        :func:`qcar_lib.studies.chapter5.runs.run_scenarios`: scenario -> controller -> SimResult (SI).
    window : tuple of float, optional
        Time axis limits (s, s); 1.5 s to min(t_end, 5 s) by default.

    Returns
    -------
    dict of int to Figure
        Thesis figure number (1-26) -> a new figure, in order.
    """
    from ...publish.plotting import time_figure

    t1 = design.interp.t_end
    window = window or (1.5, min(t1, 5.0))
    note = _note(design)
    f = {}

    def title(n):
        return f"Fig 5.{n}: {FIGURES[n][1]}"

    def comp(scen, crit, n, ctrls=CONTROLLERS):
        f[n] = time_figure({c: (sims[scen][c].t, sims[scen][c].criteria[crit]) for c in ctrls}, crit, title(n),
                           xlim=window, note=note)

    r0 = sims["fig5_1"]["pismc"]
    f[1] = time_figure({"road": (r0.t, r0.w)}, "road", title(1), xlim=window, note=note)
    for n, c in ((2, "pismc"), (3, "lqr")):
        r = sims["fig5_1"][c]
        f[n] = time_figure({"true": (r.t, r.x[:, 4]), "estimate": (r.t, r.x_hat[:, 4])}, "road", title(n),
                           xlim=window, note=note)
    comp("fig5_1", "wheel_deflection", 4)
    comp("fig5_1", "body_acceleration", 5)
    comp("fig5_1", "suspension_travel", 6)
    d = design.pismc.delta
    f[7] = time_figure({"pismc": (r0.t, r0.sigma), "+delta": (r0.t, np.full_like(r0.t, d)),
                        "-delta": (r0.t, np.full_like(r0.t, -d))}, "sigma", title(7), xlim=window, note=note)
    f[8] = time_figure({c: (sims["fig5_1"][c].t, sims["fig5_1"][c].u) for c in ("lqr", "pismc")}, "control_force",
                       title(8), xlim=window, note=note)
    n = 9
    for crit in ("wheel_deflection", "body_acceleration", "suspension_travel"):
        for c in ("lqr", "pismc"):
            r = sims["fig5_1"][c]
            f[n] = time_figure({"plant": (r.t, r.criteria[crit]), "observer": (r.t, r.criteria_hat[crit])}, crit,
                               title(n), xlim=window, note=note)
            n += 1
    comp("RP1", "body_acceleration", 15)
    comp("RP1", "suspension_travel", 16)
    comp("RP1", "wheel_deflection", 17)
    comp("RP2", "body_acceleration", 18)
    comp("RP2", "wheel_deflection", 19)
    comp("RP2", "suspension_travel", 20)
    base = sims["fig5_1"]
    n = 21
    for crit in ("body_acceleration", "suspension_travel", "wheel_deflection"):
        for case in ("rho_positive", "rho_negative"):
            r = sims[case]["pismc"]
            label = f"PISMC rho={RHO_CASES[case]:g}"
            series = {"passive": (base["passive"].t, base["passive"].criteria[crit]), label: (r.t, r.criteria[crit])}
            extra = f"; diverged at t = {r.t_diverged:.3f} s" if r.truncated else ""
            f[n] = time_figure(series, crit, title(n) + extra, xlim=window, note=note)
            n += 1
    return dict(sorted(f.items()))


def decomposition_figure(design, res, window=None):
    """The three terms and the total of PISMC's force over time (a figure beyond the thesis).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    res : SimResult
        A PISMC run of ``design`` (one run, no batch axis).
    window : tuple of float, optional
        Time axis limits (s, s); 1.5 s to min(t_end, 5 s) by default.

    Returns
    -------
    Figure
        The force's linear, disturbance and switching terms of (3.17) and their total, N, against time, s.
    """
    from ...publish.plotting import time_figure

    d = force_decomposition(design, res)
    window = window or (1.5, min(design.interp.t_end, 5.0))
    series = {"linear K x_hat": (res.t, d["linear"]), "disturbance -(CB)^-1 C f_hat": (res.t, d["disturbance"]),
              "switching -(CB)^-1 rho phi": (res.t, d["switching"]), "total": (res.t, d["total"])}
    return time_figure(series, "control_force", "Beyond the thesis: PISMC's force (3.17) in its terms, Fig 5.1 road",
                       xlim=window, note=_note(design))


def c9_step_figure(rows: list[dict], bound: float, f_cut_hz: float, fraction: float):
    """C9 against the fixed step (a figure beyond the thesis): the force's energy fraction above
    ``f_cut_hz`` with the boundary layer and with the sign function, per step (s, log axes), the
    held layer's bound ``2 delta / rho`` (s) and C9's tolerance ``fraction`` marked, the deciding step circled.

    ``rows``: :func:`qcar_lib.studies.chapter5.runs.c9_step_sweep`.

    Parameters
    ----------
    rows : list of dict
        :func:`qcar_lib.studies.chapter5.runs.c9_step_sweep`: per step ``dt`` (s), the energy fractions with the
        layer and with the sign function (-), and ``decides``.
    bound : float
        The held layer's bound ``2 delta / rho``, s.
    f_cut_hz : float
        Cut-off frequency of the energy fraction, Hz.
    fraction : float
        C9's tolerance on the fraction, -.

    Returns
    -------
    Figure
        Energy fraction (log) against step (s, log).
    """
    from ...publish.plotting import ReaderFigure

    dt = np.array([r["dt"] for r in rows])
    fig = ReaderFigure(figsize=(7.0, 3.8), layout="constrained")
    ax = fig.subplots()
    floor = 1e-8  # a fraction of exactly 0 drawn at the axis floor
    for key, label, style in (("hf_fraction_layer", "boundary layer (3.17)", dict(color="C0", marker="o")),
                              ("hf_fraction_sign", "sign function (delta -> 0)", dict(color="C3", marker="s", ls="--"))):
        ax.loglog(dt * 1e3, np.maximum([r[key] for r in rows], floor), label=label, **style)
    ax.axvline(bound * 1e3, color="0.4", ls=":", lw=1.0)
    ax.text(bound * 1e3, ax.get_ylim()[0] * 3, " 2 delta/rho", fontsize=8, color="0.3")
    ax.axhline(fraction, color="0.6", ls="-.", lw=0.8)
    ax.text(dt[0] * 1e3, fraction * 1.3, f"C9 tolerance ({fraction:.0%})", fontsize=8, color="0.35")
    for r in rows:
        if r["decides"]:
            ax.loglog([r["dt"] * 1e3], [max(r["hf_fraction_layer"], floor)], "o", ms=12, mfc="none", color="k",
                      label="the step that decides C9")
    ax.set_xlabel("fixed step of the sampled controller (ms)")
    ax.set_ylabel(f"force energy above {f_cut_hz:g} Hz (fraction)")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=8, loc="center right")
    fig.suptitle("Beyond the thesis: C9 against the fixed step, rho = 1e5, Fig 5.1 road", fontsize=10)
    return fig


#: the figure beyond the thesis that draws verdict against tolerance: (number, slug)
MARGIN_FIGURE = ("b3", "tolerance_margins")


def verdict_against_tolerance(inputs: dict, cid: str, n: int = 400) -> dict:
    """``cid``'s verdict at each of ``n`` tolerances, by calling its rule (:func:`qcar_lib.studies.claims.judge_all`).

    Parameters
    ----------
    inputs : dict
        The claims ledger's inputs (:func:`qcar_lib.studies.chapter5.runs.claim_inputs`).
    cid : str
        A claim of :data:`qcar_lib.studies.claims.TOLERANCES`.
    n : int
        Number of tolerances: log-spaced over the flip points and the rule's tolerance for a
        fraction (C5, C6, C9), linear for C10's (which may be negative), plus each flip point
        and the tolerance itself.

    Returns
    -------
    dict
        ``tolerance`` (ndarray, fraction), ``verdict`` (list of str), ``margin`` (the claim's
        :func:`qcar_lib.studies.claims.margins` entry).
    """
    from .. import claims as claims_mod

    if cid not in claims_mod.TOLERANCES:
        raise ValueError(f"cid must be one of {sorted(claims_mod.TOLERANCES)}; got {str(cid)[:50]!r}")
    param, default, _ = claims_mod.TOLERANCES[cid]
    g = claims_mod.margins(inputs).get(cid)
    pts = [f["at"] for f in g["flips"]] if g else []
    if param == "retain_tol":
        span = max([abs(default)] + [abs(x) for x in pts]) * 2.0
        x = np.linspace(-span, span, n)
    else:
        pos = [v for v in pts + [default] if v > 0]
        x = np.logspace(np.log10(min(pos)) - 1.0, np.log10(max(max(pos) * 3.0, 1.0)), n)
    x = np.unique(np.concatenate([x, pts, [default]]))
    verdicts = [claims_mod.judge_all(inputs, **{param: float(t)}, with_margins=False)[cid]["verdict"] for t in x]
    return {"tolerance": x, "verdict": verdicts, "margin": g}


def tolerance_margin_figure(inputs: dict):
    """Verdict against tolerance for every rule with a tolerance (C5, C6, C9, C10): a figure beyond the thesis.

    Each panel calls the claim's rule at every tolerance (:func:`verdict_against_tolerance`); the
    dashed line is the ledger's tolerance, the dotted lines the flip points (:func:`qcar_lib.studies.claims.margins`).

    Parameters
    ----------
    inputs : dict
        The claims ledger's inputs (:func:`qcar_lib.studies.chapter5.runs.claim_inputs`).

    Returns
    -------
    Figure
        One panel per claim with a tolerance and flip points: verdict against tolerance.
    """
    from .. import claims as claims_mod
    from ...publish.plotting import ReaderFigure

    levels = list(reversed(claims_mod.VERDICTS))  # not testable at the bottom, reproduced at the top
    cids = [c for c in claims_mod.TOLERANCES if claims_mod.margins(inputs).get(c)]
    fig = ReaderFigure(figsize=(8.0, 1.9 * max(len(cids), 1) + 0.6), layout="constrained")
    axes = fig.subplots(max(len(cids), 1), 1, squeeze=False)[:, 0]
    for ax, cid in zip(axes, cids):
        d = verdict_against_tolerance(inputs, cid)
        param, default, stat = claims_mod.TOLERANCES[cid]
        y = [levels.index(v) for v in d["verdict"]]
        ax.step(100 * d["tolerance"], y, where="post", color="tab:blue", lw=1.5)
        ax.axvline(100 * default, color="0.3", ls="--", lw=1, label=f"ledger's tolerance {100 * default:g} %")
        for f in d["margin"]["flips"]:
            ax.axvline(100 * f["at"], color="tab:red", ls=":", lw=1)
            ax.annotate(f"{100 * f['at']:.3g} %", (100 * f["at"], len(levels) - 0.6), fontsize=7, color="tab:red",
                        ha="left", va="top", rotation=90)
        if param != "retain_tol":
            ax.set_xscale("log")
        ax.set_yticks(range(len(levels)), levels, fontsize=7)
        ax.set_ylim(-0.4, len(levels) - 0.4)
        ax.set_xlabel(f"{cid} tolerance (%) on {stat}", fontsize=8)
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(True, alpha=0.3)
    fig.suptitle("Beyond the thesis: each verdict against its rule's tolerance (Fig 5.1 road, the runs above)",
                 fontsize=10)
    return fig
