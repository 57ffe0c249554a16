"""make article: the [Re] paper shows the results' verdicts and numbers, every figure, no typed-in number.

The PDF's checks read its text with ``pdftotext`` (Debian's poppler-utils, installed by .ci/run);
the article is built from the results of a quick run of every notebook (the session fixture
``executed_notebooks`` of tests/conftest.py), so it carries the QUICK banner.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from qcar_lib.pipeline import article
from qcar_lib.pipeline.article import ARTICLE_FIGURES, TEMPLATE, build_article, citation_article, fmt, load_results
from qcar_lib.studies.claims import CLAIMS
from qcar_lib.publish.provenance import MixedReadings

ROOT = Path(__file__).resolve().parents[1]
PDFTOTEXT = shutil.which("pdftotext")
needs_pdftotext = pytest.mark.skipif(PDFTOTEXT is None, reason="pdftotext (poppler-utils) is not installed")


def _pdf_text(pdf: Path, layout: bool = False) -> str:
    args = [PDFTOTEXT] + (["-layout"] if layout else []) + [str(pdf), "-"]
    return subprocess.run(args, capture_output=True, text=True, check=True).stdout


def _flat(text: str) -> str:
    """Whitespace runs to one space (lines broken by the layout joined)."""
    return re.sub(r"\s+", " ", text)


@pytest.fixture(scope="module")
def quick_outputs(executed_notebooks, tmp_path_factory):
    """One outputs folder with every notebook's quick-run results/ and figures/ (the fixture runs each apart)."""
    out = tmp_path_factory.mktemp("article_outputs")
    for stem, run in executed_notebooks.items():
        assert run["returncode"] == 0, f"{stem} failed in quick mode:\n{run['log']}"
        for sub in ("results", "figures"):
            src = run["output"] / sub
            if src.is_dir():
                shutil.copytree(src, out / sub, dirs_exist_ok=True)
    return out


@pytest.fixture(scope="module")
def built(quick_outputs):
    pdf = build_article(quick_outputs)
    return quick_outputs, pdf


# ---------------------------------------------------------------------------------------------
# the PDF against the results


def verdict_mismatches(pdf: Path, claims: dict) -> list[str]:
    """Where the PDF's abstract lists or verdict table disagree with the results' verdicts."""
    bad = []
    text = _flat(_pdf_text(pdf))
    # the abstract lists the claims of each verdict
    for verdict, label in (("reproduced", r"claims are reproduced"), ("partly reproduced", r"partly"),
                           ("not reproduced", r"not reproduced"), ("not testable", r"not testable")):
        expected = [cid for cid in CLAIMS if claims[cid]["verdict"] == verdict]
        m = re.search(rf"(\d+) (?:of \d+ )?{label} \(([^)]*)\)", text)
        if not m:
            bad.append(f"the abstract has no '{label} (...)' list")
        elif int(m.group(1)) != len(expected) or m.group(2) != (", ".join(expected) or "none"):
            bad.append(f"abstract {m.group(0)!r}, results {verdict}: {expected}")
    # the verdict table: the first line of each row reads 'C1  reproduced  PISMC gives ...'
    layout = _pdf_text(pdf, layout=True)
    table = layout[layout.index("Verdicts."):layout.index("Performance on the Fig 5.1 road")]
    rows = {}
    for line in table.splitlines():
        m = re.match(r"(C\d+)\s+(not reproduced|partly reproduced|not testable|reproduced)\b", line.strip())
        if m and m.group(1) not in rows:
            rows[m.group(1)] = m.group(2)
    bad += [f"{cid}: the table says {rows.get(cid)!r}, the results {claims[cid]['verdict']!r}"
            for cid in CLAIMS if rows.get(cid) != claims[cid]["verdict"]]
    return bad


#: three numbers of the performance table (criterion, controller, statistic)
TABLE_NUMBERS = (("wheel_deflection", "lqr", "peak"), ("body_acceleration", "pismc", "peak"),
                 ("suspension_travel", "pismc", "rms"))


