"""Figures and sentences of the multiverse appendix (A3), from :mod:`qcar_lib.studies.multiverse.study` summaries.

Each function returns a new :class:`qcar_lib.publish.plotting.ReaderFigure` (shown inline as the saved PNG) (or a string) and
touches no global state.
"""

from __future__ import annotations

import numpy as np
from ...publish.plotting import ReaderFigure

from ..claims import CLAIMS, VERDICTS

__all__ = ["fraction_figure", "influence_figure", "sentences", "readme_block", "notebook_subset", "space_block",
           "doc_blocks_in", "docs_blocks", "update_docs", "VERDICT_COLOURS"]

VERDICT_COLOURS = {"reproduced": "#2a9d55", "partly reproduced": "#e9c46a", "not reproduced": "#d1495b",
                   "not testable": "#9aa5b1", "failed": "#3d4451"}


def fraction_figure(summary: dict, title: str, figsize=(7.5, 4.2)) -> ReaderFigure:
    """Stacked bars: per claim, the fraction of the built readings with each verdict.

    The readings that were not built (a design that fails, an unstable loop) and those lost
    to the cluster are counted in the axis label, not in the bars, as in every other
    fraction of the multiverse (:func:`qcar_lib.studies.multiverse.study.summarize`).

    Parameters
    ----------
    summary : dict
        :func:`qcar_lib.studies.multiverse.study.summarize` output.
    title : str
        Figure title.
    figsize : tuple of float
        Width and height (inch).

    Returns
    -------
    qcar_lib.publish.plotting.ReaderFigure
    """
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    ax = fig.add_subplot()
    ids = list(summary["claims"])
    left = np.zeros(len(ids))
    for verdict in VERDICTS:
        key = f"fraction_{verdict.replace(' ', '_')}"
        vals = np.array([summary["claims"][c][key] for c in ids])
        ax.barh(ids, vals, left=left, color=VERDICT_COLOURS[verdict], label=verdict)
        left += vals
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel(f"fraction of the {summary['n_built']} built readings (-); of {summary['n_readings']} run, "
                  f"{summary['n_failed']} not built ({summary['n_unstable']} unstable), "
                  f"{summary['n_task_failed']} lost to the cluster", fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.08), ncol=4, fontsize=8, frameon=False)
    return fig


def influence_figure(influence: dict, title: str, figsize=(8.5, 4.6)) -> ReaderFigure:
    """Heat map of the main-effect variance share (eta^2) of each option on each claim.

    Parameters
    ----------
    influence : dict
        claim -> option -> share in [0, 1] (:func:`qcar_lib.studies.multiverse.study.influence`).
    title : str
        Figure title.
    """
    claims = list(influence)
    options = list(next(iter(influence.values())))
    m = np.array([[influence[c][o] for o in options] for c in claims])
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    ax = fig.add_subplot()
    im = ax.imshow(m, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(options)), options, rotation=40, ha="right", fontsize=8)
    ax.set_yticks(range(len(claims)), claims, fontsize=8)
    for i in range(len(claims)):
        for j in range(len(options)):
            if m[i, j] >= 0.05:
                ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="black" if m[i, j] > 0.6 else "white")
    fig.colorbar(im, ax=ax, label="share of the verdict's variance, eta^2 (-)")
    ax.set_title(title, fontsize=10)
    return fig


def sentences(summary: dict, influence: dict, smallest: dict) -> list[str]:
    """Three sentences that say what the multiverse run shows, every number computed.

    Parameters
    ----------
    summary, influence, smallest : dict
        :func:`~qcar_lib.studies.multiverse.study.summarize`, claim -> :func:`~qcar_lib.studies.multiverse.study.influence`
        and claim -> :func:`~qcar_lib.studies.multiverse.study.smallest_conditions` of one run.
    """
    n, nf, nu = summary["n_readings"], summary["n_failed"], summary["n_unstable"]
    claims = summary["claims"]
    key = "fraction_reproduced"
    built = [c for c in claims if claims[c][key] == claims[c][key]]  # NaN when nothing was built
    if not built:
        s1 = f"None of the {n} readings run could be built or simulated."
    else:
        untestable = [c for c in built if claims[c]["fraction_not_testable"] == 1.0]
        judged = [c for c in built if c not in untestable]
        best = max(judged, key=lambda c: claims[c][key]) if judged else None
        none = [c for c in judged if claims[c][key] == 0.0]
        s1 = (f"Of {n} readings (a seeded, stratified sample of the {summary['n_full_factorial']:,} of the full "
              f"factorial), {nf} ({nf / n:.0%}) cannot be built or simulated"
              + (f" ({nu} of them because a closed loop is unstable)" if nu else "")
              + (f"; among the {summary['n_built']} that can, the most robust claim is {best}, reproduced in "
                 f"{claims[best][key]:.0%} of them" if best else "")
              + (f", while {', '.join(none)} {'is' if len(none) == 1 else 'are'} reproduced in none" if none else "")
              + (f" ({', '.join(untestable)} not testable in any: {'its' if len(untestable) == 1 else 'their'} runs "
                 "were left out)" if untestable else "") + ".")
    movers = {}
    for c, inf in influence.items():
        if inf and max(inf.values()) > 0:
            o = max(inf, key=inf.get)
            movers.setdefault(o, []).append(c)
    s2 = ("The option that moves the verdict most is " + "; ".join(
        f"`{o}` for {', '.join(cs)}" for o, cs in sorted(movers.items(), key=lambda kv: -len(kv[1])))
          + " (largest main-effect share of the verdict's variance)." if movers else
          "No option moves any verdict among the readings run.")
    conds = {c: s for c, s in smallest.items() if s["conditions"]}
    if conds:
        c = min(conds, key=lambda k: (len(conds[k]["conditions"]), -conds[k]["support"]))
        cs = ", ".join(f"`{k}={v}`" for k, v in conds[c]["conditions"].items())
        s3 = (f"The smallest set of choices that makes a claim hold in every reading run is {cs} for {c} "
              f"({conds[c]['support']} readings); {sum(1 for s in smallest.values() if s['conditions'] is None)} "
              f"of the {len(CLAIMS)} claims hold under no set of up to three choices.")
    else:
        s3 = "No set of up to three choices makes any claim hold in every reading run."
    return [s1, s2, s3]


