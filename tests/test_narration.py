"""The reader's notebooks read like the paper: every figure is followed by computed numbers, and
no number of this run is typed into prose (issue 12).

Checked on the committed notebooks 01, 02, 03, 04, A1 and A2. The parameters cell and the
markdown cell right above it describe the parameters and are left out.

* A code cell that saves a figure (schematics aside: they carry no numbers) displays a computed
  Markdown sentence, itself or in the next code cell.
* 04_simulations shows its thesis figures from the saved PNGs, several per cell: in its executed
  copy every image output comes right after a Markdown output that cites the thesis (section or
  figure) and right before a Markdown output with a number and a verdict of the claims ledger.
* A markdown cell may quote a number with a unit only in a sentence that cites its source (a
  thesis section, equation, table or figure, or a standard); anything else would be a result typed
  in by hand, false as soon as a parameter changes.
"""

import re
from pathlib import Path

import nbformat
import pytest

from qcar_lib.studies.claims import VERDICTS

ROOT = Path(__file__).resolve().parents[1]
READER = ["01_model", "02_pismc", "03_observer", "04_simulations", "A1_tuning", "A2_robustness"]
THESIS_LEAD = re.compile(r"\s*(>\s*)?\*\*(The thesis|Beyond the thesis)\b")

NUMBER_WITH_UNIT = re.compile(r"(?<![\w.])[-+−]?\d+(?:\.\d+)?\s*(?:%|Hz|cm|mm|m/s²|m/s\^2|m/s|kg|N|s|m)(?![\w/])")
SOURCE = re.compile(r"Section|eqs?\.|\(\d\.\d+\)|\d\.\d+–\d\.\d+|Table|Fig|ISO|thesis|quick mode", re.I)


def prose_cells(nb):
    """Markdown cells other than the one right above the parameters cell."""
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    skip = {tagged[0] - 1} if tagged else set()
    return [(i, c) for i, c in enumerate(nb.cells) if c.cell_type == "markdown" and i not in skip]


def typed_numbers(nb) -> list[str]:
    found = []
    for i, cell in prose_cells(nb):
        text = re.sub(r"\$[^$]*\$|`[^`]*`", " ", cell.source)  # math and code are not prose numbers
        for sentence in re.split(r"(?<=[.!?])\s+(?=[A-Z*(])|\n\s*\n|\n\s*[-*]\s|\n\s*\d+[.)]\s", text):
            if NUMBER_WITH_UNIT.search(sentence) and not SOURCE.search(sentence):
                found.append(f"cell {i}: {sentence.strip()[:100]!r}")
    return found


def unnarrated_figures(nb) -> list[str]:
    code = [(i, c) for i, c in enumerate(nb.cells) if c.cell_type == "code"]
    found = []
    for k, (i, cell) in enumerate(code):
        if "outputs.save_figure(" in cell.source and "schematics" not in cell.source:
            nxt = code[k + 1][1].source if k + 1 < len(code) else ""
            if "display(Markdown(" not in cell.source and "display(Markdown(" not in nxt:
                found.append(f"cell {i} saves a figure and no computed sentence follows it")
    return found


def _markdown(out) -> str:
    return "".join(out.get("data", {}).get("text/markdown", "")) if out is not None else ""


def unnarrated_images(nb) -> list[str]:
    """Image outputs of an executed notebook without a thesis passage before and a computed one after."""
    outs = [(i, o) for i, c in enumerate(nb.cells) if c.cell_type == "code" for o in c.get("outputs", [])]
    found = []
    for k, (i, out) in enumerate(outs):
        if "image/png" not in out.get("data", {}):
            continue
        before = _markdown(outs[k - 1][1]) if k > 0 else ""
        after = _markdown(outs[k + 1][1]) if k + 1 < len(outs) else ""
        if not (THESIS_LEAD.match(before) and re.search(r"Section \d", before)):
            found.append(f"cell {i}: an image without a thesis passage (with its section) right before it")
        if not (re.search(r"\d", after) and any(f"**{v}**" in after for v in VERDICTS)):
            found.append(f"cell {i}: an image without computed numbers and a verdict right after it")
    return found


