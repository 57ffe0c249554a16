"""The verdicts a referee signs: margins, the two robustness labels and the sensors finding (docs/verdicts.md).

Every number on the page comes from a fresh computation under the literal reading
(:func:`verdicts_page`); ``python -m qcar_lib.studies.chapter5.verdicts docs/verdicts.md`` rewrites
the page, and a test checks that the committed page equals a fresh computation.
The notebook ``04_simulations`` shows the same sections from its own runs.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .. import chapter4, claims as claims_mod
from ...model.quarter_car import QuarterCarParams
from ...model.options import literal_interpretation
from ...publish.md_tables import markdown_table

__all__ = ["margin_figure_notes", "margins_markdown", "flip_points_markdown", "shares_markdown", "sensors_markdown", "verdicts_page",
           "write_verdicts_page"]


def margins_markdown(claims: dict) -> str:
    """One row per rule with a tolerance: the tolerance, the verdict, every flip point and the margin.

    Parameters
    ----------
    claims : dict
        :func:`qcar_lib.studies.claims.judge_all`'s output (each claim's ``margin``).

    Returns
    -------
    str
        A markdown table.
    """
    rows = []
    for cid in claims_mod.TOLERANCES:
        g = claims[cid].get("margin")
        if not g:
            rows.append({"claim": cid, "tolerance": "", "verdict": claims[cid]["verdict"], "flip points": "no run",
                         "margin": ""})
            continue
        rows.append({"claim": cid, "tolerance": f"{g['parameter']} = {100 * g['tolerance']:g} %",
                     "verdict": g["verdict"], "statistic": g["statistic"],
                     "flip points": "; ".join(f"{100 * f['at']:.4g} % ({f['below']} below, {f['above']} from it)"
                                              for f in g["flips"]) or "none",
                     "margin": claims_mod.margin_text(g)})
    return markdown_table(rows)


def margin_figure_notes(claims: dict) -> dict:
    """The passages around the verdict-against-tolerance figure: ``thesis`` (fixed) and ``run`` (computed).

    Parameters
    ----------
    claims : dict
        :func:`qcar_lib.studies.claims.judge_all`'s output.

    Returns
    -------
    dict
        ``{'thesis': str, 'run': str}`` (markdown).
    """
    thesis = ("**Beyond the thesis.** The thesis gives no number for what 'follow' means (Section 5.1.1, "
              "Figs 5.9-5.14), for 'good agreement' of the road estimate (Section 6.1), for 'retaining road "
              "handling' (Section 5.1.1) or for the chattering the boundary layer overcomes (Section 5.2): the "
              "ledger's tolerances are choices. Each panel calls the claim's rule at every tolerance on the "
              "measured values of this run.")
    parts = []
    for cid in claims_mod.TOLERANCES:
        g = claims[cid].get("margin")
        parts.append(f"{cid} **{claims[cid]['verdict']}**: " + (claims_mod.margin_text(g) if g else "no run"))
    return {"thesis": thesis, "run": "; ".join(parts) + "."}


def flip_points_markdown(robust: dict) -> str:
    """The bisected flip points of :func:`qcar_lib.studies.chapter5.study.robustness` as a table (or a sentence: none).

    Parameters
    ----------
    robust : dict
        :func:`qcar_lib.studies.chapter5.study.robustness`: claim -> its labels and flip points.

    Returns
    -------
    str
        Markdown table, or the sentence that no claim flips.
    """
    pts = robust.get("flip_points") or []
    if not pts:
        return "No claim flips between neighbouring swept values."
    return markdown_table([{"option": f["option"], "claim": f["claim"], "bracket": f"[{f['lower']:.6g}, {f['upper']:.6g}]",
                            "verdict below": f["verdict_lower"], "verdict above": f["verdict_upper"],
                            "note": f["note"]} for f in pts])


def shares_markdown(robust: dict) -> str:
    """Each claim's two labels: the numerical sweep and the share of the readings grid under which it holds.

    Parameters
    ----------
    robust : dict
        :func:`qcar_lib.studies.chapter5.study.robustness`.

    Returns
    -------
    str
        Markdown table.
    """
    share = robust.get("readings_share")
    if not share:
        raise ValueError("robust has no readings_share; expected chapter5.robustness(..., grid=rows)")
    return markdown_table([{"claim": cid, "verdict (literal)": robust[cid]["verdict"],
                            "numerical sweep": robust[cid]["label"],
                            "readings holding it": f"{s['holds']} of {s['of']} ({100 * s['share']:.0f} %)",
                            "holds under the literal reading": "yes" if s["literal_holds"] else "no",
                            "not testable": s["not_testable"], "not built": s["not_built"]}
                           for cid, s in share.items()])


def sensors_markdown(grid: list[dict], lag_rows: list[dict]) -> str:
    """The verdicts under each sensor set of the grid (the other readings literal), and why full_state's C5/C6 fail.

    Parameters
    ----------
    grid : list of dict
        :func:`qcar_lib.studies.chapter5.study.readings_grid`'s rows (with a ``sensors`` factor).
    lag_rows : list of dict
        :func:`qcar_lib.studies.chapter4.estimate_lag`'s rows.

    Returns
    -------
    str
        Markdown: a table claim x sensor set, then :func:`qcar_lib.studies.chapter4.estimate_lag_markdown`.
    """
    lit = literal_interpretation()
    rows = [r for r in grid if "sensors" in r["reading"]
            and all(getattr(lit, k) == v for k, v in r["reading"].items() if k != "sensors")]
    if not rows:
        raise ValueError("grid has no sensors axis; expected chapter5.readings_grid's rows with GRID_FACTORS")
    names = [r["reading"]["sensors"] + (" (default)" if r["literal"] else "") for r in rows]
    table = markdown_table([{"claim": cid, **{n: r["verdicts"][cid] for n, r in zip(names, rows)}}
                            for cid in claims_mod.CLAIMS])
    head = ("Verdicts under each sensor set that passes the checks Section 4.3 reports (rank(CB) = rank B = 1, "
            "the rank condition 6, (A, C) observable), every other option at its literal reading:")
    return head + "\n\n" + table + "\n\n" + chapter4.estimate_lag_markdown(lag_rows)


def verdicts_page(params: QuarterCarParams = QuarterCarParams(), res: dict | None = None, grid: list | None = None,
                  rob: dict | None = None) -> str:
    """docs/verdicts.md from a fresh computation under the literal reading (full sweep).

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI).
    res, grid, rob : optional
        Parts already computed for ``params`` (shared with
        :func:`qcar_lib.studies.chapter5.study.readme_blocks`): ``chapter5.compute(params)``,
        its ``readings_grid`` and its full ``robustness`` over that grid; each one absent is computed.

    Returns
    -------
    str
        The page (markdown).
    """
    from . import study as chapter5
    from .figures import MARGIN_FIGURE
    from .replication_report import grid_factors

    res = chapter5.compute(params) if res is None else res
    grid = chapter5.readings_grid(params, base_result=res) if grid is None else grid
    rob = chapter5.robustness(params, base_result=res, grid=grid) if rob is None else rob
    interp = res["design"].interp
    lag = chapter4.estimate_lag(params, interp, res["roads"]["fig5_1"])
    fig = f"figures/fig_5_{MARGIN_FIGURE[0]}_{MARGIN_FIGURE[1]}.png"
    lines = [
        "# Verdicts: margins, two robustness labels, and the sensors",
        "",
        "<!-- generated by `python -m qcar_lib.studies.chapter5.verdicts docs/verdicts.md` from a fresh computation under "
        "the literal reading; tests/test_sensor_lag.py checks it is current -->",
        "",
        "Every verdict of the claims ledger (`qcar_lib.studies.claims`) under the literal reading, with three things a "
        "referee asks of it: how far each tolerance is from flipping the verdict (the **margin**), whether the "
        "verdict survives the numerical choices nobody can read from the text (the **numerical sweep**, each "
        "flip located by bisection), and under how many of the readings the text leaves open it holds (the "
        "**readings share**, over the readings grid of `04_simulations`, which now includes the sensor set).",
        "",
        "## The verdict table",
        "",
        claims_mod.ledger_markdown(res["claims"], chapter5.claim_labels(rob)),
        "",
        "## A margin for every tolerance",
        "",
        "The 5 % of C5 and C6, C10's 5 % and C9's 1 % above 30 Hz are choices, not readings of the text. "
        "Each rule takes its tolerance as an argument (`claims.judge_all(m, follow_tol=..., retain_tol=..., "
        "chatter_fraction=...)`); `claims.margins` lists the tolerances at which the rule itself gives another "
        "verdict, from the same measured values. Verdict against tolerance is drawn in "
        f"`{fig}` (notebook 04).",
        "",
        margins_markdown(res["claims"]),
        "",
        "## Flip points of the numerical sweep",
        "",
        f"{rob['_meta']['note']}. Swept one at a time: "
        + ", ".join(f"`{k}` {v}" for k, v in rob["_meta"]["swept"].items()) + ".",
        "",
        flip_points_markdown(rob),
        "",
        "## Two labels per claim",
        "",
        f"The readings grid runs {grid_factors(grid)} ({len(grid)} readings; the "
        "sensor sets are those of `chapter5.GRID_SENSORS`); the literal row is the reading every other table "
        "uses.",
        "",
        shares_markdown(rob),
        "",
        "## The sensors the text does not state",
        "",
        "Section 4.3 reports rank(CB) = 1 and the rank condition 6 for its own C, and Assumption 1 remarks that "
        f"the assumption holds under full-state measurement (C = I). {len(chapter5.GRID_SENSORS)} candidate sets "
        "pass those checks and observe the road (`chapter4.sensor_comparison`): "
        + ", ".join(f"`{n}`" for n in chapter5.GRID_SENSORS) + ". The default "
        f"(`{interp.sensors}`) stays: the text states no sensor set, C = I is named "
        "as the case where Assumption 1 holds trivially, and Chapter 4 introduces the observer to reduce the "
        "sensors (see the `sensors` option's literal note in `qcar_lib.model.options`).",
        "",
        sensors_markdown(grid, lag),
        "",
    ]
    return "\n".join(lines)


def write_verdicts_page(path) -> Path:
    """Write :func:`verdicts_page` to ``path`` (e.g. docs/verdicts.md); returns the path.

    Parameters
    ----------
    path : str or path-like
        Where to write (atomically).

    Returns
    -------
    Path
        ``path``.
    """
    from ...publish.outputs import atomic_write_text

    return atomic_write_text(Path(path), verdicts_page())


if __name__ == "__main__":  # pragma: no cover - a command-line entry point
    if len(sys.argv) != 2:
        sys.exit("usage: python -m qcar_lib.studies.chapter5.verdicts docs/verdicts.md")
    print(write_verdicts_page(sys.argv[1]))
