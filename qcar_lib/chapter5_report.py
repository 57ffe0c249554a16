"""Chapter 5's report text: the readings grid as a table, the 'In short' summary, the replication report.

Below :mod:`qcar_lib.chapter5` (the 04_simulations notebook's study): markdown from the numbers of
one run (:func:`summary_markdown`, :func:`summary_for`, :func:`report_markdown`), and the two
design facts the summary states (:func:`lqr_match_pct`, :func:`literal_observer_pole`).
"""

from __future__ import annotations

import numpy as np

from . import claims as claims_mod
from .chapter5_notes import decomposition_sentence
from .controllers import label
from .observer_assumptions import single_output_rank_bound
from .options import Interpretation, literal_interpretation

__all__ = ["grid_markdown", "grid_factors", "reading_heading", "summary_markdown", "report_markdown", "summary_for",
           "lqr_match_pct", "literal_observer_pole"]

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


def grid_factors(rows: list[dict]) -> str:
    """The options a readings grid varies, e.g. '`k_sign` x `disturbance_estimate` x `sensors`'.

    Parameters
    ----------
    rows : list of dict
        :func:`qcar_lib.chapter5.readings_grid`'s rows.

    Returns
    -------
    str
        The option names in code marks, joined by ' x '.
    """
    return " x ".join(f"`{k}`" for k in rows[0]["reading"]) if rows else "(empty)"


def reading_heading(interp: Interpretation) -> str:
    """'the literal reading' or the options where ``interp`` departs from it."""
    lit = literal_interpretation()
    diff = {k: v for k, v in interp.as_dict().items() if getattr(lit, k) != v}
    if not diff:
        return "the literal reading"
    return "a non-literal reading (" + ", ".join(f"{k}={v}" for k, v in diff.items()) + ")"


#: a summary names the readings of a count only up to this many (the grid's table lists them all)
_LIST_AT_MOST = 6


def _listed(readings: list[str]) -> str:
    """': `a`; `b`' for a few readings, ' (listed in the readings grid)' for many, ': none' for none."""
    if not readings:
        return ": none"
    if len(readings) > _LIST_AT_MOST:
        return " (listed in the readings grid)"
    return ": " + "; ".join(f"`{r}`" for r in readings)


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
        parts.append(f"Of the {len(grid)} readings of the grid ({grid_factors(grid)}), C1-C3, C7 and C10 all "
                     f"hold under {len(ok)}" + _listed(ok) + ".")
        perf = ("C1", "C2", "C3", "C7", "C10")
        by_sign = {}
        for r in grid:
            by_sign.setdefault(r["reading"].get("k_sign"), []).append(tuple(r["verdicts"][c] for c in perf))
        if len(by_sign) > 1:
            same_within = {s: len(set(v)) == 1 for s, v in by_sign.items()}
            held_by_sign = {s: sum(all(x == "reproduced" for x in v) for v in vs) for s, vs in by_sign.items()}
            parts.append("Readings with k_sign = " + ", ".join(f"{s}: {n} of {len(by_sign[s])}" for s, n in held_by_sign.items())
                         + " reproduce all five performance claims"
                         + ("; within each sign the other readings " + ("never change them." if all(same_within.values())
                                                                        else "change them too.")))
        worse = [", ".join(f"{k}={v}" for k, v in r["reading"].items()) for r in grid if r["metrics"]
                 and all(r["metrics"][c]["body_acceleration"]["peak"] > r["metrics"]["passive"]["body_acceleration"]["peak"]
                         for c in ("pismc", "lqr"))]
        if worse:
            parts.append(f"Both controllers give a larger peak body acceleration than the passive car under "
                         f"{len(worse)} of them" + _listed(worse) + ".")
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

    rob = {k: v for k, v in robust.items() if k in claims_mod.CLAIMS} if robust else None
    lines = ["# Replication report: A. Ahmad (2005), *An Observer Design for Active Suspension System*", "",
             "Generated by `notebooks/04_simulations.ipynb` (`make figures`). Every verdict below is",
             "computed from this run's simulations; nothing is typed in.", "",
             f"## Verdicts under {reading_heading(interp)}", ""]
    from . import provenance  # a quick run or non-default parameters say so loudly, under the heading

    warn = provenance.banner({"04_simulations": provenance.current("04_simulations")})
    lines += ([warn, ""] if warn else []) + [claims_mod.ledger_markdown(claims, rob), ""]
    if summary:
        lines += [summary, ""]
    if robust:
        lines += [f"Robustness: {robust['_meta']['note']}; swept one at a time: " +
                  ", ".join(f"`{k}` {v}" for k, v in robust["_meta"]["swept"].items()) + ".", ""]
    if grid:
        lines += [f"## The readings grid: {grid_factors(grid)}", "", grid_markdown(grid), ""]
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
    """:func:`summary_markdown` of one :func:`qcar_lib.chapter5.compute` result (the README's and the report's summary)."""
    d = result["design"]
    return summary_markdown(result["claims"], d.interp, grid, decomposition, lqr_match_pct(d), literal_observer_pole(d),
                            single_output_rank_bound(d.params, d.B))


def literal_observer_pole(design) -> float:
    """Largest real part (1/s) of ``eig(A - L C)`` with ``L`` placed on A* (the literal observer design)."""
    from .observer import literal_design_error_poles

    ev = literal_design_error_poles(design.params, design.observer.poles, design.observer.sensors, design.A_star,
                                    design.B)
    return float(np.max(ev.real))
