"""Controls: for every claim a negative and a positive case, each a simulation judged by the unchanged rule.

A control is never a set of numbers edited after a run. Each side of each claim is a
*case* (options and parameters changed from the reading under test) that goes through the
same code path as the verdict: :func:`qcar_lib.sim.design.make_design` ->
:func:`qcar_lib.studies.chapter5.runs.run_scenarios` (loops, :func:`qcar_lib.sim.simulate.simulate`) ->
:func:`qcar_lib.studies.chapter5.runs.claim_inputs` -> :func:`qcar_lib.studies.claims.judge_all`.

* the **negative** control is a case where the claim is false for a physical reason; the rule
  must judge it ``not reproduced``;
* the **positive** control is a case where the claim is true; the rule must judge it
  ``reproduced``.

Where one side has no physical case (C8's rho < 0 half can never satisfy the reaching
condition: Theorem 2 gives ``sigma sigma' = -rho sigma^2/(|sigma| + delta) > 0`` for rho < 0),
the case is still run and judged, and its ``reason`` says why the verdict cannot be the one
asked for. Each side records the fingerprints of the runs it was judged from (``runs``:
scenario/controller -> sha1 of the run's arrays), and :func:`verify` recomputes a side's values
from its runs: a control whose numbers were edited after the runs fails it.

``docs/controls.md`` is generated from :func:`controls_markdown` (``make figures`` writes it;
a test checks it against a fresh computation).
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np

from .. import claims as claims_mod
from .runs import (C9_DT, RHO_C9, RHO_CASES, chattering_from_runs, claim_inputs, run_scenarios,
                            switching_runs)
from ...sim.controllers import C_THESIS, DELTA_THESIS, RHO_THESIS
from ...sim.design import make_design
from ...sim.observer import GAMMA_THESIS, K_OBS_THESIS
from ...model.options import literal_interpretation

__all__ = ["CASES", "controls", "run_case", "verify", "fingerprint", "controls_markdown", "c9_markdown",
           "performance_search", "search_markdown", "SEARCH_RHOS",
           "EXPECTED"]

#: the verdict each side must get from the unchanged rule
EXPECTED = {"negative": "not reproduced", "positive": "reproduced"}

_SLOW = {"observer_pole_scale": 0.1}  # 0.1 x the fastest LQR pole: slower than the loop it serves

#: claim -> side -> case: 'case' (what and why), 'interp' (options changed), 'design' (make_design's
#: parameters changed), 'run' (``rho_cases`` of C8, ``c9_dt``/``c9_rho`` of C9), 'reason' (why the
#: expected verdict cannot come out, where it cannot)
CASES = {
    **{cid: {"negative": {"case": "the gain's sign corrected (k_sign=lqr): PISMC's linear law is LQR's u = -Kx, "
                                  "plus the road-height feed-forward and the switching term, which add force "
                                  "without adding information",
                          "interp": {"k_sign": "lqr"}},
             "positive": {"case": "the printed sign (PISMC u = +Kx, LQR u = -Kx) without PISMC's disturbance "
                                  "term (disturbance_estimate=none): the advantage is carried by PISMC's own linear "
                                  "law, not by the road estimate",
                          "interp": {"disturbance_estimate": "none"}}}
       for cid in ("C1", "C2", "C3", "C7")},
    "C10": {"negative": {"case": "both corrections (k_sign=lqr, disturbance_estimate=observer): PISMC is LQR's "
                                 "law plus a road-rate feed-forward and the switching term, worse in ride and more "
                                 "than 5 % worse in handling (k_sign=lqr alone keeps handling within 5 %)",
                         "interp": {"k_sign": "lqr", "disturbance_estimate": "observer"}},
            "positive": {"case": "the printed sign without PISMC's disturbance term (disturbance_estimate=none)",
                         "interp": {"disturbance_estimate": "none"}}},
    "C4": {"negative": {"case": "no sliding gain to speak of (rho = 1e-3): the reaching law alone needs far longer "
                                "than the run from sigma0 = 10 delta, and nothing holds sigma in the layer at the bump",
                        "design": {"rho": 1e-3}},
           "positive": {"case": "Section 5.1.3's sliding gain (rho = 1e5): the reaching law alone reaches the layer "
                                "in milliseconds and the switching term holds sigma in it through the bump",
                        "design": {"rho": 1e5}}},
    "C5": {"negative": {"case": "an observer slower than the plant (observer_pole_scale = 0.1, K_obs = 0, so the "
                                "effective poles are the placed ones) fed only the body's absolute displacement "
                                "(sensors=body_displacement): with the literal sensors the suspension travel is "
                                "measured, and its estimate follows whatever the observer's poles",
                        "interp": {**_SLOW, "sensors": "body_displacement"}, "design": {"K_obs": 0.0}},
           "positive": {"case": "observer poles at 2x the fastest LQR pole (observer_pole_scale = 2, the low "
                                "end of the usual 2-6x rule)", "interp": {"observer_pole_scale": 2.0}}},
    "C6": {"negative": {"case": "an observer slower than the plant (observer_pole_scale = 0.1, K_obs = 0): the "
                                "road estimate cannot follow a 0.25 s bump",
                        "interp": dict(_SLOW), "design": {"K_obs": 0.0}},
           "positive": {"case": "observer poles at 2x the fastest LQR pole (observer_pole_scale = 2)",
                        "interp": {"observer_pole_scale": 2.0}}},
    "C8": {"negative": {"case": "the thesis's rho = 3 as the rho > 0 case, from the off-surface start: the "
                                "switching term (rho/|CB|) is too weak to pull sigma back against the plant, so the "
                                "reaching condition is violated; the rho < 0 case stays rho = -1e5",
                        "run": {"rho_cases": {"rho_positive": 3.0, "rho_negative": -1e5}},
                        "reason": "C8 has two halves and only the rho > 0 half can be made false: for rho < 0 "
                                  "the switching term pushes sigma away from the surface (Theorem 2: "
                                  "sigma sigma' = -rho sigma^2/(|sigma| + delta) > 0), so no physical case makes "
                                  "the rho < 0 half hold; the best negative is 'partly reproduced' with the "
                                  "rho > 0 half failing"},
           "positive": {"case": "Section 5.1.3's gains at 0.3x (rho = +3e4 and -3e4), from the off-surface start "
                                "(at 0.1x, +1e4 is too weak for the body-velocity start: it violates the condition)",
                        "run": {"rho_cases": {"rho_positive": 3e4, "rho_negative": -3e4}}}},
    "C9": {"negative": {"case": "a fixed step of 1 ms at rho = 1e5, above the held layer's bound 2 delta/rho "
                                "(qcar_lib.studies.chapter5.runs.layer_step_bound): sigma overshoots the surface at every "
                                "step and the layer chatters too",
                        "run": {"c9_dt": 1e-3}},
           "positive": {"case": "a fixed step of 25 us at rho = 1e5, well below 2 delta/rho",
                        "run": {"c9_dt": 2.5e-5}}},
}

_DESIGN_THESIS = {"C": C_THESIS, "rho": RHO_THESIS, "delta": DELTA_THESIS, "gamma": GAMMA_THESIS,
                  "K_obs": K_OBS_THESIS}
_RUN_DEFAULTS = {"rho_cases": RHO_CASES, "c9_dt": C9_DT, "c9_rho": RHO_C9}


def fingerprint(run) -> str:
    """sha1 (16 hex digits) of one run's arrays: a SimResult's ``t``, ``z``, ``u`` and ``sigma``, or a
    switching run's ``t``, ``u``, ``sigma`` (:func:`qcar_lib.studies.chapter5.runs.simulate_switching`).

    Parameters
    ----------
    run : SimResult or dict
        One run (no batch axis needed).

    Returns
    -------
    str
        16 hex digits; equal for equal arrays.

    Examples
    --------
    >>> fingerprint({"t": [0.0, 1.0], "u": [0.0, 2.0]}) == fingerprint({"t": [0.0, 1.0], "u": [0.0, 2.0]})
    True
    >>> fingerprint({"t": [0.0, 1.0], "u": [0.0, 2.0]}) == fingerprint({"t": [0.0, 1.0], "u": [0.0, 2.5]})
    False
    """
    h = hashlib.sha1()
    get = run.get if isinstance(run, dict) else (lambda k: getattr(run, k, None))
    for key in ("t", "z", "u", "sigma"):
        a = get(key)
        if a is not None:
            h.update(key.encode())
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()[:16]


def _design_kwargs(design) -> dict:
    p, o = design.pismc, design.observer
    k = np.asarray(o.K_obs, float).ravel()  # the scalar of (4.2), on the sensors the gain structure gives it
    nz = np.flatnonzero(k)
    return {"C": np.asarray(p.C, float), "rho": float(p.rho), "delta": float(p.delta), "gamma": float(o.gamma),
            "K_obs": float(k[nz[0]]) if nz.size else 0.0}


def _changes(interp, kwargs: dict, run: dict) -> dict:
    """The options, parameters and run settings of a case that differ from the literal reading."""
    lit = literal_interpretation()
    out = {k: v for k, v in interp.as_dict().items() if getattr(lit, k) != v}
    for k, v in kwargs.items():
        if not np.array_equal(np.asarray(v, float), np.asarray(_DESIGN_THESIS[k], float)):
            out[k] = np.asarray(v, float).tolist() if np.ndim(v) else float(v)
    for k, v in run.items():
        if v != _RUN_DEFAULTS[k]:
            out[k] = v
    return out


def run_case(claim: str, spec: dict, design, roads: dict, bump_height: float) -> dict:
    """Simulate one control case and judge ``claim`` by the unchanged rule.

    Parameters
    ----------
    claim : str
        One of :data:`qcar_lib.studies.claims.CLAIMS`.
    spec : dict
        A side of :data:`CASES` (``interp``, ``design``, ``run`` changes; all optional).
    design : Design
        The reading under test (the case changes it).
    roads : dict
        :func:`qcar_lib.sim.design.thesis_roads` of that reading.
    bump_height : float
        RP1's bump height, m.

    Returns
    -------
    dict
        ``case``, ``changes`` (from the literal reading), ``verdict``, ``note``, ``values`` (the rule's),
        ``expected``, ``reason`` (or None), ``runs`` (fingerprints) and ``_runs`` (the runs themselves
        and what :func:`verify` needs to recompute the values).
    """
    if claim not in claims_mod.CLAIMS:
        raise ValueError(f"claim must be one of {list(claims_mod.CLAIMS)}; got {claim!r}")
    interp = replace(design.interp, **spec.get("interp", {}))
    kwargs = {**_design_kwargs(design), **spec.get("design", {})}
    run = {**({"rho_cases": RHO_CASES} if claim == "C8" else {}),
           **({"c9_dt": C9_DT, "c9_rho": RHO_C9} if claim == "C9" else {}), **spec.get("run", {})}
    d = make_design(design.params, interp, **kwargs)
    sims = run_scenarios(d, roads, rho_cases=run.get("rho_cases", RHO_CASES), include_rho=claim == "C8")
    sw = switching_runs(d, roads["fig5_1"], (None, run["c9_rho"]), run["c9_dt"]) if claim == "C9" else None
    got = _judge(claim, d, sims, sw, run.get("c9_dt"), bump_height, roads)
    prints = {f"{sc}/{c}": fingerprint(r) for sc, dd in sims.items() for c, r in dd.items()}
    if sw:
        prints.update({f"c9_{k}/{s}": fingerprint(v[s]) for k, v in sw.items() for s in ("layer", "sign")})
    return {"case": spec["case"], "changes": _changes(interp, kwargs, run), "verdict": got["verdict"],
            "note": got["note"], "values": got["values"], "reason": spec.get("reason"), "runs": prints,
            "_runs": {"claim": claim, "design": d, "sims": sims, "switching": sw, "c9_dt": run.get("c9_dt"),
                      "bump_height": bump_height, "roads": roads}}


def _judge(claim, design, sims, sw, c9_dt, bump_height, roads) -> dict:
    chat = chattering_from_runs(design, sw, c9_dt) if sw else None
    return claims_mod.judge_all(claim_inputs(design, sims, bump_height, roads, chat))[claim]


def controls(design, sims, inputs, roads, claims=None, keep_runs: bool = False) -> dict:
    """Both controls of every claim, simulated and judged by the unchanged rule (:data:`CASES`).

    Parameters
    ----------
    design : Design
        The reading under test (the literal one in the notebook).
    sims, inputs : dict
        Its runs and claim inputs (:func:`qcar_lib.studies.chapter5.study.compute`); only ``inputs['bump_height']``
        (m) is read: every control makes its own runs.
    roads : dict
        Its roads.
    claims : iterable of str, optional
        A subset of the claims (default: all).
    keep_runs : bool
        Keep each side's runs (``_runs``: SimResults, for :func:`verify`); off for the results JSON.

    Returns
    -------
    dict
        claim -> {'negative': side, 'positive': side}, each side as :func:`run_case` returns it.
    """
    del sims  # every control simulates its own case; none reuses or edits the verdict's numbers
    bump = float(inputs["bump_height"])
    wanted = list(claims_mod.CLAIMS) if claims is None else list(claims)
    out = {}
    for cid in wanted:
        out[cid] = {}
        for side in ("negative", "positive"):
            got = run_case(cid, CASES[cid][side], design, roads, bump)
            got["expected"] = EXPECTED[side]
            if not keep_runs:
                got.pop("_runs")
            out[cid][side] = got
    return out


def verify(side: dict) -> None:
    """Recompute one control's values from its own runs; raise if they differ.

    Checks that each run's fingerprint matches the one recorded and that the claim inputs
    built from those runs, judged by the unchanged rule, give the recorded verdict and values.

    Parameters
    ----------
    side : dict
        One side (negative or positive) of a claim's control from :func:`controls`, built with its runs
        kept: ``runs`` (run name -> :func:`fingerprint`), ``verdict``, ``values`` and ``_runs`` (the runs
        and what judged them).

    Raises
    ------
    ValueError
        Naming the claim and what differs (a control built from numbers edited after its runs).
    """
    from ...publish.outputs import to_jsonable

    if "_runs" not in side:
        raise ValueError("control has no runs to verify (built with keep_runs=False)")
    r = side["_runs"]
    prints = {f"{sc}/{c}": fingerprint(x) for sc, dd in r["sims"].items() for c, x in dd.items()}
    if r["switching"]:
        prints.update({f"c9_{k}/{s}": fingerprint(v[s]) for k, v in r["switching"].items() for s in ("layer", "sign")})
    if prints != side["runs"]:
        bad = sorted(k for k in set(prints) | set(side["runs"]) if prints.get(k) != side["runs"].get(k))
        raise ValueError(f"{r['claim']}: the runs' fingerprints differ from the recorded ones at {bad[:5]}")
    got = _judge(r["claim"], r["design"], r["sims"], r["switching"], r["c9_dt"], r["bump_height"], r["roads"])
    if got["verdict"] != side["verdict"]:
        raise ValueError(f"{r['claim']}: verdict {side['verdict']!r} recorded, {got['verdict']!r} from its runs")
    if to_jsonable(got["values"]) != to_jsonable(side["values"]):
        raise ValueError(f"{r['claim']}: the recorded values are not the values of its runs "
                         f"(recorded {str(to_jsonable(side['values']))[:200]}; from the runs "
                         f"{str(to_jsonable(got['values']))[:200]})")


def _key_numbers(cid: str, side: dict) -> str:
    """A short string of the numbers that decided one control (from its values)."""
    v = side["values"]
    if cid in ("C1", "C2", "C3"):
        return (f"peak PISMC {v['pismc_peak']:.4g} / LQR {v['lqr_peak']:.4g}; "
                f"RMS {v['pismc_rms']:.4g} / {v['lqr_rms']:.4g}")
    if cid == "C10":
        r, h = v["ride"], v["handling"]
        return (f"peak body acc. PISMC {r['pismc_peak']:.4g} / LQR {r['lqr_peak']:.4g} m/s^2; peak wheel defl. "
                f"{h['pismc_peak'] * 1e3:.4g} / {h['lqr_peak'] * 1e3:.4g} mm")
    return side.get("note", "")


def controls_markdown(ctrl: dict) -> str:
    """The controls as a markdown table (``docs/controls.md``'s generated block): one row per claim and side.

    Parameters
    ----------
    ctrl : dict
        :func:`controls`: claim -> negative and positive control.

    Returns
    -------
    str
        Markdown table.
    """
    lines = ["| claim | side | case | changes from the literal reading | verdict (expected) | numbers |",
             "|---|---|---|---|---|---|"]
    for cid, sides in ctrl.items():
        for side in ("negative", "positive"):
            s = sides[side]
            ch = ", ".join(f"`{k}={v}`" for k, v in s["changes"].items()) or "none"
            verdict = f"**{s['verdict']}** ({s['expected']})"
            if s.get("reason"):
                verdict += f"; {s['reason']}"
            cells = [cid, side, s["case"], ch, verdict, _key_numbers(cid, s)]
            lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def c9_markdown(rows: list[dict]) -> str:
    """C9's step sweep (:func:`qcar_lib.studies.chapter5.runs.c9_step_sweep`) as a markdown table.

    Parameters
    ----------
    rows : list of dict
        :func:`qcar_lib.studies.chapter5.runs.c9_step_sweep`.

    Returns
    -------
    str
        Markdown table.
    """
    lines = ["| fixed step (ms) | step / (2 delta/rho) | force energy above 30 Hz, layer | same, sign function | C9 verdict |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['dt'] * 1e3:g}{' (decides C9)' if r['decides'] else ''} | {r['dt_over_bound']:.3g} | "
                     f"{r['hf_fraction_layer']:.3g} | {r['hf_fraction_sign']:.4g} | {r['verdict']} |")
    return "\n".join(lines)


#: where a positive control of the performance claims was looked for: every disturbance reading under each
#: sign of K, at the thesis's rho and four larger ones (Section 5.1.3's 1e5 included)
SEARCH_RHOS = (3.0, 300.0, 3000.0, 3e4, 1e5)


def performance_search(design, roads, rhos=SEARCH_RHOS) -> list[dict]:
    """C1-C3, C7 and C10 judged over ``k_sign`` x ``disturbance_estimate`` x ``rhos`` (simulated, unchanged rule).

    Where PISMC beats LQR, and where it does not: the search behind the positive controls of the
    performance claims. Rows: ``k_sign``, ``disturbance_estimate``, ``rho``, the five verdicts and
    PISMC's and LQR's peak body acceleration (m/s^2) on the Fig 5.1 road.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (the literal reading).
    roads : dict
        Scenario -> RoadProfile (:func:`qcar_lib.sim.design.thesis_roads`).
    rhos : sequence of float
        Sliding gains searched (default :data:`SEARCH_RHOS`).

    Returns
    -------
    list of dict
        One row per combination, as above.
    """
    from ...model.options import OPTIONS

    rows = []
    for ks in OPTIONS["k_sign"][0]:
        for de in OPTIONS["disturbance_estimate"][0]:
            for rho in rhos:
                d = make_design(design.params, replace(design.interp, k_sign=ks, disturbance_estimate=de),
                                **{**_design_kwargs(design), "rho": float(rho)})
                sims = run_scenarios(d, roads, include_rho=False)
                v = claims_mod.judge_all(claim_inputs(d, sims, float(roads["RP1"].bumps[0].height), roads))
                m = sims["fig5_1"]
                rows.append({"k_sign": ks, "disturbance_estimate": de, "rho": float(rho),
                             **{cid: v[cid]["verdict"] for cid in claims_mod.PERFORMANCE_CLAIMS},
                             "pismc_peak_body_acc": float(m["pismc"].metrics["body_acceleration"]["peak"]),
                             "lqr_peak_body_acc": float(m["lqr"].metrics["body_acceleration"]["peak"])})
    return rows


def search_markdown(rows: list[dict]) -> str:
    """:func:`performance_search` summed up per sign of K, then the table.

    Parameters
    ----------
    rows : list of dict
        :func:`performance_search`.

    Returns
    -------
    str
        Markdown.
    """
    perf = claims_mod.PERFORMANCE_CLAIMS
    lines = []
    for ks in dict.fromkeys(r["k_sign"] for r in rows):
        sub = [r for r in rows if r["k_sign"] == ks]
        held = [r for r in sub if all(r[c] == "reproduced" for c in perf)]
        best = min(sub, key=lambda r: r["pismc_peak_body_acc"] - r["lqr_peak_body_acc"])
        lines.append(f"- `k_sign={ks}`: all five performance claims hold in {len(held)} of {len(sub)} cases; "
                     f"PISMC's peak body acceleration comes closest to (or furthest below) LQR's at "
                     f"`disturbance_estimate={best['disturbance_estimate']}`, rho = {best['rho']:g}: "
                     f"{best['pismc_peak_body_acc']:.4g} against {best['lqr_peak_body_acc']:.4g} m/s^2.")
    lines += ["", "| k_sign | disturbance_estimate | rho | " + " | ".join(perf) + " | peak body acc. PISMC / LQR (m/s^2) |",
              "|---|---|---|" + "---|" * len(perf) + "---|"]
    for r in rows:
        lines.append(f"| {r['k_sign']} | {r['disturbance_estimate']} | {r['rho']:g} | "
                     + " | ".join(r[c] for c in perf)
                     + f" | {r['pismc_peak_body_acc']:.4g} / {r['lqr_peak_body_acc']:.4g} |")
    return "\n".join(lines)
