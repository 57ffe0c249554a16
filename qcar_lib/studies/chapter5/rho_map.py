"""The claims together, over the sliding gain rho (issue 25, section 4): where do C1-C4, C8 and C10 hold?

Each claim is judged at the thesis's rho = 3 (Section 5.1.1) and C8 at rho = +-1e5 (Section 5.1.3).
This module judges the six claims that depend on rho at every rho of a log grid (and at a few
boundary layers delta), through the same code path as the verdict of the ledger:
:func:`qcar_lib.sim.design.make_design` (``rho=..., delta=...``) ->
:func:`qcar_lib.studies.chapter5.runs.run_scenarios` -> :func:`~qcar_lib.studies.chapter5.runs.claim_inputs` ->
:func:`qcar_lib.studies.claims.judge_all`. C8 at a given rho is the thesis's pair of cases at that
magnitude: ``+rho`` must satisfy the reaching condition from an off-surface start and ``-rho``
must not (``rho_cases = {'rho_positive': rho, 'rho_negative': -rho}``). Passive and LQR do not
depend on rho or delta; their runs are shared by every point.

:func:`rho_map` builds the map, :func:`joint_consistency` its summary for the results,
:func:`map_sentence` the computed sentence of the summary and :func:`map_figure` the figure
``fig_5_b4_claims_over_rho``.
"""

from __future__ import annotations

import math

import numpy as np

from .. import claims as claims_mod
from ...model._validate import require_finite_positive
from .runs import claim_inputs, run_scenarios
from ...sim.controllers import DELTA_THESIS, RHO_THESIS
from ...sim.design import make_design, thesis_roads
from ...model.quarter_car import QuarterCarParams
from ...model.options import Interpretation, literal_interpretation

__all__ = ["MAP_CLAIMS", "GROUPS", "DELTA_FACTORS", "rho_grid", "map_point", "rho_map", "joint_consistency",
           "holding_ranges", "map_sentence", "map_markdown", "map_figure", "FIGURE_NUMBER", "FIGURE_SLUG", "FIGURE_NOTE",
           "DOCS_BLOCK", "docs_block", "update_docs"]

#: the claims whose verdict depends on rho (C5-C7, C9 are judged elsewhere: observer, RP1/RP2, chattering)
MAP_CLAIMS = ("C1", "C2", "C3", "C4", "C8", "C10")
#: the performance claims (PISMC against LQR on the Fig 5.1 road) and the sliding claims
GROUPS = {"performance": ("C1", "C2", "C3", "C10"), "sliding": ("C4", "C8")}
#: boundary layers of the map, as factors on the design's delta (Section 5.1.1: 15)
DELTA_FACTORS = (0.1, 1.0, 10.0)
#: the figure: fig_5_b4_claims_over_rho, and what the thesis says about it (shown before it)
FIGURE_NUMBER, FIGURE_SLUG = "b4", "claims_over_rho"
FIGURE_NOTE = ("> **Beyond the thesis.** No figure of the thesis varies rho continuously: Section 5.1.1 judges the "
               "performance (C1-C3, C10) and the sliding surface (C4, Fig 5.7) at rho = 3, Section 5.1.3 the reaching "
               "condition (C8) at rho = +-100000. Green: C1-C3 and C10 all reproduced; purple: C4 and C8 both "
               "reproduced; bottom: every verdict, at the design's delta.")


def rho_grid(quick: bool = False, include=(RHO_THESIS,), lo: float = 1e-2, hi: float = 1e6) -> np.ndarray:
    """The rho of the map: a log grid from ``lo`` to ``hi`` (25 points, 3 a decade; 7 in quick mode), plus ``include``.

    Parameters
    ----------
    quick : bool
        7 points instead of 25.
    include : sequence of float
        Values added to the grid (the design's rho, so that the map contains the ledger's point).
    lo, hi : float
        Ends of the grid (> 0).

    Returns
    -------
    ndarray, shape (n,)
        Sorted, distinct, > 0.

    Examples
    --------
    >>> rho_grid(quick=True).round(3).tolist()
    [0.01, 0.215, 3.0, 4.642, 100.0, 2154.435, 46415.888, 1000000.0]
    >>> len(rho_grid())
    26
    """
    lo, hi = require_finite_positive("lo", lo), require_finite_positive("hi", hi)
    if hi <= lo:
        raise ValueError(f"hi must be above lo; got lo={lo!r}, hi={hi!r}")
    n = 7 if quick else 25
    extra = [require_finite_positive("include", float(v)) for v in include]
    return np.unique(np.r_[np.logspace(math.log10(lo), math.log10(hi), n), extra])


