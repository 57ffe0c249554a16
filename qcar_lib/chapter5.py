"""Chapter 5: the simulation study as functions -- scenarios, metrics table, claim inputs, sweep, report.

The notebook ``04_simulations`` calls these; the tests call them too (the
README's verdict table is checked against :func:`compute` on the defaults).
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np

from . import claims as claims_mod
from .metrics import high_frequency_fraction, pct_change, road_estimate_error, total_variation
from .model import CRITERIA, QuarterCarParams
from .options import OPTIONS, Interpretation
from .pismc import PISMC, reaching_condition
from .simulate import build_loop, resolving_step, simulate
from .study import CONTROLLERS, make_design, run_roads, thesis_roads

__all__ = ["FIGURES", "RHO_CASES", "run_scenarios", "metrics_table", "claim_inputs", "compute",
           "sensitivity_sweep", "SWEEP_FACTORS", "report_markdown", "make_figures"]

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

RHO_CASES = {"rho_positive": 100000.0, "rho_negative": -100000.0}  # Section 5.1.3, Cases 1 and 2


def run_scenarios(design, roads: dict, rho_cases=RHO_CASES, include_rho: bool = True) -> dict:
    """Every Chapter 5 run, observer in the loop: scenario -> controller -> SimResult.

    Scenarios ``fig5_1``, ``RP1``, ``RP2`` with passive, LQR and PISMC, and
    (``include_rho``) PISMC with the sliding gains of Section 5.1.3 on the
    Fig 5.1 road, at a step refined to resolve their boundary layer; the
    diverging case is returned truncated (NaN after the divergence).
    """
    scen = ("fig5_1", "RP1", "RP2")
    sims = {sc: {} for sc in scen}
    for c in CONTROLLERS:  # one batched run per controller over the three roads
        for sc, res in zip(scen, run_roads(design, c, [roads[sc] for sc in scen])):
            sims[sc][c] = res
    if include_rho:
        for name, rho in rho_cases.items():
            ctrl = PISMC(design.A, design.B, design.K_pismc, C=design.pismc.C, rho=rho,
                         delta=design.pismc.delta, D=design.D)
            loop = build_loop(ctrl, design.params, design.observer, design.interp.disturbance_estimate,
                              B_plant=design.B, label=f"PISMC rho={rho:g}")
            dt = resolving_step(loop, design.interp.dt)
            sims[name] = {"PISMC": simulate(loop, roads["fig5_1"], t_end=design.interp.t_end, dt=dt,
                                            on_divergence="truncate")}
    return sims


def metrics_table(sims: dict) -> tuple[dict, list[dict]]:
    """Metrics (scenario -> controller -> criterion -> {peak, rms}) and flat table rows with % changes."""
    metrics = {sc: {c: {k: dict(v) for k, v in r.metrics.items()} for c, r in d.items()}
               for sc, d in sims.items()}
    rows = []
    for sc, d in metrics.items():
        base_p = metrics.get(sc, {}).get("passive") or metrics["fig5_1"]["passive"]
        base_l = metrics.get(sc, {}).get("LQR") or metrics["fig5_1"]["LQR"]
        for c, m in d.items():
            row = {"scenario": sc, "controller": c}
            for k in CRITERIA + ("control_force",):
                for stat in ("peak", "rms"):
                    row[f"{stat} {k}"] = m[k][stat]
                    if k != "control_force":
                        row[f"{stat} {k} vs passive %"] = float(pct_change(m[k][stat], base_p[k][stat]))
                        row[f"{stat} {k} vs LQR %"] = float(pct_change(m[k][stat], base_l[k][stat]))
            rows.append(row)
    return metrics, rows


def claim_inputs(design, sims: dict, bump_height: float) -> dict:
    """The measured values the claims ledger needs, from the runs."""
    metrics = {sc: {c: {k: dict(v) for k, v in r.metrics.items()} for c, r in sims[sc].items()}
               for sc in ("fig5_1", "RP1", "RP2")}
    ps = sims["fig5_1"]["PISMC"]
    delta = design.pismc.delta
    sig = ps.sigma
    sigma = {"max_abs": float(np.max(np.abs(sig))), "delta": float(delta),
             "final_abs": float(abs(sig[-1])), "fraction_inside": float(np.mean(np.abs(sig) <= delta))}
    estimates = {}
    road = {}
    for c in ("LQR", "PISMC"):
        r = sims["fig5_1"][c]
        estimates[c] = {k: float(np.max(np.abs(r.criteria_hat[k] - r.criteria[k])) / np.max(np.abs(r.criteria[k])))
                        for k in CRITERIA}
        road[c] = road_estimate_error(r)["peak"]
    rho = {}
    for name in ("rho_positive", "rho_negative"):
        key = "positive" if name.endswith("positive") else "negative"
        if name not in sims:
            rho[key] = {"violations": 0, "outside": 0, "diverged": False, "not_run": True}
            continue
        r = sims[name]["PISMC"]
        ok = np.isfinite(r.sigma)
        rc = reaching_condition(r.sigma[ok], np.gradient(r.sigma[ok], r.t[ok]), delta) if ok.sum() > 2 else \
            {"violations": 0, "outside": 0, "max_abs_sigma": float("nan")}
        rho[key] = {"violations": rc["violations"], "outside": rc["outside"], "diverged": bool(r.truncated),
                    "t_diverged": r.t_diverged, "max_abs_sigma": rc["max_abs_sigma"]}
    lq = sims["fig5_1"]["LQR"]
    dt = float(ps.t[1] - ps.t[0])
    chatter = {"hf_fraction_pismc": high_frequency_fraction(ps.u, dt, claims_mod.CHATTER_F_CUT),
               "hf_fraction_lqr": high_frequency_fraction(lq.u, dt, claims_mod.CHATTER_F_CUT),
               "tv_pismc": float(total_variation(ps.u)), "tv_lqr": float(total_variation(lq.u)),
               "switching_bound": float(abs(design.pismc.rho / design.pismc.CB))}
    return {"metrics": metrics, "sigma": sigma, "estimates": estimates, "road": road,
            "bump_height": float(bump_height), "rho": rho, "chattering": chatter}


def compute(params: QuarterCarParams = QuarterCarParams(), interp: Interpretation = Interpretation(),
            include_rho: bool = True, **design_kwargs) -> dict:
    """Design, run every scenario, and judge every claim, under one interpretation."""
    design = make_design(params, interp, **design_kwargs)
    roads = thesis_roads(interp)
    sims = run_scenarios(design, roads, include_rho=include_rho)
    bump = roads["RP1"].bumps[0].height
    inputs = claim_inputs(design, sims, bump)
    return {"design": design, "roads": roads, "sims": sims, "inputs": inputs,
            "claims": claims_mod.judge_all(inputs)}


#: options varied by the sensitivity sweep (all combinations of these), and the one-at-a-time rest
SWEEP_FACTORS = ("k_sign", "disturbance_estimate", "lqr_comparison_design")
_COMPARATIVE = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C9", "C10")


def sensitivity_sweep(params: QuarterCarParams = QuarterCarParams(), base: Interpretation = Interpretation(),
                      factors=SWEEP_FACTORS, one_at_a_time=None, quick: bool = False) -> list[dict]:
    """Which readings reproduce each claim: the claims under many interpretations.

    All combinations of ``factors`` (each over its choices), plus each other
    listed option changed alone from ``base`` (``one_at_a_time``, default all
    the remaining choice options). C8 (the rho cases) is the same under every
    reading of these options and is judged once, in :func:`compute`.
    Returns one row per reading: the options that differ from ``base`` and a
    verdict per claim (each reading takes well under a second on the compiled core).
    """
    readings = []
    choices = {f: OPTIONS[f][0] for f in factors}
    for combo in itertools.product(*choices.values()):
        readings.append(dict(zip(factors, combo)))
    if quick:
        readings = readings[:3]
    rest = one_at_a_time
    if rest is None:
        rest = [k for k, (c, _, _) in OPTIONS.items() if c is not None and k not in factors]
    for name in rest:
        for value in OPTIONS[name][0]:
            if value != getattr(base, name):
                readings.append({name: value})
                if quick:
                    break
        if quick:
            break
    return [_sweep_one((params, base, change)) for change in readings]


def _sweep_one(job) -> dict:
    params, base, change = job
    interp = replace(base, **change)
    label = ", ".join(f"{k}={v}" for k, v in change.items() if getattr(base, k) != v) or "defaults"
    try:
        res = compute(params, interp, include_rho=False)
        verdicts = {cid: res["claims"][cid]["verdict"] for cid in _COMPARATIVE}
        err = ""
    except (ValueError, RuntimeError) as exc:  # a reading that cannot be built is reported, not hidden
        verdicts = {cid: "not testable" for cid in _COMPARATIVE}
        err = f"{type(exc).__name__}: {exc}"[:160]
    return {"reading": label, **verdicts, "error": err}


def report_markdown(claims: dict, interp: Interpretation, sweep_rows: list[dict], metric_rows: list[dict]) -> str:
    """The human replication report (``results/replication_report.md``)."""
    from . import provenance
    from .report import markdown_table

    lines = ["# Replication report: A. Ahmad (2005), *An Observer Design for Active Suspension System*", "",
             "Generated by `notebooks/04_simulations.ipynb` (`make figures`). Every verdict below is",
             "computed from this run's simulations; nothing is typed in.", "",
             *provenance.report_heading("04_simulations"), "", claims_mod.ledger_markdown(claims), "",
             "## Measured values behind each verdict", ""]
    for cid, c in claims.items():
        lines += [f"### {cid}: {c['claim']}", "", f"- rule: {c['rule']}", f"- verdict: **{c['verdict']}**",
                  f"- values: `{_short(c['values'])}`", ""]
    lines += ["## Interpretation used", "", markdown_table([{"option": k, "value": v} for k, v in interp.as_dict().items()]), "",
              "## Sensitivity: which readings reproduce each claim", "",
              markdown_table(sweep_rows), "",
              "## Metrics (SI: m/s^2, m, N)", "",
              markdown_table([{k: v for k, v in r.items() if "%" not in k or "peak" in k} for r in metric_rows], digits=4), ""]
    return "\n".join(lines)


def _short(values, limit: int = 900) -> str:
    from .io import to_jsonable

    text = str(to_jsonable(values))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def make_figures(design, sims: dict, window=None) -> dict:
    """Every Chapter 5 figure (5.1-5.26) as a new Figure, titled with its thesis number and caption.

    Comparison figures carry the passive suspension as a baseline (the thesis
    leaves it out). The rho < 0 figures show the run up to its divergence, if any.
    """
    from .plotting import time_figure

    t1 = design.interp.t_end
    window = window or (1.5, min(t1, 5.0))
    note = "options: " + ", ".join(f"{k}={v}" for k, v in design.interp.as_dict().items()
                                   if k in ("k_sign", "disturbance_estimate", "sensors", "fig51_road"))
    f = {}

    def title(n):
        return f"Fig 5.{n}: {FIGURES[n][1]}"

    def comp(scen, crit, n, ctrls=CONTROLLERS):
        f[n] = time_figure({c: (sims[scen][c].t, sims[scen][c].criteria[crit]) for c in ctrls}, crit, title(n),
                           xlim=window, note=note)

    r0 = sims["fig5_1"]["PISMC"]
    f[1] = time_figure({"road": (r0.t, r0.w)}, "road", title(1), xlim=window, note=note)
    for n, c in ((2, "PISMC"), (3, "LQR")):
        r = sims["fig5_1"][c]
        f[n] = time_figure({"true": (r.t, r.x[:, 4]), "estimate": (r.t, r.x_hat[:, 4])}, "road", title(n),
                           xlim=window, note=note)
    comp("fig5_1", "wheel_deflection", 4)
    comp("fig5_1", "body_acceleration", 5)
    comp("fig5_1", "suspension_travel", 6)
    d = design.pismc.delta
    f[7] = time_figure({"PISMC": (r0.t, r0.sigma), "+delta": (r0.t, np.full_like(r0.t, d)),
                        "-delta": (r0.t, np.full_like(r0.t, -d))}, "sigma", title(7), xlim=window, note=note)
    f[8] = time_figure({c: (sims["fig5_1"][c].t, sims["fig5_1"][c].u) for c in ("LQR", "PISMC")}, "control_force",
                       title(8), xlim=window, note=note)
    n = 9
    for crit in ("wheel_deflection", "body_acceleration", "suspension_travel"):
        for c in ("LQR", "PISMC"):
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
            r = sims[case]["PISMC"]
            label = f"PISMC rho={RHO_CASES[case]:g}"
            series = {"passive": (base["passive"].t, base["passive"].criteria[crit]), label: (r.t, r.criteria[crit])}
            extra = f"; diverged at t = {r.t_diverged:.3f} s" if r.truncated else ""
            f[n] = time_figure(series, crit, title(n) + extra, xlim=window, note=note)
            n += 1
    return dict(sorted(f.items()))
