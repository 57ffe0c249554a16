"""make report: every page exists, links back to the index, needs no network, renders markdown.

The rendered-page checks (images load, math typeset, in a real browser) are in
tests/test_site_browser.py; these are the static checks of the files themselves.
"""

import json
import re

import nbformat
import pytest

from qcar_lib.publish.provenance import file_hash
from qcar_lib.publish.md_tables import markdown_table
from qcar_lib.pipeline.website import build_site, figure_label

REF = re.compile(r"""<(?:a|img|script|link)\b[^>]*?\b(?:href|src)\s*=\s*["']([^"']+)["']""", re.I)


def _refs(text):
    return REF.findall(text)


def _remote(text):
    return [r for r in _refs(text) if re.match(r"(https?:)?//", r)]


@pytest.fixture
def fake_build(tmp_path):
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# A page\n\nThe law $u = Kx$."), nbformat.v4.new_code_cell("1 + 1")]
    nbformat.write(nb, nbdir / "01_model.ipynb")
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "results").mkdir()
    for name in ("fig_5_7_sliding_surface.png", "fig_2_3_road_bump.png", "fig_4_b1_road_estimate_lqr.png"):
        (out / "figures" / name).write_bytes(b"\x89PNG fake")
    claims = {"C1": {"claim": "PISMC < LQR", "where": "5.1.1", "rule": "peak |x| < ...", "verdict": "not reproduced"}}
    (out / "results" / "04_simulations.json").write_text(json.dumps({"claims": claims}))
    report = "# report\n\n" + markdown_table([{"max |sigma| (-)": 1.5, "rule": "a | b"}])
    (out / "results" / "replication_report.md").write_text(report)
    manifest(out, "04_simulations", [p.relative_to(out) for d in ("figures", "results") for p in (out / d).iterdir()])
    manifest(out, "01_model", [], executed=nbdir / "01_model.ipynb")
    return nbdir, out, tmp_path / "site"


def manifest(out, stem, files, executed=None):
    """A manifest listing ``files`` (relative to ``out``) with their hashes, as a run publishes it."""
    m = out / "build" / "manifest" / f"{stem}.json"
    m.parent.mkdir(parents=True, exist_ok=True)
    m.write_text(json.dumps({"notebook": stem, "status": "ok", "outputs": {str(r): file_hash(out / r) for r in files},
                             **({"executed_sha256": file_hash(executed)} if executed else {})}))


def test_every_link_of_the_index_exists(fake_build):
    nbdir, out, site = fake_build
    text = build_site(nbdir, site, outputs=out).read_text()
    links = [r.split("?")[0] for r in _refs(text) if not r.startswith("#")]
    assert links, "index has no links"
    for link in links:
        assert not link.startswith(("/", "http")), link  # opens from disk
        assert (site / link).exists(), link
    assert {"01_model.html", "figures/fig_5_7_sliding_surface.png", "replication_report.html"} <= set(links)
    assert "not reproduced" in text and "id=\"verdicts\"" in text


def test_every_page_links_back_to_the_index_and_needs_no_network(fake_build):
    nbdir, out, site = fake_build
    build_site(nbdir, site, outputs=out)
    pages = sorted(site.glob("*.html"))
    assert {p.name for p in pages} == {"index.html", "01_model.html", "replication_report.html"}
    for page in pages:
        text = page.read_text()
        assert "index.html" in _refs(text), page.name
        assert _remote(text) == [], f"{page.name} loads {_remote(text)}"
    assert (site / "mathjax" / "MathJax.js").is_file()
    assert "mathjax/MathJax.js?config=" in (site / "01_model.html").read_text()


def test_remote_reference_check_rejects_a_cdn_page():
    page = ("<html><head><script src=\"https://cdnjs.cloudflare.com/ajax/libs/mathjax/2.7.7/latest.js\"></script>"
            "<link rel='stylesheet' href='//fonts.example/x.css'></head><body><a href='index.html'>i</a></body></html>")
    assert _remote(page) == ["https://cdnjs.cloudflare.com/ajax/libs/mathjax/2.7.7/latest.js", "//fonts.example/x.css"]


def test_report_is_rendered_html_with_its_table(fake_build):
    nbdir, out, site = fake_build
    build_site(nbdir, site, outputs=out)
    text = (site / "replication_report.html").read_text()
    assert "<table" in text and "<pre>| max" not in text
    head = re.search(r"<thead>(.*?)</thead>", text, re.S).group(1)
    cells = re.findall(r"<th[^>]*>(.*?)</th>", head, re.S)
    assert [c.strip() for c in cells] == ["max |sigma| (-)", "rule"]  # the | in the header did not split it