def _metrics(res) -> dict:
    return {k: {s: float(v[s]) for s in ("peak", "rms")} for k, v in res.metrics.items()}


def map_point(params: QuarterCarParams, interp: Interpretation, rho: float, delta: float, base_sims: dict,
              roads: dict, bump_height: float, **design_kwargs) -> dict:
    """The six claims at one (rho, delta), judged by the ledger's rule from the ledger's runs.

    Parameters
    ----------
    params, interp
        The car and the reading.
    rho : float
        Sliding gain (> 0); C8 runs ``+rho`` and ``-rho`` from the off-surface start.
    delta : float
        Boundary layer (> 0, unit of sigma).
    base_sims : dict
        A :func:`~qcar_lib.studies.chapter5.runs.run_scenarios` result under the same reading, whose passive and
        LQR runs are reused (they depend on neither rho nor delta).
    roads : dict
        :func:`qcar_lib.sim.design.thesis_roads`.
    bump_height : float
        m, the height of RP1's bump (C6's scale; recorded by ``claim_inputs``).
    **design_kwargs
        To :func:`qcar_lib.sim.design.make_design` (C, gamma, K_obs, ...).

    Returns
    -------
    dict
        ``rho``, ``delta``, ``verdicts`` (claim -> verdict), ``pismc`` (criterion -> {'peak', 'rms'}, SI, Fig 5.1
        road from rest), ``max_abs_sigma``, ``fraction_inside`` (share of the samples with |sigma| <= delta),
        ``c8`` (violations of the reaching condition outside the layer for +rho and -rho, divergence) and
        ``error`` ('' or why the point could not be run; its verdicts are then ``not testable``).
    """
    rho = require_finite_positive("rho", rho)
    delta = require_finite_positive("delta", delta)
    out = {"rho": rho, "delta": delta}
    try:
        design = make_design(params, interp, rho=rho, delta=delta, **design_kwargs)
        sims = run_scenarios(design, roads, rho_cases={"rho_positive": rho, "rho_negative": -rho}, reuse=base_sims)
        inputs = claim_inputs(design, sims, bump_height, roads)
    except (ValueError, RuntimeError, MemoryError) as exc:  # e.g. the step delta/rho over the memory budget
        return {**out, "verdicts": {c: "not testable" for c in MAP_CLAIMS}, "pismc": {}, "max_abs_sigma": None,
                "fraction_inside": None, "c8": {}, "error": f"{type(exc).__name__}: {exc}"[:300]}
    verdicts = claims_mod.judge_all(inputs)
    rp, rn = inputs["rho"]["positive"], inputs["rho"]["negative"]
    return {**out, "verdicts": {c: verdicts[c]["verdict"] for c in MAP_CLAIMS},
            "pismc": _metrics(sims["fig5_1"]["pismc"]), "max_abs_sigma": inputs["sigma"]["max_abs"],
            "fraction_inside": inputs["sigma"]["fraction_inside"],
            "c8": {"positive_violations": int(rp["violations"]), "positive_outside": int(rp["outside"]),
                   "positive_diverged": bool(rp["diverged"]), "negative_violations": int(rn["violations"]),
                   "negative_diverged": bool(rn["diverged"])},
            "error": ""}


