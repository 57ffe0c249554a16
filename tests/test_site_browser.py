"""The site of `make report`, opened from disk in headless chromium with no network.

Checked on the *rendered* page (DevTools protocol, tests/browser.py): every image has loaded
(naturalWidth > 0), no markdown math is left as raw ``$...$``, every request the page made
was to a local file (the site needs no network), every page links back to the index, the
index holds the verdict table and the replication report is HTML tables, not raw text.
Screenshots go to ``build/screenshots/`` (out of git). Without chromium the tests skip and say
so; `.ci/run` installs it, so CI always runs them.
"""

import shutil
from pathlib import Path

import pytest

from browser import Browser, find_chromium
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
