"""The claims ledger: each thesis claim (C1-C10), the rule that decides it, and its verdict.

Verdicts are computed from numbers at run time, never typed in. Every rule
is a pure function of a small dict of measured values, so tests can feed it
fabricated numbers that satisfy or break it; :mod:`qcar_lib.studies.chapter5.runs` builds
that dict from real simulations (``claim_inputs``) and :mod:`qcar_lib.studies.chapter5.controls`,
for every claim, a negative and a positive control: simulations judged by the same rule.

Verdicts: ``reproduced``, ``partly reproduced``, ``not reproduced``, ``not testable``.
A claim whose runs cannot decide it (a missing run, a horizon that ends before
the event, a comparison whose two sides cannot differ) is ``not testable``,
with the reason in ``note``; it never falls back to a default verdict.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["VERDICTS", "CLAIMS", "PERFORMANCE_CLAIMS", "judge_all", "compare_controllers", "ledger_markdown",
           "RULES", "Rule", "FOLLOW_TOL", "RETAIN_TOL", "CHATTER_FRACTION", "CHATTER_F_CUT", "TOLERANCES", "margins",
           "margin_text"]

VERDICTS = ("reproduced", "partly reproduced", "not reproduced", "not testable")

#: id -> (statement, where in the thesis)
CLAIMS = {
    "C1": ("PISMC gives smaller wheel deflection than LQR", "5.1.1, fig 5.4"),
    "C2": ("PISMC gives smaller body acceleration than LQR (better ride comfort)", "5.1.1, fig 5.5"),
    "C3": ("PISMC gives smaller suspension travel than LQR", "5.1.1, fig 5.6"),
    "C4": ("PISMC drives the state onto the sliding surface and keeps it there", "fig 5.7"),
    "C5": ("the observer's estimates of wheel deflection, body acceleration and suspension travel "
           "follow the plant, for both controllers", "figs 5.9-5.14"),
    "C6": ("the road profile is estimated in good agreement with the real one", "figs 5.2-5.3, ch 6"),
    "C7": ("on RP1 and RP2 PISMC again beats LQR", "5.1.2, figs 5.15-5.20"),
    "C8": ("rho > 0 satisfies the reaching condition; rho < 0 does not", "5.1.3, figs 5.21-5.26"),
    "C9": ("the boundary layer removes chattering", "5.2"),
    "C10": ("PISMC improves ride comfort while retaining road handling, compared to LQR", "5.1.1, 6.1"),
}

#: claims that compare the controllers' performance (shown with their change against passive)
PERFORMANCE_CLAIMS = ("C1", "C2", "C3", "C7", "C10")

#: tolerance of "follows" (C5) and "good agreement" (C6): 5 % of the true peak / of the bump
FOLLOW_TOL = 0.05
#: "retaining road handling" (C10): PISMC's wheel deflection at most 5 % above LQR's
RETAIN_TOL = 0.05
#: "no chattering" (C9): at most 1 % of the force's energy above CHATTER_F_CUT (Hz), 3x the wheel-hop mode
CHATTER_FRACTION = 0.01
CHATTER_F_CUT = 30.0

#: claim -> (keyword of :func:`judge_all` that sets its tolerance, the default, the measured statistic)
#: -- choices, not readings of the text: each gets its margin (:func:`margins`)
TOLERANCES = {
    "C5": ("follow_tol", FOLLOW_TOL, "max |estimate - plant| / plant peak, per controller and criterion"),
    "C6": ("follow_tol", FOLLOW_TOL, "peak |w_hat - w| / bump height, per controller"),
    "C9": ("chatter_fraction", CHATTER_FRACTION, "energy fraction of the force above CHATTER_F_CUT, "
                                                 "boundary layer and sign function"),
    "C10": ("retain_tol", RETAIN_TOL, "PISMC's wheel-deflection peak and RMS over LQR's, minus 1"),
}

_CRITERION_CLAIMS = (("C1", "wheel_deflection"), ("C2", "body_acceleration"), ("C3", "suspension_travel"))


def _count_verdict(passed: int, total: int) -> str:
    if total == 0:
        return "not testable"
    if passed == total:
        return "reproduced"
    return "partly reproduced" if passed > 0 else "not reproduced"


def _pct(value, reference):
    return float("nan") if not reference else 100.0 * (value - reference) / abs(reference)


def compare_controllers(metrics: dict, criterion: str) -> dict:
    """PISMC against LQR (and both against passive, in %) on one criterion of one scenario.

    ``peak``/``rms`` are True where PISMC's value is smaller than LQR's; with a
    ``passive`` entry, ``pismc_peak_vs_passive_pct`` etc. give each controller's
    change against the passive car (negative: better than passive).

    Parameters
    ----------
    metrics : dict
        controller name (``'pismc'``, ``'lqr'``, optional ``'passive'``) -> criterion ->
        ``{'peak', 'rms'}`` (SI: m/s^2 or m).
    criterion : str
        One of :data:`qcar_lib.model.quarter_car.CRITERIA`.

    Returns
    -------
    dict
        The four values, ``peak`` and ``rms`` (bool: PISMC smaller) and, with a passive
        entry, the changes against it (%) and ``both_worse_than_passive``.

    Examples
    --------
    >>> m = {"pismc": {"body_acceleration": {"peak": 2.0, "rms": 0.5}},
    ...      "lqr": {"body_acceleration": {"peak": 3.0, "rms": 0.4}},
    ...      "passive": {"body_acceleration": {"peak": 4.0, "rms": 0.5}}}
    >>> c = compare_controllers(m, "body_acceleration")
    >>> c["peak"], c["rms"], c["pismc_peak_vs_passive_pct"], c["lqr_peak_vs_passive_pct"]
    (True, False, -50.0, -25.0)
    """
    p, q = metrics["pismc"][criterion], metrics["lqr"][criterion]
    out = {"pismc_peak": p["peak"], "lqr_peak": q["peak"], "pismc_rms": p["rms"], "lqr_rms": q["rms"],
           "peak": p["peak"] < q["peak"], "rms": p["rms"] < q["rms"]}
    if "passive" in metrics:
        b = metrics["passive"][criterion]
        for name, v in (("pismc", p), ("lqr", q)):
            for s in ("peak", "rms"):
                out[f"{name}_{s}_vs_passive_pct"] = _pct(v[s], b[s])
        out["both_worse_than_passive"] = all(out[f"{n}_{s}_vs_passive_pct"] > 0
                                             for n in ("pismc", "lqr") for s in ("peak", "rms"))
    return out


def _passive_note(comps: list[dict]) -> str:
    """'PISMC -14 % / LQR +16 % (peak) vs passive' over one or more comparisons (worst PISMC, worst LQR)."""
    if not comps or "pismc_peak_vs_passive_pct" not in comps[0]:
        return ""
    parts = []
    for s in ("peak", "rms"):
        pv = max(c[f"pismc_{s}_vs_passive_pct"] for c in comps)
        lv = max(c[f"lqr_{s}_vs_passive_pct"] for c in comps)
        parts.append(f"{s}: PISMC {pv:+.1f} %, LQR {lv:+.1f} %")
    worse = [c for c in comps if c.get("both_worse_than_passive")]
    tail = f"; both worse than passive on {len(worse)} of {len(comps)}" if worse else ""
    lead = "vs passive" if len(comps) == 1 else "vs passive (largest over the comparisons)"
    return f"{lead}: " + "; ".join(parts) + tail


def _horizon_gap(m: dict, scenarios) -> str:
    """Why the runs cannot decide a claim on ``scenarios`` (the run ends before the road's last edge), or ''."""
    h = m.get("horizon")
    if not h:
        return ""
    gaps = [f"{sc}'s last road event ends at {h['last_edge'][sc]:g} s, after t_end = {h['t_end']:g} s"
            for sc in scenarios if h["last_edge"].get(sc, 0.0) > h["t_end"] + 1e-12]
    return "; ".join(gaps)


def _missing(m: dict, key: str) -> bool:
    v = m.get(key)
    return v is None or (isinstance(v, dict) and v.get("not_run"))


# --------------------------------------------------------------------------------------------
# One rule per claim. Each ``_rule_cN(m, tol)`` judges its claim from inputs known to be there
# and inside the horizon and returns ``(verdict, values, note)`` (and, for C6, a suffix of the
# rule's text); :func:`_judge_claim` writes once what every claim shares: a missing run or a
# horizon that ends before the road's last event makes the claim ``not testable``.
# --------------------------------------------------------------------------------------------

def _criterion_rule(m: dict, criterion: str) -> tuple:
    """C1-C3: PISMC's peak and RMS of one criterion against LQR's on the fig5_1 road."""
    c = compare_controllers(m["metrics"]["fig5_1"], criterion)
    return _count_verdict(int(c["peak"]) + int(c["rms"]), 2), c, _passive_note([c])


def _rule_c1(m: dict, tol: dict) -> tuple:
    """C1: wheel deflection."""
    return _criterion_rule(m, "wheel_deflection")


def _rule_c2(m: dict, tol: dict) -> tuple:
    """C2: body acceleration."""
    return _criterion_rule(m, "body_acceleration")


def _rule_c3(m: dict, tol: dict) -> tuple:
    """C3: suspension travel."""
    return _criterion_rule(m, "suspension_travel")


def _rule_c4(m: dict, tol: dict) -> tuple:
    """C4: reaching (from off the surface, before the deadline) and staying (from sigma(0) = 0)."""
    s, r = m["sigma"], m["reaching"]
    reached = bool(r["reached"]) and r["t_reach"] is not None and r["t_reach"] <= r["deadline"]
    stays = s["max_abs"] <= s["delta"]
    ideal = r.get("t_reach_ideal")
    note = (f"reaching {'in %.3g s' % r['t_reach'] if r['t_reach'] is not None else 'never'} from sigma0 = "
            f"{r['sigma0']:g}" + (f" (the reaching law alone: {ideal:.3g} s)" if ideal is not None else "")
            + f" (deadline {r['deadline']:g} s); max |sigma| = {s['max_abs']:.3g} against delta = {s['delta']:g}")
    ab = r.get("after_bump")
    if ab:
        note += ("; after the bump sigma " + (f"is back in the layer from {ab['t_return']:.3g} s and stays"
                                              if ab["returns"] else "does not return to the layer and stay"))
    return (_count_verdict(int(reached) + int(stays), 2),
            {"reaching": r, "staying": s, "reaches": reached, "stays": stays}, note)


def _rule_c5(m: dict, tol: dict) -> tuple:
    """C5: every estimate within ``follow_tol`` of the plant's peak; measured and unmeasured criteria apart."""
    est, follow_tol = m["estimates"], tol["follow_tol"]
    measured = set(m.get("measured", ()))
    checks = {f"{c}/{k}": v <= follow_tol for c, d in est.items() for k, v in d.items()}
    groups = {g: {f"{c}/{k}": v for c, d in est.items() for k, v in d.items() if (k in measured) == (g == "measured")}
              for g in ("measured", "unmeasured")}
    gv = {g: _count_verdict(sum(v <= follow_tol for v in d.values()), len(d)) for g, d in groups.items()}
    note = f"measured ({', '.join(sorted(measured)) or 'none'}): {gv['measured']}; unmeasured: {gv['unmeasured']}"
    return (_count_verdict(sum(checks.values()), len(checks)),
            {"relative_errors": est, "passes": checks, "measured": groups["measured"],
             "unmeasured": groups["unmeasured"], "verdict_measured": gv["measured"],
             "verdict_unmeasured": gv["unmeasured"]}, note)


def _rule_c6(m: dict, tol: dict) -> tuple:
    """C6: each controller's peak road error within ``follow_tol`` of the bump height."""
    road = m["road"]
    limit = tol["follow_tol"] * m["bump_height"]
    rc = {c: e <= limit for c, e in road.items()}
    return (_count_verdict(sum(rc.values()), len(rc)), {"peak_road_error_m": road, "limit_m": limit, "passes": rc},
            "largest error " + f"{max(road.values()):.3g} m against {limit:.3g} m", f" ({limit:.4g} m)")


def _rule_c7(m: dict, tol: dict) -> tuple:
    """C7: the twelve comparisons (peak and RMS of three criteria) on RP1 and RP2."""
    tot, passed, vals = 0, 0, {}
    for sc in ("RP1", "RP2"):
        for crit in ("body_acceleration", "suspension_travel", "wheel_deflection"):
            c = compare_controllers(m["metrics"][sc], crit)
            vals[f"{sc}/{crit}"] = c
            passed += int(c["peak"]) + int(c["rms"])
            tot += 2
    return (_count_verdict(passed, tot), {"comparisons": vals, "passed": passed, "total": tot},
            f"{passed} of {tot} comparisons; " + _passive_note(list(vals.values())))


def _rule_c8(m: dict, tol: dict) -> tuple:
    """C8: rho > 0 keeps the reaching condition (and does not diverge), rho < 0 breaks it."""
    rp, rn = m["rho"]["positive"], m["rho"]["negative"]
    if rp["outside"] == 0:
        return ("not testable", m["rho"], "the rho > 0 run never leaves the boundary layer: the reaching condition "
                                          "is not exercised")
    pos_ok = rp["violations"] == 0 and not rp["diverged"]
    neg_fails = rn["violations"] > 0 or rn["diverged"]
    return (_count_verdict(int(pos_ok) + int(neg_fails), 2), m["rho"],
            f"rho > 0: {rp['violations']} violations in {rp['outside']} samples outside the layer; "
            f"rho < 0: {rn['violations']} violations" + (", diverged" if rn["diverged"] else ""))


def _rule_c9(m: dict, tol: dict) -> tuple:
    """C9: the boundary layer's high-frequency energy against the sign function's, at the decided rho."""
    chatter_fraction = tol["chatter_fraction"]
    ch = m["chattering"]

    def case(c):
        if c["hf_fraction_sign"] <= chatter_fraction:
            return "not testable"
        return "reproduced" if c["hf_fraction_layer"] <= chatter_fraction else "not reproduced"

    th, de = ch.get("thesis"), ch["decided"]
    v_th = case(th) if th else "not testable"
    v_de = case(de)
    note = (f"decided at rho = {de['rho']:g}: energy above {CHATTER_F_CUT:g} Hz {de['hf_fraction_layer']:.2g} "
            f"with the layer, {de['hf_fraction_sign']:.2g} with the sign function")
    if ch.get("dt") is not None and de.get("dt_layer_bound"):
        note += (f", on the fixed step {ch['dt']:g} s ({'below' if ch['dt'] < de['dt_layer_bound'] else 'not below'}"
                 f" the held layer's bound 2 delta/rho = {de['dt_layer_bound']:.2g} s)")
    if th:
        note += (f"; {'not testable at the thesis' + chr(39) + 's values' if v_th == 'not testable' else v_th} "
                 f"(rho = {th['rho']:g}: the switching term is bounded by rho/|CB| = "
                 f"{ch.get('switching_bound', float('nan')):.3g} N, sign function "
                 f"{th['hf_fraction_sign']:.2g}, layer {th['hf_fraction_layer']:.2g})")
    return v_de, {**ch, "verdict_thesis_rho": v_th, "verdict_decided_rho": v_de}, note


def _rule_c10(m: dict, tol: dict) -> tuple:
    """C10: ride improved (body acceleration below LQR's) and handling retained (within ``retain_tol``)."""
    retain_tol = tol["retain_tol"]
    ride = compare_controllers(m["metrics"]["fig5_1"], "body_acceleration")
    hand = compare_controllers(m["metrics"]["fig5_1"], "wheel_deflection")
    retains = (hand["pismc_peak"] <= (1 + retain_tol) * hand["lqr_peak"]
               and hand["pismc_rms"] <= (1 + retain_tol) * hand["lqr_rms"])
    improves = ride["peak"] and ride["rms"]
    return (_count_verdict(int(improves) + int(retains), 2),
            {"ride": ride, "handling": hand, "improves_ride": improves, "retains_handling": retains},
            "ride " + _passive_note([ride]) + "; handling " + _passive_note([hand]))


def _no_scenarios(*scenarios):
    """The ``missing`` check of a rule on the controllers' metrics of ``scenarios``."""
    def missing(m):
        met = m.get("metrics") or {}
        return "" if all(sc in met for sc in scenarios) else f"no {'/'.join(scenarios)} run"
    return missing


def _no_estimates(m):
    return "no observed run" if _missing(m, "estimates") or not any(m["estimates"].values()) else ""


def _no_road(m):
    return "no observed run" if _missing(m, "road") or not m["road"] else ""


def _no_sigma(m):
    if m.get("sigma") is None or _missing(m, "reaching"):
        return "no " + ("sigma" if m.get("sigma") is None else "off-surface") + " run"
    return ""


def _no_rho(m):
    return "no rho run" if _missing(m, "rho") or any(_missing(m["rho"], k) for k in ("positive", "negative")) else ""


def _no_chattering(m):
    return "no chattering run" if _missing(m, "chattering") or "decided" not in m["chattering"] else ""


def _criterion_text(criterion):
    return lambda tol: (f"PISMC's peak and RMS {criterion.replace('_', ' ')} both below LQR's on the fig5_1 road "
                        "(observer in the loop)")


@dataclass(frozen=True)
class Rule:
    """How one claim is decided: its rule function and what :func:`_judge_claim` checks before calling it.

    Attributes
    ----------
    judge : callable
        ``judge(m, tol) -> (verdict, values, note)`` or ``(verdict, values, note, text_suffix)``: the
        rule on inputs that are present and inside the horizon (``tol``: the tolerances by keyword).
    text : callable
        ``text(tol) -> str``: the rule as a sentence, with its tolerance.
    missing : callable
        ``missing(m) -> str``: why a run the rule needs is absent ('' when all are there).
    scenarios : tuple of str
        The roads whose last event the run's horizon must cover (``()``: no horizon check).
    horizon_first : bool
        Check the horizon before the missing runs (the reason a claim gives when both apply).
    untestable_values : callable
        ``untestable_values(m) -> dict``: the ``values`` of the claim when it is not testable.
    """

    judge: Callable[[dict, dict], tuple]
    text: Callable[[dict], str]
    missing: Callable[[dict], str]
    scenarios: tuple = ()
    horizon_first: bool = False
    untestable_values: Callable[[dict], dict] = lambda m: {}


#: claim id -> its :class:`Rule`, one rule function per claim
RULES = {
    "C1": Rule(_rule_c1, _criterion_text("wheel_deflection"), _no_scenarios("fig5_1"), ("fig5_1",)),
    "C2": Rule(_rule_c2, _criterion_text("body_acceleration"), _no_scenarios("fig5_1"), ("fig5_1",)),
    "C3": Rule(_rule_c3, _criterion_text("suspension_travel"), _no_scenarios("fig5_1"), ("fig5_1",)),
    "C4": Rule(_rule_c4, lambda tol: (
        "reaching: started off the surface (sigma(0) = sigma0 > delta), |sigma| enters the boundary layer "
        "before the bump starts; staying: from sigma(0) = 0, |sigma| <= delta for the whole run"),
        _no_sigma, ("fig5_1",), untestable_values=lambda m: {"sigma": m.get("sigma"), "reaching": m.get("reaching")}),
    "C5": Rule(_rule_c5, lambda tol: (
        f"for each controller and criterion, max |estimate - plant| <= {_pc(tol['follow_tol'])} of the plant's "
        "peak (criteria the sensors measure directly reported apart from the unmeasured ones)"),
        _no_estimates, ("fig5_1",), horizon_first=True),
    "C6": Rule(_rule_c6, lambda tol: f"peak |w_hat - w| <= {_pc(tol['follow_tol'])} of the bump height for each "
                                     "controller", _no_road, ("fig5_1",), horizon_first=True),
    "C7": Rule(_rule_c7, lambda tol: "on RP1 and RP2, PISMC's peak and RMS of all three criteria below LQR's "
                                     "(12 comparisons)", _no_scenarios("RP1", "RP2"), ("RP1", "RP2")),
    "C8": Rule(_rule_c8, lambda tol: (
        "from an off-surface start: rho = +1e5 gives sigma sigma' < 0 wherever |sigma| > delta (Theorem 2) "
        "and no divergence; rho = -1e5 violates it or diverges; the rho > 0 run must leave the layer "
        "at least once"), _no_rho),
    "C9": Rule(_rule_c9, lambda tol: (
        f"with the boundary layer at most {_pc(tol['chatter_fraction'])} of PISMC's force energy above "
        f"{CHATTER_F_CUT:g} Hz (3x the wheel-hop mode) on the fig5_1 road, where the sign function "
        "(delta -> 0, same rho, same fixed step) exceeds it; testable only at a rho where the sign "
        "function chatters"), _no_chattering, ("fig5_1",), horizon_first=True),
    "C10": Rule(_rule_c10, lambda tol: (
        f"body acceleration peak and RMS below LQR's, and wheel deflection peak and RMS within "
        f"{_pc(tol['retain_tol'])} of LQR's, on the fig5_1 road"), _no_scenarios("fig5_1"), ("fig5_1",)),
}


def _judge_claim(cid: str, m: dict, tol: dict, rules: dict | None = None) -> dict:
    """One claim's ledger entry: ``not testable`` on a missing run or a horizon gap, else its rule's verdict.

    The one place of the shape every claim shares. ``rules`` (default :data:`RULES`) lets a
    test hand in a registry of its own.
    """
    rule = (RULES if rules is None else rules)[cid]
    text = rule.text(tol)
    checks = (lambda: _horizon_gap(m, rule.scenarios), lambda: rule.missing(m))
    for check in (checks if rule.horizon_first else checks[::-1]):
        reason = check()
        if reason:
            return _entry(cid, "not testable", text, rule.untestable_values(m) or {}, reason)
    verdict, values, note, *suffix = rule.judge(m, tol)
    return _entry(cid, verdict, text + "".join(suffix), values, note)


def _entry(cid: str, verdict: str, rule: str, values: dict, note: str) -> dict:
    assert verdict in VERDICTS, verdict
    return {"claim": CLAIMS[cid][0], "where": CLAIMS[cid][1], "rule": rule, "values": values,
            "verdict": verdict, "note": note}


def judge_all(m: dict, follow_tol: float = FOLLOW_TOL, retain_tol: float = RETAIN_TOL,
              chatter_fraction: float = CHATTER_FRACTION, with_margins: bool = True) -> dict:
    """Verdicts for C1-C10 from measured values.

    Parameters
    ----------
    m : dict
        ``metrics``: scenario -> controller -> criterion -> {'peak','rms'} (SI), with
        scenarios ``fig5_1``, ``RP1``, ``RP2`` (``passive`` optional: the change against it);
        ``horizon`` (optional): {'t_end' (s), 'last_edge': scenario -> end of its last bump (s)};
        ``sigma``: {'max_abs', 'delta', 'final_abs', 'fraction_inside'} of PISMC on fig5_1 from
        sigma(0) = 0 (staying);
        ``reaching``: {'sigma0', 'delta', 'reached' (bool), 't_reach' (s or None), 'deadline' (s)}
        of PISMC started off the surface (reaching), optionally 't_reach_ideal' (s, the reaching law
        alone) and 'after_bump' ({'returns', 't_return'}): reported in the note, not part of the rule;
        ``estimates``: controller -> criterion -> max |estimate - true| / true peak, and
        ``measured``: the criteria the sensors measure directly (reported apart);
        ``road``: controller -> max |w_hat - w| (m), and ``bump_height`` (m);
        ``rho``: {'positive': {'violations', 'outside', 'diverged'}, 'negative': {...}}, both
        started off the surface;
        ``chattering``: {'thesis': case, 'decided': case}, each case {'rho', 'hf_fraction_layer',
        'hf_fraction_sign'} (energy fraction of the force above ``CHATTER_F_CUT`` with the
        boundary layer and with the sign function, delta -> 0), plus 'switching_bound' (N).
        A key that is absent (or marked ``not_run``) makes its claims ``not testable``.
    follow_tol : float
        C5's and C6's tolerance (fraction of the true peak / of the bump height), default
        :data:`FOLLOW_TOL`.
    retain_tol : float
        C10's "retaining road handling" tolerance (fraction above LQR's), default :data:`RETAIN_TOL`.
    chatter_fraction : float
        C9's largest energy fraction above ``CHATTER_F_CUT``, default :data:`CHATTER_FRACTION`.
    with_margins : bool
        Attach each claim's ``margin`` (:func:`margins`; ``None`` for a claim without a tolerance).

    Returns
    -------
    dict
        id -> {'claim', 'where', 'rule', 'values', 'verdict', 'note', 'margin'}.

    Examples
    --------
    Fabricated peaks on the fig5_1 road (RMS a quarter of each): PISMC below LQR in wheel
    deflection and body acceleration, above it in travel; the claims with no run are not testable.

    >>> crit = lambda wd, ba, st: {"wheel_deflection": {"peak": wd, "rms": wd / 4},
    ...                            "body_acceleration": {"peak": ba, "rms": ba / 4},
    ...                            "suspension_travel": {"peak": st, "rms": st / 4}}
    >>> v = judge_all({"metrics": {"fig5_1": {"pismc": crit(0.010, 2.0, 0.05), "lqr": crit(0.012, 3.0, 0.04)}}})
    >>> [v[c]["verdict"] for c in ("C1", "C2", "C3")]
    ['reproduced', 'reproduced', 'not reproduced']
    >>> v["C4"]["verdict"], v["C4"]["note"]
    ('not testable', 'no sigma run')
    """
    tol = {name: _tolerance(name, value) for name, value in (
        ("follow_tol", follow_tol), ("retain_tol", retain_tol), ("chatter_fraction", chatter_fraction))}
    out = {cid: _judge_claim(cid, m, tol) for cid in CLAIMS}
    if with_margins:
        mg = margins(m, **tol)
        for cid in out:
            out[cid]["margin"] = mg.get(cid)
    return out


def _tolerance(name: str, value) -> float:
    """A tolerance of a rule: a finite real number (C10's may be negative: PISMC made to beat LQR)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (v == v and abs(v) != float("inf")):
        raise ValueError(f"{name} must be a finite number; got {str(value)[:200]!r}")
    if name != "retain_tol" and v < 0:
        raise ValueError(f"{name} must be >= 0 (a fraction); got {v!r}")
    return v


def _statistics(m: dict, cid: str) -> list[float]:
    """The measured values C5/C6/C9/C10's rule compares with its tolerance (empty: nothing to compare)."""
    try:
        if cid == "C5":
            return sorted({float(v) for d in m["estimates"].values() for v in d.values()})
        if cid == "C6":
            return sorted({float(e) / float(m["bump_height"]) for e in m["road"].values()})
        if cid == "C9":
            de = m["chattering"]["decided"]
            return sorted({float(de["hf_fraction_layer"]), float(de["hf_fraction_sign"])})
        if cid == "C10":
            h = m["metrics"]["fig5_1"]
            p, q = h["pismc"]["wheel_deflection"], h["lqr"]["wheel_deflection"]
            return sorted({p["peak"] / q["peak"] - 1.0, p["rms"] / q["rms"] - 1.0})
    except (KeyError, TypeError, ZeroDivisionError, AttributeError):
        return []
    return []


def margins(m: dict, follow_tol: float = FOLLOW_TOL, retain_tol: float = RETAIN_TOL,
            chatter_fraction: float = CHATTER_FRACTION) -> dict:
    """For every rule with a tolerance, the tolerances at which its verdict flips, from the rule's own inputs.

    A candidate flip point is each measured statistic the rule compares with its tolerance
    (:data:`TOLERANCES`; statistics equal to a relative 1e-9 count once); it is kept only if
    :func:`judge_all` itself, called with the tolerance just below and just above it (a
    relative step of 1e-9), gives two different verdicts. The ``margin`` is the flip point nearest the rule's tolerance.

    Parameters
    ----------
    m : dict
        The inputs of :func:`judge_all`.
    follow_tol, retain_tol, chatter_fraction : float
        The tolerances the verdicts are given at (defaults: the module's constants).

    Returns
    -------
    dict
        claim id (C5, C6, C9, C10) -> ``{'parameter', 'tolerance', 'statistic', 'verdict',
        'flips': [{'at', 'below', 'above'}] (ascending), 'margin' (or None: no flip), 'text'}``;
        a claim whose inputs are missing is left out.

    Examples
    --------
    C5 with the largest relative error 4.48 % holds at the 5 % tolerance and flips there:

    >>> m = {"estimates": {"lqr": {"wheel_deflection": 0.0417}, "pismc": {"wheel_deflection": 0.0448}},
    ...      "measured": []}
    >>> g = margins(m)["C5"]
    >>> g["verdict"], g["margin"], [(f["below"], f["above"]) for f in g["flips"]][-1]
    ('reproduced', 0.0448, ('partly reproduced', 'reproduced'))
    >>> g["text"]
    'tolerance 5 %: reproduced down to 4.48 % (partly reproduced below)'
    """
    tol = {"follow_tol": follow_tol, "retain_tol": retain_tol, "chatter_fraction": chatter_fraction}
    out = {}
    for cid, (param, _default, stat) in TOLERANCES.items():
        values = _statistics(m, cid)
        if not values:
            continue

        def verdict_at(x, cid=cid, param=param):
            return judge_all(m, **{**tol, param: x}, with_margins=False)[cid]["verdict"]

        flips = []
        for group in _clusters(values):  # values equal to 1e-9 (e.g. the same road error of both controllers)
            lo, hi = group[0], group[-1]
            if param != "retain_tol" and hi <= 0:  # a fraction's tolerance cannot go below 0
                continue
            below = verdict_at(lo - 1e-9 * max(abs(lo), 1e-300))
            above = verdict_at(hi + 1e-9 * max(abs(hi), 1e-300))
            if below != above:
                flips.append({"at": float(hi), "below": below, "above": above})
        t = tol[param]
        here = verdict_at(t)
        near = min(flips, key=lambda f: abs(f["at"] - t)) if flips else None
        g = {"parameter": param, "tolerance": float(t), "statistic": stat, "verdict": here, "flips": flips,
             "margin": near["at"] if near else None}
        g["text"] = margin_text(g)
        out[cid] = g
    return out


def _clusters(values: list[float]) -> list[list[float]]:
    """Sorted values grouped where neighbours agree to a relative 1e-9."""
    groups = []
    for x in sorted(values):
        if groups and abs(x - groups[-1][-1]) <= 1e-9 * max(abs(x), abs(groups[-1][-1])):
            groups[-1].append(x)
        else:
            groups.append([x])
    return groups


def _pc(x: float) -> str:
    """A tolerance in a rule's text: 0.05 -> '5%', 0.0448 -> '4.48%'."""
    return f"{100 * x:.3g}%"


def _pct_text(x: float) -> str:
    return f"{100 * x:.3g} %"


def margin_text(g: dict | None) -> str:
    """A margin as a sentence, e.g. 'tolerance 5 %: reproduced down to 4.48 % (partly reproduced below)'.

    Parameters
    ----------
    g : dict or None
        One entry of :func:`margins` (``tolerance``, ``verdict``, ``flips``, ``margin``; fractions).

    Returns
    -------
    str
        The sentence (empty for None).
    """
    if not g:
        return ""
    head = f"tolerance {_pct_text(g['tolerance'])}: "
    if g["margin"] is None:
        return head + f"{g['verdict']} at every tolerance (no flip)"
    near = next(f for f in g["flips"] if f["at"] == g["margin"])
    if g["tolerance"] >= near["at"]:
        return head + f"{near['above']} down to {_pct_text(near['at'])} ({near['below']} below)"
    return head + f"{near['below']} up to {_pct_text(near['at'])} ({near['above']} from there)"


def ledger_markdown(claims: dict, robustness: dict | None = None) -> str:
    """The verdict table as markdown (the README embeds it).

    Columns: id, claim, verdict, the margin of a rule with a tolerance (the claim's ``margin``,
    :func:`margins`: the tolerance at which the verdict flips), the numerical-sweep label (when
    ``robustness`` is given: claim -> {'label', 'flips', 'undecided'}, and, where an entry has
    ``flip_points``, the bisected flip points), the readings label (where an entry has
    ``readings_share``: the share of the readings grid under which the claim holds, and whether
    it holds under the literal reading), the numbers behind the verdict (``note``) and the rule.

    Parameters
    ----------
    claims : dict
        The output of :func:`judge_all` (or a subset of it).
    robustness : dict, optional
        claim id -> robustness label, as above.

    Returns
    -------
    str
        A markdown table, one row per claim.

    Examples
    --------
    >>> table = ledger_markdown(judge_all({}))
    >>> table.splitlines()[0]
    '| id | claim (thesis section) | verdict | margin (tolerance) | numbers | rule |'
    >>> len(table.splitlines()), table.count("**not testable**")      # header, rule, 10 claims
    (12, 10)
    """
    shares = robustness is not None and any(isinstance(v, dict) and "readings_share" in v
                                            for v in robustness.values())
    head = ["id", "claim (thesis section)", "verdict", "margin (tolerance)"] + \
        (["robust? (numerical sweep)"] if robustness is not None else []) + \
        (["readings holding it"] if shares else []) + ["numbers", "rule"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cid, c in claims.items():
        cells = [cid, f"{c['claim']} ({c['where']})", f"**{c['verdict']}**", _margin_cell(cid, c.get("margin"))]
        if robustness is not None:
            cells.append(_label_cell(robustness.get(cid)))
        if shares:
            cells.append(_share_cell((robustness.get(cid) or {}).get("readings_share")))
        cells += [c.get("note", ""), c["rule"]]
        lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    return "\n".join(lines)


def _margin_cell(cid: str, g: dict | None) -> str:
    if cid not in TOLERANCES:
        return "no tolerance"
    if not g:
        return "not computed (no run)"
    text = margin_text(g)
    other = [f for f in g["flips"] if f["at"] != g["margin"]]
    if other:
        text += "; other flips at " + ", ".join(f"{_pct_text(f['at'])} ({f['below']} / {f['above']})" for f in other)
    return text


def _share_cell(sh: dict | None) -> str:
    if not sh:
        return "not run"
    return (f"{sh['holds']} of {sh['of']} built ({100 * sh['share']:.0f} %); literal reading: "
            + ("holds" if sh["literal_holds"] else "does not hold"))


def _flip_runs(flips: list[dict]) -> list[str]:
    """'option=value (verdict)' per flip; neighbouring values of one option with one verdict as 'option=a..b (verdict, n values)'."""
    def val(v):
        return v if isinstance(v, str) else f"{v:g}"

    runs = []
    for f in flips:
        if runs and runs[-1][0]["option"] == f["option"] and runs[-1][0]["verdict"] == f["verdict"] \
                and not isinstance(f["value"], str):
            runs[-1].append(f)
        else:
            runs.append([f])
    out = []
    for r in runs:
        a, b = r[0], r[-1]
        out.append(f"{a['option']}={val(a['value'])} ({a['verdict']})" if len(r) == 1 else
                   f"{a['option']}={val(a['value'])}..{val(b['value'])} ({a['verdict']}, {len(r)} values)")
    return out


def _label_cell(rob: dict | None) -> str:
    if not rob:
        return "not swept"
    text = rob["label"]
    if rob.get("flips"):
        text += ": flips at " + ", ".join(_flip_runs(rob["flips"]))
    if rob.get("undecided"):
        text += "; not testable at " + ", ".join(f"{u['option']}={u['value']}" for u in rob["undecided"])
    if rob.get("flip_points"):
        text += "; bisected flip points: " + ", ".join(
            f"{f['option']} in [{f['lower']:.4g}, {f['upper']:.4g}] ({f['verdict_lower']} / {f['verdict_upper']})"
            for f in rob["flip_points"])
    return text
