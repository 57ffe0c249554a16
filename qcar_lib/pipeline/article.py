"""``make article``: the replication article, a ReScience-C-style "[Re]" paper, from the results.

``python -m qcar_lib.pipeline.article [OUT]`` reads ``results/*.json``, ``figures/`` and
``build/manifest/*.json`` (under :func:`qcar_lib.publish.outputs.output_dir`) and writes, into
``build/article/`` (or ``OUT``):

* ``data.json``: every number, table, verdict and caption of the article, computed here from the
  results (:func:`article_data`) and formatted as text;
* ``article.typ``: the template ``qcar_lib/pipeline/templates/article.typ`` (the prose), which reads
  ``data.json``; no number is typed in it (tests/test_article.py scans it);
* ``figures/``: the published figure files it shows (SVG, vector, where the notebook wrote one);
* ``article.pdf``: compiled by typst (the ``typst`` package on PyPI ships the compiler; no TeX).

Like the site (:mod:`qcar_lib.pipeline.website`), the article refuses results made under different
readings or modes (:class:`qcar_lib.publish.provenance.MixedReadings`), and a non-default reading or a
quick run is printed as a red banner on the first page (:func:`qcar_lib.publish.provenance.banner`).
"""

from __future__ import annotations

import datetime
import json
import math
import re
import shutil
import sys
from pathlib import Path

from ..studies.claims import CLAIMS, PERFORMANCE_CLAIMS
from ..model.options import LITERAL_RULE, OPTIONS
from ..publish.outputs import atomic_write_text, output_dir, repo_root
from ..publish.provenance import banner, code_version, is_default, same_reading

__all__ = ["NOTEBOOKS", "ARTICLE_FIGURES", "TEMPLATE", "load_results", "article_data", "build_article",
           "citation_authors", "citation_article", "fmt", "main"]

#: the notebooks whose results the article reads (results/<stem>.json), in the order of the article
NOTEBOOKS = ("01_model", "02_pismc", "03_observer", "04_simulations", "A1_tuning", "A2_robustness",
             "A3_multiverse")

#: the figures the article shows: (chapter, number, what it shows); the file is found in figures/
ARTICLE_FIGURES = (
    ("5", "1", "the road profile of the simulations"),
    ("5", "5", "body acceleration, PISMC against LQR (and the passive car)"),
    ("5", "7", "the sliding variable of the PISMC"),
    ("5", "8", "the control force of the PISMC"),
    ("5", "b1", "the PISMC force split into its linear, disturbance and switching terms"),
    ("5", "b4", "the claims over the sliding gain rho"),
)

#: the template (the article's prose) shipped with the package
TEMPLATE = Path(__file__).parent / "templates" / "article.typ"
#: its references (Hayagriva YAML, typst's bibliography format), copied beside it as refs.yml
REFERENCES = Path(__file__).parent / "templates" / "article_refs.yml"

#: notebook that writes each figure chapter (the caption names it)
_FIGURE_NOTEBOOK = {"1": "01_model", "2": "01_model", "3": "02_pismc", "4": "03_observer", "5": "04_simulations",
                    "A1": "A1_tuning", "A2": "A2_robustness", "A3": "A3_multiverse"}


def fmt(x, sig: int = 3) -> str:
    """A number as text with ``sig`` significant digits (no exponent between 1e-3 and 1e5).

    Parameters
    ----------
    x : float or None
        The value.
    sig : int
        Significant digits.

    Returns
    -------
    str
        e.g. ``'0.0180'``, ``'726.9'`` -> ``'727'``; ``'n/a'`` for None or NaN.

    Examples
    --------
    >>> fmt(0.017995845), fmt(726.917), fmt(1.5e-7), fmt(None)
    ('0.0180', '727', '1.50e-07', 'n/a')
    """
    if x is None or isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        digits = max(sig - 1 - int(math.floor(math.log10(abs(x)))), 0)
        return f"{x:.{digits}f}"
    return f"{x:.{sig - 1}e}"