@pytest.fixture(params=READER)
def notebook(request):
    return nbformat.read(ROOT / "notebooks" / f"{request.param}.ipynb", as_version=4)


def test_no_hand_typed_result_in_prose(notebook):
    assert typed_numbers(notebook) == []


def test_every_figure_is_followed_by_computed_numbers(notebook):
    assert unnarrated_figures(notebook) == []


def test_04_every_figure_has_the_thesis_before_and_the_run_after(executed_notebooks):
    run = executed_notebooks["04_simulations"]
    assert run["returncode"] == 0, run["log"]
    nb = nbformat.read(run["executed"], as_version=4)
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert images == len(list((run["output"] / "figures").glob("*.png")))  # 5.1-5.26 and 5.b1, each shown once
    assert unnarrated_images(nb) == []


def _nb(*cells):
    nb = nbformat.v4.new_notebook()
    nb.cells = list(cells)
    return nb


def test_rules_reject_notebooks_built_to_break_them():
    md, code = nbformat.v4.new_markdown_cell, nbformat.v4.new_code_cell
    bad = _nb(md("PISMC lowers the peak body acceleration by 12 % against LQR."),
              md("The thesis's bump is 10 cm high (eq. 2.26)."),  # a reference value with its source: allowed
              code("fig = plotting.time_figure(...)\noutputs.save_figure(fig, 3, 'b1', 'x')\nfig"),
              code("x = 1"))
    assert typed_numbers(bad) == ["cell 0: 'PISMC lowers the peak body acceleration by 12 % against LQR.'"]
    assert unnarrated_figures(bad) == ["cell 2 saves a figure and no computed sentence follows it"]
    good = _nb(code("outputs.save_figure(fig, 3, 'b1', 'x')\ndisplay(fig)"), code("display(Markdown(f'{peak:.3g}'))"))
    assert unnarrated_figures(good) == []


def _out(kind, text=""):
    if kind == "image":
        return {"output_type": "display_data", "metadata": {}, "data": {"image/png": "iVBORw0KGgo=", "text/plain": "<Image>"}}
    return {"output_type": "display_data", "metadata": {}, "data": {"text/markdown": text, "text/plain": text}}


def test_image_rule_rejects_executed_notebooks_built_to_break_it():
    thesis = "> **The thesis (Section 5.1.1, Fig 5.4).** PISMC does better than LQR."
    run = "**This run.** PISMC peak 1.8 cm against LQR 1.93 cm. Feeds C1: **reproduced**."

    def executed(*outs):
        cell = nbformat.v4.new_code_cell("for n in figs: ...")
        cell.outputs = [nbformat.from_dict(o) for o in outs]
        return _nb(cell)

    assert unnarrated_images(executed(_out("md", thesis), _out("image"), _out("md", run))) == []
    assert unnarrated_images(executed(_out("image"), _out("md", run))) == [
        "cell 0: an image without a thesis passage (with its section) right before it"]
    for weak in ("Some figure.", "**The thesis.** PISMC does better (no section).", "See Section 5.1.1."):
        assert unnarrated_images(executed(_out("md", weak), _out("image"), _out("md", run))) == [
            "cell 0: an image without a thesis passage (with its section) right before it"]
    assert unnarrated_images(executed(_out("md", thesis), _out("image"))) == [
        "cell 0: an image without computed numbers and a verdict right after it"]
    no_verdict = "**This run.** PISMC peak 1.8 cm against LQR 1.93 cm."
    assert unnarrated_images(executed(_out("md", thesis), _out("image"), _out("md", no_verdict))) == [
        "cell 0: an image without computed numbers and a verdict right after it"]
    # two figures in a row: the second has the first's run passage before it, not a thesis passage
    assert unnarrated_images(executed(_out("md", thesis), _out("image"), _out("md", run), _out("image"),
                                      _out("md", run))) == [
        "cell 0: an image without a thesis passage (with its section) right before it"]
