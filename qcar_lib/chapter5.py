"""Chapter 5: the simulation study -- every claim judged from runs, and the judgements judged.

The notebook ``04_simulations`` calls these (the names it uses from the modules below are
importable from here); the tests call them too (the README's verdict table and summary are
checked against :func:`readme_blocks`, a fresh computation under the literal reading).

:func:`compute` designs, runs every scenario and judges every claim under one reading. Beyond
the thesis's runs, every claim is decided from runs that can decide it
(:mod:`qcar_lib.chapter5_runs`: off-surface starts for C4 and C8, fixed-step switching runs for C9), and:

* :func:`qcar_lib.controls.controls` (re-exported here) runs, for every claim, a negative and a positive
  control: cases where the claim is false and true, simulated and judged by the same rule;
* :func:`readings_grid` and :func:`robustness` judge the claims under other readings
  and other numerical choices; :func:`sensitivity_sweep` changes the other options one at a time;
* :mod:`qcar_lib.rho_map` judges C1-C4, C8 and C10 together over a log grid of rho (the README summary's last sentence).

Below it: :mod:`qcar_lib.chapter5_runs` (the runs and the claim inputs),
:mod:`qcar_lib.chapter5_figures` (Figs 5.1-5.26), :mod:`qcar_lib.chapter5_notes` (each figure
narrated) and :mod:`qcar_lib.chapter5_report` (the summary and the replication report).
"""

from __future__ import annotations

import itertools
import textwrap
from dataclasses import replace

import numpy as np

from . import claims as claims_mod
from .chapter5_figures import FIGURES, c9_step_figure, decomposition_figure, make_figures
from .chapter5_notes import c9_step_notes, figure_notes
from .chapter5_report import controls_table, grid_markdown, reading_heading, report_markdown, summary_for
from .chapter5_runs import (C9_DT, C9_STEPS, C9_STEPS_QUICK, RHO_C9, c9_step_sweep, chattering_inputs, claim_inputs,
                            decomposition_summary, layer_step_bound, metrics_table, run_scenarios)
from .controls import controls
from .model import QuarterCarParams
from .options import OPTIONS, Interpretation, is_literal, literal_interpretation
from .design import make_design, thesis_roads

__all__ = ["compute", "controls", "c9_step_sweep", "readings_grid", "GRID_FACTORS", "robustness", "ROBUSTNESS_SWEEP",
           "ROBUSTNESS_SWEEP_QUICK", "sensitivity_sweep", "readme_blocks", "update_readme",
           # the notebook's calls into the modules below
           "C9_DT", "C9_STEPS", "C9_STEPS_QUICK", "RHO_C9", "layer_step_bound", "controls_table",
           "FIGURES", "make_figures", "decomposition_figure", "c9_step_figure", "c9_step_notes", "figure_notes",
           "grid_markdown", "reading_heading",
           "report_markdown", "summary_for", "chattering_inputs", "claim_inputs", "decomposition_summary",
           "metrics_table", "run_scenarios"]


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
        # at most 160 characters, cut between words and marked as cut (a table cell, not a log)
        err = textwrap.shorten(f"{type(exc).__name__}: {exc}", 160, placeholder=" [...]")
    return {"reading": label, **verdicts, "error": err}


# --------------------------------------------------------------------------------------------
# The README's generated blocks
# --------------------------------------------------------------------------------------------

def readme_blocks(params: QuarterCarParams = QuarterCarParams(), quick: bool = False) -> dict:
    """The README's generated blocks under the literal reading: ``verdicts`` (table with robustness labels)
    and ``inshort`` (the summary, one bullet per sentence, with the claims over rho of
    :mod:`qcar_lib.rho_map`), from a fresh computation."""
    res = compute(params)
    rob = robustness(params, base_result=res, quick=quick)
    grid = readings_grid(params, base_result=res)
    dec = decomposition_summary(res["design"], res["sims"])
    claims = res["claims"]
    from .rho_map import rho_map  # the claims over rho (issue 25, section 4): passive and LQR runs reused

    rmap = rho_map(params, base_sims=res["sims"])
    return {"verdicts": claims_mod.ledger_markdown(claims, {k: v for k, v in rob.items() if not k.startswith("_")}),
            "inshort": summary_for(res, grid, dec, rho_map=rmap, bullets=True)}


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