#: the readings grid's cells
_SHORT = {"reproduced": "yes", "partly reproduced": "partly", "not reproduced": "no", "not testable": "n/t"}


def _pct(fraction, sig: int = 3) -> str:
    return "n/a" if fraction is None else fmt(100.0 * fraction, sig) + " %"


def citation_authors(path=None) -> list[str]:
    """The authors' names listed in ``CITATION.cff`` (its top-level ``authors:`` block).

    Parameters
    ----------
    path : path, optional
        The file; default the repository's ``CITATION.cff``.

    Returns
    -------
    list of str
        ``name`` entries, or ``given-names family-names``.
    """
    path = Path(path) if path else repo_root() / "CITATION.cff"
    text = path.read_text(encoding="utf-8")
    m = re.search(r"^authors:\n((?:[ \t]+.*\n)+)", text, re.M)
    if not m:
        raise ValueError(f"{path}: no top-level 'authors:' block; expected a CITATION.cff with authors")
    names = []
    for item in re.split(r"\n\s*-\s+", "\n" + m.group(1)):
        fields = dict(re.findall(r"([a-z-]+):\s*\"?([^\"\n]+)\"?", item))
        if "name" in fields:
            names.append(fields["name"].strip())
        elif "family-names" in fields:
            names.append(f"{fields.get('given-names', '').strip()} {fields['family-names'].strip()}".strip())
    if not names:
        raise ValueError(f"{path}: the 'authors:' block names nobody")
    return names


def citation_article(path=None) -> dict:
    """The ``preferred-citation`` block of ``CITATION.cff`` (the article): its ``title`` and ``version``.

    Parameters
    ----------
    path : path, optional
        The file; default the repository's ``CITATION.cff``.

    Returns
    -------
    dict
        ``{"title": str, "version": str}``.
    """
    path = Path(path) if path else repo_root() / "CITATION.cff"
    m = re.search(r"^preferred-citation:\n((?:[ \t]+.*\n)+)", path.read_text(encoding="utf-8"), re.M)
    if not m:
        raise ValueError(f"{path}: no 'preferred-citation:' block; expected the article's entry (title, version)")
    fields = dict(re.findall(r"^  (title|version):\s*\"?([^\"\n]+)\"?", m.group(1), re.M))
    if set(fields) != {"title", "version"}:
        raise ValueError(f"{path}: the preferred-citation block has {sorted(fields)}; expected title and version")
    return fields


def load_results(outputs=None) -> dict:
    """Every notebook's ``results/<stem>.json`` and ``build/manifest/<stem>.json``, checked for one reading.

    Parameters
    ----------
    outputs : path, optional
        Root of ``results/``, ``figures/`` and ``build/``; default :func:`qcar_lib.publish.outputs.output_dir`.

    Returns
    -------
    dict
        ``{"results": {stem: dict}, "manifests": {stem: dict}, "provenance": common block or None,
        "banner": '' or the warning}``.

    Raises
    ------
    FileNotFoundError
        When ``results/04_simulations.json`` (the verdicts) is missing: run ``make figures``.
    qcar_lib.publish.provenance.MixedReadings
        When two results files were made under different readings or modes.
    """
    outputs = Path(outputs) if outputs else output_dir()
    res_dir = outputs / "results"
    if not (res_dir / "04_simulations.json").is_file():
        raise FileNotFoundError(f"outputs = {str(outputs)[:300]!r} has no results/04_simulations.json (the verdicts); "
                                "run `make figures` first")
    results = {s: json.loads((res_dir / f"{s}.json").read_text()) for s in NOTEBOOKS if (res_dir / f"{s}.json").is_file()}
    manifests = {}
    for s in NOTEBOOKS:
        f = outputs / "build" / "manifest" / f"{s}.json"
        if f.is_file():
            manifests[s] = json.loads(f.read_text())
    provs = {f"results/{s}.json": r.get("provenance") for s, r in results.items()}
    common = same_reading(provs)
    return {"results": results, "manifests": manifests, "provenance": common, "banner": banner(provs)}