def rho_map(params: QuarterCarParams = QuarterCarParams(), interp: Interpretation | None = None,
            base_sims: dict | None = None, rhos=None, delta: float = DELTA_THESIS, delta_factors=DELTA_FACTORS,
            quick: bool = False, rho: float = RHO_THESIS, bump_height: float | None = None, **design_kwargs) -> dict:
    """The verdicts of C1-C4, C8 and C10 over a log grid of rho, at each delta ``delta * delta_factors``.

    Parameters
    ----------
    params, interp
        The car and the reading (default: the literal one).
    base_sims : dict, optional
        A :func:`~qcar_lib.studies.chapter5.runs.run_scenarios` result whose passive and LQR runs are reused;
        computed once here if absent.
    rhos : sequence of float, optional
        Default :func:`rho_grid` (with ``rho``, the design's sliding gain, included).
    delta : float
        The design's boundary layer (Section 5.1.1: 15); the map's layers are its multiples ``delta_factors``.
    delta_factors : sequence of float
        The multiples of ``delta`` mapped (default :data:`DELTA_FACTORS`), -.
    quick : bool
        The quick grid (7 log points).
    rho : float
        The design's sliding gain (Section 5.1.1: 3), always on the grid.
    bump_height : float, optional
        m; the height of RP1's bump (eq. 2.26: 0.1 m).
    **design_kwargs
        To :func:`qcar_lib.sim.design.make_design` (C, gamma, K_obs, ...).

    Returns
    -------
    dict
        ``rhos`` (list), ``rho`` and ``delta`` of the design, ``claims`` (:data:`MAP_CLAIMS`), ``groups``,
        ``lqr`` and ``passive`` (criterion -> {'peak', 'rms'} on the Fig 5.1 road), ``quick``, and ``maps``:
        one per delta factor, ``{'delta_factor', 'delta', 'rows'}`` with ``rows`` the :func:`map_point` of
        each rho.
    """
    interp = literal_interpretation() if interp is None else interp
    delta = require_finite_positive("delta", delta)
    roads = thesis_roads(interp) if bump_height is None else thesis_roads(interp, height=bump_height)
    bump = roads["RP1"].bumps[0].height
    if base_sims is None:
        base_sims = run_scenarios(make_design(params, interp, rho=rho, delta=delta, **design_kwargs), roads,
                                  include_rho=False)
    grid = rho_grid(quick, include=(rho,) if rho > 0 else ()) if rhos is None else \
        np.unique([require_finite_positive("rhos", float(r)) for r in rhos])
    maps = []
    for f in delta_factors:
        d = delta * require_finite_positive("delta_factors", f)
        maps.append({"delta_factor": float(f), "delta": d,
                     "rows": [map_point(params, interp, float(r), d, base_sims, roads, bump, **design_kwargs)
                              for r in grid]})
    return {"rhos": [float(r) for r in grid], "rho": float(rho), "delta": delta, "claims": list(MAP_CLAIMS),
            "groups": {k: list(v) for k, v in GROUPS.items()}, "quick": bool(quick),
            "lqr": _metrics(base_sims["fig5_1"]["lqr"]), "passive": _metrics(base_sims["fig5_1"]["passive"]),
            "maps": maps}


def _holds(row, claim_ids) -> bool:
    return all(row["verdicts"][c] == "reproduced" for c in claim_ids)


def holding_ranges(rhos, ok) -> list[tuple[float, float]]:
    """The runs of consecutive grid points where ``ok`` is true, as (first rho, last rho).

    Parameters
    ----------
    rhos : sequence of float
        The grid of sliding gains, in order.
    ok : sequence of bool
        Whether the claim holds at each, same length.

    Returns
    -------
    list of (float, float)
        The first and last rho of each run.

    Examples
    --------
    >>> holding_ranges([1, 10, 100, 1000], [True, True, False, True])
    [(1.0, 10.0), (1000.0, 1000.0)]
    >>> holding_ranges([1, 10], [False, False])
    []
    """
    out, start = [], None
    rhos = [float(r) for r in rhos]
    for i, (r, k) in enumerate(zip(rhos, ok)):
        if k and start is None:
            start = r
        if start is not None and (not k or i == len(rhos) - 1):
            out.append((start, r if k else rhos[i - 1]))
            start = None
    return out


def _main_map(rmap: dict) -> dict:
    """The map at the design's own delta (factor 1), else the first."""
    return next((m for m in rmap["maps"] if m["delta_factor"] == 1.0), rmap["maps"][0])


def _numbers(row) -> dict:
    """The numbers behind one point's verdicts (None where the point was not run)."""
    acc = row["pismc"].get("body_acceleration", {})
    return {"pismc_peak_body_acceleration": acc.get("peak"), "pismc_rms_body_acceleration": acc.get("rms"),
            "max_abs_sigma": row["max_abs_sigma"], "fraction_inside": row["fraction_inside"]}