def test_markdown_table_escapes_pipes_in_headers_and_cells():
    text = markdown_table([{"max |sigma|": "a | b", "n": 2}])
    head, sep, row = text.splitlines()
    assert head == "| max \\|sigma\\| | n |" and row == "| a \\| b | 2 |"
    # unescaped, the header would have four cells and the table would not parse
    assert len(re.split(r"(?<!\\)\|", head)) - 2 == 2


def test_gallery_is_in_thesis_order():
    names = ["fig_5_10_a.png", "fig_5_2_b.png", "fig_2_3_c.png", "fig_5_b1_d.png"]
    assert sorted(names, key=lambda n: figure_label(n)[0]) == ["fig_2_3_c.png", "fig_5_2_b.png", "fig_5_10_a.png",
                                                                "fig_5_b1_d.png"]
    assert figure_label("fig_5_7_sliding_surface.png")[1] == "Fig 5.7"


def test_missing_build_folder_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="make figures"):
        build_site(tmp_path / "nope", tmp_path / "site", outputs=tmp_path)


def test_docs_pages_are_rendered_into_the_site_and_linked_from_the_index(fake_build):
    # issue 26: the site renders docs/ too, by the same exporter, every page linked from the index
    from qcar_lib.publish.outputs import repo_root

    nbdir, out, site = fake_build
    text = build_site(nbdir, site, outputs=out).read_text()
    stems = {p.stem for p in (repo_root() / "docs").glob("*.md")}
    assert stems and {p.stem for p in (site / "docs").glob("*.html")} == stems
    assert {f"docs/{s}.html" for s in stems} <= set(_refs(text))
    page = (site / "docs" / "options.html").read_text()
    assert "<table" in page and "as_printed" in page and "<pre>| option" not in page  # markdown rendered, not raw
    assert "../index.html" in _refs(page) and _remote(page) == []
    assert "../mathjax/MathJax.js?config=" in page and (site / "docs" / "img").is_dir()


def test_docs_links_are_rewritten_to_the_site_pages(tmp_path):
    from qcar_lib.pipeline.website import build_docs

    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "a.md").write_text("# Page `A`\n\nSee [b](b.md#part), [the README](../README.md), [code](../qcar_lib/x.py), "
                               "[gone](gone.md).\n\n| x | y |\n|---|---|\n| 1 | $u = Kx$ |\n")
    (docs / "b.md").write_text("# Page B\n\n## part\n\nback to [a](a.md)\n")
    written = build_docs(tmp_path / "site", docs)
    assert written == [("a", "Page A"), ("b", "Page B")]
    refs = _refs((tmp_path / "site" / "docs" / "a.html").read_text())
    assert {"b.html#part", "../index.html", "../qcar_lib/x.py", "gone.md"} <= set(refs)  # a missing page stays .md
    assert "a.html" in _refs((tmp_path / "site" / "docs" / "b.html").read_text())
    assert build_docs(tmp_path / "site2", tmp_path / "nothing") == []
# ---------------------------------------------------------------- issue 29


def test_item05_site_shows_only_files_a_manifest_lists(fake_build):
    # today's main: a PNG copied into figures/ under a thesis-like name appeared in the gallery as Fig 5.99
    nbdir, out, site = fake_build
    (out / "figures" / "fig_5_99_foreign.png").write_bytes(b"\x89PNG not made by any run")
    (out / "figures" / "fig_2_3_road_bump.png").write_bytes(b"\x89PNG changed after the run")
    text = build_site(nbdir, site, outputs=out).read_text()
    assert "Fig 5.99" not in text and "fig_5_99_foreign.png" not in _refs(text)
    assert not (site / "figures" / "fig_5_99_foreign.png").exists()
    assert "figures/fig_2_3_road_bump.png" not in _refs(text)  # listed, but not the bytes the run published
    assert "Fig 5.7" in text and "figures/fig_5_7_sliding_surface.png" in _refs(text)  # what a run made: shown
    assert "Not shown: 2 file(s)" in text and "fig_5_99_foreign.png" in text