def number_mismatches(pdf: Path, sim: dict) -> list[str]:
    """Where three numbers of the PDF's performance table differ from the results (cell by column)."""
    m = next(g for g in sim["readings_grid"] if g["literal"])["metrics"]
    lines = _pdf_text(pdf, layout=True).splitlines()
    bad = []
    for crit, ctl, stat in TABLE_NUMBERS:
        row = next(ln for ln in lines if ln.strip().startswith(crit.replace("_", " ")) and re.search(r"\d", ln))
        # columns: passive peak, passive rms, lqr peak, lqr rms, pismc peak, pismc rms
        cell = row.split()[-6:][{"passive": 0, "lqr": 2, "pismc": 4}[ctl] + (stat == "rms")]
        if cell != fmt(m[ctl][crit][stat]):
            bad.append(f"{crit} {ctl} {stat}: the PDF says {cell}, the results {fmt(m[ctl][crit][stat])}")
    return bad


@needs_pdftotext
def test_article_pdf_shows_the_verdict_of_every_claim_as_in_the_results(built):
    outputs, pdf = built
    claims = json.loads((outputs / "results" / "04_simulations.json").read_text())["claims"]
    assert verdict_mismatches(pdf, claims) == []


@needs_pdftotext
def test_article_pdf_numbers_of_the_performance_table_equal_the_results(built):
    outputs, pdf = built
    sim = json.loads((outputs / "results" / "04_simulations.json").read_text())
    assert number_mismatches(pdf, sim) == []


def _rebuilt_with(pdf: Path, tmp_path: Path, change) -> Path:
    """The article recompiled from a copy of its data.json changed by ``change(data)``."""
    import typst

    for f in ("article.typ", "refs.yml"):
        shutil.copyfile(pdf.parent / f, tmp_path / f)
    shutil.copytree(pdf.parent / "figures", tmp_path / "figures")
    data = json.loads((pdf.parent / "data.json").read_text())
    change(data)
    (tmp_path / "data.json").write_text(json.dumps(data))
    typst.compile(str(tmp_path / "article.typ"), output=str(tmp_path / "article.pdf"), root=str(tmp_path))
    return tmp_path / "article.pdf"


@needs_pdftotext
def test_pdf_checks_catch_a_wrong_verdict_and_a_wrong_number(built, tmp_path):
    outputs, pdf = built
    sim = json.loads((outputs / "results" / "04_simulations.json").read_text())

    def flip(data):  # C4's row and one number of the table, as if the article had them wrong
        row = next(c for c in data["claims"] if c["id"] == "C4")
        row["verdict"] = "partly reproduced" if row["verdict"] != "partly reproduced" else "reproduced"
        data["metrics"][0]["lqr_peak"] = "9.99"

    wrong = _rebuilt_with(pdf, tmp_path, flip)
    assert any(b.startswith("C4:") for b in verdict_mismatches(wrong, sim["claims"]))
    assert [b.split(":")[0] for b in number_mismatches(wrong, sim)] == ["wheel_deflection lqr peak"]


@needs_pdftotext
def test_article_embeds_every_figure_with_its_thesis_number_and_notebook(built):
    import typst

    outputs, pdf = built
    src = pdf.with_name("article.typ")
    figures = json.loads(typst.query(str(src), "figure", root=str(pdf.parent)))
    figures = [f for f in figures if f.get("kind") == "image"]
    assert len(figures) == len(ARTICLE_FIGURES)
    sources = [f["body"]["source"] for f in figures]
    for (ch, num, _), source in zip(ARTICLE_FIGURES, sources):
        published = outputs / source
        assert source.startswith(f"figures/fig_{ch}_{num}_"), source
        assert (pdf.parent / source).read_bytes() == published.read_bytes(), f"{source} is not the published file"
    text = _flat(_pdf_text(pdf))
    for ch, num, _ in ARTICLE_FIGURES:
        assert re.search(rf"Figure \d+: (?:Thesis )?Fig {ch}\.{num}\b.*?Made by notebook \w+", text), f"no caption of Fig {ch}.{num}"
    assert len(re.findall(r"Figure \d+: (?:Thesis )?Fig ", text)) == len(ARTICLE_FIGURES)


