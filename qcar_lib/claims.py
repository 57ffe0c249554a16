"""The claims ledger: each thesis claim (docs/thesis.md, C1-C10), the rule that decides it, and its verdict.

Verdicts are computed from numbers at run time, never typed in. Every rule
is a pure function of a small dict of measured values, so tests can feed it
fabricated numbers that satisfy or break it.

Verdicts: ``reproduced``, ``partly reproduced``, ``not reproduced``, ``not testable``.
"""

from __future__ import annotations

__all__ = ["VERDICTS", "CLAIMS", "judge_all", "compare_controllers", "ledger_markdown"]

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

#: tolerance of "follows" (C5) and "good agreement" (C6): 5 % of the true peak / of the bump
FOLLOW_TOL = 0.05
#: "retaining road handling" (C10): PISMC's wheel deflection at most 5 % above LQR's
RETAIN_TOL = 0.05
#: "no chattering" (C9): at most 1 % of the force's energy above CHATTER_F_CUT (Hz), 3x the wheel-hop mode
CHATTER_FRACTION = 0.01
CHATTER_F_CUT = 30.0


def _count_verdict(passed: int, total: int) -> str:
    if total == 0:
        return "not testable"
    if passed == total:
        return "reproduced"
    return "partly reproduced" if passed > 0 else "not reproduced"


def compare_controllers(metrics: dict, criterion: str) -> dict:
    """PISMC against LQR on one criterion: ``{'peak': bool, 'rms': bool, values...}`` (True = PISMC smaller)."""
    p, q = metrics["PISMC"][criterion], metrics["LQR"][criterion]
    return {"pismc_peak": p["peak"], "lqr_peak": q["peak"], "pismc_rms": p["rms"], "lqr_rms": q["rms"],
            "peak": p["peak"] < q["peak"], "rms": p["rms"] < q["rms"]}


def _judge_smaller(metrics, criterion, scenario):
    c = compare_controllers(metrics[scenario], criterion)
    passed = int(c["peak"]) + int(c["rms"])
    rule = (f"PISMC's peak and RMS {criterion.replace('_', ' ')} both below LQR's on the "
            f"{scenario} road (observer in the loop)")
    return _count_verdict(passed, 2), rule, c


def judge_all(m: dict) -> dict:
    """Verdicts for C1-C10 from measured values.

    Parameters
    ----------
    m : dict
        ``metrics``: scenario -> controller -> criterion -> {'peak','rms'} (SI), with
        scenarios ``fig5_1``, ``RP1``, ``RP2``;
        ``sigma``: {'max_abs', 'delta', 'final_abs', 'fraction_inside'} of PISMC on fig5_1;
        ``estimates``: controller -> criterion -> max |estimate - true| / true peak;
        ``road``: controller -> max |w_hat - w| (m), and ``bump_height`` (m);
        ``rho``: {'positive': {'violations', 'outside', 'diverged'}, 'negative': {...}};
        ``chattering``: {'hf_fraction_pismc', 'hf_fraction_lqr' (energy fraction of the
        force above ``CHATTER_F_CUT``), 'tv_pismc', 'tv_lqr' (N), 'switching_bound' (N)}.

    Returns
    -------
    dict
        id -> {'claim', 'where', 'rule', 'values', 'verdict'}.
    """
    met = m["metrics"]
    out = {}

    def put(cid, verdict, rule, values):
        out[cid] = {"claim": CLAIMS[cid][0], "where": CLAIMS[cid][1], "rule": rule, "values": values,
                    "verdict": verdict}

    for cid, crit in (("C1", "wheel_deflection"), ("C2", "body_acceleration"), ("C3", "suspension_travel")):
        put(cid, *_judge_smaller(met, crit, "fig5_1"))

    s = m["sigma"]
    if s["max_abs"] <= s["delta"]:
        v4 = "reproduced"
    elif s["final_abs"] <= s["delta"]:
        v4 = "partly reproduced"
    else:
        v4 = "not reproduced"
    put("C4", v4, "PISMC's |sigma| stays within the boundary layer delta for the whole run "
                  "(partly: it leaves but is back inside at the end)", s)

    est = m["estimates"]
    checks = {f"{c}/{k}": v <= FOLLOW_TOL for c, d in est.items() for k, v in d.items()}
    put("C5", _count_verdict(sum(checks.values()), len(checks)),
        f"for each controller and criterion, max |estimate - plant| <= {FOLLOW_TOL:.0%} of the plant's peak",
        {"relative_errors": est, "passes": checks})

    road = m["road"]
    limit = FOLLOW_TOL * m["bump_height"]
    rc = {c: e <= limit for c, e in road.items()}
    put("C6", _count_verdict(sum(rc.values()), len(rc)),
        f"peak |w_hat - w| <= {FOLLOW_TOL:.0%} of the bump height ({limit:.4g} m) for each controller",
        {"peak_road_error_m": road, "limit_m": limit, "passes": rc})

    tot, passed, vals = 0, 0, {}
    for sc in ("RP1", "RP2"):
        for crit in ("body_acceleration", "suspension_travel", "wheel_deflection"):
            c = compare_controllers(met[sc], crit)
            vals[f"{sc}/{crit}"] = c
            passed += int(c["peak"]) + int(c["rms"])
            tot += 2
    put("C7", _count_verdict(passed, tot),
        "on RP1 and RP2, PISMC's peak and RMS of all three criteria below LQR's (12 comparisons)",
        {"comparisons": vals, "passed": passed, "total": tot})

    r = m["rho"]
    pos_ok = r["positive"]["violations"] == 0 and not r["positive"]["diverged"]
    neg_fails = r["negative"]["violations"] > 0 or r["negative"]["diverged"]
    put("C8", _count_verdict(int(pos_ok) + int(neg_fails), 2),
        "rho = +1e5: sigma sigma' < 0 wherever |sigma| > delta (Theorem 2), no divergence; "
        "rho = -1e5: the condition is violated or the loop diverges", r)

    ch = m["chattering"]
    ok = ch["hf_fraction_pismc"] <= CHATTER_FRACTION
    put("C9", "reproduced" if ok else "not reproduced",
        f"at most {CHATTER_FRACTION:.0%} of PISMC's force energy above {CHATTER_F_CUT:g} Hz (3x the "
        "wheel-hop mode) on the fig5_1 road; the switching term itself is bounded by rho/|CB| N", ch)

    ride = compare_controllers(met["fig5_1"], "body_acceleration")
    hand = compare_controllers(met["fig5_1"], "wheel_deflection")
    retains = (hand["pismc_peak"] <= (1 + RETAIN_TOL) * hand["lqr_peak"]
               and hand["pismc_rms"] <= (1 + RETAIN_TOL) * hand["lqr_rms"])
    improves = ride["peak"] and ride["rms"]
    put("C10", _count_verdict(int(improves) + int(retains), 2),
        f"body acceleration peak and RMS below LQR's, and wheel deflection peak and RMS within "
        f"{RETAIN_TOL:.0%} of LQR's, on the fig5_1 road", {"ride": ride, "handling": hand,
                                                          "improves_ride": improves, "retains_handling": retains})
    return out


def ledger_markdown(claims: dict) -> str:
    """The verdict table (id, claim, verdict, rule) as markdown; the README embeds this."""
    lines = ["| id | claim (thesis section) | verdict | rule |", "|---|---|---|---|"]
    for cid, c in claims.items():
        cells = [cid, f"{c['claim']} ({c['where']})", f"**{c['verdict']}**", c["rule"]]
        lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    return "\n".join(lines)
