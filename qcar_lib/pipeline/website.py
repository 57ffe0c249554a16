"""``make report``: a static HTML site of the replication that works from disk, offline.

``python -m qcar_lib.pipeline.website [BUILD_NOTEBOOKS] [SITE]`` writes, into ``SITE`` (``build/site``):

* one page per executed notebook (``build/notebooks/*.ipynb``), rendered by nbconvert's
  ``lab`` HTML template, with the figures embedded in the page;
* ``replication_report.html``: ``results/replication_report.md`` rendered to HTML by the same
  exporter (its markdown cell renderer: tables, math), not shown as raw text;
* ``index.html``: the verdict table, a gallery of every figure under its thesis number, links
  to every page;
* ``docs/<page>.html``: every page of the repository's ``docs/`` (:func:`build_docs`), by the same
  exporter, linked from the index;
* ``mathjax/``: MathJax 2.7 copied from the ``jupyter-server-mathjax`` package, so that every
  page's equations render with no network (nbconvert's default loads MathJax from a CDN).

Why nbconvert: it is the tool that already renders these notebooks (JupyterLab's own look, every
output type, math, no extra dependency), and its exporter renders plain markdown too when the
markdown is wrapped in a one-cell notebook; so every page, the index and the report included,
comes out of one renderer with one MathJax configuration. A documentation generator (mkdocs,
jupyter-book) would add a build system and a theme for a few pages.

Every page starts with a link back to the index; every link is relative.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import sys
from pathlib import Path

from ..publish.outputs import atomic_write_text, output_dir

__all__ = ["build_site", "build_docs", "figure_label", "mathjax_source", "MATHJAX_URL", "notebook_figure_problems",
           "HEADLINE_FIGURES", "headline_figures", "image_difference", "published_files", "answer_markdown", "link_article"]

#: Chapter 5 figures shown at the top of the README (small snapshots in docs/img, kept true by a test)
HEADLINE_FIGURES = (5, 2)
#: dots per inch of the README snapshots (small files; enough to read the curves)
HEADLINE_DPI = 80

#: MathJax entry point relative to each page, with a configuration file the package ships
MATHJAX_URL = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full,Safe"

_CSS = """<style>
.qcar-nav{font-family:system-ui,sans-serif;font-size:90%;margin:0 0 1em 0}
table.verdicts td,table.verdicts th{border:1px solid #ccc;padding:4px 8px;vertical-align:top;text-align:left}
.gallery{display:grid;grid-template-columns:repeat(auto-fill,minmax(320px,1fr));gap:12px}
.gallery figure{margin:0;border:1px solid #ddd;padding:6px}.gallery figure img{width:100%}
.gallery figcaption{font-size:85%}
.verdicts tr.v-reproduced td{background:#e6f4ea !important}.verdicts tr.v-partly td{background:#fff4e0 !important}
.verdicts tr.v-not td{background:#fde8e8 !important}
</style>"""


def figure_label(name: str) -> tuple:
    """Sort key and label of ``fig_<chapter>_<number>_<slug>.png``: (key, 'Fig 5.7', slug).

    Chapters in order, then the appendices A1, A2, ... each whole; within one, the thesis's
    figures by number, then those beyond the thesis (``b1``, ``b2``, ...).

    Examples
    --------
    >>> names = ["fig_A3_1_x.png", "fig_A2_2_y.png", "fig_5_b1_z.png", "fig_A2_1_w.png", "fig_5_10_v.png", "fig_5_2_u.png"]
    >>> [figure_label(n)[1] for n in sorted(names, key=lambda n: figure_label(n)[0])]
    ['Fig 5.2', 'Fig 5.10', 'Fig 5.b1 (beyond the thesis)', 'Fig A2.1', 'Fig A2.2', 'Fig A3.1']
    """
    m = re.match(r"fig_([0-9A-Za-z]+)_([0-9A-Za-z]+)_(.+)\.png$", name)
    if not m:
        return ((999, 0, name), name, name)
    ch, num, slug = m.groups()
    chapter = (int(ch), 0) if ch.isdigit() else (100 + ord(ch[0]), int(ch[1:]) if ch[1:].isdigit() else 0)
    key = (*chapter, int(num) if num.isdigit() else 1000 + (int(num[1:]) if num[1:].isdigit() else 0))
    label = f"Fig {ch}.{num}" if num.isdigit() else f"Fig {ch}.{num} (beyond the thesis)"
    return (key, label, slug.replace("_", " "))


def _verdict_class(v: str) -> str:
    return "v-reproduced" if v == "reproduced" else "v-partly" if v.startswith("partly") else "v-not"


def mathjax_source() -> Path:
    """The folder of MathJax files shipped by ``jupyter-server-mathjax`` (``MathJax.js`` inside)."""
    try:
        import jupyter_server_mathjax
    except ImportError as exc:  # pragma: no cover - the pinned environment has it
        raise ImportError("make report needs the package jupyter-server-mathjax (environment/requirements.txt) "
                          "for offline equations; install it with pip") from exc
    src = Path(jupyter_server_mathjax.__file__).parent / "static"
    if not (src / "MathJax.js").is_file():
        raise FileNotFoundError(f"jupyter-server-mathjax has no MathJax.js under {src}")
    return src


def _nav(pages, current: str) -> str:
    links = ["<a href='index.html'>&larr; index</a>"] + [
        f"<a href='{p}.html'>{html.escape(p)}</a>" if p != current else f"<b>{html.escape(p)}</b>" for p in pages]
    return "<div class='qcar-nav'>" + " · ".join(links) + "</div>"


WIDGET_MIME = "application/vnd.jupyter.widget-view+json"


def without_widgets(nb):
    """``nb`` with its widget state and widget views removed (the explorer, E1_explorer).

    The lab template loads the widgets' JavaScript from a CDN when a notebook stores widget
    state, and the site must open offline; a live widget cannot work on a static page anyway.
    Each widget view becomes a line saying how to run it live; the static picture the notebook
    saved stays.
    """
    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        if cell.get("cell_type") != "code":
            continue
        outs = []
        for out in cell.get("outputs", []):
            if WIDGET_MIME in out.get("data", {}):
                out = {"output_type": "display_data", "metadata": {},
                       "data": {"text/markdown": "*Live controls here when the notebook runs: `make explore` "
                                                 "(docs/explorer.md); below, the picture of its start state.*"}}
            outs.append(out)
        cell["outputs"] = outs
    return nb


def _render(exporter, nb, title: str) -> str:
    body, _ = exporter.from_notebook_node(without_widgets(nb), resources={"metadata": {"name": title}})
    return body


def build_site(notebooks_dir, site_dir, outputs=None) -> Path:
    """Render the site; returns the path of ``index.html``.

    Parameters
    ----------
    notebooks_dir : path
        Folder of executed notebooks (``build/notebooks``).
    site_dir : path
        Output folder (``build/site``), created if missing.
    outputs : path, optional
        Root of ``figures/`` and ``results/``; default :func:`qcar_lib.publish.outputs.output_dir`.
    """
    notebooks_dir, site_dir = Path(notebooks_dir), Path(site_dir)
    outputs = Path(outputs) if outputs else output_dir()
    if notebooks_dir.exists() and not notebooks_dir.is_dir():
        raise NotADirectoryError(f"notebooks_dir = {str(notebooks_dir)!r:.300} is a file; expected the folder of the "
                                 "executed notebooks (build/notebooks)")
    if not notebooks_dir.is_dir():
        raise FileNotFoundError(f"notebooks_dir = {str(notebooks_dir)!r:.300} does not exist; run `make figures` first")
    blocker = next((q for q in [site_dir, *site_dir.parents] if q.exists()), None)
    if blocker is not None and not blocker.is_dir():  # before anything is rendered (it was a bare [Errno 17])
        raise NotADirectoryError(f"site_dir = {str(site_dir)!r:.300}: {str(blocker)!r:.300} is a file; expected a "
                                 "folder for the site (created if missing)")
    _check_site_folder(notebooks_dir, site_dir, [outputs / "build" / "site", output_dir() / "build" / "site"])
    from ..publish.outputs import repo_root
    from ..publish.provenance import banner, same_reading  # refuse a mix of readings; say loudly if not the default

    # the notebooks' results (the site's own and the project's notebooks): others in results/,
    # such as make bench's benchmark.json, are not a reading's results and are not compared
    stems = {f.stem for f in notebooks_dir.glob("*.ipynb")} | {f.stem for f in (repo_root() / "notebooks").glob("*.ipynb")}
    shown, unshown = published_files(outputs)  # only what a run published, byte for byte
    provs = {f.name: json.loads(f.read_text()).get("provenance") for f in sorted((outputs / "results").glob("*.json"))
             if f.stem in stems and f"results/{f.name}" in shown}
    # a page's reading is its run's too (its manifest's provenance): with its results JSON deleted or
    # changed (so not shown), a quick or non-default run's pages were shown without the red warning
    from ..publish.provenance import file_hash
    from .run_notebooks import _read_manifest  # noqa: I001

    manifests = [_read_manifest(m) for m in sorted((outputs / "build" / "manifest").glob("*.json"))]
    manifests = [m for m in manifests if isinstance(m, dict)]
    for nb_path in sorted(notebooks_dir.glob("*.ipynb")):
        run_of = next((m for m in manifests if nb_path.is_file() and m.get("executed_sha256") == file_hash(nb_path)),
                      None)
        if run_of is not None and f"{nb_path.stem}.json" not in provs and isinstance(run_of.get("provenance"), dict):
            provs[f"{nb_path.stem}.ipynb"] = run_of["provenance"]
    same_reading(provs)
    warn = banner(provs)
    if warn:
        print(warn, file=sys.stderr)
    try:
        site_dir.parent.mkdir(parents=True, exist_ok=True)
        import tempfile

        # built in a staging folder beside the site (the same filesystem), renamed into place at the end:
        # a failure (or Ctrl-C) leaves the old site as it was and nothing half-written
        staging = Path(tempfile.mkdtemp(prefix=f".{site_dir.name}.staging-", dir=site_dir.parent))
    except OSError as exc:  # '/proc/site': "[Errno 2] No such file or directory", no argument named
        raise OSError(f"site_dir = {str(site_dir)!r:.300} cannot be created ({exc.strerror or exc}); expected a folder "
                      "this user can write") from None
    try:
        index = _build_into(staging, site_dir, notebooks_dir, outputs, manifests, shown, unshown, provs, warn)
        (staging / SITE_MARKER).write_text("a site written by qcar_lib.pipeline.website\n", encoding="utf-8")
        staging.chmod(0o777 & ~_umask())
        old = site_dir.with_name(f".{site_dir.name}.old-{staging.name.rsplit('-', 1)[-1]}")
        if site_dir.exists():
            site_dir.rename(old)
        staging.rename(site_dir)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return site_dir / index.name


#: the file that marks a folder as a site this builder wrote (any other non-empty folder is refused)
SITE_MARKER = ".qcar-site"


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def _check_site_folder(notebooks_dir: Path, site_dir: Path, defaults) -> None:
    """Refuse, before anything is written, a site folder that is, holds or is inside the notebooks' folder, or a
    non-empty folder that is not a site this builder wrote (no :data:`SITE_MARKER`), unless it is a default one."""
    nb, site = notebooks_dir.resolve(), site_dir.resolve()
    if site == nb or nb in site.parents or site in nb.parents:
        how = "is" if site == nb else "is inside" if nb in site.parents else "holds"
        raise ValueError(f"site_dir = {str(site_dir)!r:.300} {how} notebooks_dir = {str(notebooks_dir)!r:.300}: the "
                         "site would be written among the executed notebooks it renders; expected a folder of its own, "
                         "e.g. build/site")
    if site.is_dir() and any(site.iterdir()) and not (site / SITE_MARKER).is_file() \
            and site not in {Path(d).resolve() for d in defaults}:
        raise ValueError(f"site_dir = {str(site_dir)!r:.300} is a non-empty folder that this builder did not write (no "
                         f"{SITE_MARKER} in it): its files (an index.html...) would be replaced; expected an empty or new "
                         "folder, a site written before, or the default build/site")


def _build_into(site_dir, final_dir, notebooks_dir, outputs, manifests, shown, unshown, provs, warn) -> Path:
    """Every page of the site into ``site_dir`` (the staging folder); ``final_dir`` is where it will be."""
    import nbformat
    from nbconvert import HTMLExporter

    from ..publish.provenance import file_hash

    (site_dir / "figures").mkdir(exist_ok=True)
    shutil.copytree(mathjax_source(), site_dir / "mathjax", dirs_exist_ok=True)
    exporter = HTMLExporter(template_name="lab", mathjax_url=MATHJAX_URL,
                            extra_template_paths=[str(Path(__file__).parent / "templates")],
                            template_file="qcar_site.html.j2")

    # only an executed notebook a manifest names by its bytes is a page (issue 29 item 5: the site
    # shows what a run made); a copied, edited or corrupt one is left out, and said so
    executed = {m.get("executed_sha256") for m in manifests} - {None}
    notebooks = []
    for nb_path in sorted(notebooks_dir.glob("*.ipynb")):
        if nb_path.is_file() and file_hash(nb_path) in executed:
            notebooks.append(nb_path)
        else:
            print(f"site: not shown: {str(nb_path)!r:.300} (no manifest of {str(outputs)!r:.300} lists this executed "
                  "notebook: not made by a run, or changed since)", file=sys.stderr)
    report = outputs / "results" / "replication_report.md"
    if "results/replication_report.md" not in shown:
        report = outputs / "results" / "no published report"
    pages = [nb.stem for nb in notebooks] + (["replication_report"] if report.exists() else [])
    for path in notebooks:
        nb = nbformat.read(path, as_version=4)
        nb.cells.insert(0, nbformat.v4.new_markdown_cell(_nav(pages, path.stem)))
        atomic_write_text(site_dir / f"{path.stem}.html", _render(exporter, nb, path.stem))
    if report.exists():
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_markdown_cell(_nav(pages, "replication_report")),
                    nbformat.v4.new_markdown_cell(report.read_text(encoding="utf-8"))]
        atomic_write_text(site_dir / "replication_report.html", _render(exporter, nb, "Replication report"))

    docs = build_docs(site_dir)
    figs = sorted((outputs / "figures").glob("fig_*.png"), key=lambda p: figure_label(p.name)[0])
    figs = [f for f in figs if f"figures/{f.name}" in shown]
    for f in figs:
        shutil.copyfile(f, site_dir / "figures" / f.name)
    claims = {}
    res = outputs / "results" / "04_simulations.json"
    if "results/04_simulations.json" in shown:
        claims = json.loads(res.read_text()).get("claims", {})
    rows = "".join(
        f"<tr class='{_verdict_class(c['verdict'])}'><td>{html.escape(cid)}</td><td>{html.escape(c['claim'])} "
        f"({html.escape(c['where'])})</td><td><b>{html.escape(c['verdict'])}</b></td><td>{html.escape(c['rule'])}</td></tr>"
        for cid, c in claims.items())
    verdicts = (f"<table class='verdicts' id='verdicts'><tr><th>id</th><th>claim (thesis section)</th><th>verdict</th>"
                f"<th>rule</th></tr>{rows}</table>" if rows else "<p>(no verdicts: run make figures)</p>")
    gallery = "".join(
        f"<figure><a href='figures/{f.name}'><img src='figures/{f.name}' alt='{html.escape(f.name)}'></a>"
        f"<figcaption><b>{html.escape(figure_label(f.name)[1])}</b>: {html.escape(figure_label(f.name)[2])}</figcaption></figure>"
        for f in figs)
    article = link_article(outputs, site_dir)
    index = nbformat.v4.new_notebook()
    index.cells = [
        nbformat.v4.new_markdown_cell(_CSS + _nav(pages, "index")),
        nbformat.v4.new_markdown_cell(
            "# Replication: A. Ahmad (2005), *An Observer Design for Active Suspension System*\n\n"
            "A quarter-car active suspension: PI sliding-mode control (PISMC) with a Corless–Tu road and state "
            "observer, compared with LQR. Each notebook page below is an executed notebook; the replication "
            "report states every claim's rule and measured values."),
        *([nbformat.v4.new_markdown_cell("<p class='qcar-warning' style='background:#c00;color:#fff;padding:8px'>"
                                         + re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", html.escape(warn, quote=False))
                                         + "</p>")] if warn else []),
        nbformat.v4.new_markdown_cell(answer_markdown(claims, provs)),
        nbformat.v4.new_markdown_cell("## Verdicts\n\n" + verdicts),
        *([nbformat.v4.new_markdown_cell(article)] if article else []),
        *([nbformat.v4.new_markdown_cell("## Documentation\n\n" + " · ".join(
            f"<a href='docs/{html.escape(stem)}.html'>{html.escape(title)}</a>" for stem, title in docs))] if docs else []),
        nbformat.v4.new_markdown_cell(f"## Every figure\n\n<div class='gallery'>{gallery}</div>"),
        *([nbformat.v4.new_markdown_cell(
            f"<p class='qcar-unshown'>Not shown: {len(unshown)} file(s) in figures/ or results/ that no run "
            f"published, or whose bytes changed since (qcar_lib.pipeline.run_notebooks --verify reports them): "
            f"{html.escape(', '.join(unshown[:10]))}{' ...' if len(unshown) > 10 else ''}</p>")] if unshown else []),
    ]
    return atomic_write_text(site_dir / "index.html", _render(exporter, index, "Replication of Ahmad (2005)"))


def link_article(outputs, site_dir) -> str:
    """Copy the article's PDF (``make article``: build/article/article.pdf) into the site; its link, or ''.

    Parameters
    ----------
    outputs : path
        Root of ``build/`` (where ``make article`` wrote the PDF).
    site_dir : path
        The site's folder; the PDF goes to ``<site_dir>/article.pdf``.

    Returns
    -------
    str
        A markdown paragraph linking ``article.pdf``, or '' when there is no article.
    """
    pdf = Path(outputs) / "build" / "article" / "article.pdf"
    if not pdf.is_file():
        return ""
    shutil.copyfile(pdf, Path(site_dir) / "article.pdf")
    return ("## The article\n\n<a href='article.pdf' id='article'>The replication article (PDF)</a>, "
            "written by `make article` from these results.")


#: a markdown link or image target: ``](target)`` (no spaces in the target)
_MD_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _site_link(target: str, stems: set) -> str:
    """Where a docs page's link points in the site: another docs page ``x.md`` -> ``x.html``, the
    README -> the site's index; anything else (a repository file, an anchor, a URL) unchanged."""
    path, sep, anchor = target.partition("#")
    if path.endswith(".md") and "/" not in path and path[:-3] in stems:
        return f"{path[:-3]}.html{sep}{anchor}"
    if path == "../README.md":
        return "../index.html"
    return target


def build_docs(site_dir, docs_dir=None) -> list[tuple[str, str]]:
    """Render every ``docs/*.md`` page into ``site_dir/docs/<stem>.html`` (issue 26: the site renders docs/).

    The same renderer as the report page (a markdown cell of a one-cell notebook through nbconvert's
    ``lab`` template, MathJax from the site's own copy); links between the pages and to the README
    are rewritten to the site's pages, and ``docs/img`` is copied beside them.

    Parameters
    ----------
    site_dir : path
        The site's folder (``build/site``); the pages go to its ``docs/`` subfolder.
    docs_dir : path, optional
        The markdown pages; default the repository's ``docs/``.

    Returns
    -------
    list of (str, str)
        ``(stem, title)`` of every page written, the index first, then by name; empty without pages.
    """
    import nbformat
    from nbconvert import HTMLExporter

    from ..publish.outputs import repo_root

    docs_dir = Path(docs_dir) if docs_dir else repo_root() / "docs"
    pages = sorted(docs_dir.glob("*.md"), key=lambda p: (p.stem != "index", p.stem))
    if not pages:
        return []
    out = Path(site_dir) / "docs"
    out.mkdir(parents=True, exist_ok=True)
    if (docs_dir / "img").is_dir():
        shutil.copytree(docs_dir / "img", out / "img", dirs_exist_ok=True)
    exporter = HTMLExporter(template_name="lab", mathjax_url="../" + MATHJAX_URL,
                            extra_template_paths=[str(Path(__file__).parent / "templates")],
                            template_file="qcar_site.html.j2")
    stems, written = {p.stem for p in pages}, []
    for page in pages:
        text = page.read_text(encoding="utf-8")
        title = next((line[2:].strip() for line in text.splitlines() if line.startswith("# ")), page.stem).replace("`", "")
        text = _MD_LINK.sub(lambda m: f"]({_site_link(m.group(1), stems)})", text)
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_markdown_cell("<div class='qcar-nav'><a href='../index.html'>&larr; index</a> · "
                                                  "<a href='index.html'>documentation</a></div>"),
                    nbformat.v4.new_markdown_cell(text)]
        atomic_write_text(out / f"{page.stem}.html", _render(exporter, nb, title))
        written.append((page.stem, title))
    return written
def published_files(outputs) -> tuple:
    """The files of ``figures/`` and ``results/`` the site may show, and those it may not.

    Parameters
    ----------
    outputs : path
        Root of ``figures/``, ``results/`` and ``build/manifest/``.

    Returns
    -------
    shown : set of str
        Paths (relative to ``outputs``) that a manifest lists and whose bytes are the ones the run
        published (sha256).
    unshown : list of str
        Every other file there: foreign (no manifest lists it) or changed since, sorted.
    """
    from ..publish.provenance import file_hash
    from .run_notebooks import NOT_NOTEBOOK_OUTPUTS, PUBLISHED_FOLDERS, listed_outputs

    outputs = Path(outputs)
    listed = listed_outputs(outputs)
    shown, unshown = set(), []
    for folder in PUBLISHED_FOLDERS:
        for f in sorted((outputs / folder).rglob("*")) if (outputs / folder).is_dir() else []:
            rel = f.relative_to(outputs).as_posix()
            if not f.is_file() or rel in NOT_NOTEBOOK_OUTPUTS:
                continue
            if rel in listed and file_hash(f) == listed[rel][1]:
                shown.add(rel)
            else:
                unshown.append(rel)
    return shown, unshown


def answer_markdown(claims: dict, provs: dict) -> str:
    """The index's answer in a few lines: the reading shown, then the claims by verdict.

    Parameters
    ----------
    claims : dict
        ``claims`` of ``results/04_simulations.json``: id -> {"claim", "verdict", ...}.
    provs : dict
        Label -> provenance block of every result shown.

    Returns
    -------
    str
        Markdown.

    Examples
    --------
    >>> c = {"C1": {"claim": "a", "verdict": "reproduced"}, "C4": {"claim": "b", "verdict": "not reproduced"}}
    >>> print(answer_markdown(c, {}))  # doctest: +NORMALIZE_WHITESPACE
    ## The answer
    <BLANKLINE>
    Reading shown: the default (literal) reading: every option of qcar_lib.model.options at its default.
    <BLANKLINE>
    - **reproduced** (1 of 2): C1
    - **not reproduced** (1 of 2): C4 (b)
    """
    from ..publish.provenance import reading_text

    quick = any((p or {}).get("quick") for p in provs.values())
    lines = ["## The answer", "", f"Reading shown: {reading_text(provs)}" + ("; QUICK mode (shortened runs)" if quick
                                                                          else "") + "."]
    if not claims:
        return "\n".join(lines + ["", "(no verdicts: results/04_simulations.json is not published; run make figures)"])
    groups = {}
    for cid, c in claims.items():
        groups.setdefault(c["verdict"], []).append(cid)
    lines.append("")
    for verdict, ids in groups.items():
        why = "" if verdict == "reproduced" else " (" + "; ".join(claims[i]["claim"] for i in ids) + ")"
        lines.append(f"- **{verdict}** ({len(ids)} of {len(claims)}): {', '.join(ids)}{why}")
    return "\n".join(lines)


def notebook_figure_problems(nb, saved_pngs) -> list[str]:
    """What keeps an executed notebook from showing its figures; empty when nothing does.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        An executed notebook.
    saved_pngs : iterable of path
        The PNG files the run of that notebook saved (``<out>/figures/*.png``).

    Returns
    -------
    list of str
        One message per saved figure that no ``image/png`` output of the notebook shows
        (byte for byte: :class:`qcar_lib.publish.plotting.ReaderFigure` displays exactly the saved
        file), one per output whose text is matplotlib's ``<Figure size ...>`` placeholder,
        and one per error output.
    """
    import base64

    shown, problems = set(), []
    for i, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []) if cell.cell_type == "code" else []:
            data = out.get("data", {})
            if "image/png" in data:
                shown.add(base64.b64decode(data["image/png"]))
            text = "".join(out.get("text", "")) + "".join(data.get("text/plain", ""))
            if "<Figure size" in text:
                problems.append(f"cell {i}: matplotlib's placeholder text {text.strip()[:60]!r} in an output")
            if out.get("output_type") == "error":
                problems.append(f"cell {i}: {out.get('ename')}: {out.get('evalue')}")
    for png in sorted(Path(p) for p in saved_pngs):
        if png.read_bytes() not in shown:
            problems.append(f"{png.name} is saved but not shown in the notebook")
    return problems


def headline_figures(out_dir, params=None, interp=None, dpi: int = HEADLINE_DPI) -> list[Path]:
    """Draw the README's headline figures (:data:`HEADLINE_FIGURES`) from a fresh Chapter 5 run.

    The same functions as notebook 04_simulations (:func:`qcar_lib.studies.chapter5.runs.run_scenarios`,
    :func:`qcar_lib.studies.chapter5.figures.make_figures`), default parameters and reading unless given;
    written as ``out_dir/fig_5_<n>_<slug>.png`` at ``dpi``. Returns the paths.
    """
    from ..studies.chapter5.figures import FIGURES, make_figures
    from ..studies.chapter5.runs import run_scenarios
    from ..model.quarter_car import QuarterCarParams
    from ..model.options import Interpretation
    from ..sim.design import make_design, thesis_roads

    design = make_design(params or QuarterCarParams(), interp or Interpretation())
    figs = make_figures(design, run_scenarios(design, thesis_roads(design.interp)))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for n in HEADLINE_FIGURES:
        path = out_dir / f"fig_5_{n}_{FIGURES[n][0]}.png"
        figs[n].savefig(path, dpi=dpi, metadata={"Software": None})
        paths.append(path)
    return paths


def image_difference(a, b) -> float:
    """Mean absolute difference of two PNG images, 0 (same pixels) to 1; ``inf`` if their sizes differ."""
    from matplotlib.image import imread

    x, y = imread(a), imread(b)
    if x.shape != y.shape:
        return float("inf")
    return float(abs(x.astype(float) - y.astype(float)).mean())


USAGE = ("usage: python -m qcar_lib.pipeline.website [BUILD_NOTEBOOKS [SITE]]   (default: build/notebooks "
         "build/site under QCAR_OUTPUT_DIR or the checkout)\n"
         "       python -m qcar_lib.pipeline.website --headline [FOLDER]      (the README's headline figures, "
         "default docs/img)")


def _failed() -> str:
    """The head of a refusal: ``make report``'s when make runs it, else the command's own name."""
    import os

    return "FAILED make report" if os.environ.get("MAKELEVEL") else "FAILED python -m qcar_lib.pipeline.website"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["--help"], ["-h"]):  # it was taken for the notebooks' folder
        print(USAGE)
        return 0
    unknown = [a for a in argv if a.startswith("-") and a != "--headline"]
    if unknown or "--headline" in argv[1:] or len(argv) > 2:
        what = f"unknown option {unknown[0]!r:.100}" if unknown else f"{len(argv)} arguments ({' '.join(argv)!r:.300})"
        print(f"{_failed()}: {what}; expected\n{USAGE}", file=sys.stderr)
        return 2
    if argv[:1] == ["--headline"]:  # python -m qcar_lib.pipeline.website --headline docs/img
        for path in headline_figures(argv[1] if len(argv) > 1 else "docs/img"):
            print(f"headline figure written: {path}")
        return 0
    from ..publish.outputs import OutputDirError
    from ..publish.provenance import MixedReadings

    try:
        nbdir = Path(argv[0]) if argv else output_dir() / "build" / "notebooks"
        site = Path(argv[1]) if len(argv) > 1 else output_dir() / "build" / "site"
        index = build_site(nbdir, site)
    except (MixedReadings, OutputDirError, OSError, ValueError) as exc:  # OSError: the site's folder is a file, unwritable
        print(f"{_failed()}: {exc}", file=sys.stderr)
        return 2
    print(f"site written: {index}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
