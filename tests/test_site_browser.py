"""The site of `make report`, opened from disk in headless chromium with no network.

Checked on the *rendered* page (DevTools protocol, tests/browser.py): every image has loaded
(naturalWidth > 0), no markdown math is left as raw ``$...$``, every request the page made
was to a local file (the site needs no network), every page links back to the index, the
index holds the verdict table and the replication report is HTML tables, not raw text.
Screenshots go to ``build/screenshots/`` (out of git). Without chromium the tests skip and say
so; `.ci/run` installs it, so CI always runs them.
"""

import json
import shutil
from pathlib import Path

import pytest

from browser import Browser, find_chromium
from qcar_lib.publish.provenance import file_hash
from qcar_lib.pipeline.website import build_site

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "build" / "screenshots"
CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium on PATH: the rendered-site tests need a headless browser "
                             "(Debian: apt-get install chromium; .ci/run installs it)")


def _local(url: str) -> bool:
    return url.startswith(("file://", "data:", "about:"))


@pytest.fixture(scope="module")
def browser():
    with Browser(CHROMIUM) as b:
        yield b


@pytest.fixture(scope="module")
def site(executed_notebooks, tmp_path_factory):
    """The site built from the quick-mode executed notebooks, their outputs merged."""
    root = tmp_path_factory.mktemp("site")
    nbdir, outputs = root / "notebooks", root / "outputs"
    nbdir.mkdir()
    for stem, run in executed_notebooks.items():
        assert run["returncode"] == 0, run["log"]
        shutil.copyfile(run["executed"], nbdir / run["executed"].name)
        shutil.copytree(run["output"], outputs, dirs_exist_ok=True)
        # the site shows what a manifest lists (issue 29 item 5): each run's files, as the runner lists them
        files = [p for d in ("figures", "results") for p in (run["output"] / d).rglob("*") if p.is_file()]
        m = outputs / "build" / "manifest" / f"{stem}.json"
        m.parent.mkdir(parents=True, exist_ok=True)
        # and the executed notebook the run made (its hash: a page is made only for a notebook a run made)
        m.write_text(json.dumps({"notebook": stem, "status": "ok", "outputs": {
            f.relative_to(run["output"]).as_posix(): file_hash(f) for f in files},
            "executed_sha256": file_hash(nbdir / run["executed"].name)}))
    build_site(nbdir, root / "site", outputs=outputs)
    return root / "site"


def _pages(site):
    return sorted(site.glob("*.html"))


@needs_chromium
def test_every_page_renders_offline(site, browser):
    pages = _pages(site)
    assert {"index.html", "replication_report.html", "04_simulations.html", "01_model.html"} <= {p.name for p in pages}
    for page in pages:
        r = browser.inspect(page, screenshot=SHOTS / f"{page.stem}.png")
        assert r["mathjax_loaded"], f"{page.name}: MathJax did not load from the site's own copy"
        assert r["raw_dollar"] == [], f"{page.name}: math left raw: {r['raw_dollar'][:3]}"
        broken = [i["src"] for i in r["images"] if not i["naturalWidth"]]
        assert broken == [], f"{page.name}: images that did not load: {broken[:3]}"
        assert [u[:80] for u in r["requests"] if not _local(u)] == [], f"{page.name} asks the network"
        failed = [f for f in r["failed_requests"] if not f.startswith("about:")]  # about:blank: MathJax's own frame
        assert failed == [], f"{page.name}: failed requests {failed}"
        if page.name != "index.html":
            assert "index.html" in r["links"], f"{page.name} has no link back to the index"


@needs_chromium
def test_index_holds_the_verdict_table_and_every_figure(site, browser):
    r = browser.inspect(site / "index.html")
    table = [t for t in r["tables"] if t["id"] == "verdicts"]
    assert table and table[0]["head"][:3] == ["id", "claim (thesis section)", "verdict"]
    assert table[0]["rows"] >= 1 + 10, "the verdict table should list C1-C10"
    assert len(r["images"]) == len(list((site / "figures").glob("*.png"))) > 0


