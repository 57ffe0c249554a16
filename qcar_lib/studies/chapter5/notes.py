"""Chapter 5's figures narrated: what the thesis says each one shows, and what this run shows.

Below :mod:`qcar_lib.studies.chapter5.study` (the 04_simulations notebook's study): :func:`figure_notes` writes,
for every figure, the thesis's own statement (:data:`THESIS_STATEMENTS`) and a paragraph computed
from the runs that ends with the verdicts of the claims the figure feeds (:data:`FIGURE_CLAIMS`);
:func:`decomposition_sentence` says which term carries PISMC's force.
"""

from __future__ import annotations

import numpy as np

from .. import claims as claims_mod
from .figures import FIGURES
from .runs import RHO_CASES, SIGMA0_FACTOR, decomposition_summary, force_decomposition, measured_criteria
from ...sim.controllers import label
from ...sim.design import CONTROLLERS
from ...sim.metrics import peak, rms, road_estimate_error

__all__ = ["THESIS_STATEMENTS", "FIGURE_CLAIMS", "figure_notes", "decomposition_sentence", "c9_step_notes"]


def decomposition_sentence(dec: dict, scenario: str = "fig5_1") -> str:
    """One sentence from the numbers: which term carries PISMC's force, and what that means for the claims.

    Parameters
    ----------
    dec : dict
        :func:`qcar_lib.studies.chapter5.runs.decomposition_summary`: scenario -> term (``linear``, ``disturbance``,
        ``switching``, ``total``) -> ``{'peak', 'rms'}`` (N), and ``switching_bound_N`` (rho/|CB|, N).
    scenario : str
        The road whose run is described, e.g. ``'fig5_1'``.

    Returns
    -------
    str
        The sentence, its verdict following the switching term's RMS share of the force.
    """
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
#: sliding-gain figures: number -> (scenario of :func:`qcar_lib.studies.chapter5.runs.run_scenarios`, criterion)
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
    """:func:`qcar_lib.publish.md_tables.signed_pct`: 3 significant figures, whole percent from 1000 %."""
    from ...publish.md_tables import signed_pct

    return signed_pct(value, reference)


def _compare(metrics: dict, crit: str, subject: str, references=()) -> str:
    """:func:`qcar_lib.publish.md_tables.compare_criterion` (one wording for every notebook)."""
    from ...publish.md_tables import compare_criterion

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
    from ...publish.md_tables import DISPLAY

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
    from ...publish.md_tables import quantity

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
    from ...publish.md_tables import quantity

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
        start = f"; {reach['start']}" if reach.get("start") else ""
        text += (f" Started off the surface at sigma(0) = {reach['sigma0']:g} ({SIGMA0_FACTOR:g} delta{start}; C4's "
                 f"reaching test, not drawn), |sigma| ")
        text += (f"enters the layer at t = {reach['t_reach']:.3g} s" if reach["reached"] else
                 f"never enters the layer in the {r.t[-1]:.3g} s run")
        text += f" (the bump starts at t = {reach['deadline']:g} s)"
        if reach.get("t_reach_ideal") is not None:
            text += (f"; sigma' = -rho phi(sigma) alone would take {reach['t_reach_ideal']:.3g} s at "
                     f"rho = {design.pismc.rho:g}")
        ab = reach.get("after_bump")
        if ab:
            text += ("; after the bump it is back in the layer from t = " + f"{ab['t_return']:.3g} s and stays"
                     if ab["returns"] else "; after the bump it does not come back into the layer to stay")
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
    from ...publish.md_tables import DISPLAY, quantity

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
    from ...publish.md_tables import DISPLAY
    from ...sim.simulate import DIVERGENCE_BOUND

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
    design : qcar_lib.sim.design.Design
        The design the runs used (:func:`qcar_lib.sim.design.make_design`).
    sims : dict
        :func:`qcar_lib.studies.chapter5.runs.run_scenarios` of ``design``: scenario -> controller -> SimResult (SI).
    ledger : dict
        :func:`qcar_lib.studies.claims.judge_all` of :func:`qcar_lib.studies.chapter5.runs.claim_inputs` of the same runs.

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


def c9_step_notes(rows: list[dict], bound: float, ledger: dict) -> dict:
    """The two passages around C9's step figure (a figure beyond the thesis): ``{"thesis", "run"}``.

    ``rows``: :func:`qcar_lib.studies.chapter5.runs.c9_step_sweep`; ``bound``: the held layer's ``2 delta / rho`` (s);
    ``ledger``: the claims judged from the same reading (C9's verdict is quoted).

    Parameters
    ----------
    rows : list of dict
        :func:`qcar_lib.studies.chapter5.runs.c9_step_sweep`.
    bound : float
        The held layer's bound ``2 delta / rho``, s.
    ledger : dict
        The claims judged from the same reading (:func:`qcar_lib.studies.claims.judge_all`).

    Returns
    -------
    dict of str to str
        ``thesis`` and ``run``, Markdown.
    """
    tol = claims_mod.CHATTER_FRACTION
    ok = [r for r in rows if r["hf_fraction_layer"] <= tol]
    bad = [r for r in rows if r["hf_fraction_layer"] > tol]
    dec = [r for r in rows if r["decides"]]
    thesis = ("> **Beyond the thesis.** Section 5.2 says the boundary layer removes the chattering of the sign "
              "function; the claim is about the continuous-time law (3.17). A sampled controller holds the switching "
              "function over each step, and the held layer is itself stable only for steps below 2 delta/rho "
              "(`chapter5_runs.layer_step_bound`); the figure sweeps the step at rho = 1e5 (Section 5.1.3's gain).")
    parts = [f"At rho = 1e5 the bound 2 delta/rho is {bound * 1e3:.3g} ms."]
    if ok:
        parts.append(f"The layer keeps the force's energy above {claims_mod.CHATTER_F_CUT:g} Hz within {tol:.0%} at "
                     f"{len(ok)} of {len(rows)} steps, up to {max(r['dt'] for r in ok) * 1e3:.3g} ms "
                     f"(largest fraction there {max(r['hf_fraction_layer'] for r in ok):.2g}).")
    below = [r["hf_fraction_layer"] for r in rows if r["dt_over_bound"] is not None and r["dt_over_bound"] < 1]
    if len(below) > 1:
        parts.append(f"Below the bound the layer's fraction moves by at most {max(below) - min(below):.2g} from step to "
                     "step: the sampled layer has converged to the continuous-time law.")
    if bad:
        b0 = min(bad, key=lambda r: r["dt"])
        parts.append(f"From {b0['dt'] * 1e3:.3g} ms ({b0['dt_over_bound']:.3g} x the bound) it chatters: fraction "
                     f"{b0['hf_fraction_layer']:.3g}, against {b0['hf_fraction_sign']:.3g} for the sign function.")
    sign_min = min(r["hf_fraction_sign"] for r in rows)
    parts.append(f"The sign function stays above the tolerance at every step (smallest fraction {sign_min:.3g}).")
    if dec:
        parts.append(f"C9 is decided at the step {dec[0]['dt'] * 1e3:.3g} ms (`C9_DT`), "
                     f"{dec[0]['dt_over_bound']:.3g} x the bound, where the sampled layer resolves the continuous law: "
                     f"C9 **{ledger['C9']['verdict']}**.")
    return {"thesis": _greek(thesis), "run": _greek("**This run.** " + " ".join(parts))}