def _figure_file(figdir: Path, chapter: str, number: str) -> Path | None:
    """The published file of figure ``chapter.number``: its SVG (vector) if there is one, else the PNG."""
    pngs = sorted(figdir.glob(f"fig_{chapter}_{number}_*.png"))
    if not pngs:
        return None
    svg = pngs[0].with_suffix(".svg")
    return svg if svg.is_file() else pngs[0]


def _verdict_counts(claims: dict) -> dict:
    out = {}
    for v in ("reproduced", "partly reproduced", "not reproduced", "not testable"):
        ids = [cid for cid, c in claims.items() if c.get("verdict") == v]
        out[v.replace(" ", "_")] = {"n": str(len(ids)), "ids": ", ".join(ids) if ids else "none"}
    return out


def _control_text(ctrl: dict | None) -> str:
    """A control's verdict, with a mark: as expected (ok) or not (UNEXPECTED)."""
    if not ctrl or not ctrl.get("verdict"):
        return "n/a"
    v, exp = str(ctrl["verdict"]), ctrl.get("expected")
    if exp is None or v == exp:
        return v if exp is None else f"{v} (ok)"
    # a side with a stated physical reason why the asked-for verdict cannot come out (controls.CASES)
    return f"{v} (expected {exp}; no physical case can give it: see the controls' reason)" if ctrl.get("reason") \
        else f"{v} (UNEXPECTED; expected {exp})"


def _claim_rows(sim: dict) -> list[dict]:
    claims = sim.get("claims", {})
    controls = sim.get("controls", {}) or {}
    robust = sim.get("robustness", {}) or {}
    rows = []
    for cid, (statement, where) in CLAIMS.items():
        c = claims.get(cid, {})
        ctrl = controls.get(cid, {}) or {}
        rob = robust.get(cid, {}) or {}
        share = rob.get("readings_share")
        margin = c.get("margin")
        rows.append({
            "id": cid, "claim": statement, "where": where, "verdict": c.get("verdict", "missing"),
            "rule": c.get("rule", ""), "note": c.get("note", ""),
            "negative": _control_text(ctrl.get("negative")), "positive": _control_text(ctrl.get("positive")),
            "margin": (margin.get("text") if isinstance(margin, dict) else (str(margin) if margin else "none")) or "none",
            "robustness": str(rob.get("label", "n/a")),
            "readings_share": (f"{share['holds']} of {share['of']}" if isinstance(share, dict) and "of" in share
                               else "n/a"),
            "negative_case": str((ctrl.get("negative") or {}).get("case") or ""),
        })
    return rows


def _metrics_rows(sim: dict) -> list[dict]:
    """Peak and RMS of the three criteria on the Fig 5.1 road, passive / LQR / PISMC (the C1-C3 numbers)."""
    grid = sim.get("readings_grid") or []
    lit = next((g for g in grid if g.get("literal")), None)
    m = (lit or {}).get("metrics") or {}
    units = {"wheel_deflection": "m", "body_acceleration": "m/s²", "suspension_travel": "m", "control_force": "N"}
    rows = []
    for crit, unit in units.items():
        row = {"criterion": crit.replace("_", " "), "unit": unit}
        for ctl in ("passive", "lqr", "pismc"):
            v = (m.get(ctl) or {}).get(crit) or {}
            row[f"{ctl}_peak"], row[f"{ctl}_rms"] = fmt(v.get("peak")), fmt(v.get("rms"))
        rows.append(row)
    return rows


def _grid_rows(sim: dict) -> tuple[list[str], list[dict]]:
    grid = sim.get("readings_grid") or []
    axes = sorted({k for g in grid for k in (g.get("reading") or {})})
    rows = []
    for g in grid:
        r = g.get("reading") or {}
        rows.append({"reading": ", ".join(f"{k} = {r[k]}" for k in axes if k in r) + (" (literal)" if g.get("literal") else ""),
                     "verdicts": [_SHORT.get(g.get("verdicts", {}).get(cid), "-") for cid in CLAIMS]})
    return axes, rows


