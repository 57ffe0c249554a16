"""``make report``: a static HTML site of the replication for readers without Python.

``python -m qcar_lib.site [BUILD_NOTEBOOKS] [SITE]`` renders every executed notebook
(``build/notebooks/*.ipynb``) to a page with nbconvert, copies the figures, and writes
``index.html``: the verdict table, a gallery of every figure under its thesis number,
and links to each notebook page and to the replication report. Every link is relative,
so the site opens from disk in a browser with no server.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import sys
from pathlib import Path

from .io import atomic_write_text, output_dir

__all__ = ["build_site", "figure_label"]

_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:90%}td,th{border:1px solid #ccc;padding:4px 8px;vertical-align:top}
.gallery{display:grid;grid-template-columns:repeat(auto-fill,minmax(320px,1fr));gap:12px}
figure{margin:0;border:1px solid #ddd;padding:6px}figure img{width:100%}figcaption{font-size:85%}
.v-reproduced{background:#e6f4ea}.v-partly{background:#fff4e0}.v-not{background:#fde8e8}"""


def figure_label(name: str) -> tuple:
    """Sort key and label of ``fig_<chapter>_<number>_<slug>.png``: (key, 'Fig 5.7', slug)."""
    m = re.match(r"fig_([0-9A-Za-z]+)_([0-9A-Za-z]+)_(.+)\.png$", name)
    if not m:
        return ((99, name), name, name)
    ch, num, slug = m.groups()
    key = (int(ch) if ch.isdigit() else 50 + ord(ch[0]), int(num) if num.isdigit() else 1000 + (int(num[1:]) if num[1:].isdigit() else 0))
    label = f"Fig {ch}.{num}" if num.isdigit() else f"Fig {ch}.{num} (beyond the thesis)"
    return (key, label, slug.replace("_", " "))


def _verdict_class(v: str) -> str:
    return "v-reproduced" if v == "reproduced" else "v-partly" if v.startswith("partly") else "v-not"


def build_site(notebooks_dir, site_dir, outputs=None) -> Path:
    """Render the site; returns the path of ``index.html``."""
    from nbconvert import HTMLExporter

    notebooks_dir, site_dir = Path(notebooks_dir), Path(site_dir)
    outputs = Path(outputs) if outputs else output_dir()
    if not notebooks_dir.is_dir():
        raise FileNotFoundError(f"notebooks_dir = {str(notebooks_dir)!r} does not exist; run `make figures` first")
    from .provenance import banner, same_reading  # refuse a mix of readings; say loudly if not the default

    provs = {f.name: json.loads(f.read_text()).get("provenance") for f in sorted((outputs / "results").glob("*.json"))}
    same_reading(provs)
    warn = banner(provs)
    if warn:
        print(warn, file=sys.stderr)
    site_dir.mkdir(parents=True, exist_ok=True)
    (site_dir / "figures").mkdir(exist_ok=True)
    exporter = HTMLExporter()
    pages = []
    for nb in sorted(notebooks_dir.glob("*.ipynb")):
        body, _ = exporter.from_filename(str(nb))
        atomic_write_text(site_dir / f"{nb.stem}.html", body)
        pages.append(nb.stem)
    figs = sorted((outputs / "figures").glob("fig_*.png"), key=lambda p: figure_label(p.name)[0])
    for f in figs:
        shutil.copyfile(f, site_dir / "figures" / f.name)
    report = outputs / "results" / "replication_report.md"
    if report.exists():
        atomic_write_text(site_dir / "replication_report.html",
                          "<!doctype html><meta charset='utf-8'><title>Replication report</title>"
                          f"<style>{_CSS}</style><pre>{html.escape(report.read_text())}</pre>")
    claims = {}
    res = outputs / "results" / "04_simulations.json"
    if res.exists():
        claims = json.loads(res.read_text()).get("claims", {})
    rows = "".join(
        f"<tr class='{_verdict_class(c['verdict'])}'><td>{html.escape(cid)}</td><td>{html.escape(c['claim'])} "
        f"({html.escape(c['where'])})</td><td><b>{html.escape(c['verdict'])}</b></td><td>{html.escape(c['rule'])}</td></tr>"
        for cid, c in claims.items())
    gallery = "".join(
        f"<figure><a href='figures/{f.name}'><img src='figures/{f.name}' alt='{html.escape(f.name)}'></a>"
        f"<figcaption><b>{html.escape(figure_label(f.name)[1])}</b>: {html.escape(figure_label(f.name)[2])}</figcaption></figure>"
        for f in figs)
    nav = " · ".join(f"<a href='{p}.html'>{html.escape(p)}</a>" for p in pages)
    rep = "<a href='replication_report.html'>replication report</a>" if report.exists() else ""
    index = (f"<!doctype html><meta charset='utf-8'><title>Replication of Ahmad (2005)</title><style>{_CSS}</style>"
             "<h1>Replication: A. Ahmad (2005), <i>An Observer Design for Active Suspension System</i></h1>"
             + (f"<p style='background:#c00;color:#fff;padding:8px'>{html.escape(warn)}</p>" if warn else "")
             + f"<p>Notebooks: {nav}. {rep}</p><h2>Verdicts</h2>"
             + (f"<table><tr><th>id</th><th>claim</th><th>verdict</th><th>rule</th></tr>{rows}</table>" if rows
                else "<p>(no verdicts: run make figures)</p>")
             + f"<h2>Every figure</h2><div class='gallery'>{gallery}</div>")
    return atomic_write_text(site_dir / "index.html", index)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    nbdir = Path(argv[0]) if argv else Path("build/notebooks")
    site = Path(argv[1]) if len(argv) > 1 else Path("build/site")
    index = build_site(nbdir, site)
    print(f"site written: {index}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