def readme_block(rows: list[dict]) -> str:
    """The multiverse paragraph of docs/multiverse.md: :func:`sentences` of one run (the test regenerates it)."""
    from . import study as mv

    summary = mv.summarize(rows)
    inf = {c: mv.influence(rows, c) for c in CLAIMS}
    small = {c: mv.smallest_conditions(rows, c) for c in CLAIMS}
    return " ".join(sentences(summary, inf, small))


def notebook_subset(path) -> dict:
    """``limit``, ``seed`` and ``all_claims`` of the run that ``notebooks/A3_multiverse.ipynb`` makes (its parameters cell)."""
    import ast
    import json

    nb = json.loads(open(path, encoding="utf-8").read())
    src = next("".join(c["source"]) for c in nb["cells"] if "parameters" in c["metadata"].get("tags", []))
    vals = {n.targets[0].id: ast.literal_eval(n.value) for n in ast.parse(src).body}
    return {"limit": None if vals["full"] else vals["n_readings"], "seed": vals["seed"],
            "all_claims": vals["all_claims"]}


def space_block() -> str:
    """The docs' paragraph on the sampled space: its size and the values kept out, with their reason.

    Every number is computed (:func:`qcar_lib.studies.multiverse.readings.axes`,
    :func:`~qcar_lib.studies.multiverse.readings.unbuildable_by_construction`); the docs' test regenerates it.

    Returns
    -------
    str
        Markdown: one sentence, then a table of the values kept out (or a sentence saying none is).
    """
    from . import readings as mr

    ax = mr.axes()
    n = mr.n_readings()
    text = (f"The sampled space has {len(ax)} axes ({' × '.join(str(len(v)) for v in ax.values())} levels): "
            f"{n:,} readings.")
    kept = mr.unbuildable_by_construction()
    if not kept:
        return text + " Every value of every option is sampled."
    rows = "\n".join(f"| `{u['option']}` | `{u['value']}` | {u['reason']} | {u['readings_added']:,} | "
                     f"{u['factorial_with']:,} |" for u in kept)
    import math

    n_obs = math.prod(len(ax[a]) for a in mr.OBSERVER_AXES)
    return (text + " Not sampled, because `qcar_lib.model.options` marks them not buildable (on the Table 2.1 car "
            f"each fails in all {n_obs:,} combinations of the axes that decide the observer's gain, "
            f"{', '.join(f'`{a}`' for a in mr.OBSERVER_AXES)}; `tests/test_multiverse.py` builds each):\n\n"
            "| option | value | why it cannot be built | readings it would add | factorial with it |\n"
            "|---|---|---|---|---|\n" + rows)


def doc_blocks_in(text: str) -> dict:
    """The ``<!-- name:start --> ... <!-- name:end -->`` blocks of a Markdown text: name -> body (stripped).

    Examples
    --------
    >>> doc_blocks_in("a\\n<!-- x:start -->\\n1 2\\n<!-- x:end -->\\nb")
    {'x': '1 2'}
    """
    import re

    return {m.group(1): m.group(2).strip()
            for m in re.finditer(r"<!-- ([a-z0-9-]+):start -->\n(.*?)\n<!-- \1:end -->", text, re.S)}


def docs_blocks(rows: list[dict]) -> dict:
    """Every generated block of docs/multiverse.md: ``multiverse-space`` and ``multiverse`` (from ``rows``).

    Parameters
    ----------
    rows : list of dict
        Rows of the run that notebooks/A3_multiverse.ipynb makes (:func:`notebook_subset`).
    """
    return {"multiverse-space": space_block(), "multiverse": readme_block(rows)}


def update_docs(path=None, local_workers: int = 2) -> dict:
    """Rewrite the generated blocks of docs/multiverse.md from a fresh run of the notebook's subset.

    Parameters
    ----------
    path : str or os.PathLike, optional
        The docs file (default: ``docs/multiverse.md`` of the checkout).
    local_workers : int
        Worker processes of the run (0: in this process).

    Returns
    -------
    dict
        The blocks written (:func:`docs_blocks`).
    """
    from pathlib import Path

    from . import study as mv
    from ...publish.md_tables import update_readme
    from ...publish.outputs import repo_root

    root = repo_root()
    path = Path(path) if path is not None else root / "docs" / "multiverse.md"
    subset = notebook_subset(root / "notebooks" / "A3_multiverse.ipynb")
    blocks = docs_blocks(mv.run(**subset, local_workers=local_workers))
    update_readme(path, blocks)
    return blocks