@needs_chromium
def test_report_and_notebooks_show_rendered_content(site, browser):
    rep = browser.inspect(site / "replication_report.html")
    assert rep["top_level_pre"] == 0 and len(rep["tables"]) >= 1
    model = browser.inspect(site / "01_model.html")
    assert model["math"] > 0, "01_model's equations were not typeset"
    assert len(model["images"]) >= len(list(site.glob("figures/fig_2_*.png")))


@needs_chromium
def test_inspection_rejects_a_page_built_to_break(tmp_path, browser):
    # raw math without MathJax, a missing image, a CDN script: each must be reported
    page = tmp_path / "broken.html"
    page.write_text("<!doctype html><html><head><script src='https://cdn.example.invalid/x.js'></script></head>"
                    "<body><p>The law $u = Kx$ (3.17).</p><img src='missing.png'></body></html>")
    r = browser.inspect(page)
    assert r["raw_dollar"] and "$u = Kx$" in r["raw_dollar"][0]
    assert [i for i in r["images"] if not i["naturalWidth"]]
    assert [u for u in r["requests"] if not _local(u)] == ["https://cdn.example.invalid/x.js"]
    assert not r["mathjax_loaded"]


@pytest.fixture(scope="module")
def wide_site(tmp_path_factory):
    """A site of one page with the kinds of table 04 and the report have: too wide, and narrow."""
    import nbformat

    from qcar_lib.publish.md_tables import markdown_table

    root = tmp_path_factory.mktemp("wide")
    nbdir = root / "notebooks"
    nbdir.mkdir()
    wide = markdown_table([{"reading": f"k_sign=as_printed, disturbance_estimate=reading_{i}",
                            **{f"C{j}": "not reproduced" for j in range(1, 11)},
                            "peak body acc. PISMC / LQR / passive (m/s^2)": "7.02 / 9.45 / 8.15",
                            "error": "the design fails"} for i in range(3)])
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# Wide\n\n" + wide),
                nbformat.v4.new_markdown_cell(markdown_table([{"id": "C1", "verdict": "reproduced"}])),
                nbformat.v4.new_code_cell("display(Markdown(grid))", outputs=[nbformat.v4.new_output(
                    "display_data", data={"text/markdown": wide, "text/plain": "<Markdown>"})])]
    nbformat.write(nb, nbdir / "04_simulations.ipynb")
    m = root / "out" / "build" / "manifest" / "04_simulations.json"
    m.parent.mkdir(parents=True)
    m.write_text(json.dumps({"notebook": "04_simulations", "status": "ok", "outputs": {},
                             "executed_sha256": file_hash(nbdir / "04_simulations.ipynb")}))
    build_site(nbdir, root / "site", outputs=root / "out")
    return root / "site"


@needs_chromium
def test_wide_tables_on_the_site_scroll_sideways_and_say_so(wide_site, browser):
    # the newcomer: the readings grid clipped at the right edge, its last header read "erro"
    tables = browser.wide_tables(wide_site / "04_simulations.html")
    assert [t["state"] for t in tables] == ["scrolls", "fits", "scrolls"], tables  # markdown cell, narrow, output
    for t in tables:
        if t["state"] == "scrolls":
            assert t["head"] == "error" and t["note"] and f"This table ({t['columns']} columns) is wider" in t["note"]
        else:
            assert t["note"] is None
    browser.inspect(wide_site / "04_simulations.html", screenshot=SHOTS / "wide_tables.png")


@needs_chromium
def test_wide_table_check_rejects_a_page_built_to_clip(tmp_path, browser):
    # the same wide table in a box that hides its overflow (what the lab template does without the
    # site's CSS), and one that runs off the page: each is reported
    cells = "".join(f"<td>not reproduced, column {i}</td>" for i in range(30))
    page = tmp_path / "clipped.html"
    page.write_text("<!doctype html><html><body style='margin:0'><div style='width:600px;overflow:hidden'>"
                    f"<table><tr>{cells}</tr></table></div><table><tr>{cells}</tr></table></body></html>")
    assert [t["state"] for t in browser.wide_tables(page)] == ["clipped", "page"]
