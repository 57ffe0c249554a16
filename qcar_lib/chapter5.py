"""Chapter 5: the simulation study as functions -- scenarios, claim inputs, readings grid, robustness, report.

The notebook ``04_simulations`` calls these; the tests call them too (the
README's verdict table and summary are checked against :func:`readme_blocks`,
a fresh computation under the literal reading).

Beyond the thesis's runs, every claim is decided from runs that can decide it:

* C4 and C8 start PISMC off the sliding surface (``sigma(0) = SIGMA0_FACTOR * delta``)
  so that reaching is exercised, not only staying;
* C9 compares the boundary layer with the sign function (``delta -> 0``) on one
  fixed step with the switching function held over each step
  (:func:`simulate_switching`), at the thesis's rho and at :data:`RHO_C9`;
* :func:`counterfactuals` builds, for every claim, a run in which it is false;
* :func:`readings_grid` and :func:`robustness` judge the claims under other readings
  and other numerical choices.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import scipy.linalg as sla

from . import claims as claims_mod
from .metrics import high_frequency_fraction, pct_change, peak, rms, road_estimate_error, total_variation
from .model import CRITERIA, QuarterCarParams
from .observer import single_output_rank_bound
from .options import OPTIONS, Interpretation, is_literal, literal_interpretation
from .controllers import PISMC, label, saturation
from .sliding_mode import reaching_condition
from .loop import build_loop
from .simulate import resolving_step, simulate, simulate_batch, split
from .design import CONTROLLERS, make_design, run_roads, thesis_roads

__all__ = ["FIGURES", "RHO_CASES", "RHO_C9", "SIGMA0_FACTOR", "C9_DT", "run_scenarios", "metrics_table",
           "claim_inputs", "compute", "simulate_switching", "force_decomposition", "decomposition_sentence",
           "counterfactuals", "readings_grid", "GRID_FACTORS", "robustness", "ROBUSTNESS_SWEEP",
           "ROBUSTNESS_SWEEP_QUICK", "sensitivity_sweep", "report_markdown", "readme_blocks", "update_readme",
           "make_figures", "decomposition_figure", "decomposition_summary", "measured_criteria", "chattering_inputs",
           "grid_markdown", "reading_heading", "summary_markdown", "summary_for", "lqr_match_pct",
           "THESIS_STATEMENTS", "FIGURE_CLAIMS", "figure_notes"]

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
#: C4/C8 start off the surface at sigma(0) = SIGMA0_FACTOR * delta (a choice: an order of magnitude outside)
SIGMA0_FACTOR = 10.0
#: C9 is decided at the thesis's own Case 1 sliding gain (Section 5.1.3), where switching is 1e4 N strong
RHO_C9 = 100000.0
#: fixed step (s) of the C9 runs (switching function held over each step, as a sampled controller)
C9_DT = 1e-4


def _pismc_like(design, rho=None, delta=None):
    """A PISMC of ``design`` with another sliding gain and/or boundary layer."""
    p = design.pismc
    return PISMC(design.A, design.B, design.K_pismc, C=p.C, rho=p.rho if rho is None else rho,
                 delta=p.delta if delta is None else delta, D=design.D)


def _loop(design, ctrl, label):
    return build_loop(ctrl, design.params, design.observer, design.interp.disturbance_estimate,
                      B_plant=design.B, label=label)


def _off_surface_z0(loop, sigma0: float) -> np.ndarray:
    """Loop state at rest with the PI integral offset so that ``sigma(0) = C xhat - s = sigma0``."""
    z0 = np.zeros(loop.nz)
    z0[-1] = -float(sigma0)
    return z0


def run_scenarios(design, roads: dict, rho_cases=RHO_CASES, include_rho: bool = True, reuse: dict | None = None) -> dict:
    """Every Chapter 5 run, observer in the loop: scenario -> controller -> SimResult.

    Scenarios ``fig5_1``, ``RP1``, ``RP2`` with passive, LQR and PISMC;
    ``fig5_1_off_surface`` (PISMC from ``sigma(0) = SIGMA0_FACTOR * delta``, C4's reaching
    test); with ``include_rho`` PISMC with the sliding gains of Section 5.1.3 on the
    Fig 5.1 road from rest (``rho_positive``/``rho_negative``, figs 5.21-5.26) and from
    off the surface (``*_off_surface``, C8), in one batched run at a step refined to
    resolve their boundary layer (a diverging case is returned truncated).
    ``reuse``: a previous result of this function whose passive and LQR runs are
    valid for ``design`` (same LQR gain, observer and roads); only PISMC is rerun.
    """
    scen = ("fig5_1", "RP1", "RP2")
    sims = {sc: {} for sc in scen}
    for c in CONTROLLERS:  # one batched run per controller over the three roads
        if reuse is not None and c != "pismc":
            for sc in scen:
                sims[sc][c] = reuse[sc][c]
            continue
        for sc, res in zip(scen, run_roads(design, c, [roads[sc] for sc in scen])):
            sims[sc][c] = res
    delta = design.pismc.delta
    lp = _loop(design, design.pismc, "pismc")
    sims["fig5_1_off_surface"] = {"pismc": simulate(lp, roads["fig5_1"], t_end=design.interp.t_end,
                                                    dt=resolving_step(lp, design.interp.dt),
                                                    z0=_off_surface_z0(lp, SIGMA0_FACTOR * delta),
                                                    on_divergence="truncate")}
    if include_rho:
        names = list(rho_cases)
        loops, z0 = [], []
        for start in ("rest", "off_surface"):
            for name in names:
                lp = _loop(design, _pismc_like(design, rho=rho_cases[name]), f"PISMC rho={rho_cases[name]:g}")
                loops.append(lp)
                z0.append(np.zeros(lp.nz) if start == "rest" else _off_surface_z0(lp, SIGMA0_FACTOR * delta))
        dt = min(resolving_step(lp, design.interp.dt) for lp in loops)
        res = split(simulate_batch(loops, roads["fig5_1"], t_end=design.interp.t_end, dt=dt, z0=np.array(z0),
                                   on_divergence="truncate"))
        for i, (start, name) in enumerate(itertools.product(("rest", "off_surface"), names)):
            sims[name if start == "rest" else f"{name}_off_surface"] = {"pismc": res[i]}
    return sims


def metrics_table(sims: dict) -> tuple[dict, list[dict]]:
    """Metrics (scenario -> controller -> criterion -> {peak, rms}) and flat table rows with % changes."""
    metrics = {sc: {c: {k: dict(v) for k, v in r.metrics.items()} for c, r in d.items()}
               for sc, d in sims.items()}
    rows = []
    for sc, d in metrics.items():
        base_p = metrics.get(sc, {}).get("passive") or metrics["fig5_1"]["passive"]
        base_l = metrics.get(sc, {}).get("lqr") or metrics["fig5_1"]["lqr"]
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


def measured_criteria(observer) -> list[str]:
    """The criteria the sensors measure directly: rows of ``[C_crit, D_crit]`` in the span of ``[Cy, Dy]``."""
    A = observer.A
    rows = {"body_acceleration": np.r_[A[0], observer.B[0, 0]],
            "suspension_travel": np.r_[0, 0, 1.0, -1.0, 0, 0],
            "wheel_deflection": np.r_[0, 0, 0, 1.0, -1.0, 0]}
    S = np.hstack([observer.Cy, observer.Dy])
    out = []
    for name, r in rows.items():
        coef, *_ = np.linalg.lstsq(S.T, r, rcond=None)
        if np.linalg.norm(S.T @ coef - r) <= 1e-9 * np.linalg.norm(r):
            out.append(name)
    return out


def _last_edge(road) -> float:
    return float(max(getattr(road, "edges", ()) or (0.0,)))


def _rho_check(r, delta) -> dict:
    ok = np.isfinite(r.sigma)
    rc = reaching_condition(r.sigma[ok], np.gradient(r.sigma[ok], r.t[ok]), delta) if ok.sum() > 2 else \
        {"violations": 0, "outside": 0, "max_abs_sigma": float("nan")}
    return {"violations": rc["violations"], "outside": rc["outside"], "diverged": bool(r.truncated),
            "t_diverged": r.t_diverged, "max_abs_sigma": rc["max_abs_sigma"]}


def claim_inputs(design, sims: dict, bump_height: float, roads: dict | None = None, chattering: dict | None = None) -> dict:
    """The measured values the claims ledger needs, from the runs (:func:`run_scenarios`).

    A run that is absent from ``sims`` leaves its key out (or marks it ``not_run``),
    so that its claims are judged ``not testable``. ``roads`` gives the horizon check
    (the end of each road's last bump against ``t_end``); ``chattering`` the C9 runs
    (:func:`chattering_inputs`).
    """
    out = {"bump_height": float(bump_height)}
    metrics = {sc: {c: {k: dict(v) for k, v in r.metrics.items()} for c, r in sims[sc].items()}
               for sc in ("fig5_1", "RP1", "RP2") if sc in sims}
    out["metrics"] = metrics
    if roads is not None:
        out["horizon"] = {"t_end": float(design.interp.t_end),
                          "last_edge": {sc: _last_edge(roads[sc]) for sc in ("fig5_1", "RP1", "RP2")}}
    delta = float(design.pismc.delta)
    if "pismc" in sims.get("fig5_1", {}):
        sig = sims["fig5_1"]["pismc"].sigma
        out["sigma"] = {"max_abs": float(np.max(np.abs(sig))), "delta": delta, "final_abs": float(abs(sig[-1])),
                        "fraction_inside": float(np.mean(np.abs(sig) <= delta))}
    if "fig5_1_off_surface" in sims:
        r = sims["fig5_1_off_surface"]["pismc"]
        inside = np.flatnonzero(np.abs(r.sigma) <= delta)
        k = int(inside[0]) if inside.size else None
        deadline = float(min(roads["fig5_1"].edges)) if roads is not None and roads["fig5_1"].edges else float(r.t[-1])
        out["reaching"] = {"sigma0": float(r.sigma[0]), "delta": delta, "reached": k is not None,
                           "t_reach": float(r.t[k]) if k is not None else None, "deadline": deadline,
                           # from sigma' = -rho phi(sigma) alone (f = f_hat): ((s0 - d) + d ln(s0/d)) / rho
                           "t_reach_ideal": float(((abs(r.sigma[0]) - delta) + delta * np.log(abs(r.sigma[0]) / delta))
                                                  / design.pismc.rho) if design.pismc.rho > 0 and abs(r.sigma[0]) > delta
                           else None}
    estimates, road = {}, {}
    for c in ("lqr", "pismc"):
        if c not in sims.get("fig5_1", {}) or sims["fig5_1"][c].x_hat is None:
            continue
        r = sims["fig5_1"][c]
        # relative to the true peak; a criterion that never moved (peak 0: nothing to follow) is left out
        estimates[c] = {k: float(np.max(np.abs(r.criteria_hat[k] - r.criteria[k])) / np.max(np.abs(r.criteria[k])))
                        for k in CRITERIA if np.max(np.abs(r.criteria[k])) > 0}
        road[c] = road_estimate_error(r)["peak"]
    if estimates:
        out["estimates"] = estimates
        out["measured"] = measured_criteria(design.observer)
        out["road"] = road
    if all(f"{n}_off_surface" in sims for n in ("rho_positive", "rho_negative")):
        out["rho"] = {"positive": _rho_check(sims["rho_positive_off_surface"]["pismc"], delta),
                      "negative": _rho_check(sims["rho_negative_off_surface"]["pismc"], delta),
                      "sigma0": SIGMA0_FACTOR * delta}
    if chattering is not None:
        out["chattering"] = chattering
    return out


# --------------------------------------------------------------------------------------------
# C9: the switching function held over each fixed step, boundary layer against sign function
# --------------------------------------------------------------------------------------------

def simulate_switching(loop, road, t_end: float, dt: float = C9_DT, switching: str = "layer", z0=None) -> dict:
    """Fixed-step run with the switching function held over each step (a sampled controller).

    ``z_{k+1} = Phi z_k + Gamma (N r(t_k + dt/2) + E psi_k)`` with ``Phi = exp(M dt)``,
    ``Gamma = int_0^dt exp(M s) ds`` (exact for the held inputs) and
    ``psi_k = sigma_k / (|sigma_k| + delta)`` (``'layer'``, eq. 3.17) or
    ``sign(sigma_k)`` (``'sign'``, the limit delta -> 0). The same scheme for both, so
    that only the switching function differs. Returns ``t`` (s), ``u`` (N) and ``sigma``.
    """
    if switching not in ("layer", "sign"):
        raise ValueError(f"switching must be 'layer' or 'sign'; got {switching!r}")
    dt = float(dt)
    n = int(round(t_end / dt))
    nz = loop.nz
    aug = np.zeros((2 * nz, 2 * nz))
    aug[:nz, :nz] = loop.M * dt
    aug[:nz, nz:] = np.eye(nz) * dt
    ex = sla.expm(aug)
    Phi, Gam = ex[:nz, :nz], ex[:nz, nz:]
    GN, GE = Gam @ loop.N, Gam @ loop.E
    t = np.arange(n + 1) * dt
    r_mid = np.ascontiguousarray(road.rate(t[:-1] + dt / 2), dtype=float)
    r_at = np.ascontiguousarray(road.rate(t), dtype=float)
    z = np.zeros(nz) if z0 is None else np.asarray(z0, float).copy()
    u, sig = _switching_loop(np.ascontiguousarray(Phi), np.ascontiguousarray(GN), np.ascontiguousarray(GE),
                             np.ascontiguousarray(loop.Sz, dtype=float), np.ascontiguousarray(loop.Yz[3]),
                             float(loop.Yr[3]), float(loop.Yphi[3]), float(loop.delta), switching == "sign",
                             r_mid, r_at, z)
    return {"t": t, "u": u, "sigma": sig}


def _switching_loop_py(Phi, GN, GE, Sz, Yu, yr, yphi, delta, use_sign, r_mid, r_at, z):
    """The fixed-step recursion of :func:`simulate_switching` (compiled by numba when available)."""
    n = r_mid.shape[0]
    nz = z.shape[0]
    u = np.empty(n + 1)
    sig = np.empty(n + 1)
    znew = np.empty(nz)
    for k in range(n + 1):
        s = 0.0
        uk = 0.0
        for i in range(nz):
            s += Sz[i] * z[i]
            uk += Yu[i] * z[i]
        if use_sign:
            psi = 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
        else:
            psi = s / (abs(s) + delta)
        sig[k] = s
        u[k] = uk + yr * r_at[k] + yphi * psi
        if k < n:
            for i in range(nz):
                acc = GN[i] * r_mid[k] + GE[i] * psi
                for j in range(nz):
                    acc += Phi[i, j] * z[j]
                znew[i] = acc
            for i in range(nz):
                z[i] = znew[i]
    return u, sig


try:  # the same recursion compiled (about 100x faster than the Python loop); numba is a pinned dependency
    from numba import njit

    _switching_loop = njit(cache=True)(_switching_loop_py)
except ImportError:  # pragma: no cover
    _switching_loop = _switching_loop_py


def chattering_inputs(design, road, rhos=(None, RHO_C9), dt: float = C9_DT) -> dict:
    """C9's values: the force's energy fraction above CHATTER_F_CUT with the layer and with the sign function.

    ``rhos``: the thesis's rho (``None``) and the deciding rho. Observer in the loop, the
    design's disturbance reading, the Fig 5.1 road, one fixed step ``dt`` for both.
    """
    out = {"switching_bound": float(abs(design.pismc.rho / design.pismc.CB)), "dt": dt,
           "f_cut_hz": claims_mod.CHATTER_F_CUT}
    for key, rho in zip(("thesis", "decided"), rhos):
        lp = _loop(design, _pismc_like(design, rho=rho), "pismc")
        case = {"rho": float(design.pismc.rho if rho is None else rho)}
        for sw in ("layer", "sign"):
            r = simulate_switching(lp, road, design.interp.t_end, dt, sw)
            case[f"hf_fraction_{sw}"] = high_frequency_fraction(r["u"], dt, claims_mod.CHATTER_F_CUT)
            case[f"tv_{sw}_N"] = float(total_variation(r["u"]))
            case[f"peak_u_{sw}_N"] = float(np.max(np.abs(r["u"])))
        out[key] = case
    return out


def compute(params: QuarterCarParams = QuarterCarParams(), interp: Interpretation | None = None,
            include_rho: bool = True, reuse: dict | None = None, bump_height: float | None = None,
            include_chattering: bool = True, **design_kwargs) -> dict:
    """Design, run every scenario, and judge every claim, under one interpretation (default: the literal one).

    ``bump_height`` (m) sets the height of RP1/RP2 (eq. 2.26: 0.1 m); ``design_kwargs`` go to
    :func:`qcar_lib.design.make_design` (C, rho, delta, gamma, K_obs, ...). Without
    ``include_rho`` (the rho cases, C8) or ``include_chattering`` (the fine-step runs of C9)
    those claims are judged ``not testable`` (the ledger's rule for a missing run).
    """
    interp = literal_interpretation() if interp is None else interp
    design = make_design(params, interp, **design_kwargs)
    roads = thesis_roads(interp) if bump_height is None else thesis_roads(interp, height=bump_height)
    sims = run_scenarios(design, roads, include_rho=include_rho, reuse=reuse)
    bump = roads["RP1"].bumps[0].height
    chat = chattering_inputs(design, roads["fig5_1"]) if include_chattering else None
    inputs = claim_inputs(design, sims, bump, roads, chat)
    return {"design": design, "roads": roads, "sims": sims, "inputs": inputs,
            "claims": claims_mod.judge_all(inputs)}


# --------------------------------------------------------------------------------------------
# PISMC's force in its terms
# --------------------------------------------------------------------------------------------

def force_decomposition(design, res) -> dict:
    """PISMC's force (3.17) in its terms, over time: linear ``K xhat``, disturbance ``-(CB)^-1 C D f_hat``,
    switching ``-(CB)^-1 rho phi(sigma)``, and their sum (N, each shape (n_t,)).

    ``res`` is an observed PISMC run of ``design``; ``total_minus_u`` checks the sum against the
    simulated force.
    """
    p = design.pismc
    xh = res.x_hat if res.x_hat is not None else res.x
    terms = {"linear": xh @ p.K[0], "disturbance": -p.CD * res.f_hat / p.CB,
             "switching": -p.rho * saturation(res.sigma, p.delta) / p.CB}
    terms["total"] = terms["linear"] + terms["disturbance"] + terms["switching"]
    terms["total_minus_u"] = float(np.max(np.abs(terms["total"] - res.u)))
    return terms


def decomposition_summary(design, sims) -> dict:
    """Peak and RMS (N) of each term of PISMC's force, per scenario (``pismc_force_decomposition``)."""
    out = {}
    for sc in ("fig5_1", "RP1", "RP2"):
        d = force_decomposition(design, sims[sc]["pismc"])
        out[sc] = {k: {"peak": float(peak(d[k])), "rms": float(rms(d[k]))}
                   for k in ("linear", "disturbance", "switching", "total")}
        out[sc]["total_minus_u_max_N"] = d["total_minus_u"]
    out["switching_bound_N"] = float(abs(design.pismc.rho / design.pismc.CB))
    return out


def decomposition_sentence(dec: dict, scenario: str = "fig5_1") -> str:
    """One sentence from the numbers: which term carries PISMC's force, and what that means for the claims."""
    d = dec[scenario]
    share = {k: d[k]["rms"] / d["total"]["rms"] if d["total"]["rms"] else float("nan")
             for k in ("linear", "disturbance", "switching")}
    text = (f"On the {scenario} road PISMC's force of {d['total']['peak']:.4g} N peak ({d['total']['rms']:.4g} N RMS) "
            f"is the linear term K x_hat ({d['linear']['peak']:.4g} N peak, {d['linear']['rms']:.4g} N RMS), the "
            f"disturbance term ({d['disturbance']['peak']:.4g} N peak, {d['disturbance']['rms']:.4g} N RMS) and the "
            f"switching term ({d['switching']['peak']:.3g} N peak, {d['switching']['rms']:.3g} N RMS; at most "
            f"rho/|CB| = {dec['switching_bound_N']:.3g} N)")
    if share["switching"] < 0.01:
        text += (": the switching term is below 1 % of the force (RMS), so whatever PISMC does differently from "
                 "LQR comes from the sign of K and the road feed-forward, not from sliding-mode action.")
    else:
        text += f": the switching term carries {100 * share['switching']:.3g} % of the force (RMS)."
    return text


def decomposition_figure(design, res, window=None):
    """The three terms and the total of PISMC's force over time (a figure beyond the thesis)."""
    from .plotting import time_figure

    d = force_decomposition(design, res)
    window = window or (1.5, min(design.interp.t_end, 5.0))
    series = {"linear K x_hat": (res.t, d["linear"]), "disturbance -(CB)^-1 C f_hat": (res.t, d["disturbance"]),
              "switching -(CB)^-1 rho phi": (res.t, d["switching"]), "total": (res.t, d["total"])}
    return time_figure(series, "control_force", "Beyond the thesis: PISMC's force (3.17) in its terms, Fig 5.1 road",
                       xlim=window, note=_note(design))


# --------------------------------------------------------------------------------------------
# Counterfactuals: a run for every claim in which it is false, judged by the same rule
# --------------------------------------------------------------------------------------------

def _swap(metrics: dict) -> dict:
    """PISMC made no better than LQR: per scenario, criterion and statistic, PISMC gets the larger value.

    Where PISMC was better this is the comparison with the controllers swapped; where it was
    already worse nothing moves. Either way "PISMC below LQR" is false by construction, whatever
    the reading (a plain swap would make the claims true where PISMC is the worse controller).
    """
    out = {}
    for sc, d in metrics.items():
        if "pismc" not in d or "lqr" not in d:
            out[sc] = d
            continue
        p, q = d["pismc"], d["lqr"]
        worse = {k: {s: max(p[k][s], q[k][s]) for s in p[k] if s in q[k]} for k in p if k in q}
        better = {k: {s: min(p[k][s], q[k][s]) for s in p[k] if s in q[k]} for k in p if k in q}
        out[sc] = {**d, "pismc": worse, "lqr": better}
    return out


def counterfactuals(design, sims, inputs, roads, slow_observer_scale: float = 0.01, small_rho: float = 1e-3) -> dict:
    """For each claim a case built so that the claim is false, judged by the same rule as the claim.

    C1-C3, C7, C10: the run's own numbers with PISMC made no better than LQR (the larger of the two
    values given to PISMC for every comparison: the swap where PISMC was better);
    C4: the off-surface start with ``rho = small_rho`` (nothing brings sigma back);
    C5, C6: an observer placed with ``observer_pole_scale = slow_observer_scale`` and ``K_obs = 0``
    (with K_obs = 50 the input-estimate path keeps the effective poles fast whatever the placed ones),
    its slowest pole slower than the body mode;
    C8: the two rho cases exchanged (rho < 0 judged as the case that must satisfy the condition);
    C9: the sign function at ``RHO_C9`` judged as if it were the boundary layer.
    Returns claim -> {'case', 'verdict', 'values'}.
    """
    out = {}
    judge = claims_mod.judge_all
    sw = dict(inputs, metrics=_swap(inputs["metrics"]))
    vs = judge(sw)
    for cid in ("C1", "C2", "C3", "C7", "C10"):
        out[cid] = {"case": "the same runs with PISMC made no better than LQR (the larger value of each comparison "
                            "given to PISMC: PISMC and LQR swapped where PISMC was better)", "verdict": vs[cid]["verdict"],
                    "values": vs[cid]["values"]}
    # C4: no sliding gain, started off the surface
    lp = _loop(design, _pismc_like(design, rho=small_rho), "PISMC rho=0")
    r = simulate(lp, roads["fig5_1"], t_end=design.interp.t_end, dt=resolving_step(lp, design.interp.dt),
                 z0=_off_surface_z0(lp, SIGMA0_FACTOR * design.pismc.delta), on_divergence="truncate")
    s4 = {**inputs, "reaching": claim_inputs(design, {"fig5_1_off_surface": {"pismc": r}}, inputs["bump_height"],
                                             roads)["reaching"]}
    v = judge(s4)["C4"]
    out["C4"] = {"case": f"started off the surface (sigma0 = {SIGMA0_FACTOR:g} delta) with rho = {small_rho:g}",
                 "verdict": v["verdict"], "values": v["values"]}
    # C5, C6: a slow observer
    scale = float(slow_observer_scale)
    try:
        slow = make_design(design.params, replace(design.interp, observer_pole_scale=scale),
                           C=design.pismc.C, rho=design.pismc.rho, delta=design.pismc.delta,
                           gamma=design.observer.gamma, K_obs=0.0)
        ss = run_scenarios(slow, roads, include_rho=False)
        si = claim_inputs(slow, ss, inputs["bump_height"], roads)
        vj = judge(si)
        slowest = float(np.max(slow.observer.effective_poles.real))
        body = float(np.max(np.linalg.eigvals(design.A[:4, :4]).real))
        for cid in ("C5", "C6"):
            out[cid] = {"case": f"observer poles at observer_pole_scale = {scale:g} and no input-estimate gain "
                                f"(K_obs = 0, so the effective poles are the placed ones; slowest "
                                f"{slowest:.3g} 1/s against the passive body mode's {body:.3g} 1/s)",
                        "verdict": vj[cid]["verdict"],
                        "values": vj[cid]["values"]}
    except (ValueError, RuntimeError) as exc:
        for cid in ("C5", "C6"):
            out[cid] = {"case": f"observer_pole_scale = {scale:g}", "verdict": "not testable",
                        "values": {"error": f"{type(exc).__name__}: {exc}"[:200]}}
    # C8: the rho cases exchanged
    if "rho" in inputs:
        s8 = {**inputs, "rho": {"positive": inputs["rho"]["negative"], "negative": inputs["rho"]["positive"]}}
        v = judge(s8)["C8"]
        out["C8"] = {"case": "rho = -1e5 judged as the case that must satisfy the reaching condition, and "
                             "rho = +1e5 as the one that must break it (both off the surface)",
                     "verdict": v["verdict"], "values": v["values"]}
    else:
        out["C8"] = {"case": "no rho run", "verdict": "not testable", "values": {}}
    # C9: the sign function judged as if it were the boundary layer
    ch = inputs.get("chattering")
    if ch:
        de = dict(ch["decided"], hf_fraction_layer=ch["decided"]["hf_fraction_sign"])
        v = judge({**inputs, "chattering": {**ch, "decided": de}})["C9"]
        out["C9"] = {"case": f"the sign function (delta -> 0) at rho = {ch['decided']['rho']:g}, fixed step "
                             f"{ch['dt']:g} s", "verdict": v["verdict"], "values": v["values"]}
    else:
        out["C9"] = {"case": "no chattering run", "verdict": "not testable", "values": {}}
    return {cid: out[cid] for cid in claims_mod.CLAIMS}


# --------------------------------------------------------------------------------------------
# The readings grid and the robustness sweep
# --------------------------------------------------------------------------------------------

#: the two readings that decide the performance claims; the grid runs all their combinations
GRID_FACTORS = ("k_sign", "disturbance_estimate")


def _verdicts(res) -> dict:
    return {cid: c["verdict"] for cid, c in res["claims"].items()}


def readings_grid(params: QuarterCarParams = QuarterCarParams(), base: Interpretation | None = None,
                  factors=GRID_FACTORS, base_result: dict | None = None, **design_kwargs) -> list[dict]:
    """C1-C10 under every combination of ``factors`` (each over its choices), around ``base``.

    Rows ``{'reading': {option: value}, 'literal': bool, 'verdicts': {C1..C10},
    'metrics': {controller: {criterion: {'peak', 'rms'}}}}``: the metrics of passive,
    LQR and PISMC on the Fig 5.1 road (SI). Passive and LQR do not depend on these two
    options (the LQR gain and the observer are the same), so their runs are reused.
    A reading that cannot be built is a row with every verdict ``not testable`` and its ``error``.
    """
    base = literal_interpretation() if base is None else base
    rows = []
    reuse = base_result["sims"] if base_result is not None else None
    for combo in itertools.product(*(OPTIONS[f][0] for f in factors)):
        change = dict(zip(factors, combo))
        interp = replace(base, **change)
        row = {"reading": change, "literal": all(is_literal(k, v) for k, v in change.items())}
        try:
            if base_result is not None and interp == base_result["design"].interp:
                res = base_result
            else:
                res = compute(params, interp, reuse=reuse, **design_kwargs)
                reuse = reuse or res["sims"]
            row["verdicts"] = _verdicts(res)
            row["metrics"] = {c: {k: dict(v) for k, v in m.items()} for c, m in res["inputs"]["metrics"]["fig5_1"].items()}
            row["error"] = ""
        except (ValueError, RuntimeError) as exc:  # a reading that cannot be built is reported, not hidden
            row["verdicts"] = {cid: "not testable" for cid in claims_mod.CLAIMS}
            row["metrics"] = {}
            row["error"] = f"{type(exc).__name__}: {exc}"[:200]
        rows.append(row)
    return rows


def grid_markdown(rows: list[dict]) -> str:
    """The readings grid as a markdown table (one row per reading, the literal one marked)."""
    from .report import markdown_table

    table = []
    for r in rows:
        t = {"reading": ", ".join(f"{k}={v}" for k, v in r["reading"].items()) + (" **(literal)**" if r["literal"] else "")}
        t.update({cid: v for cid, v in r["verdicts"].items()})
        if r["metrics"]:
            m = r["metrics"]
            t["peak body acc. PISMC / LQR / passive (m/s^2)"] = " / ".join(
                f"{m[c]['body_acceleration']['peak']:.3g}" for c in ("pismc", "lqr", "passive"))
        t["error"] = r.get("error", "")
        table.append(t)
    return markdown_table(table)


#: numerical choices nobody can read from the text, swept one at a time around the default reading
ROBUSTNESS_SWEEP = {"observer_pole_scale": [2.0, 3.0, 4.0, 6.0, 8.0, 10.0],
                    "rp2_second_bump_delay": [0.25, 0.5, 1.0, 1.5, 2.0],
                    "t_end": [3.0, 4.0, 5.0, 7.5, 10.0]}
#: quick mode (QCAR_QUICK, make test): the ends of each range only (recorded in the results)
ROBUSTNESS_SWEEP_QUICK = {k: [v[0], v[-1]] for k, v in ROBUSTNESS_SWEEP.items()}


def robustness(params: QuarterCarParams = QuarterCarParams(), base: Interpretation | None = None,
               sweep: dict | None = None, base_result: dict | None = None, quick: bool = False,
               **design_kwargs) -> dict:
    """Label each claim robust (same verdict at every swept value) or fragile (the values where it flips).

    Each option of ``sweep`` (default :data:`ROBUSTNESS_SWEEP`, or the quick one) is
    changed alone from ``base``. A value at which the runs cannot decide the claim
    (``not testable``, e.g. a horizon before RP2's second bump) is listed in
    ``undecided``, not counted as a flip. Returns claim -> {'label', 'swept', 'flips',
    'undecided', 'verdicts'} and ``_meta`` (quick or full, the values swept).
    """
    base = literal_interpretation() if base is None else base
    sweep = sweep or (ROBUSTNESS_SWEEP_QUICK if quick else ROBUSTNESS_SWEEP)
    base_res = base_result if base_result is not None else compute(params, base, **design_kwargs)
    ref = _verdicts(base_res)
    per = {cid: [] for cid in claims_mod.CLAIMS}
    for name, values in sweep.items():
        for value in values:
            if value == getattr(base, name):
                v = ref
            else:
                try:
                    v = _verdicts(compute(params, replace(base, **{name: value}), **design_kwargs))
                except (ValueError, RuntimeError):
                    v = {cid: "not testable" for cid in claims_mod.CLAIMS}
            for cid in per:
                per[cid].append({"option": name, "value": _num(value), "verdict": v[cid]})
    out = {}
    for cid, seen in per.items():
        flips = [s for s in seen if s["verdict"] != ref[cid] and s["verdict"] != "not testable"]
        undecided = [s for s in seen if s["verdict"] == "not testable" and ref[cid] != "not testable"]
        out[cid] = {"label": "fragile" if flips else "robust", "swept": {k: list(map(_num, v)) for k, v in sweep.items()},
                    "flips": flips, "undecided": undecided, "verdict": ref[cid]}
    out["_meta"] = {"quick": bool(quick), "swept": {k: list(map(_num, v)) for k, v in sweep.items()},
                    "note": ("quick mode: only the ends of each range" if quick else "full sweep")}
    return out


def _num(value):
    return float(value) if isinstance(value, (int, float, np.floating, np.integer)) else value


#: options varied by the sensitivity sweep, one at a time (k_sign x disturbance_estimate is the grid)
SWEEP_FACTORS = ()
_COMPARATIVE = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C9", "C10")


def sensitivity_sweep(params: QuarterCarParams = QuarterCarParams(), base: Interpretation | None = None,
                      factors=SWEEP_FACTORS, one_at_a_time=None, quick: bool = False) -> list[dict]:
    """Which readings reproduce each claim: every other choice option changed alone from ``base``.

    ``factors`` (all combinations) default to none: ``k_sign`` x ``disturbance_estimate``
    is :func:`readings_grid`. C8 (the rho cases) is judged in :func:`compute`.
    """
    base = literal_interpretation() if base is None else base
    readings = [dict(zip(factors, combo)) for combo in itertools.product(*(OPTIONS[f][0] for f in factors))] \
        if factors else []
    rest = one_at_a_time
    if rest is None:
        rest = [k for k, (c, _, _) in OPTIONS.items() if c is not None and len(c) > 1 and k not in factors
                and k not in GRID_FACTORS]
    for name in rest:
        for value in OPTIONS[name][0]:
            if value != getattr(base, name):
                readings.append({name: value})
                if quick:
                    break
        if quick and len(readings) >= 2:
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


# --------------------------------------------------------------------------------------------
# Report and README
# --------------------------------------------------------------------------------------------

def reading_heading(interp: Interpretation) -> str:
    """'the literal reading' or the options where ``interp`` departs from it."""
    lit = literal_interpretation()
    diff = {k: v for k, v in interp.as_dict().items() if getattr(lit, k) != v}
    if not diff:
        return "the literal reading"
    return "a non-literal reading (" + ", ".join(f"{k}={v}" for k, v in diff.items()) + ")"


def _both_worse(claims: dict) -> list[str]:
    """Criteria of the Fig 5.1 road on which both controllers are worse than passive (peak and RMS)."""
    out = []
    for cid, crit in (("C1", "wheel_deflection"), ("C2", "body_acceleration"), ("C3", "suspension_travel")):
        v = claims[cid]["values"]
        if v.get("both_worse_than_passive"):
            out.append(crit.replace("_", " "))
    return out


def _worse_than_passive(claims: dict) -> dict:
    """controller -> criteria of the Fig 5.1 road where its peak is above passive's."""
    out = {"pismc": [], "lqr": []}
    for cid, crit in (("C1", "wheel_deflection"), ("C2", "body_acceleration"), ("C3", "suspension_travel")):
        v = claims[cid]["values"]
        for c in ("pismc", "lqr"):
            if v.get(f"{c.lower()}_peak_vs_passive_pct", -1) > 0:
                out[c].append(f"{crit.replace('_', ' ')} ({v[f'{c.lower()}_peak_vs_passive_pct']:+.1f} %)")
    return out


def summary_markdown(claims: dict, interp: Interpretation, grid: list[dict] | None, decomposition: dict | None,
                     lqr_match_pct: float | None = None, literal_unstable_pole: float | None = None,
                     rank_bound: dict | None = None) -> str:
    """The README's 'In short' paragraph, from the numbers of one run."""
    held = [cid for cid, c in claims.items() if c["verdict"] == "reproduced"]
    partly = [cid for cid, c in claims.items() if c["verdict"] == "partly reproduced"]
    failed = [cid for cid, c in claims.items() if c["verdict"] == "not reproduced"]
    untest = [cid for cid, c in claims.items() if c["verdict"] == "not testable"]
    law = "PISMC u = +Kx, LQR u = -Kx" if interp.k_sign == "as_printed" else "both controllers u = -Kx"
    parts = [f"**In short.** Under {reading_heading(interp)} (`k_sign={interp.k_sign}`: {law}; "
             f"`disturbance_estimate={interp.disturbance_estimate}`), "
             f"reproduced: {', '.join(held) or 'none'}; partly: {', '.join(partly) or 'none'}; "
             f"not reproduced: {', '.join(failed) or 'none'}; not testable: {', '.join(untest) or 'none'}."]
    if lqr_match_pct is not None:
        parts.append(f"LQR on A* = A - TH/R (eq. 3.21) gives the printed K to {lqr_match_pct:.2g} % of its largest entry.")
    c4 = claims["C4"]
    if c4["verdict"] != "not testable":
        parts.append(f"C4: {c4['note']}.")
    wp = _worse_than_passive(claims)
    both = _both_worse(claims)
    if both:
        parts.append(f"On the Fig 5.1 road both controllers are worse than the passive car (peak and RMS) in "
                     f"{', '.join(both)}.")
    for c in ("lqr", "pismc"):
        if wp[c]:
            parts.append(f"{label(c)}'s peak is above the passive car's in {', '.join(wp[c])}.")
    if decomposition is not None:
        parts.append(decomposition_sentence(decomposition))
    if grid:
        ok = [", ".join(f"{k}={v}" for k, v in r["reading"].items()) for r in grid
              if all(r["verdicts"][c] == "reproduced" for c in ("C1", "C2", "C3", "C7", "C10"))]
        parts.append(f"Of the {len(grid)} readings of the grid (`k_sign` x `disturbance_estimate`), C1-C3, C7 and C10 all "
                     f"hold under {len(ok)}: " + ("; ".join(f"`{o}`" for o in ok) if ok else "none") + ".")
        perf = ("C1", "C2", "C3", "C7", "C10")
        by_sign = {}
        for r in grid:
            by_sign.setdefault(r["reading"].get("k_sign"), []).append(tuple(r["verdicts"][c] for c in perf))
        if len(by_sign) > 1:
            same_within = {s: len(set(v)) == 1 for s, v in by_sign.items()}
            held_by_sign = {s: sum(all(x == "reproduced" for x in v) for v in vs) for s, vs in by_sign.items()}
            parts.append("Readings with k_sign = " + ", ".join(f"{s}: {n} of {len(by_sign[s])}" for s, n in held_by_sign.items())
                         + " reproduce all five performance claims"
                         + ("; within each sign the disturbance reading " + ("never changes them." if all(same_within.values())
                                                                          else "changes them too.")))
        worse = [", ".join(f"{k}={v}" for k, v in r["reading"].items()) for r in grid if r["metrics"]
                 and all(r["metrics"][c]["body_acceleration"]["peak"] > r["metrics"]["passive"]["body_acceleration"]["peak"]
                         for c in ("pismc", "lqr"))]
        if worse:
            parts.append(f"Both controllers give a larger peak body acceleration than the passive car under "
                         f"{len(worse)} of them: " + "; ".join(f"`{w}`" for w in worse) + ".")
    if rank_bound is not None:
        parts.append(f"Sensors are not stated: one output (what `acker` and the scalar K = 50 imply) gives "
                     f"rank [[A, B], [C, 0]] <= {rank_bound['bound']} at lambda = 0 (computed over every single sensor: "
                     f"at most {max(rank_bound['ranks'].values())}), against the reported {rank_bound['reported']}; "
                     f"the default `{interp.sensors}` gives it.")
    if literal_unstable_pole is not None:
        parts.append(f"The literal observer design `acker(A*', C', S)` cannot be built (an eigenvalue of A - LC at "
                     f"{literal_unstable_pole:+.2g} 1/s): the observer is placed on A (`observer_design_model`).")
    return " ".join(parts)


def report_markdown(claims: dict, interp: Interpretation, sweep_rows: list[dict], metric_rows: list[dict],
                    grid: list[dict] | None = None, decomposition: dict | None = None,
                    counterfactual: dict | None = None, robust: dict | None = None, summary: str | None = None) -> str:
    """The human replication report (``results/replication_report.md``); its heading names the reading."""
    from .report import markdown_table

    rob = {k: v for k, v in (robust or {}).items() if not k.startswith("_")} if robust else None
    lines = ["# Replication report: A. Ahmad (2005), *An Observer Design for Active Suspension System*", "",
             "Generated by `notebooks/04_simulations.ipynb` (`make figures`). Every verdict below is",
             "computed from this run's simulations; nothing is typed in.", "",
             f"## Verdicts under {reading_heading(interp)}", ""]
    from . import provenance# a quick run or non-default parameters say so loudly, under the heading

    warn = provenance.banner({"04_simulations": provenance.current("04_simulations")})
    lines += ([warn, ""] if warn else []) + [claims_mod.ledger_markdown(claims, rob), ""]
    if summary:
        lines += [summary, ""]
    if robust:
        lines += [f"Robustness: {robust['_meta']['note']}; swept one at a time: " +
                  ", ".join(f"`{k}` {v}" for k, v in robust["_meta"]["swept"].items()) + ".", ""]
    if grid:
        lines += ["## The readings grid: `k_sign` x `disturbance_estimate`", "", grid_markdown(grid), ""]
    if decomposition:
        lines += ["## PISMC's force in its terms (N)", "", decomposition_sentence(decomposition), "",
                  markdown_table([{"scenario": sc, **{f"{k} {s}": v[k][s] for k in ("linear", "disturbance", "switching", "total")
                                                       for s in ("peak", "rms")}}
                                  for sc, v in decomposition.items() if isinstance(v, dict) and "linear" in v], digits=4), ""]
    if counterfactual:
        lines += ["## Counterfactuals: every rule can fail", "",
                  markdown_table([{"claim": cid, "case": c["case"], "verdict": c["verdict"]}
                                  for cid, c in counterfactual.items()]), ""]
    lines += ["## Measured values behind each verdict", ""]
    for cid, c in claims.items():
        lines += [f"### {cid}: {c['claim']}", "", f"- rule: {c['rule']}", f"- verdict: **{c['verdict']}**",
                  f"- numbers: {c.get('note', '')}", f"- values: `{_short(c['values'])}`", ""]
    lines += ["## Interpretation used", "", markdown_table([{"option": k, "value": v} for k, v in interp.as_dict().items()]), "",
              "## Sensitivity: other options changed one at a time", "",
              markdown_table(sweep_rows) if sweep_rows else "(sweep switched off)", "",
              "## Metrics (SI: m/s^2, m, N)", "",
              markdown_table([{k: v for k, v in r.items() if "%" not in k or "peak" in k} for r in metric_rows], digits=4), ""]
    return "\n".join(lines)


def _short(values, limit: int = 900) -> str:
    from .outputs import to_jsonable

    text = str(to_jsonable(values))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def lqr_match_pct(design) -> float:
    """max |K_derived - K_printed| as % of the printed K's largest entry (Section 5.1.1)."""
    from .lqr import K_PRINTED

    return float(100 * np.max(np.abs(design.lqr_design.K - K_PRINTED)) / np.max(np.abs(K_PRINTED)))


def summary_for(result: dict, grid, decomposition) -> str:
    """:func:`summary_markdown` of one :func:`compute` result (the README's and the report's summary)."""
    d = result["design"]
    return summary_markdown(result["claims"], d.interp, grid, decomposition, lqr_match_pct(d), literal_observer_pole(d),
                            single_output_rank_bound(d.params, d.B))


def readme_blocks(params: QuarterCarParams = QuarterCarParams(), quick: bool = False) -> dict:
    """The README's generated blocks under the literal reading: ``verdicts`` (table with robustness labels)
    and ``inshort`` (the summary), from a fresh computation."""
    res = compute(params)
    rob = robustness(params, base_result=res, quick=quick)
    grid = readings_grid(params, base_result=res)
    dec = decomposition_summary(res["design"], res["sims"])
    claims = res["claims"]
    return {"verdicts": claims_mod.ledger_markdown(claims, {k: v for k, v in rob.items() if not k.startswith("_")}),
            "inshort": summary_for(res, grid, dec)}


def literal_observer_pole(design) -> float:
    """Largest real part (1/s) of ``eig(A - L C)`` with ``L`` placed on A* (the literal observer design)."""
    from .observer import literal_design_error_poles

    ev = literal_design_error_poles(design.params, design.observer.poles, design.observer.sensors, design.A_star,
                                    design.B)
    return float(np.max(ev.real))


def update_readme(path, blocks: dict) -> None:
    """Replace each ``<!-- name:start --> ... <!-- name:end -->`` block of the README at ``path``."""
    import re
    from pathlib import Path

    text = Path(path).read_text()
    for name, body in blocks.items():
        pat = re.compile(rf"(<!-- {name}:start -->\n)(.*?)(\n<!-- {name}:end -->)", re.S)
        if not pat.search(text):
            raise ValueError(f"README has no {name} block")
        text = pat.sub(lambda m: m.group(1) + body + m.group(3), text)
    Path(path).write_text(text)


def _note(design) -> str:
    return "options: " + ", ".join(f"{k}={v}" for k, v in design.interp.as_dict().items()
                                   if k in ("k_sign", "disturbance_estimate", "sensors", "fig51_road"))


def make_figures(design, sims: dict, window=None) -> dict:
    """Every Chapter 5 figure (5.1-5.26) as a new Figure, titled with its thesis number and caption.

    Comparison figures carry the passive suspension as a baseline (the thesis
    leaves it out). The rho < 0 figures show the run up to its divergence, if any.
    """
    from .plotting import time_figure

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


# --------------------------------------------------------------------------------------------
# The figures narrated: what the thesis says each one shows, and what this run shows
# --------------------------------------------------------------------------------------------

#: figure -> (thesis section, what the thesis says the figure shows). Fixed reference text: the
#: thesis's own words in quotes (spelling as printed), the claim of the ledger it states in brackets.
THESIS_STATEMENTS = {
    1: ("5.1.1", "Figure 5.1 \"shows the external disturbance that generated to the active suspension system\". "
                 "The text says nothing more about it (no shape, height or timing); which road is used here is "
                 "the option `fig51_road`. Every claim of Section 5.1.1 is judged on this road."),
    2: ("5.1.1", "\"Figure 5.2 and 5.3 shows the estimated road disturbance for the system when using LQR and PISMC "
                 "controller\"; Section 6.1 concludes that \"the road profile was estimated by using observer with good "
                 "agreement between exact and estimated value\" (claim C6). Fig 5.2 is the PISMC loop."),
    3: ("5.1.1", "The same statement as Fig 5.2 (claim C6), for the LQR loop."),
    4: ("5.1.1", "\"Figure 5.4 shows the wheel deflection of both controllers for an active suspension system. The "
                 "result shows the purposed controller perform better than LQR controller\" (claim C1). Wheel deflection "
                 "is the section's measure of road handling, which PISMC is said to retain (claim C10)."),
    5: ("5.1.1", "\"Figure 5.5 illustrates clearly how the PISMC with disturbance observer technique can effectively "
                 "absorb the vehicle vibration in comparison to the LQR method. The body acceleration in the PISMC design "
                 "system performs better, which guarantee better ride comfort\" (claims C2 and C10)."),
    6: ("5.1.1", "\"Figure 5.6 shows the suspension travel of both controllers [...] the active suspension utilizing the "
                 "PISMC with disturbance observer technique performs better as compared to the others\" (claim C3)."),
    7: ("5.1.1", "\"Figure 5.7 shows that the proposed controller with disturbance observer is able to drive the state "
                 "trajectory of the system onto sliding surface and remain thereafter\" (claim C4): the sliding "
                 "variable sigma of (3.4) reaches the surface and stays in the boundary layer |sigma| ≤ delta of (3.17)."),
    8: ("5.1.1", "\"The control signal from the proposed controller shows in figure 5.8. It shows the PISMC with "
                 "disturbance observer is utilized to overcome external disturbance due to the road profile\"; from "
                 "Figs 5.4-5.8 the section concludes that PISMC \"improves the ride comfort while retaining road handling "
                 "characteristics, as compared to the LQR method\" (claim C10). Section 5.2 adds that the continuous "
                 "switching function and the boundary layer overcome chattering (claim C9)."),
    9: ("5.1.1", "\"Figure 5.9 and figure 5.10 show the wheel deflection between plant and observer for both controllers. "
                 "It shows the estimated wheel deflection follow the wheel deflection from plant\" (claim C5). Fig 5.9 is "
                 "the LQR loop."),
    10: ("5.1.1", "The same statement as Fig 5.9 (claim C5), for the PISMC loop."),
    11: ("5.1.1", "\"Figure 5.11 and figure 5.12 show the estimated body acceleration from the observer follow the body "
                  "acceleration from plant for the both controller\" (claim C5). Fig 5.11 is the LQR loop."),
    12: ("5.1.1", "The same statement as Fig 5.11 (claim C5), for the PISMC loop."),
    13: ("5.1.1", "\"Figure 5.13 and figure 5.14 shows the suspension travel between plant and the observer [...] It shows "
                  "the estimated suspension travel follow the suspension travel from plant\", whence \"the proposed "
                  "observer work properly which the estimated and actual output is equal\" (claim C5). Fig 5.13 is the "
                  "LQR loop."),
    14: ("5.1.1", "The same statement as Fig 5.13 (claim C5), for the PISMC loop."),
    15: ("5.1.2", "\"Road profile 1 (RP1) represents a disturbance 10cm bump height\" (eq. 2.26); on it \"the PISMC with "
                  "disturbance observer and the proposed observer is robustness to overcome and performance better than "
                  "LQR controller\" (claim C7). Figs 5.15-5.17 are RP1; Fig 5.15 is the body acceleration."),
    16: ("5.1.2", "Suspension travel on RP1, under the same statement as Fig 5.15 (claim C7)."),
    17: ("5.1.2", "Wheel deflection on RP1, under the same statement as Fig 5.15 (claim C7)."),
    18: ("5.1.2", "\"Road profile 2 (RP2) represent the double disturbance 10 cm bump height\"; Figs 5.18-5.20 show it "
                  "under the same statement as RP1 (claim C7). The text does not say when the second bump comes "
                  "(option `rp2_second_bump_delay`). Fig 5.18 is the body acceleration."),
    19: ("5.1.2", "Wheel deflection on RP2, under the same statement as Fig 5.18 (claim C7)."),
    20: ("5.1.2", "Suspension travel on RP2, under the same statement as Fig 5.18 (claim C7)."),
    21: ("5.1.3", "\"The reaching mode condition is satisfied if sliding gain, rho > 0 and not satisfied if rho < 0\": "
                  "Case 1 rho = 100000 (\"satisfying the reaching mode condition\"), Case 2 rho = -100000 (\"not "
                  "satisfying\"). \"Figure (5.21-5.26) illustrates the effects of varying the sliding gain on the body "
                  "acceleration, suspension travel and wheel deflection. From the result, it shows that the reaching mode "
                  "condition is satisfied for the positive sliding gain\" (claim C8). Fig 5.21 is the body acceleration "
                  "of Case 1."),
    22: ("5.1.3", "Body acceleration of Case 2 (rho = -100000, the reaching condition not satisfied; claim C8). The text "
                  "does not describe what the figure looks like."),
    23: ("5.1.3", "Suspension travel of Case 1 (rho = 100000; claim C8)."),
    24: ("5.1.3", "Suspension travel of Case 2 (rho = -100000; claim C8)."),
    25: ("5.1.3", "Wheel deflection of Case 1 (rho = 100000; claim C8)."),
    26: ("5.1.3", "Wheel deflection of Case 2 (rho = -100000; claim C8)."),
    "b1": ("5.1.1, 5.2", "No figure of the thesis splits the force. The law (3.17) is a linear term, a disturbance "
                         "(road feed-forward) term and a switching term bounded by rho/|CB|; the thesis credits PISMC "
                         "with disturbance observer with its advantage over LQR (Section 5.1.1, claims C1-C3, C10) and the "
                         "continuous switching function with the boundary layer with removing chattering (Section 5.2, "
                         "claim C9)."),
}

#: figure -> the claims of the ledger it feeds (Fig 5.1, the road, feeds every claim judged on it)
FIGURE_CLAIMS = {1: ("C1", "C2", "C3", "C4", "C5", "C6", "C9", "C10"), 2: ("C6",), 3: ("C6",), 4: ("C1", "C10"),
                 5: ("C2", "C10"), 6: ("C3",), 7: ("C4",), 8: ("C10", "C9"),
                 **{n: ("C5",) for n in range(9, 15)}, **{n: ("C7",) for n in range(15, 21)},
                 **{n: ("C8",) for n in range(21, 27)}, "b1": ("C9",)}

#: comparison figures: number -> (scenario, criterion)
_COMPARISON_FIGURES = {4: ("fig5_1", "wheel_deflection"), 5: ("fig5_1", "body_acceleration"),
                       6: ("fig5_1", "suspension_travel"), 15: ("RP1", "body_acceleration"),
                       16: ("RP1", "suspension_travel"), 17: ("RP1", "wheel_deflection"),
                       18: ("RP2", "body_acceleration"), 19: ("RP2", "wheel_deflection"),
                       20: ("RP2", "suspension_travel")}
#: plant-against-observer figures: number -> (controller, criterion)
_OBSERVER_FIGURES = {9: ("lqr", "wheel_deflection"), 10: ("pismc", "wheel_deflection"),
                     11: ("lqr", "body_acceleration"), 12: ("pismc", "body_acceleration"),
                     13: ("lqr", "suspension_travel"), 14: ("pismc", "suspension_travel")}
#: sliding-gain figures: number -> (scenario of :func:`run_scenarios`, criterion)
_RHO_FIGURES = {21: ("rho_positive", "body_acceleration"), 22: ("rho_negative", "body_acceleration"),
                23: ("rho_positive", "suspension_travel"), 24: ("rho_negative", "suspension_travel"),
                25: ("rho_positive", "wheel_deflection"), 26: ("rho_negative", "wheel_deflection")}
_ROAD_LABEL = {"fig5_1": "the Fig 5.1 road", "RP1": "road profile 1", "RP2": "road profile 2"}


def _feeds(ledger: dict, cids, short: bool = False) -> str:
    """'Feeds C1 (statement; where): **verdict**.' for each claim, from the ledger of this run
    (``short``: ids and verdicts only)."""
    if short:
        return "Feeds every claim judged on it: " + ", ".join(f"{cid} **{ledger[cid]['verdict']}**" for cid in cids) + "."
    parts = [f"{cid} ({ledger[cid]['claim']}; {ledger[cid]['where']}): **{ledger[cid]['verdict']}**" for cid in cids]
    return "Feeds " + "; ".join(parts) + "."


_GREEK = (("sigma", "σ"), ("rho", "ρ"), ("delta", "δ"), ("phi", "φ"))


def _greek(text: str) -> str:
    """sigma, rho, delta, phi as whole words -> Greek letters (``rp2_second_bump_delay`` is left alone)."""
    import re

    for word, letter in _GREEK:
        text = re.sub(rf"(?<![\w`]){word}(?![\w`])", letter, text)
    return text


def _pct_text(value, reference) -> str:
    """:func:`qcar_lib.report.signed_pct`: 3 significant figures, whole percent from 1000 %."""
    from .report import signed_pct

    return signed_pct(value, reference)


def _compare(metrics: dict, crit: str, subject: str, references=()) -> str:
    """:func:`qcar_lib.report.compare_criterion` (one wording for every notebook)."""
    from .report import compare_criterion

    return compare_criterion(metrics, crit, subject, references)


def _relation(p: dict, q: dict, subject: str = "pismc", ref: str = "lqr") -> str:
    """Whether ``subject``'s peak and RMS (``p``) are below, equal to or above ``ref``'s (``q``), as a clause."""
    def rel(a, b):
        return "below" if a < b else ("equal to" if a == b else "above")

    rp, rr = rel(p["peak"], q["peak"]), rel(p["rms"], q["rms"])
    subject, ref = label(subject), label(ref)
    if rp == rr:
        return f"{subject}'s peak and RMS are both {rp} {ref}'s"
    return f"{subject}'s peak is {rp} {ref}'s and its RMS {rr} {ref}'s"


def _comparison_run(sims: dict, scenario: str, crit: str) -> str:
    """Peak and RMS of ``crit`` for PISMC, LQR and passive on one road, the % changes and the relation."""
    from .report import DISPLAY

    d = sims[scenario]
    m = {c: d[c].metrics for c in CONTROLLERS if c in d}
    name = DISPLAY[crit][0]
    text = (f"On {_ROAD_LABEL[scenario]}, {name} — {_compare(m, crit, 'pismc', ('lqr', 'passive'))}; "
            f"{_compare(m, crit, 'lqr', ('passive',))}; {_compare(m, crit, 'passive')}. "
            f"{_relation(m['pismc'][crit], m['lqr'][crit])}")
    text += f", and {_relation(m['pismc'][crit], m['passive'][crit], ref='the passive car')}."
    return text


def _check_ledger(sims: dict, ledger: dict) -> None:
    """Raise ValueError if ``ledger`` was not judged from ``sims`` (C1-C3's measured peaks and RMS differ)."""
    for cid, crit in (("C1", "wheel_deflection"), ("C2", "body_acceleration"), ("C3", "suspension_travel")):
        v = ledger[cid]["values"]
        if "pismc_peak" not in v or "fig5_1" not in sims:
            continue
        for c in ("pismc", "lqr"):
            for s in ("peak", "rms"):
                got, want = float(sims["fig5_1"][c].metrics[crit][s]), float(v[f"{c.lower()}_{s}"])
                if not np.isclose(got, want, rtol=1e-12, atol=0.0):
                    raise ValueError(f"ledger does not belong to these runs: {cid}'s {c} {s} {crit} is {want!r} in "
                                     f"the ledger and {got!r} in sims['fig5_1']; expected a ledger judged from sims "
                                     f"(claims.judge_all(claim_inputs(design, sims, ...)))")


def _road_run(design, sims: dict) -> str:
    from .report import quantity

    r = sims["fig5_1"]["pismc"]
    w = np.asarray(r.w, float)
    top = float(np.max(np.abs(w)))
    if top == 0.0:
        return f"The road of this run (`fig51_road = {design.interp.fig51_road}`) is flat over the {r.t[-1]:.3g} s run."
    on = np.flatnonzero(np.abs(w) > 1e-9 * top)
    text = (f"The road of this run (`fig51_road = {design.interp.fig51_road}`) reaches {100 * top:.3g} cm; it is off "
            f"the ground from t = {r.t[on[0]]:.4g} s to t = {r.t[on[-1]]:.4g} s of the {r.t[-1]:.4g} s run")
    if on[-1] == w.size - 1:
        text += f" and still at {quantity('wheel_deflection', w[-1])} when the run ends"
    return text + "."


def _road_estimate_run(design, sims: dict, ledger: dict, c: str) -> str:
    from .report import quantity

    e = road_estimate_error(sims["fig5_1"][c])
    text = (f"In the {label(c)} loop the observer's road estimate is off by at most {quantity('road_error', e['peak'])} "
            f"(RMS {quantity('road_error', e['rms'])})")
    v = ledger["C6"]["values"]
    if "limit_m" in v:
        lim = v["limit_m"]
        text += (f", against C6's limit of {quantity('road_error', lim)} ({100 * claims_mod.FOLLOW_TOL:g} % of the bump "
                 f"height): {'within' if e['peak'] <= lim else 'outside'} it, at {100 * e['peak'] / lim:.3g} % of the limit")
    text += "."
    if c == "lqr" and "pismc" in sims["fig5_1"]:
        text += _same_error_remark(e["peak"], road_estimate_error(sims["fig5_1"]["pismc"])["peak"], "Fig 5.2")
    return text


def _same_error_remark(err: float, other: float, where: str) -> str:
    """' The same ... as in the other loop (where): ...' when the two peak errors agree to 1e-6, else ''.

    The estimation error of a linear observer that is given the applied force obeys
    e' = (A - L C) e + D w' whatever the controller, so the two loops' errors coincide.
    """
    if np.isclose(err, other, rtol=1e-6, atol=0.0):
        return (f" The same peak error as in the other loop ({where}), to six digits: the observer is given the "
                "force the plant gets, so its error does not depend on the controller.")
    return ""


def _sigma_run(design, sims: dict, ledger: dict) -> str:
    r = sims["fig5_1"]["pismc"]
    delta = float(design.pismc.delta)
    sig = np.abs(r.sigma)
    top = float(np.max(sig))
    text = (f"From rest (sigma(0) = 0, the figure) |sigma| reaches {top:.3g} against delta = {delta:g}: it "
            + ("stays in the boundary layer" if top <= delta else
               f"leaves the boundary layer (inside for {100 * float(np.mean(sig <= delta)):.3g} % of the run)")
            + f" and ends at |sigma| = {float(sig[-1]):.3g}.")
    reach = ledger["C4"]["values"].get("reaching")
    if reach:
        text += (f" Started off the surface at sigma(0) = {reach['sigma0']:g} ({SIGMA0_FACTOR:g} delta, C4's reaching "
                 f"test, not drawn), |sigma| ")
        text += (f"enters the layer at t = {reach['t_reach']:.3g} s" if reach["reached"] else
                 f"never enters the layer in the {r.t[-1]:.3g} s run")
        text += f" (the bump starts at t = {reach['deadline']:g} s)"
        if reach.get("t_reach_ideal") is not None:
            text += (f"; sigma' = -rho phi(sigma) alone would take {reach['t_reach_ideal']:.3g} s at "
                     f"rho = {design.pismc.rho:g}")
        text += "."
    return text


def _force_run(design, sims: dict, ledger: dict) -> str:
    p, q = sims["fig5_1"]["pismc"].metrics["control_force"], sims["fig5_1"]["lqr"].metrics["control_force"]
    d = force_decomposition(design, sims["fig5_1"]["pismc"])
    sw_rms, tot_rms = float(rms(d["switching"])), float(rms(d["total"]))
    text = (f"PISMC's force peaks at {p['peak']:.4g} N (RMS {p['rms']:.4g} N), LQR's at {q['peak']:.4g} N (RMS "
            f"{q['rms']:.4g} N): PISMC against LQR peak {_pct_text(p['peak'], q['peak'])}, RMS "
            f"{_pct_text(p['rms'], q['rms'])}. Its switching term -(CB)^-1 rho phi(sigma) peaks at "
            f"{float(peak(d['switching'])):.3g} N (at most rho/|CB| = {abs(design.pismc.rho / design.pismc.CB):.3g} N), "
            + (f"{100 * sw_rms / tot_rms:.3g} % of the force's RMS." if tot_rms else "and the force is zero."))
    th = ledger["C9"]["values"].get("thesis")
    if th:
        text += (f" At the thesis's rho = {th['rho']:g} a fraction {th['hf_fraction_layer']:.2g} of the force's energy "
                 f"lies above {claims_mod.CHATTER_F_CUT:g} Hz (C9's measure; with the sign function "
                 f"{th['hf_fraction_sign']:.2g}).")
    return text


def _observer_run(design, sims: dict, c: str, crit: str) -> str:
    from .report import DISPLAY, quantity

    r = sims["fig5_1"][c]
    true, est = r.criteria[crit], r.criteria_hat[crit]
    err, top = float(np.max(np.abs(est - true))), float(np.max(np.abs(true)))
    name = DISPLAY[crit][0]
    text = f"In the {label(c)} loop the observer's {name} differs from the plant's by at most {quantity(crit, err)}"
    if top > 0:
        rel = err / top
        text += (f", {100 * rel:.3g} % of the plant's peak of {quantity(crit, top)}, against C5's tolerance of "
                 f"{100 * claims_mod.FOLLOW_TOL:g} %: {'within' if rel <= claims_mod.FOLLOW_TOL else 'outside'} it")
    if c == "pismc" and "lqr" in sims["fig5_1"]:
        o = sims["fig5_1"]["lqr"]
        fig = next(k for k, v in _OBSERVER_FIGURES.items() if v == ("lqr", crit))
        text += "." + _same_error_remark(err, float(np.max(np.abs(o.criteria_hat[crit] - o.criteria[crit]))),
                                         f"Fig 5.{fig}")
    else:
        text += "."
    measured = crit in measured_criteria(design.observer)
    text += (f" The sensors (`sensors = {design.interp.sensors}`) "
             + ("measure it directly, so this is the output estimate of a measured signal."
                if measured else "do not measure it: the observer infers it."))
    return text


def _rho_run(design, sims: dict, ledger: dict, n: int) -> str:
    from .report import DISPLAY
    from .simulate import DIVERGENCE_BOUND

    case, crit = _RHO_FIGURES[n]
    rho = RHO_CASES[case]
    if case not in sims:
        return f"This run has no rho = {rho:g} case (run_scenarios(include_rho=False)): nothing is drawn."
    r = sims[case]["pismc"]
    label = f"PISMC rho = {rho:g}"
    m = {label: r.metrics, "the passive car": sims["fig5_1"]["passive"].metrics,
         f"PISMC at rho = {design.pismc.rho:g}": sims["fig5_1"]["pismc"].metrics}
    text = (f"From rest on the Fig 5.1 road, {DISPLAY[crit][0]} — "
            f"{_compare(m, crit, label, tuple(k for k in m if k != label))}.")
    if r.truncated:
        text += (f" The run diverged at t = {r.t_diverged:.4g} s (a state non-finite or beyond {DIVERGENCE_BOUND:g} m); "
                 "its numbers are over the run up to then.")
    if crit == "body_acceleration":
        sig = np.abs(r.sigma[np.isfinite(r.sigma)])
        delta = float(design.pismc.delta)
        text += f" Here |sigma| reaches {float(np.max(sig)):.3g} (delta = {delta:g})"
        if rho < 0 and not r.truncated:
            xb = r.x[:, 2]
            text += (f" and the body ends at x_b = {100 * float(xb[-1]):.3g} cm (largest |x_b| "
                     f"{100 * float(np.max(np.abs(xb))):.3g} cm): the states stay within the {DIVERGENCE_BOUND:g} m "
                     f"bound, the switching force saturated at rho/|CB| = {abs(rho / design.pismc.CB):.4g} N pushing "
                     "the car off the surface to a new rest position")
        text += "."
        v = ledger["C8"]["values"]
        if "positive" in v and "negative" in v:
            rp, rn = v["positive"], v["negative"]
            text += (f" From off the surface (sigma(0) = {SIGMA0_FACTOR:g} delta, C8's test, not drawn): rho > 0 breaks "
                     f"sigma sigma' < 0 in {rp['violations']} of its {rp['outside']} samples outside the layer"
                     + (" and diverges" if rp["diverged"] else "")
                     + f"; rho < 0 in {rn['violations']} of {rn['outside']}" + (" and diverges" if rn["diverged"] else "")
                     + ".")
    return text


def figure_notes(design, sims: dict, ledger: dict) -> dict:
    """What the thesis says each Chapter 5 figure shows, and what this run shows, as markdown.

    Parameters
    ----------
    design : qcar_lib.design.Design
        The design the runs used (:func:`qcar_lib.design.make_design`).
    sims : dict
        :func:`run_scenarios` of ``design``: scenario -> controller -> SimResult (SI).
    ledger : dict
        :func:`qcar_lib.claims.judge_all` of :func:`claim_inputs` of the same runs.

    Returns
    -------
    dict
        figure (1..26, and ``"b1"`` for the force decomposition) -> ``{"thesis": str, "run": str}``.
        ``thesis`` is the fixed reference text of :data:`THESIS_STATEMENTS` with its section;
        ``run`` is computed from ``sims`` (peak, RMS, % against passive and LQR, in SI or
        cm/mm) and ends with the verdicts of the claims it feeds (:data:`FIGURE_CLAIMS`).

    Raises
    ------
    ValueError
        If ``ledger`` was not judged from ``sims`` (C1-C3's measured values differ).
    """
    missing = [cid for cid in claims_mod.CLAIMS if cid not in ledger]
    if missing:
        raise ValueError(f"ledger must judge every claim; missing {missing}")
    _check_ledger(sims, ledger)
    runs = {1: _road_run(design, sims), 2: _road_estimate_run(design, sims, ledger, "pismc"),
            3: _road_estimate_run(design, sims, ledger, "lqr"), 7: _sigma_run(design, sims, ledger),
            8: _force_run(design, sims, ledger)}
    runs.update({n: _comparison_run(sims, sc, crit) for n, (sc, crit) in _COMPARISON_FIGURES.items()})
    for n in range(15, 21):
        sc, crit = _COMPARISON_FIGURES[n]
        p, q = sims[sc]["pismc"].metrics[crit], sims[sc]["lqr"].metrics[crit]
        v = ledger["C7"]["values"]
        k = int(p["peak"] < q["peak"]) + int(p["rms"] < q["rms"])
        runs[n] += (f" This figure holds 2 of C7's comparisons (peak and RMS); PISMC is below LQR in {k} of them"
                    + (f" ({v['passed']} of {v['total']} over RP1 and RP2)." if "passed" in v else "."))
    runs.update({n: _observer_run(design, sims, c, crit) for n, (c, crit) in _OBSERVER_FIGURES.items()})
    runs.update({n: _rho_run(design, sims, ledger, n) for n in _RHO_FIGURES})
    runs["b1"] = decomposition_sentence(decomposition_summary(design, sims))
    out = {}
    for n in list(FIGURES) + ["b1"]:
        sec, statement = THESIS_STATEMENTS[n]
        head = "Beyond the thesis" if n == "b1" else f"The thesis (Section {sec}, Fig 5.{n})"
        out[n] = {"thesis": _greek(f"> **{head}.** {statement}"),
                  "run": _greek(f"**This run.** {runs[n]} {_feeds(ledger, FIGURE_CLAIMS[n], short=n == 1)}")}
    return out