@needs_pdftotext
def test_article_pdf_has_no_placeholder_left_and_shows_the_quick_banner(built):
    outputs, pdf = built
    text = _flat(_pdf_text(pdf))
    for placeholder in ("n/a", "#d.", "{{", "}}", "TODO"):
        assert placeholder not in text, f"{placeholder!r} left in the article"
    assert "WARNING: NOT THE DEFAULT READING" in text and "QUICK mode" in text
    assert "NOT the default full run" in text
    # the code version of the results is printed on the first page
    first = _flat(_pdf_text(pdf).split("\f")[0])
    prov = json.loads((outputs / "results" / "04_simulations.json").read_text())["provenance"]
    assert str(prov["code_version"]["git"]) in first


def test_placeholder_check_would_catch_a_missing_key(built, tmp_path):
    """A key the data does not have is a compile error, never a silent blank."""
    import typst

    _, pdf = built
    for f in ("data.json", "refs.yml"):
        shutil.copyfile(pdf.parent / f, tmp_path / f)
    shutil.copytree(pdf.parent / "figures", tmp_path / "figures")
    (tmp_path / "article.typ").write_text(TEMPLATE.read_text().replace("#d.n_claims", "#d.no_such_key", 1))
    with pytest.raises(Exception, match="no_such_key"):
        typst.compile(str(tmp_path / "article.typ"), root=str(tmp_path))


# ---------------------------------------------------------------------------------------------
# the template: no number typed in by hand

#: a number in the prose is allowed only as a reference (equation, section, table, figure, claim,
#: appendix, ISO standard), a year, or a layout length
_REFERENCE = re.compile(r"(?:eqs?\.|Sections?|Chapter|Table|Fig|figs?|ISO|C|A|Appendix)\s*$")
_YEARS = {"1998", "2005", "2016"}
_NUMBER = re.compile(r"(?<![\w.])\d+(?:[.–-]\d+)*")
_LENGTH = re.compile(r"^(?:pt|em|cm|mm|fr|%)")


def typed_numbers(template: str) -> list[str]:
    """Numbers in the template's prose (below the PROSE marker) that are not references, years or lengths.

    Code spans (names such as `04_simulations`) and comment lines are not prose.
    """
    if "// ==== PROSE ====" not in template:
        raise ValueError("the template has no '// ==== PROSE ====' marker")
    prose = template.split("// ==== PROSE ====", 1)[1]
    bad = []
    for line in prose.splitlines():
        if line.lstrip().startswith("//"):
            continue
        line = re.sub(r"`[^`]*`", lambda m: " " * len(m.group(0)), line)  # code spans: names (`04_simulations`)
        for m in _NUMBER.finditer(line):
            before, after = line[:m.start()], line[m.end():]
            if before.endswith(("#d.", ".")) and re.search(r"#d(\.\w+)*\.$", before):
                continue  # part of a data path
            if _REFERENCE.search(before) or m.group(0) in _YEARS or _LENGTH.match(after) \
                    or before.endswith(('fig("', "columns: ")):  # a figure's key, a column count
                continue
            if re.search(r"(?:eqs?\.|Sections?|Table|Fig|figs?)\s[\d.,–\s-]*(?:and\s)?$", before):
                continue  # the second of 'eqs. 3.4 and 3.17', 'Sections 5.1, 5.2'
            bad.append(f"{m.group(0)!r} in {line.strip()[:120]!r}")
    return bad


def test_template_prose_types_in_no_number():
    assert typed_numbers(TEMPLATE.read_text()) == []


def test_typed_number_check_catches_an_injected_number():
    text = TEMPLATE.read_text()
    injected = text.replace("are reproduced (#d.counts.reproduced.ids)",
                            "are reproduced (#d.counts.reproduced.ids), 9 of them robust", 1)
    assert injected != text
    bad = typed_numbers(injected)
    assert len(bad) == 1 and bad[0].startswith("'9'"), bad
    # a measured value typed into a caption-like sentence is caught too, a reference is not
    assert typed_numbers("// ==== PROSE ====\nthe peak is 0.0180 m (eq. 2.19, Fig 5.1, Table 2.1, 2016)") == ["'0.0180' in "
                                                                                                           "'the peak is 0.0180 m (eq. 2.19, Fig 5.1, Table 2.1, 2016)'"]


