"""House rules a green run could hide: pins agree, notebooks are clean and parameterised, README is current."""

import ast
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def _pins_txt():
    pins = {}
    for line in (ROOT / "environment" / "requirements.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[name.lower()] = version
    return pins


def _pins_yml():
    pins = {}
    for line in (ROOT / "environment" / "environment.yml").read_text().splitlines():
        # conda pins (name=version) and the pip section's (name==version)
        m = re.match(r"\s*-\s*([A-Za-z0-9_.-]+)==?([0-9][^\s#]*)", line)
        if m and m.group(1) != "python":
            pins[m.group(1).lower()] = m.group(2)
    return pins


def test_requirements_and_environment_yml_pin_the_same_versions():
    txt, yml = _pins_txt(), _pins_yml()
    assert txt, "requirements.txt has no pins"
    assert txt == yml


def test_every_requirement_is_pinned_exactly():
    for line in (ROOT / "environment" / "requirements.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            assert re.fullmatch(r"[A-Za-z0-9_.-]+==[0-9][0-9A-Za-z.]*", line), line


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_committed_clean_with_one_literal_parameters_cell(path):
    nb = json.loads(path.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    for c in code:
        assert not c.get("outputs") and not c.get("execution_count"), f"{path.name} keeps outputs"
    tagged = [c for c in nb["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{path.name}: expected one cell tagged parameters, got {len(tagged)}"
    src = "".join(tagged[0]["source"])
    tree = ast.parse(src)
    for node in tree.body:  # plain literals only, each with a unit comment
        assert isinstance(node, ast.Assign), ast.dump(node)
        ast.literal_eval(node.value)
    for line in src.splitlines():
        if line.strip():
            assert "#" in line, f"{path.name}: parameter line without a unit comment: {line!r}"
    assert nb["metadata"]["kernelspec"]["name"] == "python3"


def _block(text, name):
    m = re.search(rf"<!-- {name}:start -->\n(.*?)\n<!-- {name}:end -->", text, re.S)
    assert m, f"README has no {name} block"
    return m.group(1).strip()


def test_options_page_table_is_the_library_one():
    # the options table lives in docs/options.md (moved from the README, issue 26)
    from qcar_lib.model.options import options_markdown

    assert _block((ROOT / "docs" / "options.md").read_text(), "options") == options_markdown()


def test_options_page_check_fails_on_a_table_edited_by_hand():
    from qcar_lib.model.options import options_markdown

    text = (ROOT / "docs" / "options.md").read_text().replace("| `k_sign` | as_printed, lqr | `as_printed` |",
                                                             "| `k_sign` | as_printed, lqr | `lqr` |", 1)
    assert _block(text, "options") != options_markdown()


def test_readme_verdict_table_is_the_one_a_run_computes(chapter5_parts, chapter5_rho_map):
    # Recomputes Chapter 5 under the literal reading (the same functions 04_simulations calls):
    # the verdict table with its robustness labels (full sweep) and the summary built from the numbers;
    # the computations are this session's, shared with the other generated pages' tests (tests/conftest.py)
    from qcar_lib.studies.chapter5 import study as chapter5

    blocks = chapter5.readme_blocks(**chapter5_parts, rmap=chapter5_rho_map)
    text = (ROOT / "README.md").read_text()
    assert _block(text, "verdicts") == blocks["verdicts"]
    assert _block(text, "inshort") == blocks["inshort"]


def test_ci_runs_the_readme_test_command():
    assert "make test" in (ROOT / ".ci" / "run").read_text()
    assert "make test" in (ROOT / "README.md").read_text()


def _quick_start(text):
    """The Quick start's python block and the output shown under it (between the quickstart markers)."""
    m = re.search(r"## Quick start\n.*?```python\n(.*?)```", text, re.S)
    assert m, "README has no Quick start python block"
    shown = re.search(r"<!-- quickstart:start -->\n```text\n(.*?)```\n<!-- quickstart:end -->", text, re.S)
    assert shown, "README shows no Quick start output (```text block between the quickstart markers)"
    return m.group(1), shown.group(1)


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_readme_quick_start_runs_as_printed():
    """The README's Quick start block, run exactly as a reader would paste it, prints what the README shows."""
    import subprocess
    import sys

    code, shown = _quick_start((ROOT / "README.md").read_text())
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stdout.splitlines() if "peak body acceleration" in line]
    assert [line.split()[0] for line in lines] == ["passive", "LQR", "PISMC"]
    peaks = {}
    for line in lines:
        value = float(line.split()[-2])
        assert 0.5 < value < 50.0, line  # a finite, physical acceleration (m/s^2)
        peaks[line.split()[0]] = value
    sentence = out.stdout.splitlines()[-1]  # computed from the run: the highest peak is named first
    assert sentence.startswith("On the road") and f"{max(peaks, key=peaks.get)}'s peak is the highest" in sentence
    assert out.stdout == shown, f"the README's Quick start output is stale; the block prints:\n{out.stdout}"


def test_quick_start_without_its_shown_output_is_an_error():
    text = (ROOT / "README.md").read_text()
    with pytest.raises(AssertionError, match="Quick start output"):
        _quick_start(text.replace("<!-- quickstart:start -->\n```text", "<!-- quickstart:start -->\n```", 1))

_UNSTAGED = re.compile(r"`papermill\s+\S+\.ipynb")  # a papermill command line offered to the reader


def unstaged_advice(nb: dict) -> list[str]:
    """The markdown cells' offers of a direct papermill command (which publishes unstaged)."""
    return [m.group(0) for c in nb["cells"] if c["cell_type"] == "markdown"
            for m in _UNSTAGED.finditer("".join(c["source"]))]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_no_notebook_advises_the_unstaged_papermill_path(path):
    assert unstaged_advice(json.loads(path.read_text())) == []


def test_unstaged_advice_is_found_when_a_cell_offers_it():
    nb = {"cells": [{"cell_type": "markdown", "source": ["rerun: `papermill notebooks/04_simulations.ipynb out.ipynb -p k_sign lqr`"]},
                    {"cell_type": "code", "source": ["`papermill a.ipynb`"]}]}
    assert unstaged_advice(nb) == ["`papermill notebooks/04_simulations.ipynb"]