def joint_consistency(rmap: dict) -> dict:
    """What the results store (``joint_consistency``): per delta, per rho the verdicts, and where each holds.

    Returns
    -------
    dict
        ``claims``, ``groups``, ``rhos``, ``design`` ({'rho', 'delta'}), ``sentence`` (:func:`map_sentence`) and
        ``lqr_body_acceleration`` and ``passive_body_acceleration`` ({'peak', 'rms'}, m/s^2) and
        ``per_delta``: one entry per delta, ``{'delta', 'delta_factor', 'verdicts': [{'rho', C1.., the PISMC peak
        and RMS body acceleration (m/s^2), max |sigma|, the share inside the layer, 'error'}],
        'holds': claim -> [rho], 'groups_hold': group -> [rho], 'all_hold': [rho]}`` (``all_hold`` may be empty).

    Parameters
    ----------
    rmap : dict
        :func:`rho_map`.
    """
    per = []
    for m in rmap["maps"]:
        rows = m["rows"]
        per.append({"delta": m["delta"], "delta_factor": m["delta_factor"],
                    "verdicts": [{"rho": r["rho"], **r["verdicts"], **_numbers(r), "error": r["error"]} for r in rows],
                    "holds": {c: [r["rho"] for r in rows if r["verdicts"][c] == "reproduced"] for c in rmap["claims"]},
                    "groups_hold": {g: [r["rho"] for r in rows if _holds(r, ids)] for g, ids in rmap["groups"].items()},
                    "all_hold": [r["rho"] for r in rows if _holds(r, rmap["claims"])],
                    "not_run": [r["rho"] for r in rows if r["error"]]})
    return {"claims": rmap["claims"], "groups": rmap["groups"], "rhos": rmap["rhos"],
            "design": {"rho": rmap["rho"], "delta": rmap["delta"]}, "quick": rmap["quick"],
            "lqr_body_acceleration": rmap["lqr"]["body_acceleration"],
            "passive_body_acceleration": rmap["passive"]["body_acceleration"],
            "sentence": map_sentence(rmap), "per_delta": per}


def _where(ranges, rhos) -> str:
    if not ranges:
        return "at no rho of the grid"
    lo, hi = min(rhos), max(rhos)
    if len(ranges) == 1:
        a, b = ranges[0]
        if a == lo and b == hi:
            return "at every rho of the grid"
        if a == lo:
            return f"only for rho <= {b:.3g}"
        if b == hi:
            return f"only for rho >= {a:.3g}"
    return "only for rho in " + " and ".join(f"[{a:.3g}, {b:.3g}]" for a, b in ranges)


def _label(ids) -> str:
    return "C1-C3 and C10" if tuple(ids) == ("C1", "C2", "C3", "C10") else " and ".join(ids)


def map_sentence(rmap: dict) -> str:
    """The map in one computed sentence (the summary's and the report's), at the design's delta.

    Where the performance claims hold: the largest share of the run inside the boundary layer there;
    where the sliding claims hold: the smallest PISMC peak body acceleration there, against LQR's and the
    passive car's; where all six hold (possibly nowhere); and the same joint set at the other deltas.

    Parameters
    ----------
    rmap : dict
        :func:`rho_map`.

    Returns
    -------
    str
        The sentence, Markdown.
    """
    m = _main_map(rmap)
    rows = [r for r in m["rows"] if not r["error"]]
    rhos = [r["rho"] for r in m["rows"]]
    lqr, pas = rmap["lqr"]["body_acceleration"]["peak"], rmap["passive"]["body_acceleration"]["peak"]
    perf, slide = rmap["groups"]["performance"], rmap["groups"]["sliding"]
    perf_rows = [r for r in rows if _holds(r, perf)]
    slide_rows = [r for r in rows if _holds(r, slide)]
    parts = [f"Over rho from {min(rhos):.3g} to {max(rhos):.3g} ({len(rhos)} values, delta = {m['delta']:g}, "
             f"the Fig 5.1 road): {_label(perf)} all hold "
             + _where(holding_ranges(rhos, [_holds(r, perf) for r in m["rows"]]), rhos)]
    if perf_rows:
        parts[-1] += (f", where the state spends at most {100 * max(r['fraction_inside'] for r in perf_rows):.0f} % of "
                      f"the run inside the boundary layer")
    parts.append(f"{_label(slide)} both hold " + _where(holding_ranges(rhos, [_holds(r, slide) for r in m["rows"]]), rhos))
    if slide_rows:
        best = min(slide_rows, key=lambda r: r["pismc"]["body_acceleration"]["peak"])
        parts[-1] += (f", where PISMC's peak body acceleration is at least {best['pismc']['body_acceleration']['peak']:.3g} "
                      f"m/s^2 against LQR's {lqr:.3g} and the passive car's {pas:.3g}")
    joint = [r["rho"] for r in m["rows"] if _holds(r, rmap["claims"])]
    parts.append(("no rho of the grid makes all six hold" if not joint else
                  "all six hold " + _where(holding_ranges(rhos, [_holds(r, rmap["claims"]) for r in m["rows"]]), rhos)))
    others = []
    for o in rmap["maps"]:
        if o is m:
            continue
        j = [r["rho"] for r in o["rows"] if _holds(r, rmap["claims"])]
        others.append(f"delta = {o['delta']:g}: " + (", ".join(f"{x:.3g}" for x in j) if j else "none"))
    text = "; ".join(parts) + "."
    if others:
        text += " Values of rho where all six hold at the other boundary layers: " + "; ".join(others) + "."
    skipped = [f"rho = {r['rho']:.3g} at delta = {o['delta']:g} ({r['error'].split(':')[0]})"
               for o in rmap["maps"] for r in o["rows"] if r["error"]]
    if skipped:
        text += " Not simulated: " + ("; ".join(skipped) if len(skipped) <= 3 else f"{len(skipped)} points") + \
            " (judged not testable; the reason is in the results)."
    return text