# ---------------------------------------------------------------------------------------------
# mixed and non-default results


def _fake_results(tmp_path, provs: dict) -> Path:
    res = tmp_path / "results"
    res.mkdir(parents=True)
    for stem, prov in provs.items():
        (res / f"{stem}.json").write_text(json.dumps({"claims": {}, "provenance": prov}))
    return tmp_path


def _prov(**changes):
    p = {"notebook": "x", "reading": {"k_sign": "as_printed", "dt": 0.001}, "default_reading": True, "non_default": {},
         "quick": False, "code_version": {"git": "abc", "qcar_lib_sha256": "0" * 64}}
    p.update(changes)
    return p


def test_article_refuses_results_made_under_different_readings(tmp_path):
    out = _fake_results(tmp_path, {"04_simulations": _prov(),
                                   "A2_robustness": _prov(reading={"k_sign": "lqr", "dt": 0.001})})
    with pytest.raises(MixedReadings, match="k_sign"):
        load_results(out)


def test_article_refuses_a_mix_of_quick_and_full_runs(tmp_path):
    out = _fake_results(tmp_path, {"04_simulations": _prov(), "01_model": _prov(quick=True)})
    with pytest.raises(MixedReadings, match="quick"):
        load_results(out)


def test_article_banners_a_non_default_reading_and_not_the_default(tmp_path):
    nd = _fake_results(tmp_path / "nd", {"04_simulations": _prov(default_reading=False, non_default={"k_sign": "lqr"}),
                                         "01_model": _prov(default_reading=False, non_default={"k_sign": "lqr"})})
    warn = load_results(nd)["banner"]
    assert "NOT THE DEFAULT READING" in warn and "k_sign='lqr'" in warn
    default = _fake_results(tmp_path / "d", {"04_simulations": _prov(), "01_model": _prov()})
    assert load_results(default)["banner"] == ""


def test_article_without_results_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="make figures"):
        load_results(tmp_path)


# ---------------------------------------------------------------------------------------------
# citation and the site


def test_citation_cites_the_article_at_the_package_version():
    version = re.search(r'^version\s*=\s*"([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    cite = citation_article()
    assert cite["version"] == version
    assert cite["title"].startswith("[Re] ")


def test_citation_article_rejects_a_file_without_the_entry(tmp_path):
    f = tmp_path / "CITATION.cff"
    f.write_text("cff-version: 1.2.0\nauthors:\n  - name: \"X\"\n")
    with pytest.raises(ValueError, match="preferred-citation"):
        citation_article(f)
    assert article.citation_authors(f) == ["X"]


def test_site_links_the_article_pdf_when_it_exists(tmp_path):
    from qcar_lib.pipeline.website import link_article

    site = tmp_path / "site"
    site.mkdir()
    assert link_article(tmp_path, site) == ""
    (tmp_path / "build" / "article").mkdir(parents=True)
    (tmp_path / "build" / "article" / "article.pdf").write_bytes(b"%PDF-1.7 test")
    html = link_article(tmp_path, site)
    assert "href='article.pdf'" in html and (site / "article.pdf").read_bytes() == b"%PDF-1.7 test"


def test_site_index_links_the_article(tmp_path):
    import nbformat

    from qcar_lib.pipeline.website import build_site

    nbdir, out = tmp_path / "notebooks", tmp_path / "out"
    nbdir.mkdir()
    nbformat.write(nbformat.v4.new_notebook(), nbdir / "01_model.ipynb")
    (out / "results").mkdir(parents=True)
    (out / "figures").mkdir()
    index = build_site(nbdir, tmp_path / "site", outputs=out)
    assert "article.pdf" not in index.read_text()
    (out / "build" / "article").mkdir(parents=True)
    (out / "build" / "article" / "article.pdf").write_bytes(b"%PDF-1.7 test")
    index = build_site(nbdir, tmp_path / "site", outputs=out)
    assert re.search(r"href=[\"']article\.pdf[\"']", index.read_text()) and (tmp_path / "site" / "article.pdf").is_file()
