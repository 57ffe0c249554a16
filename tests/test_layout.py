"""The table of qcar_lib modules names exactly the modules that exist (issue 13).

The table sits under the heading "### The modules of `qcar_lib`" in the Layout section of
docs/architecture.md (moved from the README, issue 26),
one row per module: group, module, job, notebook. A module added without a row, or a row left
behind by a removed or renamed module, fails here.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEADING = "### The modules of `qcar_lib`"
LAYOUT_PAGE = ROOT / "docs" / "architecture.md"
GROUPS = ("study", "core", "model", "infrastructure")
NOTEBOOKS = {p.stem for p in (ROOT / "notebooks").glob("*.ipynb")}


def layout_rows(readme: str) -> list[dict]:
    """The rows of the module table under ``HEADING``: dicts with group, module, job, notebook.

    Raises ValueError when the heading or its table is missing, or a row is malformed.
    """
    start = readme.find(HEADING + "\n")
    if start < 0:
        raise ValueError(f"{LAYOUT_PAGE.name} has no heading {HEADING!r}")
    section = readme[start + len(HEADING):]
    section = section[: m.start()] if (m := re.search(r"^#{1,3} ", section, re.M)) else section
    lines = [line for line in section.splitlines() if line.startswith("|")]
    if len(lines) < 3 or [c.strip() for c in lines[0].strip("|").split("|")] != ["group", "module", "job", "notebook"]:
        raise ValueError(f"the table under {HEADING!r} must have the columns group | module | job | notebook")
    rows = []
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4:
            raise ValueError(f"layout row {line!r} has {len(cells)} cells; expected 4")
        group, module, job, notebook = cells
        m = re.fullmatch(r"`([A-Za-z_][A-Za-z0-9_]*)`", module)
        if not m:
            raise ValueError(f"layout row {line!r}: module cell {module!r} is not one `name`")
        rows.append({"group": group, "module": m.group(1), "job": job, "notebook": notebook.strip("`")})
    return rows


def library_modules() -> set[str]:
    """Every module of qcar_lib (its .py files but __init__)."""
    return {p.stem for p in (ROOT / "qcar_lib").glob("*.py") if p.stem != "__init__"}


def layout_problems(rows: list[dict], modules: set[str]) -> list[str]:
    """What is wrong with the table against the modules that exist (empty when it matches)."""
    named = [r["module"] for r in rows]
    problems = [f"qcar_lib.{m} has no row in the layout table" for m in sorted(modules - set(named))]
    problems += [f"the layout table names qcar_lib.{m}, which does not exist" for m in sorted(set(named) - modules)]
    problems += [f"the layout table lists qcar_lib.{m} twice" for m in sorted({m for m in named if named.count(m) > 1})]
    for r in rows:
        if r["group"] not in GROUPS:
            problems.append(f"{r['module']}: group {r['group']!r} is not one of {GROUPS}")
        if not r["job"]:
            problems.append(f"{r['module']}: no job")
        if r["notebook"] != "shared" and r["notebook"] not in NOTEBOOKS:
            problems.append(f"{r['module']}: notebook {r['notebook']!r} is neither 'shared' nor one of {sorted(NOTEBOOKS)}")
    return problems


def _readme() -> str:
    """The page that holds the module table (docs/architecture.md)."""
    return LAYOUT_PAGE.read_text(encoding="utf-8")


def test_layout_table_names_exactly_the_modules_of_qcar_lib():
    assert layout_problems(layout_rows(_readme()), library_modules()) == []


def test_every_notebook_has_a_module_row():
    # 01_model's row is `schematics` (it calls model and the core directly; docs/architecture.md says so)
    served = {r["notebook"] for r in layout_rows(_readme())}
    assert NOTEBOOKS - served == set()


def _drop_row(text: str, module: str) -> str:
    out = re.sub(rf"^\| [a-z]+ \| `{module}` \|.*\n", "", text, count=1, flags=re.M)
    assert out != text
    return out


def test_a_missing_row_is_rejected():
    rows = layout_rows(_drop_row(_readme(), "integrator"))
    assert layout_problems(rows, library_modules()) == ["qcar_lib.integrator has no row in the layout table"]


def test_a_row_for_a_module_that_does_not_exist_is_rejected():
    text = _readme().replace("| core | `loop` |", "| core | `tuning` | the old name | shared |\n| core | `loop` |", 1)
    assert layout_problems(layout_rows(text), library_modules()) == [
        "the layout table names qcar_lib.tuning, which does not exist"]


def test_a_new_module_without_a_row_is_rejected():
    # e.g. a module split off a study that docs/architecture.md does not yet describe
    problems = layout_problems(layout_rows(_readme()), library_modules() | {"chapter5_extras"})
    assert problems == ["qcar_lib.chapter5_extras has no row in the layout table"]


def test_duplicate_rows_bad_groups_and_unknown_notebooks_are_rejected():
    text = _readme().replace("| model | `road` | ", "| model | `road` | again | shared |\n| model | `road` | ", 1)
    assert layout_problems(layout_rows(text), library_modules()) == ["the layout table lists qcar_lib.road twice"]
    text = _readme().replace("| model | `iso` |", "| models | `iso` |", 1)
    assert any("group 'models'" in p for p in layout_problems(layout_rows(text), library_modules()))
    text = _readme().replace("| `02_pismc` |", "| `02_sliding` |", 1)
    assert any("'02_sliding'" in p for p in layout_problems(layout_rows(text), library_modules()))


@pytest.mark.parametrize("broken, message", [
    (lambda t: t.replace(HEADING, "### Modules"), "no heading"),
    (lambda t: t.replace("| group | module | job | notebook |", "| module | job |"), "columns"),
    (lambda t: t.replace("| core | `loop` |", "| core | loop, integrator |"), "is not one `name`"),
])
def test_a_malformed_table_is_an_error_not_a_pass(broken, message):
    with pytest.raises(ValueError, match=message):
        layout_rows(broken(_readme()))


# ---------------------------------------------------------------------------
# The house rules of the layout: no standard-library names, no module over about
# 500 lines, nothing changed in the process by importing the package.
# ---------------------------------------------------------------------------

MAX_LINES = 520  # "about 500"


def shadowing(modules) -> list:
    """The modules whose names shadow a standard-library module."""
    return sorted(m for m in modules if m in sys.stdlib_module_names)


def too_long(paths, limit=MAX_LINES) -> list:
    """(module, lines) of the files longer than ``limit`` lines."""
    out = []
    for p in paths:
        n = len(p.read_text(encoding="utf-8").splitlines())
        if n > limit:
            out.append((p.stem, n))
    return out


def test_no_module_shadows_the_standard_library():
    assert shadowing(library_modules()) == []
    assert shadowing(library_modules() | {"io", "site"}) == ["io", "site"]  # the old names are caught


def test_no_module_is_much_over_500_lines(tmp_path):
    assert too_long(sorted((ROOT / "qcar_lib").glob("*.py"))) == []
    big = tmp_path / "big.py"
    big.write_text("x = 1\n" * (MAX_LINES + 1))
    assert too_long([big]) == [("big", MAX_LINES + 1)]


_IMPORT_ALL = r"""
import importlib, json, os, pkgutil, sys, warnings
import numpy as np
def state():
    m = os.umask(0o022); os.umask(m)
    return {"umask": m, "cwd": os.getcwd(), "warnings": len(warnings.filters),
            "np_print": repr(sorted(np.get_printoptions().items())), "np_err": repr(sorted(np.geterr().items())),
            "np_random": repr(np.random.get_state()[1][:4].tolist()),
            "mpl_backend": sys.modules["matplotlib"].get_backend() if "matplotlib" in sys.modules else None,
            "env": sorted(os.environ)}
# the dependencies first: what their own imports change (scipy adds warning filters) is not ours
import matplotlib, control, numba, scipy.integrate, scipy.linalg, scipy.optimize, scipy.signal, scipy.special, scipy.stats
before = state()
import qcar_lib
for m in pkgutil.iter_modules(qcar_lib.__path__):
    importlib.import_module("qcar_lib." + m.name)
after = state()
print(json.dumps({k: [before[k], after[k]] for k in before if before[k] != after[k]}))
"""


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_importing_every_module_changes_no_process_state():
    out = subprocess.run([sys.executable, "-c", _IMPORT_ALL], capture_output=True, text=True, cwd=ROOT,
                         env={k: v for k, v in os.environ.items() if k != "QCAR_QUICK"})
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {}
    # the check sees a change when there is one
    bad = _IMPORT_ALL.replace("after = state()", "os.umask(0o077)\nnp.seterr(all='raise')\nafter = state()")
    out = subprocess.run([sys.executable, "-c", bad], capture_output=True, text=True, cwd=ROOT)
    assert set(json.loads(out.stdout.strip().splitlines()[-1])) == {"umask", "np_err"}