def _decomposition(sim: dict) -> dict:
    d = sim.get("pismc_force_decomposition") or {}
    f = d.get("fig5_1") or {}
    out = {k: {"peak": fmt((f.get(k) or {}).get("peak")), "rms": fmt((f.get(k) or {}).get("rms"))}
           for k in ("linear", "disturbance", "switching", "total")}
    lin, sw, tot = ((f.get(k) or {}).get("rms") for k in ("linear", "switching", "total"))
    out["switching_share_of_rms"] = _pct(sw / tot, 2) if sw is not None and tot else "n/a"
    out["switching_small"] = bool(sw is not None and tot and sw / tot < 0.01)  # the summary's criterion
    out["linear_over_total_rms"] = fmt(lin / tot, 3) if lin is not None and tot else "n/a"
    out["switching_bound_N"] = fmt(d.get("switching_bound_N"))
    return out


def _multiverse(a3: dict | None) -> dict:
    if not a3:
        return {"present": False}
    claims = a3.get("claims") or {}
    rows = []
    for cid in CLAIMS:
        c = claims.get(cid) or {}
        # every fraction of the multiverse is over the built readings (appendix_a3.summarize)
        rows.append({"id": cid, "of_built": _pct(c.get("fraction_reproduced"), 2)})
    sentences = a3.get("sentences")
    if isinstance(sentences, dict):
        sentences = list(sentences.values())
    minority = sum(1 for cid in CLAIMS if ((claims.get(cid) or {}).get("fraction_reproduced") or 0) < 0.5)
    kept_out = a3.get("unbuildable_by_construction") or []
    return {"present": True, "n_minority": str(minority), "n_readings": str(a3.get("n_readings", "n/a")),
            "n_built": str(a3.get("n_built", "n/a")), "n_failed": str(a3.get("n_failed", "n/a")),
            "n_kept_out": str(len(kept_out)),
            "n_full_factorial": str(a3.get("n_full_factorial", "n/a")), "axes": str(len(a3.get("axes") or [])),
            "rows": rows, "sentences": [_plain(s) for s in (sentences or [])][:6]}


def _a1(a1: dict | None) -> dict:
    if not a1:
        return {"present": False}
    g = lambda k: fmt(a1.get(k))  # noqa: E731
    return {"present": True, "thesis_cost": g("thesis_cost"), "thesis_lqr_cost": g("thesis_lqr_cost"),
            "tuned_cost": g("tuned_cost"), "tuned_cost_with_tuned_K": g("tuned_cost_with_tuned_K"),
            "lqr_tuned_cost": g("lqr_tuned_cost"),
            "roads": str(len((a1.get("cost") or {}).get("roads") or [])),
            "gain_pct": _pct((a1["thesis_cost"] - a1["tuned_cost"]) / a1["thesis_cost"], 2)
            if a1.get("thesis_cost") and a1.get("tuned_cost") is not None else "n/a"}


def _a2(a2: dict | None) -> dict:
    if not a2:
        return {"present": False}
    iso = a2.get("iso8608") or {}
    rows = []
    for cls, v in iso.items():
        rows.append({"class": cls, **{ctl: fmt((v.get(ctl) or {}).get("iso2631_weighted_rms")) for ctl in ("passive", "lqr", "pismc")}})
    mc = a2.get("monte_carlo") or {}
    p50 = {ctl: fmt((((mc.get(ctl) or {}).get("percentiles") or {}).get("body_acceleration") or {}).get("rms", {}).get("p50"))
           for ctl in ("passive", "lqr", "pismc")}
    n_mc = str((a2.get("parameters") or {}).get("mc_samples", "n/a"))
    return {"present": True, "iso_rows": rows, "mc_p50_rms_acc": p50, "mc_samples": n_mc}


