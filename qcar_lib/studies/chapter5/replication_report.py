"""Chapter 5's report text: the readings grid as a table, the 'In short' summary, the replication report.

Below :mod:`qcar_lib.studies.chapter5.study` (the 04_simulations notebook's study): markdown from the numbers of
one run (:func:`summary_markdown`, :func:`summary_for`, :func:`report_markdown`), and the two
design facts the summary states (:func:`lqr_match_pct`, :func:`literal_observer_pole`).
"""

from __future__ import annotations

import numpy as np

from .. import claims as claims_mod
from .notes import decomposition_sentence
from ...sim.controllers import label
from ...sim.observer_assumptions import single_output_rank_bound
from ...model.options import Interpretation, literal_interpretation

__all__ = ["grid_markdown", "grid_factors", "reading_heading", "summary_markdown", "report_markdown", "controls_table",
           "summary_for", "gain_match", "peak_sampling_error", "numerics_markdown",
           "lqr_match_pct", "literal_observer_pole"]

def grid_markdown(rows: list[dict]) -> str:
    """The readings grid as a markdown table (one row per reading, the literal one marked).

    Parameters
    ----------
    rows : list of dict
        :func:`qcar_lib.studies.chapter5.study.readings_grid`'s rows.

    Returns
    -------
    str
        Markdown table.
    """
    from ...publish.md_tables import markdown_table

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
        :func:`qcar_lib.studies.chapter5.study.readings_grid`'s rows.

    Returns
    -------
    str
        The option names in code marks, joined by ' x '.
    """
    return " x ".join(f"`{k}`" for k in rows[0]["reading"]) if rows else "(empty)"


def reading_heading(interp: Interpretation) -> str:
    """'the literal reading' or the options where ``interp`` departs from it.

    Parameters
    ----------
    interp : Interpretation
        The readings of the open points.

    Returns
    -------
    str
        E.g. ``'the literal reading'`` or ``'k_sign=lqr'``.
    """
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
                     rank_bound: dict | None = None, bullets: bool = False) -> str:
    """The 'In short' summary, from the numbers of one run: a paragraph (the report), or with
    ``bullets=True`` one markdown bullet per sentence, wrapped at :data:`BULLET_WIDTH` characters
    (the README: no line of hundreds of characters; it renders as the same words).

    Parameters
    ----------
    claims : dict
        The judged claims (:func:`qcar_lib.studies.claims.judge_all`).
    interp : Interpretation
        The reading they were judged under.
    grid : list of dict or None
        :func:`qcar_lib.studies.chapter5.study.readings_grid`'s rows, or None.
    decomposition : dict or None
        :func:`qcar_lib.studies.chapter5.runs.decomposition_summary`, or None.
    lqr_match_pct : float, optional
        :func:`lqr_match_pct`, %.
    literal_unstable_pole : float, optional
        :func:`literal_observer_pole`, 1/s.
    rank_bound : dict, optional
        :func:`qcar_lib.sim.observer_assumptions.single_output_rank_bound`.
    bullets : bool
        One bullet per sentence instead of a paragraph.

    Returns
    -------
    str
        Markdown.
    """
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
    return "\n".join(_bullet(p) for p in parts) if bullets else " ".join(parts)


#: the longest line of a bulleted summary (characters)
BULLET_WIDTH = 220


def _bullet(sentence: str, width: int = BULLET_WIDTH) -> str:
    """One markdown bullet, its continuation lines indented (never split inside a word)."""
    import textwrap

    return textwrap.fill(sentence, width, initial_indent="- ", subsequent_indent="  ", break_long_words=False,
                         break_on_hyphens=False)


def report_markdown(claims: dict, interp: Interpretation, sweep_rows: list[dict], metric_rows: list[dict],
                    grid: list[dict] | None = None, decomposition: dict | None = None,
                    controls: dict | None = None, robust: dict | None = None, summary: str | None = None,
                    rho_map: dict | None = None) -> str:
    """The human replication report (``results/replication_report.md``); its heading names the reading.

    ``controls``: :func:`qcar_lib.studies.chapter5.controls.controls` (claim -> negative and positive control), shown
    beside each verdict (a table after the ledger) and under each claim's measured values.
    ``rho_map`` (optional, :func:`qcar_lib.studies.chapter5.rho_map.rho_map`) adds the section "The claims together, over rho".

    Parameters
    ----------
    claims : dict
        The judged claims (:func:`qcar_lib.studies.claims.judge_all`).
    interp : Interpretation
        The reading they were judged under (the heading names it).
    sweep_rows : list of dict
        :func:`qcar_lib.studies.chapter5.study.sensitivity_sweep`.
    metric_rows : list of dict
        :func:`qcar_lib.studies.chapter5.runs.metrics_table`'s rows.
    grid : list of dict, optional
        :func:`qcar_lib.studies.chapter5.study.readings_grid`.
    decomposition : dict, optional
        :func:`qcar_lib.studies.chapter5.runs.decomposition_summary`.
    controls : dict, optional
        :func:`qcar_lib.studies.chapter5.controls.controls`.
    robust : dict, optional
        The robustness labels (:func:`qcar_lib.studies.chapter5.study.robustness`).
    summary : str, optional
        The 'In short' text (:func:`summary_for`).
    rho_map : dict, optional
        :func:`qcar_lib.studies.chapter5.rho_map.rho_map`.

    Returns
    -------
    str
        The report, Markdown.
    """
    from ...publish.md_tables import markdown_table

    rob = {k: v for k, v in robust.items() if k in claims_mod.CLAIMS} if robust else None
    lines = ["# Replication report: A. Ahmad (2005), *An Observer Design for Active Suspension System*", "",
             "Generated by `notebooks/04_simulations.ipynb` (`make figures`). Every verdict below is",
             "computed from this run's simulations; nothing is typed in.", "",
             f"## Verdicts under {reading_heading(interp)}", ""]
    from ...publish import provenance  # a quick run or non-default parameters say so loudly, under the heading

    warn = provenance.banner({"04_simulations": provenance.current("04_simulations")})
    lines += ([warn, ""] if warn else []) + [claims_mod.ledger_markdown(claims, rob), ""]
    if controls:
        lines += ["## Controls beside each verdict", "",
                  "Each control is a simulation of a case where the claim is false (negative) or true (positive), "
                  "judged by the same rule (`qcar_lib.studies.chapter5.controls`, `docs/controls.md`).", "",
                  controls_table(claims, controls), ""]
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
    if rho_map:
        from .rho_map import map_markdown, map_sentence

        lines += ["## The claims together, over rho", "", map_sentence(rho_map), "", map_markdown(rho_map), ""]
    lines += ["## Measured values behind each verdict", ""]
    for cid, c in claims.items():
        lines += [f"### {cid}: {c['claim']}", "", f"- rule: {c['rule']}", f"- verdict: **{c['verdict']}**",
                  f"- numbers: {c.get('note', '')}", f"- values: `{_short(c['values'])}`"]
        for side in ("negative", "positive"):
            k = (controls or {}).get(cid, {}).get(side)
            if k:
                lines.append(f"- {side} control: {k['case']} ({_changes_text(k['changes'])}): **{k['verdict']}** "
                             f"(expected {k['expected']}); {k.get('note', '')}"
                             + (f"; why not {k['expected']}: {k['reason']}" if k.get("reason") else ""))
        lines.append("")
    lines += ["## Interpretation used", "", markdown_table([{"option": k, "value": v} for k, v in interp.as_dict().items()]), "",
              "## Sensitivity: other options changed one at a time", "",
              markdown_table(sweep_rows) if sweep_rows else "(sweep switched off)", "",
              "## Metrics (SI: m/s^2, m, N)", "",
              markdown_table([{k: v for k, v in r.items() if "%" not in k or "peak" in k} for r in metric_rows], digits=4), ""]
    return "\n".join(lines)


def _changes_text(changes: dict) -> str:
    return ", ".join(f"`{k}={v}`" for k, v in changes.items()) or "no change"


def controls_table(claims: dict, controls: dict) -> str:
    """Each claim's verdict with its negative and positive control (case changes -> verdict, expected).

    Parameters
    ----------
    claims : dict
        The judged claims.
    controls : dict
        :func:`qcar_lib.studies.chapter5.controls.controls`: claim -> negative and positive control.

    Returns
    -------
    str
        Markdown table.
    """
    from ...publish.md_tables import markdown_table

    rows = []
    for cid, c in claims.items():
        row = {"claim": cid, "verdict": f"**{c['verdict']}**"}
        for side in ("negative", "positive"):
            k = controls.get(cid, {}).get(side)
            row[f"{side} control"] = (f"{_changes_text(k['changes'])} -> {k['verdict']} (expected {k['expected']})"
                                      + ("; reason given" if k.get("reason") else "")) if k else "none"
        rows.append(row)
    return markdown_table(rows)


def _short(values, limit: int = 900) -> str:
    from ...publish.outputs import to_jsonable

    text = str(to_jsonable(values))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def lqr_match_pct(design) -> float:
    """max |K_derived - K_printed| as % of the printed K's largest entry (Section 5.1.1).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.

    Returns
    -------
    float
        The difference, %.
    """
    from ...sim.lqr import K_PRINTED

    return float(100 * np.max(np.abs(design.lqr_design.K - K_PRINTED)) / np.max(np.abs(K_PRINTED)))


def summary_for(result: dict, grid, decomposition, rho_map: dict | None = None, bullets: bool = False) -> str:
    """:func:`summary_markdown` of one :func:`qcar_lib.studies.chapter5.study.compute` result (the README's and the report's summary).

    ``rho_map`` (optional, :func:`qcar_lib.studies.chapter5.rho_map.rho_map`): the claims over rho, appended as
    :func:`qcar_lib.studies.chapter5.rho_map.map_sentence`; without it the summary is the one-reading summary alone.
    ``bullets=True``: one markdown bullet per sentence (the README), else one paragraph (the report).

    Parameters
    ----------
    result : dict
        :func:`qcar_lib.studies.chapter5.study.compute`.
    grid : list of dict or None
        :func:`qcar_lib.studies.chapter5.study.readings_grid`'s rows.
    decomposition : dict or None
        :func:`qcar_lib.studies.chapter5.runs.decomposition_summary`.
    rho_map : dict, optional
        :func:`qcar_lib.studies.chapter5.rho_map.rho_map`.
    bullets : bool
        Bullets (the README) or one paragraph (the report).

    Returns
    -------
    str
        Markdown.
    """
    d = result["design"]
    text = summary_markdown(result["claims"], d.interp, grid, decomposition, lqr_match_pct(d), literal_observer_pole(d),
                            single_output_rank_bound(d.params, d.B), bullets=bullets)
    if rho_map is not None:
        from .rho_map import map_sentence

        text += ("\n" + _bullet(map_sentence(rho_map))) if bullets else (" " + map_sentence(rho_map))
    return text


def literal_observer_pole(design) -> float:
    """Largest real part (1/s) of ``eig(A - L C)`` with ``L`` placed on A* (the literal observer design).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (its plant, poles and sensors).

    Returns
    -------
    float
        The largest real part, 1/s (> 0: that observer cannot be built).
    """
    from ...sim.observer import literal_design_error_poles

    ev = literal_design_error_poles(design.params, design.observer.poles, design.observer.sensors, design.A_star,
                                    design.B)
    return float(np.max(ev.real))


def gain_match(design) -> dict:
    """The derived K against the printed one (Section 5.1.1): per entry, and the largest difference.

    Returns ``{'derived', 'printed' (lists), 'largest_abs_diff', 'largest_at' (1-based entry),
    'largest_pct_of_max' (% of the printed K's largest entry), 'beyond_rounding' (entries whose
    difference exceeds half a unit of the printed digit, 0.05)}``.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.

    Returns
    -------
    dict
        As above (K entries in N per state unit).
    """
    from ...sim.lqr import K_PRINTED

    k, p = np.asarray(design.lqr_design.K, float).ravel(), np.asarray(K_PRINTED, float).ravel()
    d = np.abs(k - p)
    i = int(np.argmax(d))
    return {"derived": k.tolist(), "printed": p.tolist(), "largest_abs_diff": float(d[i]), "largest_at": i + 1,
            "largest_pct_of_max": float(100 * d[i] / np.max(np.abs(p))),
            "beyond_rounding": [int(j + 1) for j in np.flatnonzero(d > 0.05 + 1e-12)]}


def peak_sampling_error(design, roads: dict, factor: int = 8) -> dict:
    """How far each criterion's peak on the ``dt`` grid is from the peak on a ``factor``-times finer grid.

    Passive, LQR and PISMC (observer in the loop) on the Fig 5.1 road at ``design.interp.dt`` (s)
    and ``dt / factor``. Returns ``{'dt', 'dt_fine' (s), 'rows': [{controller, criterion, peak,
    peak_fine, rel_diff}], 'largest': the row with the largest relative difference}``.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    roads : dict
        Scenario -> RoadProfile (the ``fig5_1`` road is used).
    factor : int
        How many times finer the comparison grid is.

    Returns
    -------
    dict
        As above (peaks SI, ``rel_diff`` -).
    """
    from ...sim.design import run

    dt = float(design.interp.dt)
    rows = []
    for c in ("passive", "lqr", "pismc"):
        a = run(design, c, roads["fig5_1"], dt=dt)
        b = run(design, c, roads["fig5_1"], dt=dt / factor)
        for k in a.metrics:
            if k == "control_force" and c == "passive":
                continue
            pa, pb = a.metrics[k]["peak"], b.metrics[k]["peak"]
            rows.append({"controller": c, "criterion": k, "peak": float(pa), "peak_fine": float(pb),
                         "rel_diff": float(abs(pa - pb) / abs(pb)) if pb else 0.0})
    return {"dt": dt, "dt_fine": dt / factor, "rows": rows, "largest": max(rows, key=lambda r: r["rel_diff"])}


def numerics_markdown(gm: dict, ps: dict) -> str:
    """The two numerical facts of issue 25 section 9 as sentences, from :func:`gain_match` and :func:`peak_sampling_error`.

    Parameters
    ----------
    gm : dict
        :func:`gain_match`.
    ps : dict
        :func:`peak_sampling_error`.

    Returns
    -------
    str
        Two Markdown bullets.
    """
    lg = ps["largest"]
    return (f"- The derived K against the printed K of Section 5.1.1: derived "
            f"[{', '.join(f'{v:.6g}' for v in gm['derived'])}], printed [{', '.join(f'{v:g}' for v in gm['printed'])}]. "
            f"The largest difference is {gm['largest_abs_diff']:.3g} (entry {gm['largest_at']}), "
            f"{gm['largest_pct_of_max']:.2g} % of the printed K's largest entry; "
            + (f"entries {', '.join(map(str, gm['beyond_rounding']))} differ by more than the printed rounding (0.05), "
               "so the derived K matches the printed one closely, not to its rounding."
               if gm["beyond_rounding"] else "every entry matches to the printed rounding (0.05).") + "\n"
            f"- Peaks on the {ps['dt'] * 1e3:g} ms grid against a {ps['dt'] / ps['dt_fine']:g}x finer grid "
            f"({ps['dt_fine'] * 1e3:g} ms), Fig 5.1 road, observer in the loop: the largest relative difference is "
            f"{lg['rel_diff']:.2g} ({lg['controller']} {lg['criterion'].replace('_', ' ')}: {lg['peak']:.6g} against "
            f"{lg['peak_fine']:.6g}); over all {len(ps['rows'])} peaks the median is "
            f"{float(np.median([r['rel_diff'] for r in ps['rows']])):.2g}. (The trajectory on the grid itself is within "
            "1e-6 of a DOP853 reference: tests/test_simulate.py.)")