def test_item05_site_shows_no_verdicts_from_a_results_file_no_run_published(fake_build):
    nbdir, out, site = fake_build
    (out / "build" / "manifest" / "04_simulations.json").unlink()
    text = build_site(nbdir, site, outputs=out).read_text()
    assert "not reproduced" not in text and "no verdicts" in text
    assert "replication_report.html" not in _refs(text)


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_item05_verify_and_summary_report_foreign_files(fake_build):
    import subprocess
    import sys

    nbdir, out, site = fake_build
    (out / "figures" / "fig_5_99_foreign.png").write_bytes(b"\x89PNG not made by any run")
    (out / "results" / "benchmark.json").write_text("{}")  # make bench's: not foreign
    env = {k: v for k, v in __import__("os").environ.items() if k != "QCAR_QUICK"}
    env["QCAR_OUTPUT_DIR"] = str(out)
    for mode, stream in (("--verify", "stdout"), ("--summary", "stderr")):
        r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", mode, str(nbdir / "01_model.ipynb")],
                           env=env, capture_output=True, text=True, timeout=60)
        said = getattr(r, stream)
        assert "foreign: 1 file(s) in figures/ or results/ that no manifest lists" in said, (r.stdout, r.stderr)
        assert "figures/fig_5_99_foreign.png" in said and "benchmark.json" not in said
    assert (out / "figures" / "fig_5_99_foreign.png").exists()  # reported, not deleted


def _prov(stem, used, **reading):
    from qcar_lib.model.options import OPTIONS

    r = {k: o.default for k, o in OPTIONS.items()}
    r.update(reading)
    nd = {k: v for k, v in reading.items() if v != OPTIONS[k].default}
    return {"notebook": stem, "reading": r, "options_used": used, "default_reading": not nd, "non_default": nd,
            "quick": False, "code_version": {}}


def _results(out, stem, prov, **extra):
    (out / "results" / f"{stem}.json").write_text(json.dumps({"provenance": prov, **extra}))


def test_item06_a_site_under_another_reading_builds_with_its_red_warning(fake_build):
    # today's main: 01_model (no k_sign) and 04 under k_sign=lqr raised MixedReadings: no whole site
    nbdir, out, site = fake_build
    claims = json.loads((out / "results" / "04_simulations.json").read_text())["claims"]
    _results(out, "04_simulations", _prov("04_simulations", ["k_sign", "dt"], k_sign="lqr"), claims=claims)
    _results(out, "01_model", _prov("01_model", ["dt"]))
    manifest(out, "04_simulations", [p.relative_to(out) for d in ("figures", "results") for p in (out / d).iterdir()])
    text = build_site(nbdir, site, outputs=out).read_text()
    warning = re.search(r"<p class=.qcar-warning.[^>]*>(.*?)</p>", text, re.S).group(1)
    assert "<b>WARNING: NOT THE DEFAULT READING.</b>" in warning and "k_sign='lqr'" in warning, warning
    assert "Reading shown: a NON-DEFAULT reading: k_sign=lqr" in text


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_item06_make_report_on_mixed_readings_is_one_clear_line(fake_build):
    import os
    import subprocess
    import sys

    nbdir, out, site = fake_build
    _results(out, "02_pismc", _prov("02_pismc", ["k_sign"]))
    _results(out, "04_simulations", _prov("04_simulations", ["k_sign"], k_sign="lqr"))
    manifest(out, "04_simulations", [p.relative_to(out) for d in ("figures", "results") for p in (out / d).iterdir()])
    env = {**os.environ, "QCAR_OUTPUT_DIR": str(out)}
    r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.website", str(nbdir), str(site)], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "04_simulations.json and 02_pismc.json were made under different readings" in r.stderr


def test_site_index_names_the_reading_and_gives_the_answer(fake_build):
    nbdir, out, site = fake_build
    claims = {"C1": {"claim": "PISMC < LQR", "where": "5.1.1", "rule": "r", "verdict": "reproduced"},
              "C4": {"claim": "sigma reaches the layer", "where": "5.1.3", "rule": "r", "verdict": "not reproduced"}}
    _results(out, "04_simulations", _prov("04_simulations", ["k_sign"]), claims=claims)
    manifest(out, "04_simulations", [p.relative_to(out) for d in ("figures", "results") for p in (out / d).iterdir()])
    text = build_site(nbdir, site, outputs=out).read_text()
    assert "Reading shown: the default (literal) reading" in text and "WARNING" not in text
    assert re.search(r"<strong>reproduced</strong> \(1 of 2\): C1</li>", text), text[-3000:]
    assert re.search(r"<strong>not reproduced</strong> \(1 of 2\): C4 \(sigma reaches the layer\)", text)