def _timings(manifests: dict) -> dict:
    rows, total = [], 0.0
    for s in NOTEBOOKS:
        t = ((manifests.get(s) or {}).get("timings_s") or {}).get("wall")
        if isinstance(t, (int, float)):
            total += t
        rows.append({"notebook": s, "wall": fmt(t) + " s" if isinstance(t, (int, float)) else "not recorded"})
    return {"rows": rows, "total": fmt(total) + " s" if total else "not recorded"}


#: where each part of the article comes from: (what, notebook, results key)
_SOURCES = (
    ("verdicts, rules, notes", "04_simulations", "results/04_simulations.json: claims"),
    ("negative and positive controls", "04_simulations", "results/04_simulations.json: controls"),
    ("margins of the tolerances", "04_simulations", "results/04_simulations.json: claims.<id>.margin"),
    ("robustness to numerical settings, readings share", "04_simulations", "results/04_simulations.json: robustness"),
    ("peaks and RMS (passive, LQR, PISMC)", "04_simulations", "results/04_simulations.json: readings_grid (literal row)"),
    ("readings grid", "04_simulations", "results/04_simulations.json: readings_grid"),
    ("force decomposition (Fig 5.b1)", "04_simulations", "results/04_simulations.json: pismc_force_decomposition"),
    ("claims over rho (Fig 5.b4)", "04_simulations", "results/04_simulations.json: joint_consistency"),
    ("step-size check of C9", "04_simulations", "results/04_simulations.json: c9_step_sweep"),
    ("model parameters, natural frequencies", "01_model", "results/01_model.json: parameters, natural_frequencies_hz"),
    ("A1 tuning", "A1_tuning", "results/A1_tuning.json"),
    ("A2 robustness", "A2_robustness", "results/A2_robustness.json: iso8608, monte_carlo"),
    ("multiverse", "A3_multiverse", "results/A3_multiverse.json: claims, sentences"),
    ("run times, code version", "every notebook", "build/manifest/<notebook>.json: timings_s, code_version"),
)


def _grouped_controls(rows: list[dict]) -> list[dict]:
    """The performance claims' negative controls, claims with the same case and verdict listed together."""
    groups: dict = {}
    for r in rows:
        if r["id"] in PERFORMANCE_CLAIMS:
            groups.setdefault((r["negative_case"], r["negative"]), []).append(r["id"])
    return [{"ids": ", ".join(ids), "case": case, "verdict": v} for (case, v), ids in groups.items()]


def _plain(text) -> str:
    """Markdown emphasis and code marks dropped (the article sets the sentence as plain text)."""
    return re.sub(r"\*\*|`", "", str(text or ""))


def _c9_agree(sweep: dict) -> str:
    """How many step sizes at or below the bound give the decided step's verdict, as 'n of m'."""
    rows, bound = sweep.get("rows") or [], sweep.get("bound_s")
    dec = next((r for r in rows if r.get("decides")), None)
    if not rows or bound is None or dec is None:
        return "n/a"
    below = [r for r in rows if r["dt"] <= bound]
    return f"{sum(r['verdict'] == dec['verdict'] for r in below)} of {len(below)}"