def map_markdown(rmap: dict, delta_factor: float = 1.0) -> str:
    """The verdict map at one delta as a markdown table: one row per rho, with the numbers behind it.

    Parameters
    ----------
    rmap : dict
        :func:`rho_map`.
    delta_factor : float
        Which of the map's layers (a multiple of the design's delta in ``rmap``), -.

    Returns
    -------
    str
        Markdown table.
    """
    from ...publish.md_tables import markdown_table

    m = next(x for x in rmap["maps"] if x["delta_factor"] == delta_factor)
    table = []
    for r in m["rows"]:
        row = {"rho": f"{r['rho']:.3g}" + (" **(design)**" if r["rho"] == rmap["rho"] else "")}
        row.update({c: f"**{r['verdicts'][c]}**" for c in rmap["claims"]})
        if r["pismc"]:
            row["PISMC peak / RMS body acc. (m/s^2)"] = (f"{r['pismc']['body_acceleration']['peak']:.3g} / "
                                                         f"{r['pismc']['body_acceleration']['rms']:.3g}")
            row["max abs sigma"] = f"{r['max_abs_sigma']:.3g}"
            row["inside the layer"] = f"{100 * r['fraction_inside']:.0f} %"
        row["error"] = r["error"][:80]
        table.append(row)
    return markdown_table(table)


_COLOURS = {"reproduced": "#4daf4a", "partly reproduced": "#ffd92f", "not reproduced": "#e41a1c", "not testable": "#bdbdbd"}


def _spans(rhos):
    """Each grid point's span on a log axis: from the geometric midpoint with its left neighbour to the right one."""
    r = np.asarray(rhos, float)
    mid = np.sqrt(r[1:] * r[:-1])
    left = np.r_[r[0] / math.sqrt(r[1] / r[0]) if len(r) > 1 else r[0] / 2, mid]
    right = np.r_[mid, r[-1] * math.sqrt(r[-1] / r[-2]) if len(r) > 1 else r[-1] * 2]
    return left, right


