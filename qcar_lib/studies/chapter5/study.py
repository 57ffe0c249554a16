"""Chapter 5: the simulation study -- every claim judged from runs, and the judgements judged.

The notebook ``04_simulations`` calls these (the names it uses from the modules below are
importable from here); the tests call them too (the README's verdict table and summary are
checked against :func:`readme_blocks`, a fresh computation under the literal reading).

:func:`compute` designs, runs every scenario and judges every claim under one reading. Beyond
the thesis's runs, every claim is decided from runs that can decide it
(:mod:`qcar_lib.studies.chapter5.runs`: off-surface starts for C4 and C8, fixed-step switching runs for C9), and:

* :func:`qcar_lib.studies.chapter5.controls.controls` (re-exported here) runs, for every claim, a negative and a positive
  control: cases where the claim is false and true, simulated and judged by the same rule;
* :func:`readings_grid` and :func:`robustness` judge the claims under other readings
  and other numerical choices; :func:`sensitivity_sweep` changes the other options one at a time;
* :mod:`qcar_lib.studies.chapter5.rho_map` judges C1-C4, C8 and C10 together over a log grid of rho (the README summary's last sentence).

Below it: :mod:`qcar_lib.studies.chapter5.runs` (the runs and the claim inputs),
:mod:`qcar_lib.studies.chapter5.figures` (Figs 5.1-5.26), :mod:`qcar_lib.studies.chapter5.notes` (each figure
narrated) and :mod:`qcar_lib.studies.chapter5.replication_report` (the summary and the replication report).
"""

from __future__ import annotations

import itertools
import textwrap
from dataclasses import replace

import numpy as np

from .. import claims as claims_mod
from .figures import (FIGURES, MARGIN_FIGURE, c9_step_figure, decomposition_figure, make_figures,
                               tolerance_margin_figure)
from .notes import c9_step_notes, figure_notes
from .replication_report import controls_table, grid_markdown, reading_heading, report_markdown, summary_for
from .runs import (C9_DT, C9_STEPS, C9_STEPS_QUICK, RHO_C9, c9_step_sweep, chattering_inputs, claim_inputs,
                            decomposition_summary, layer_step_bound, metrics_table, run_scenarios)
from .controls import controls
from ...model.quarter_car import QuarterCarParams
from ...model.options import OPTIONS, Interpretation, literal_interpretation
from ...sim.design import make_design, thesis_roads
from ...publish.md_tables import update_readme

__all__ = ["compute", "controls", "c9_step_sweep", "readings_grid", "GRID_FACTORS", "GRID_SENSORS", "readings_share",
           "claim_labels", "robustness", "ROBUSTNESS_SWEEP", "ROBUSTNESS_SWEEP_QUICK", "BISECT_TOL", "sensitivity_sweep",
           "readme_blocks", "update_readme", "docs_blocks",
           # the notebook's calls into the modules below
           "C9_DT", "C9_STEPS", "C9_STEPS_QUICK", "RHO_C9", "layer_step_bound", "controls_table",
           "FIGURES", "make_figures", "decomposition_figure", "c9_step_figure", "c9_step_notes", "figure_notes",
           "MARGIN_FIGURE", "tolerance_margin_figure", "grid_markdown", "reading_heading",
           "report_markdown", "summary_for", "chattering_inputs", "claim_inputs", "decomposition_summary",
           "metrics_table", "run_scenarios"]