def article_data(outputs=None, today: datetime.date | None = None) -> dict:
    """Every number, table and verdict of the article, as text, computed from the results.

    Parameters
    ----------
    outputs : path, optional
        Root of ``results/``, ``figures/``, ``build/manifest``; default :func:`qcar_lib.publish.outputs.output_dir`.
    today : datetime.date, optional
        The article's date; default today (UTC).

    Returns
    -------
    dict
        The content of ``data.json`` (JSON-serialisable; every leaf a string, bool or list).

    Raises
    ------
    FileNotFoundError, qcar_lib.publish.provenance.MixedReadings
        As :func:`load_results`; also when a figure the article shows is missing from ``figures/``.
    """
    outputs = Path(outputs) if outputs else output_dir()
    loaded = load_results(outputs)
    res, prov = loaded["results"], loaded["provenance"] or {}
    sim = res["04_simulations"]
    claims = sim.get("claims", {})
    figdir = outputs / "figures"
    figures = []
    for ch, num, what in ARTICLE_FIGURES:
        f = _figure_file(figdir, ch, num)
        if f is None:
            raise FileNotFoundError(f"figure {ch}.{num} ({what}) is not in {figdir}: expected fig_{ch}_{num}_*.png; "
                                    "run `make figures`")
        figures.append({"key": f"{ch}.{num}", "file": f"figures/{f.name}", "what": what,
                        "thesis": f"Thesis Fig {ch}.{num}" if num.isdigit() else f"Fig {ch}.{num} (beyond the thesis)",
                        "notebook": _FIGURE_NOTEBOOK.get(ch, "?"),
                        "vector": f.suffix == ".svg"})
    cv = (sim.get("provenance") or prov).get("code_version") or {}  # the verdicts' code version
    gits = sorted({str(((r.get("provenance") or {}).get("code_version") or {}).get("git")) for r in res.values()}
                  - {str(cv.get("git"))})
    model = res.get("01_model", {})
    params = model.get("parameters") or {}
    counts = _verdict_counts(claims)
    axes, grid = _grid_rows(sim)
    interp = sim.get("interpretation") or prov.get("reading") or {}
    options = [{"name": k, "default": str(o[1]), "literal": "none" if o.literal is None else
                (str(o.literal) + ("" if o.buildable else " (not buildable)")),
                "used": str(interp.get(k, o[1]))} for k, o in OPTIONS.items()]
    holds = [r for r in _claim_rows(sim) if r["verdict"] == "reproduced"]
    fails = [r for r in _claim_rows(sim) if r["verdict"] != "reproduced"]
    return {
        "meta": {
            "title": citation_article()["title"],
            "authors": citation_authors(),
            "original": ("A. Ahmad (2005). An Observer Design for Active Suspension System. M.Eng. project report "
                         "(Electrical - Mechatronics & Automatic Control), Faculty of Electrical Engineering, "
                         "Universiti Teknologi Malaysia, November 2005."),
            "version": citation_article()["version"],
            "results_git": str(cv.get("git") or "not recorded"),
            "results_sha": str(cv.get("qcar_lib_sha256") or "not recorded")[:16],
            "other_gits": ", ".join(gits),
            "article_git": str(code_version().get("git") or "not recorded"),
            "date": (today or datetime.datetime.now(datetime.timezone.utc).date()).isoformat(),
            "default_reading": bool(prov) and is_default(prov),
            "quick": bool(prov.get("quick")),
            "banner": loaded["banner"].replace("**", ""),
            "reading": str(sim.get("reading") or ""),
        },
        "counts": counts,
        "n_claims": str(len(CLAIMS)),
        "claims": _claim_rows(sim),
        "holds": [{"id": r["id"], "note": r["note"]} for r in holds],
        "performance_controls": _grouped_controls(_claim_rows(sim)),
        "fails": [{"id": r["id"], "verdict": r["verdict"], "note": r["note"] or r["rule"]} for r in fails],
        "metrics": _metrics_rows(sim),
        "figures": figures,
        "model": {"parameters": [{"name": k, "value": fmt(v, 4)} for k, v in params.items()
                                 if isinstance(v, (int, float))],
                  "natural_frequencies_hz": ", ".join(fmt(v) for v in dict(model.get("natural_frequencies_hz") or {}).values())},
        "thesis_values": {k: (", ".join(f"{x:g}" for x in v) if isinstance(v, list) else f"{v:g}")
                          for k, v in (sim.get("thesis_values") or {}).items()},
        "dt": fmt(interp.get("dt")), "t_end": fmt(interp.get("t_end")),
        "literal_rule": LITERAL_RULE,
        "options": options,
        "grid_axes": axes, "grid": grid, "claim_ids": list(CLAIMS),
        "decomposition": _decomposition(sim),
        "multiverse": _multiverse(res.get("A3_multiverse")),
        "a1": _a1(res.get("A1_tuning")),
        "a2": _a2(res.get("A2_robustness")),
        "timings": _timings(loaded["manifests"]),
        "summary": _plain(sim.get("summary")),
        "rho_sentence": _plain((sim.get("joint_consistency") or {}).get("sentence")),
        "c9": {"bound": fmt((sim.get("c9_step_sweep") or {}).get("bound_s")),
               "decided_dt": fmt((sim.get("c9_step_sweep") or {}).get("decided_dt_s")),
               "n_steps": str(len((sim.get("c9_step_sweep") or {}).get("rows") or [])),
               "smallest": fmt(min((r["dt"] for r in (sim.get("c9_step_sweep") or {}).get("rows") or []), default=None)),
               "largest": fmt(max((r["dt"] for r in (sim.get("c9_step_sweep") or {}).get("rows") or []), default=None)),
               "agree": _c9_agree(sim.get("c9_step_sweep") or {})},
        "sources": [{"what": w, "notebook": nb, "key": k} for w, nb, k in _SOURCES],
    }


