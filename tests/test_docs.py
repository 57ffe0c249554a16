"""The README is what a newcomer reads in five minutes, and every link of it and of docs/ resolves (issue 26).

The README keeps what a newcomer needs first (at most :data:`MAX_README_LINES` lines, no line of prose
over :data:`MAX_PROSE_LINE` characters: table rows are exempt, a markdown row cannot wrap); the rest
lives in docs/, whose pages link each other. A link to a page that does not exist fails here.
"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_README_LINES = 150
MAX_PROSE_LINE = 300
_LINK = re.compile(r"\]\(([^)\s]+)\)")


def long_lines(text: str, limit: int = MAX_PROSE_LINE) -> list[int]:
    """Line numbers (1-based) of the lines longer than ``limit`` that are not table rows."""
    return [n for n, line in enumerate(text.splitlines(), start=1) if len(line) > limit and not line.startswith("|")]


def broken_links(page: Path, text: str | None = None) -> list[str]:
    """The relative link targets of a markdown page that name no existing file (anchors and URLs skipped)."""
    text = page.read_text(encoding="utf-8") if text is None else text
    out = []
    for target in _LINK.findall(text):
        path = target.split("#")[0]
        if not path or re.match(r"[a-z]+:", path):
            continue
        if not (page.parent / path).exists():
            out.append(target)
    return out


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines (at most {MAX_README_LINES})"


def test_readme_has_no_line_of_prose_over_a_few_hundred_characters():
    assert long_lines((ROOT / "README.md").read_text(encoding="utf-8")) == []
    assert long_lines("short\n" + "x" * 301 + "\n| " + "y" * 400 + " |\n") == [2]  # the check sees one


def test_every_link_of_the_readme_and_docs_resolves():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    found = {p.name: broken_links(p) for p in pages}
    assert {k: v for k, v in found.items() if v} == {}


def test_a_broken_link_is_found():
    page = ROOT / "docs" / "index.md"
    assert broken_links(page, "[ok](thesis.md#x) [web](https://example.org) [top](#a) [no](nope.md)") == ["nope.md"]


def test_docs_index_links_every_docs_page():
    index = (ROOT / "docs" / "index.md").read_text(encoding="utf-8")
    linked = {t.split("#")[0] for t in _LINK.findall(index)}
    missing = {p.name for p in (ROOT / "docs").glob("*.md")} - linked - {"index.md"}
    assert missing == set(), f"docs/index.md does not link {sorted(missing)}"


def test_summary_bullets_keep_every_word_and_wrap_within_the_width():
    from qcar_lib.studies.chapter5.replication_report import _bullet

    sentence = "Both controllers are worse under " + "; ".join(f"`k_sign=lqr, disturbance_estimate=x{i}`" for i in range(12)) + "."
    text = _bullet(sentence, 80)
    lines = text.splitlines()
    assert len(lines) > 1 and lines[0].startswith("- ") and all(line.startswith("  ") for line in lines[1:])
    assert all(len(line) <= 80 for line in lines)
    assert " ".join(text[2:].split()) == " ".join(sentence.split())  # the same words, in order


def _bench_tests():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_tests", ROOT / "benchmarks" / "bench_tests.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _test_times_block(text: str) -> str:
    m = re.search(r"<!-- test_times:start -->\n(.*?)\n<!-- test_times:end -->", text, re.S)
    assert m, "docs/performance.md has no test_times block"
    return m.group(1)


def test_performance_page_test_times_are_the_committed_measurement():
    # docs/performance.md's table of the two tiers is benchmarks/bench_tests.py's rendering of the
    # committed benchmarks/test_times.json (no timing typed by hand)
    import json

    bench = _bench_tests()
    data = json.loads((ROOT / "benchmarks" / "test_times.json").read_text())
    assert _test_times_block((ROOT / "docs" / "performance.md").read_text(encoding="utf-8")) == bench.markdown(data)
    # the counter-case: one run's time changed in the data gives another table
    data[next(iter(data))]["median_wall_s"] += 1.0
    assert _test_times_block((ROOT / "docs" / "performance.md").read_text(encoding="utf-8")) != bench.markdown(data)