def compute(params: QuarterCarParams = QuarterCarParams(), interp: Interpretation | None = None,
            include_rho: bool = True, reuse: dict | None = None, bump_height: float | None = None,
            include_chattering: bool = True, **design_kwargs) -> dict:
    """Design, run every scenario, and judge every claim, under one interpretation (default: the literal one).

    ``bump_height`` (m) sets the height of RP1/RP2 (eq. 2.26: 0.1 m); ``design_kwargs`` go to
    :func:`qcar_lib.sim.design.make_design` (C, rho, delta, gamma, K_obs, ...). Without
    ``include_rho`` (the rho cases, C8) or ``include_chattering`` (the fine-step runs of C9)
    those claims are judged ``not testable`` (the ledger's rule for a missing run).

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI); Table 2.1 by default.
    interp : Interpretation, optional
        The readings of the open points (:mod:`qcar_lib.model.options`); the literal one by default.
    include_rho : bool
        Run the rho cases of Section 5.1.3 (C8).
    reuse : dict, optional
        A previous ``compute(...)["sims"]`` whose passive and LQR runs hold for this design; only
        PISMC is rerun.
    bump_height : float, optional
        Height of the RP1/RP2 bump, m; 0.1 m (eq. 2.26) by default.
    include_chattering : bool
        Run the fine-step runs of C9.
    **design_kwargs
        Passed to :func:`qcar_lib.sim.design.make_design` (C, rho, delta, gamma, K_obs, ...).

    Returns
    -------
    dict
        ``design`` (:class:`~qcar_lib.sim.design.Design`), ``roads`` (name -> RoadProfile), ``sims``
        (scenario -> controller -> SimResult, SI), ``inputs`` (the numbers the claims are judged on) and
        ``claims`` (C1-C10 -> ``{'verdict', ...}``, :func:`qcar_lib.studies.claims.judge_all`).

    Examples
    --------
    Every Chapter 5 run takes tens of seconds (more on a cold numba cache), too slow for a doctest,
    so the example is skipped; ``tests/test_verdicts.py`` runs it.

    >>> res = compute()                                      # doctest: +SKIP
    >>> sorted(res), sorted(res["sims"]["RP1"])              # doctest: +SKIP
    (['claims', 'design', 'inputs', 'roads', 'sims'], ['lqr', 'passive', 'pismc'])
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
# The readings grid and the robustness sweep
# --------------------------------------------------------------------------------------------

#: the readings the grid runs in every combination: the two that decide the performance claims, and the
#: sensor set (which the text does not state: Section 4.3 checks rank(CB) = 1 and the rank condition 6
#: for its own C, and every set of :data:`GRID_SENSORS` passes both)
GRID_FACTORS = ("k_sign", "disturbance_estimate", "sensors")
#: the sensor sets of the grid: those of the ``sensors`` option that pass the checks Section 4.3 reports
#: (assumption 1 rank(CB) = rank B = 1, assumption 2 rank 6, assumption 5 observable), from
#: :func:`qcar_lib.studies.chapter4.sensor_comparison` -- the default and ``full_state`` (C = I)
GRID_SENSORS = ("acceleration_travel_and_body_displacement", "full_state")
#: options that change PISMC alone: readings differing only in these share the passive and LQR runs
_PISMC_ONLY = ("k_sign", "disturbance_estimate")


def _verdicts(res) -> dict:
    return {cid: c["verdict"] for cid, c in res["claims"].items()}


def _grid_choices(name: str):
    return GRID_SENSORS if name == "sensors" else OPTIONS[name][0]


def readings_grid(params: QuarterCarParams = QuarterCarParams(), base: Interpretation | None = None,
                  factors=GRID_FACTORS, base_result: dict | None = None, **design_kwargs) -> list[dict]:
    """C1-C10 under every combination of ``factors`` (each over its choices), around ``base``.

    ``sensors`` runs over :data:`GRID_SENSORS` (the sets that pass the checks the thesis reports),
    every other factor over its option's choices.

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI).
    base : Interpretation, optional
        The reading the factors are changed from (default: the literal one).
    factors : sequence of str
        Option names (default :data:`GRID_FACTORS`).
    base_result : dict, optional
        :func:`compute`'s result for ``base`` (reused where a row is that reading).
    **design_kwargs
        Passed to :func:`compute` (C, rho, delta, gamma, K_obs, bump_height).

    Returns
    -------
    list of dict
        Rows ``{'reading': {option: value}, 'literal': bool, 'verdicts': {C1..C10},
        'metrics': {controller: {criterion: {'peak', 'rms'}}}, 'error': str}``: the metrics of
        passive, LQR and PISMC on the Fig 5.1 road (SI). ``literal`` marks the row of the literal
        reading (:func:`qcar_lib.model.options.literal_interpretation`; for ``sensors``, which the text does
        not state, its default). Passive and LQR do not depend on ``k_sign`` or
        ``disturbance_estimate``, so their runs are shared between readings that differ only there.
        A reading that cannot be built is a row with every verdict ``not testable`` and its ``error``.
    """
    base = literal_interpretation() if base is None else base
    lit = literal_interpretation()
    rows = []
    reuse_by = {}
    if base_result is not None:
        reuse_by[tuple(getattr(base_result["design"].interp, f) for f in factors if f not in _PISMC_ONLY)] = \
            base_result["sims"]
    for combo in itertools.product(*(_grid_choices(f) for f in factors)):
        change = dict(zip(factors, combo))
        interp = replace(base, **change)
        key = tuple(v for f, v in change.items() if f not in _PISMC_ONLY)
        row = {"reading": change, "literal": all(getattr(lit, k) == v for k, v in change.items())}
        try:
            if base_result is not None and interp == base_result["design"].interp:
                res = base_result
            else:
                res = compute(params, interp, reuse=reuse_by.get(key), **design_kwargs)
                reuse_by.setdefault(key, res["sims"])
            row["verdicts"] = _verdicts(res)
            row["metrics"] = {c: {k: dict(v) for k, v in m.items()} for c, m in res["inputs"]["metrics"]["fig5_1"].items()}
            row["error"] = ""
        except (ValueError, RuntimeError) as exc:  # a reading that cannot be built is reported, not hidden
            row["verdicts"] = {cid: "not testable" for cid in claims_mod.CLAIMS}
            row["metrics"] = {}
            row["error"] = f"{type(exc).__name__}: {exc}"[:200]
        rows.append(row)
    return rows


def readings_share(rows: list[dict]) -> dict:
    """For each claim, the share of the built readings of the grid under which it holds.

    Parameters
    ----------
    rows : list of dict
        :func:`readings_grid`'s rows: each with ``reading``, ``literal``, ``verdicts`` and ``error``.

    Returns
    -------
    dict
        claim id -> ``{'holds': n, 'of': m, 'share': n / m, 'literal_holds': bool,
        'not_testable': k, 'not_built': j}``: ``holds`` counts the built rows judged
        ``reproduced``, ``of`` the built rows (a reading that cannot be built is counted apart,
        in ``not_built``), ``literal_holds`` the literal row's verdict.

    Raises
    ------
    ValueError
        Rows that are not one grid: no literal row or more than one, a reading listed twice,
        a row without a verdict for every claim or with a verdict that is not one of
        :data:`qcar_lib.studies.claims.VERDICTS`.

    Examples
    --------
    >>> rows = [{"reading": {"k": "a"}, "literal": True, "error": "",
    ...          "verdicts": {c: "reproduced" for c in claims_mod.CLAIMS}},
    ...         {"reading": {"k": "b"}, "literal": False, "error": "",
    ...          "verdicts": {c: "not reproduced" for c in claims_mod.CLAIMS}}]
    >>> readings_share(rows)["C1"]
    {'holds': 1, 'of': 2, 'share': 0.5, 'literal_holds': True, 'not_testable': 0, 'not_built': 0}
    """
    lit = [r for r in rows if r.get("literal")]
    if len(lit) != 1:
        raise ValueError(f"rows must hold exactly one literal reading; got {len(lit)}: "
                         f"{str([r.get('reading') for r in lit])[:200]}")
    seen = set()
    for r in rows:
        key = tuple(sorted(r["reading"].items()))
        if key in seen:
            raise ValueError(f"rows list the reading {str(r['reading'])[:200]} twice; expected each reading once")
        seen.add(key)
        v = r.get("verdicts") or {}
        if set(v) != set(claims_mod.CLAIMS) or any(x not in claims_mod.VERDICTS for x in v.values()):
            raise ValueError(f"row {str(r['reading'])[:120]} has verdicts {str(v)[:200]}; expected one of "
                             f"{list(claims_mod.VERDICTS)} for each of {list(claims_mod.CLAIMS)}")
    built = [r for r in rows if not r.get("error")]
    out = {}
    for cid in claims_mod.CLAIMS:
        holds = sum(r["verdicts"][cid] == "reproduced" for r in built)
        out[cid] = {"holds": holds, "of": len(built), "share": holds / len(built) if built else float("nan"),
                    "literal_holds": lit[0]["verdicts"][cid] == "reproduced",
                    "not_testable": sum(r["verdicts"][cid] == "not testable" for r in built),
                    "not_built": len(rows) - len(built)}
    return out


#: numerical choices nobody can read from the text, swept one at a time around the default reading;
#: observer_pole_scale on a 0.5 grid (C5 flips between 4 and 5), then every flip bisected (:data:`BISECT_TOL`)
ROBUSTNESS_SWEEP = {"observer_pole_scale": [float(x) for x in np.arange(2.0, 10.0 + 1e-9, 0.5)],
                    "rp2_second_bump_delay": [0.25, 0.5, 1.0, 1.5, 2.0],
                    "t_end": [3.0, 4.0, 5.0, 7.5, 10.0]}
#: quick mode (QCAR_QUICK, make test): a coarser grid (recorded in the results); the flips are still bisected
ROBUSTNESS_SWEEP_QUICK = {"observer_pole_scale": [2.0, 4.0, 6.0, 8.0, 10.0],
                          "rp2_second_bump_delay": [0.25, 2.0], "t_end": [3.0, 10.0]}
#: each flip between two swept values is bisected until its bracket is this narrow (in the option's unit)
BISECT_TOL = 1e-3


def robustness(params: QuarterCarParams = QuarterCarParams(), base: Interpretation | None = None,
               sweep: dict | None = None, base_result: dict | None = None, quick: bool = False,
               grid: list[dict] | None = None, bisect_tol: float = BISECT_TOL, **design_kwargs) -> dict:
    """Label each claim robust (same verdict at every swept value) or fragile, locate each flip, share of readings.

    Each option of ``sweep`` (default :data:`ROBUSTNESS_SWEEP`, or the quick one) is
    changed alone from ``base``. A value at which the runs cannot decide the claim
    (``not testable``, e.g. a horizon before RP2's second bump) is listed in
    ``undecided``, not counted as a flip. Wherever a claim's verdict differs between two
    neighbouring numeric values (both decided), the flip is bisected with the same runs and
    rule, on the multiples of ``bisect_tol``, until the bracket is at most ``bisect_tol`` wide (a
    midpoint that cannot be decided
    stops the bisection and is reported); two flips between the same neighbours cancel out and
    are not seen (the grid's step bounds what is resolved, and is recorded).

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI).
    base : Interpretation, optional
        The reading swept around (default: the literal one).
    sweep : dict, optional
        option -> values.
    base_result : dict, optional
        :func:`compute`'s result for ``base``.
    quick : bool
        Use :data:`ROBUSTNESS_SWEEP_QUICK` (still bisected).
    grid : list of dict, optional
        :func:`readings_grid`'s rows: adds ``readings_share`` (:func:`readings_share`), and the
        same per claim.
    bisect_tol : float
        Width of a bisected bracket (option's unit), > 0.
    **design_kwargs
        Passed to :func:`compute`.

    Returns
    -------
    dict
        claim -> ``{'label', 'swept', 'flips', 'undecided', 'verdict', 'flip_points'
        (and 'readings_share' with a grid)}``; ``flip_points``: list of ``{'option', 'claim',
        'lower', 'upper', 'at', 'verdict_lower', 'verdict_upper', 'resolution', 'note'}``
        (all claims); ``readings_share`` (with a grid); ``_meta`` (quick or full, the values
        swept, the bisection tolerance and what was not resolved).
    """
    base = literal_interpretation() if base is None else base
    sweep = sweep or (ROBUSTNESS_SWEEP_QUICK if quick else ROBUSTNESS_SWEEP)
    bisect_tol = float(bisect_tol)
    if not (bisect_tol > 0 and np.isfinite(bisect_tol)):
        raise ValueError(f"bisect_tol must be a finite number > 0; got {bisect_tol!r}")
    base_res = base_result if base_result is not None else compute(params, base, **design_kwargs)
    ref = _verdicts(base_res)
    cache = {}

    def verdicts_at(name, value):
        key = (name, _num(value))
        if key not in cache:
            if value == getattr(base, name):
                cache[key] = ref
            else:
                try:
                    cache[key] = _verdicts(compute(params, replace(base, **{name: value}), **design_kwargs))
                except (ValueError, RuntimeError):
                    cache[key] = {cid: "not testable" for cid in claims_mod.CLAIMS}
        return cache[key]

    per = {cid: [] for cid in claims_mod.CLAIMS}
    points = []
    for name, values in sweep.items():
        seen = [(value, verdicts_at(name, value)) for value in values]
        for value, v in seen:
            for cid in per:
                per[cid].append({"option": name, "value": _num(value), "verdict": v[cid]})
        if OPTIONS[name][0] is not None:  # a choice option: nothing between its values
            continue
        ordered = sorted(seen, key=lambda sv: sv[0])
        for (lo, vlo), (hi, vhi) in zip(ordered, ordered[1:]):
            for cid in claims_mod.CLAIMS:
                a, b = vlo[cid], vhi[cid]
                if a == b or "not testable" in (a, b):
                    continue
                points.append(_bisect(verdicts_at, name, cid, float(lo), float(hi), a, b, bisect_tol))
    out = {}
    for cid, seen in per.items():
        flips = [s for s in seen if s["verdict"] != ref[cid] and s["verdict"] != "not testable"]
        undecided = [s for s in seen if s["verdict"] == "not testable" and ref[cid] != "not testable"]
        out[cid] = {"label": "fragile" if flips else "robust", "swept": {k: list(map(_num, v)) for k, v in sweep.items()},
                    "flips": flips, "undecided": undecided, "verdict": ref[cid],
                    "flip_points": [f for f in points if f["claim"] == cid]}
    out["flip_points"] = points
    if grid is not None:
        share = readings_share(grid)
        out["readings_share"] = share
        for cid in claims_mod.CLAIMS:
            out[cid]["readings_share"] = share[cid]
    steps = {k: float(np.min(np.diff(sorted(v)))) for k, v in sweep.items()
             if OPTIONS[k][0] is None and len(v) > 1}
    out["_meta"] = {"quick": bool(quick), "swept": {k: list(map(_num, v)) for k, v in sweep.items()},
                    "bisect_tol": bisect_tol, "runs": len(cache),
                    "note": (("quick mode: a coarser grid" if quick else "full sweep")
                             + f"; every flip between neighbouring values bisected to {bisect_tol:g}; not resolved: "
                             "two flips between the same neighbours (smallest steps: "
                             + ", ".join(f"{k} {v:g}" for k, v in steps.items()) + ")")}
    return out


def _bisect(verdicts_at, name, cid, lo, hi, vlo, vhi, tol) -> dict:
    """Narrow the bracket [lo, hi] of ``cid``'s flip (verdict ``vlo`` at lo, ``vhi`` at hi) to ``tol``."""
    note = ""
    while hi - lo > tol * (1 + 1e-9):
        # on the multiples of tol, so that e.g. a bump delay keeps the road's edges on the time grid
        mid = round(round(0.5 * (lo + hi) / tol) * tol, 12)
        if not lo < mid < hi:
            break
        v = verdicts_at(name, mid)[cid]
        if v == vlo:
            lo = mid
        elif v == vhi:
            hi = mid
        else:  # a third verdict (or not testable) in between: report the bracket reached
            note = f"a third verdict ({v}) at {name} = {mid:.6g}: bisection stopped"
            break
    return {"option": name, "claim": cid, "lower": lo, "upper": hi, "at": 0.5 * (lo + hi),
            "verdict_lower": vlo, "verdict_upper": vhi, "resolution": hi - lo, "note": note}


def claim_labels(robust: dict) -> dict:
    """The per-claim entries of :func:`robustness`'s result (what :func:`qcar_lib.studies.claims.ledger_markdown` takes).

    Parameters
    ----------
    robust : dict
        :func:`robustness`'s result (claim entries beside ``flip_points``, ``readings_share``, ``_meta``, ...).

    Returns
    -------
    dict
        claim id -> its entry, for the claims of :data:`qcar_lib.studies.claims.CLAIMS` present.
    """
    return {cid: robust[cid] for cid in claims_mod.CLAIMS if cid in robust}


def _num(value):
    return float(value) if isinstance(value, (int, float, np.floating, np.integer)) else value


#: options varied by the sensitivity sweep, one at a time (k_sign x disturbance_estimate x GRID_SENSORS is the grid)
SWEEP_FACTORS = ()
_COMPARATIVE = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C9", "C10")


def sensitivity_sweep(params: QuarterCarParams = QuarterCarParams(), base: Interpretation | None = None,
                      factors=SWEEP_FACTORS, one_at_a_time=None, quick: bool = False) -> list[dict]:
    """Which readings reproduce each claim: every other choice option changed alone from ``base``.

    ``factors`` (all combinations) default to none: ``k_sign`` x ``disturbance_estimate`` x the
    sensor sets of :data:`GRID_SENSORS` is :func:`readings_grid`; the other sensor sets (which fail
    a check the thesis reports) are changed here one at a time. C8 (the rho cases) is judged in
    :func:`compute`.

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI).
    base : Interpretation, optional
        The reading changed from; the literal one by default.
    factors : sequence of str
        Options run in every combination (default :data:`SWEEP_FACTORS`, none).
    one_at_a_time : sequence of str, optional
        Options changed alone; by default every choice option not in the grid (and the sensor sets
        outside :data:`GRID_SENSORS`).
    quick : bool
        At most two readings (for the tests).

    Returns
    -------
    list of dict
        Per reading ``reading`` (the changes, str), the verdict of each comparative claim, and
        ``error`` (why the reading cannot be built, at most 160 characters, or '').
    """
    base = literal_interpretation() if base is None else base
    readings = [dict(zip(factors, combo)) for combo in itertools.product(*(OPTIONS[f][0] for f in factors))] \
        if factors else []
    rest = one_at_a_time
    if rest is None:
        rest = [k for k, (c, _, _) in OPTIONS.items() if c is not None and len(c) > 1 and k not in factors
                and (k not in GRID_FACTORS or k == "sensors")]
    for name in rest:
        for value in OPTIONS[name][0]:
            if name == "sensors" and value in GRID_SENSORS:  # those are the grid's
                continue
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
        # at most 160 characters, cut between words and marked as cut (a table cell, not a log)
        err = textwrap.shorten(f"{type(exc).__name__}: {exc}", 160, placeholder=" [...]")
    return {"reading": label, **verdicts, "error": err}


# --------------------------------------------------------------------------------------------
# The README's generated blocks
# --------------------------------------------------------------------------------------------

def readme_blocks(params: QuarterCarParams = QuarterCarParams(), quick: bool = False, res: dict | None = None,
                  grid: list | None = None, rob: dict | None = None, rmap: dict | None = None) -> dict:
    """The README's generated blocks under the literal reading: ``verdicts`` (table with robustness labels)
    and ``inshort`` (the summary, one bullet per sentence, with the claims over rho of
    :mod:`qcar_lib.studies.chapter5.rho_map`), from a fresh computation.

    Parameters
    ----------
    params : QuarterCarParams
        Plant parameters (SI).
    quick : bool
        A shorter robustness sweep (for the tests).
    res, grid, rob, rmap : optional
        Parts already computed for ``params`` (``make docs`` and the tests share them with
        :func:`qcar_lib.studies.chapter5.verdicts.verdicts_page`): :func:`compute`, its
        :func:`readings_grid`, its :func:`robustness` (``quick`` as here) and
        :func:`qcar_lib.studies.chapter5.rho_map.rho_map` on its runs; each one absent is computed.

    Returns
    -------
    dict of str to str
        ``verdicts`` and ``inshort``, Markdown.
    """
    res = compute(params) if res is None else res
    grid = readings_grid(params, base_result=res) if grid is None else grid
    rob = robustness(params, base_result=res, quick=quick, grid=grid) if rob is None else rob
    dec = decomposition_summary(res["design"], res["sims"])
    claims = res["claims"]
    if rmap is None:
        from .rho_map import rho_map  # the claims over rho (issue 25, section 4): passive and LQR runs reused

        rmap = rho_map(params, base_sims=res["sims"])
    return {"verdicts": claims_mod.ledger_markdown(claims, claim_labels(rob)),
            "inshort": summary_for(res, grid, dec, rho_map=rmap, bullets=True)}


def docs_blocks(params=None, ctrl: dict | None = None, res: dict | None = None, search: list | None = None) -> dict:
    """The generated blocks of ``docs/controls.md`` under the literal reading, from a fresh computation:
    ``controls`` (:func:`controls_markdown`), ``c9_steps`` (:func:`c9_markdown`), ``search``
    (:func:`performance_search`) and ``numerics``
    (:func:`qcar_lib.studies.chapter5.replication_report.numerics_markdown`). ``ctrl``: controls already computed for it.

    Parameters
    ----------
    params : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.
    ctrl : dict, optional
        :func:`qcar_lib.studies.chapter5.controls.controls` already computed for ``params``.
    res : dict, optional
        ``compute(params, include_chattering=False)`` already computed.
    search : list of dict, optional
        :func:`qcar_lib.studies.chapter5.controls.performance_search` of ``res`` already computed.

    Returns
    -------
    dict of str to str
        Block name -> Markdown.
    """
    from . import study as chapter5
    from .controls import c9_markdown, controls_markdown, performance_search, search_markdown
    from .replication_report import gain_match, numerics_markdown, peak_sampling_error
    from .runs import C9_STEPS, c9_step_sweep
    from ...model.quarter_car import QuarterCarParams

    if res is None:
        res = chapter5.compute(params or QuarterCarParams(), include_chattering=False)
    if ctrl is None:
        ctrl = controls(res["design"], res["sims"], res["inputs"], res["roads"])
    rows = c9_step_sweep(res["design"], res["roads"]["fig5_1"], C9_STEPS)
    return {"controls": controls_markdown(ctrl), "c9_steps": c9_markdown(rows),
            "search": search_markdown(performance_search(res["design"], res["roads"]) if search is None else search),
            "numerics": numerics_markdown(gain_match(res["design"]), peak_sampling_error(res["design"], res["roads"]))}