def build_article(outputs=None, out_dir=None, today=None) -> Path:
    """Write ``data.json``, ``article.typ``, ``figures/`` and compile ``article.pdf``; returns the PDF's path.

    Parameters
    ----------
    outputs : path, optional
        Root of the results (default :func:`qcar_lib.publish.outputs.output_dir`).
    out_dir : path, optional
        Where to write (default ``<outputs>/build/article``); the typst root.
    today : datetime.date, optional
        The date printed (default today, UTC).

    Returns
    -------
    Path
        ``<out_dir>/article.pdf``, written only after a successful compile (never half-written).
    """
    import typst

    outputs = Path(outputs) if outputs else output_dir()
    out_dir = Path(out_dir) if out_dir else outputs / "build" / "article"
    data = article_data(outputs, today=today)
    if data["meta"]["banner"]:
        print(data["meta"]["banner"], file=sys.stderr)
    (out_dir / "figures").mkdir(parents=True, exist_ok=True)
    for f in data["figures"]:
        shutil.copyfile(outputs / f["file"], out_dir / f["file"])
    atomic_write_text(out_dir / "data.json", json.dumps(data, indent=1, ensure_ascii=False))
    atomic_write_text(out_dir / "article.typ", TEMPLATE.read_text(encoding="utf-8"))
    atomic_write_text(out_dir / "refs.yml", REFERENCES.read_text(encoding="utf-8"))
    pdf = typst.compile(str(out_dir / "article.typ"), root=str(out_dir),
                        timestamp=datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0))
    (out_dir / ".article.pdf.tmp").write_bytes(pdf)
    (out_dir / ".article.pdf.tmp").replace(out_dir / "article.pdf")
    return out_dir / "article.pdf"


def main(argv=None) -> int:
    """``python -m qcar_lib.pipeline.article [OUT_DIR]`` (``make article``): 0 written, 2 refused.

    Parameters
    ----------
    argv : list of str, optional
        At most one argument, the folder of the article (default ``build/article``).

    Returns
    -------
    int
        The exit status; a refusal is one ``FAILED`` line naming what is missing or wrong.
    """
    import argparse

    ap = argparse.ArgumentParser(prog="python -m qcar_lib.pipeline.article",
                                 description="the [Re] replication article from the published results")
    ap.add_argument("out_dir", nargs="?", help="folder of the article (default: build/article of the output folder)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        pdf = build_article(out_dir=Path(args.out_dir) if args.out_dir else None)
    except (OSError, ValueError, KeyError) as exc:  # no results yet, a bad folder, mixed runs (MixedReadings)
        what = f"{type(exc).__name__}: {exc}"
        print(f"FAILED make article: {what[:400]}; expected the published results of `make figures` "
              "(results/, figures/, build/manifest/) under one reading", file=sys.stderr)
        return 2
    print(f"article written: {pdf}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