def map_figure(rmap: dict):
    """``fig_5_b4_claims_over_rho``: PISMC's peak and RMS body acceleration against LQR and passive over rho,
    the share of the run inside the layer, and the verdicts (bands where the performance and the sliding claims hold).

    Parameters
    ----------
    rmap : dict
        :func:`rho_map`.

    Returns
    -------
    Figure
        Body acceleration (m/s^2), share inside the layer (-) and verdict bands against rho (log axis).
    """
    from matplotlib.patches import Patch

    from ...publish.plotting import STYLE, ReaderFigure

    m = _main_map(rmap)
    rows = m["rows"]
    rhos = np.array([r["rho"] for r in rows])
    ok = np.array([not r["error"] for r in rows])
    left, right = _spans(rhos)
    fig = ReaderFigure(figsize=(7.4, 7.6), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 1.6]})
    for ax in (ax1, ax2):
        for g, colour in (("performance", "tab:green"), ("sliding", "tab:purple")):
            for i, r in enumerate(rows):
                if _holds(r, rmap["groups"][g]):
                    ax.axvspan(left[i], right[i], color=colour, alpha=0.13, lw=0)
    acc = lambda r, s: r["pismc"]["body_acceleration"][s] if r["pismc"] else np.nan  # noqa: E731
    for s, ls in (("peak", "-"), ("rms", "--")):
        ax1.plot(rhos[ok], [acc(r, s) for r in rows if not r["error"]], marker="o", ms=3, ls=ls, color=STYLE["pismc"]["color"],
                 label=f"PISMC {s} (delta = {m['delta']:g})")
        for c, name in (("lqr", "LQR"), ("passive", "passive")):
            ax1.axhline(rmap[c]["body_acceleration"][s], color=STYLE[c]["color"], ls=ls, lw=1.1, label=f"{name} {s}")
    for o in rmap["maps"]:
        if o is m:
            continue
        good = [r for r in o["rows"] if not r["error"]]
        ax1.plot([r["rho"] for r in good], [acc(r, "peak") for r in good], ls=":", lw=1.0, color="tab:red", alpha=0.6,
                 marker="x" if o["delta_factor"] < 1 else "+", ms=4, label=f"PISMC peak (delta = {o['delta']:g})")
    ax1.set_ylabel("body acceleration (m/s$^2$)", fontsize=8)
    handles, labels = ax1.get_legend_handles_labels()
    handles += [Patch(color="tab:green", alpha=0.25), Patch(color="tab:purple", alpha=0.25)]
    labels += [f"{_label(rmap['groups']['performance'])} hold", f"{_label(rmap['groups']['sliding'])} hold"]
    ax1.legend(handles, labels, fontsize=6, ncol=3, loc="upper left")
    ax2.plot(rhos[ok], [100 * r["fraction_inside"] for r in rows if not r["error"]], marker="o", ms=3, color="k",
             label="share of the run inside the layer")
    ax2.set_ylabel("inside |sigma| <= delta (%)", fontsize=8)
    ax2.set_ylim(0, 105)
    tw = ax2.twinx()
    tw.plot(rhos[ok], [r["max_abs_sigma"] / m["delta"] for r in rows if not r["error"]], marker="s", ms=3,
            color="tab:orange", ls="--", label="max |sigma| / delta")
    tw.set_yscale("log")
    tw.set_ylabel("max |sigma| / delta", fontsize=8, color="tab:orange")
    ax2.legend(fontsize=6, loc="center left")
    tw.legend(fontsize=6, loc="lower right")
    for j, c in enumerate(rmap["claims"]):
        for i, r in enumerate(rows):
            ax3.fill_between([left[i], right[i]], j - 0.42, j + 0.42, color=_COLOURS[r["verdicts"][c]], lw=0)
    ax3.set_yticks(range(len(rmap["claims"])), rmap["claims"], fontsize=7)
    ax3.set_ylim(len(rmap["claims"]) - 0.5, -0.5)
    fig.legend([Patch(color=v) for v in _COLOURS.values()], list(_COLOURS), fontsize=6, ncol=4, loc="outside lower center")
    for ax in (ax1, ax2, ax3):
        ax.set_xscale("log")
        ax.grid(True, which="major", alpha=0.3)
        ax.axvline(rmap["rho"], color="0.3", lw=0.8, ls=":")
    ax3.set_xlabel("sliding gain rho (design's rho dotted)")
    ax3.set_xlim(left[0], right[-1])
    fig.suptitle(f"Beyond the thesis: the claims over rho (Fig 5.1 road, delta = {m['delta']:g}; verdicts of the ledger)",
                 fontsize=10)
    return fig


#: the generated block of docs/claims_over_rho.md (``<!-- rhomap:start --> ... <!-- rhomap:end -->``)
DOCS_BLOCK = "rhomap"


def docs_block(rmap: dict) -> str:
    """The generated block of ``docs/claims_over_rho.md``: the sentence and the map at each delta (markdown).

    Parameters
    ----------
    rmap : dict
        :func:`rho_map`.

    Returns
    -------
    str
        Markdown.
    """
    parts = [f"**Finding.** {map_sentence(rmap)}", ""]
    for m in rmap["maps"]:
        head = "the design's" if m["delta_factor"] == 1.0 else f"{m['delta_factor']:g} x the design's"
        parts += [f"#### delta = {m['delta']:g} ({head} boundary layer)", "", map_markdown(rmap, m["delta_factor"]), ""]
    parts.append(f"LQR (does not depend on rho): peak / RMS body acceleration {rmap['lqr']['body_acceleration']['peak']:.3g} / "
                 f"{rmap['lqr']['body_acceleration']['rms']:.3g} m/s^2; passive {rmap['passive']['body_acceleration']['peak']:.3g} / "
                 f"{rmap['passive']['body_acceleration']['rms']:.3g} m/s^2.")
    return "\n".join(parts)


def update_docs(path, rmap: dict) -> None:
    """Rewrite the generated block of the page at ``path`` (``docs/claims_over_rho.md``) from ``rmap``.

    Parameters
    ----------
    path : str or path-like
        The page to rewrite.
    rmap : dict
        :func:`rho_map`.
    """
    from ...publish.md_tables import update_readme

    update_readme(path, {DOCS_BLOCK: docs_block(rmap)})
