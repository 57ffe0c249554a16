"""The layout of qcar_lib: its layers as folders, imported one way, and a table naming every module.

* The table sits under the heading "### The modules of `qcar_lib`" in docs/architecture.md, one
  row per module: layer, module (its dotted path under ``qcar_lib``, e.g. ``sim.simulate``), job,
  notebook. A module added without a row, or a row left behind by a removed or renamed module,
  fails here (issue 13).
* The import graph, built from the source (every ``import``, at the top of a module or inside a
  function), has no circle, and each layer imports only itself and the layers below it (issue 26):
  ``model`` <- ``sim`` <- ``publish`` <- ``studies`` <- ``pipeline`` <- the top-level command
  line (``qcar_lib.multiverse``). Every import inside qcar_lib names a module and a name that exist.

A module is split where its jobs differ, not at a line count: there is no length cap.
"""

import ast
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
#: the layers, lowest first: a module may import its own layer and the layers before it
LAYERS = ("model", "sim", "publish", "studies", "pipeline", "top")
GROUPS = LAYERS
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
        m = re.fullmatch(r"`([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)`", module)
        if not m:
            raise ValueError(f"layout row {line!r}: module cell {module!r} is not one `name`")
        rows.append({"group": group, "module": m.group(1), "job": job, "notebook": notebook.strip("`")})
    return rows


def library_modules(root: Path = ROOT / "qcar_lib") -> set[str]:
    """Every module of qcar_lib but the packages' ``__init__``, dotted under qcar_lib (``sim.simulate``)."""
    return {".".join(p.relative_to(root).with_suffix("").parts) for p in root.rglob("*.py")
            if p.stem != "__init__" and "__pycache__" not in p.parts}


def layer_of(module: str) -> str:
    """The layer of a module dotted under qcar_lib: its top folder, ``top`` for a top-level module."""
    return module.split(".")[0] if "." in module else "top"


def layout_problems(rows: list[dict], modules: set[str]) -> list[str]:
    """What is wrong with the table against the modules that exist (empty when it matches)."""
    named = [r["module"] for r in rows]
    problems = [f"qcar_lib.{m} has no row in the layout table" for m in sorted(modules - set(named))]
    problems += [f"the layout table names qcar_lib.{m}, which does not exist" for m in sorted(set(named) - modules)]
    problems += [f"the layout table lists qcar_lib.{m} twice" for m in sorted({m for m in named if named.count(m) > 1})]
    for r in rows:
        if r["group"] not in GROUPS:
            problems.append(f"{r['module']}: group {r['group']!r} is not one of {GROUPS}")
        elif r["module"] in modules and r["group"] != layer_of(r["module"]):
            problems.append(f"{r['module']}: group {r['group']!r} but the module is in {layer_of(r['module'])!r}")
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
    out = re.sub(rf"^\| [a-z]+ \| `{re.escape(module)}` \|.*\n", "", text, count=1, flags=re.M)
    assert out != text
    return out


def test_a_missing_row_is_rejected():
    rows = layout_rows(_drop_row(_readme(), "sim.integrator"))
    assert layout_problems(rows, library_modules()) == ["qcar_lib.sim.integrator has no row in the layout table"]


def test_a_row_for_a_module_that_does_not_exist_is_rejected():
    text = _readme().replace("| sim | `sim.loop` |", "| sim | `sim.tuning` | the old name | shared |\n| sim | `sim.loop` |", 1)
    assert layout_problems(layout_rows(text), library_modules()) == [
        "the layout table names qcar_lib.sim.tuning, which does not exist"]
    # an old flat name is a module that no longer exists
    text = _readme().replace("| sim | `sim.loop` |", "| sim | `chapter5_runs` | the old name | shared |\n| sim | `sim.loop` |", 1)
    assert layout_problems(layout_rows(text), library_modules()) == [
        "the layout table names qcar_lib.chapter5_runs, which does not exist"]


def test_a_new_module_without_a_row_is_rejected():
    # e.g. a module split off a study that docs/architecture.md does not yet describe
    problems = layout_problems(layout_rows(_readme()), library_modules() | {"studies.chapter5.extras"})
    assert problems == ["qcar_lib.studies.chapter5.extras has no row in the layout table"]


def test_duplicate_rows_bad_groups_and_unknown_notebooks_are_rejected():
    text = _readme().replace("| model | `model.road` | ", "| model | `model.road` | again | shared |\n| model | `model.road` | ", 1)
    assert layout_problems(layout_rows(text), library_modules()) == ["the layout table lists qcar_lib.model.road twice"]
    text = _readme().replace("| model | `model.iso8608` |", "| models | `model.iso8608` |", 1)
    assert any("group 'models'" in p for p in layout_problems(layout_rows(text), library_modules()))
    text = _readme().replace("| `02_pismc` |", "| `02_sliding` |", 1)
    assert any("'02_sliding'" in p for p in layout_problems(layout_rows(text), library_modules()))
    text = _readme().replace("| sim | `sim.loop` |", "| model | `sim.loop` |", 1)
    assert layout_problems(layout_rows(text), library_modules()) == ["sim.loop: group 'model' but the module is in 'sim'"]


@pytest.mark.parametrize("broken, message", [
    (lambda t: t.replace(HEADING, "### Modules"), "no heading"),
    (lambda t: t.replace("| group | module | job | notebook |", "| module | job |"), "columns"),
    (lambda t: t.replace("| sim | `sim.loop` |", "| sim | loop, integrator |"), "is not one `name`"),
])
def test_a_malformed_table_is_an_error_not_a_pass(broken, message):
    with pytest.raises(ValueError, match=message):
        layout_rows(broken(_readme()))


# ---------------------------------------------------------------------------
# The house rules of the layout: no standard-library names, imports one way (no circle, no layer
# importing a layer above it), nothing changed in the process by importing the package. A module
# is split where its jobs differ, not at a line count (issue 26): there is no length cap.
# ---------------------------------------------------------------------------

def shadowing(modules) -> list:
    """The modules whose last names shadow a standard-library module."""
    return sorted(m for m in modules if m.split(".")[-1] in sys.stdlib_module_names)


def test_no_module_shadows_the_standard_library():
    assert shadowing(library_modules()) == []
    assert shadowing(library_modules() | {"io", "publish.site"}) == ["io", "publish.site"]  # the old names are caught


def _top_names(tree: ast.Module) -> set:
    """The names a module defines at its top level (functions, classes, assignments, imports)."""
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            for t in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                names |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, (ast.If, ast.Try)):
            names |= _top_names(ast.Module(body=[n for n in ast.walk(node) if isinstance(n, ast.stmt) and n is not node],
                                           type_ignores=[]))
    return names


def import_graph(root: Path = ROOT / "qcar_lib", package: str = "qcar_lib") -> tuple[dict, list]:
    """The imports between the modules under ``root`` (a package folder named ``package``).

    Every ``import`` and ``from ... import`` counts, at a module's top or inside a function.

    Returns
    -------
    graph : dict
        module (dotted under ``package``, ``""`` for its ``__init__``) -> set of the modules it imports.
    problems : list of str
        Imports naming a module, or a name of a module, that does not exist.
    """
    files = {}
    for p in sorted(root.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        parts = p.relative_to(root).with_suffix("").parts
        is_pkg = parts[-1] == "__init__"
        mod = ".".join(parts[:-1] if is_pkg else parts)
        files[mod] = (p, is_pkg)
    trees = {m: ast.parse(p.read_text(encoding="utf-8")) for m, (p, _) in files.items()}
    defined = {m: _top_names(t) for m, t in trees.items()}
    graph, problems = {m: set() for m in files}, []

    def local(dotted: str):
        """``package.a.b`` -> ``a.b`` (``""`` for the package), or None outside the package."""
        if dotted == package:
            return ""
        return dotted[len(package) + 1:] if dotted.startswith(package + ".") else None

    for mod, tree in trees.items():
        path, is_pkg = files[mod]
        here = [package] + (mod.split(".") if mod else [])
        pkg_parts = here if is_pkg else here[:-1]
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(pkg_parts[: len(pkg_parts) - node.level + 1] + ([node.module] if node.module else []))
                targets = [(base, a.name) for a in node.names]
            for base, name in targets:
                b = local(base)
                if b is None:
                    continue
                where = f"{path.relative_to(root.parent)}:{node.lineno}"
                if name is not None and (f"{b}.{name}" if b else name) in files:
                    graph[mod].add(f"{b}.{name}" if b else name)
                elif b in files:
                    graph[mod].add(b)
                    if name is not None and name != "*" and name not in defined[b]:
                        problems.append(f"{where}: {base} has no name {name!r}")
                else:
                    problems.append(f"{where}: no module {base}")
    for m in graph:
        graph[m].discard(m)
        graph[m] = {t for t in graph[m] if t != ""}  # the package's own __init__ (a docstring)
    return graph, problems


def cycles(graph: dict) -> list:
    """The import circles: each strongly connected set of two or more modules, sorted (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def upward_imports(graph: dict) -> list:
    """The imports that run up the layers: ``module -> target`` where target's layer is above module's."""
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    return sorted(f"{m} -> {t}" for m, ts in graph.items() for t in ts
                  if m and rank[layer_of(t)] > rank[layer_of(m)])


def test_every_module_is_in_a_layer_folder():
    assert {layer_of(m) for m in library_modules()} <= set(LAYERS)
    assert sorted(m for m in library_modules() if layer_of(m) == "top") == ["multiverse"]


def test_every_import_inside_qcar_lib_names_a_module_and_a_name_that_exist():
    assert import_graph()[1] == []


def test_the_imports_of_qcar_lib_have_no_circle():
    assert cycles(import_graph()[0]) == []


def test_each_layer_imports_only_itself_and_the_layers_below():
    assert upward_imports(import_graph()[0]) == []


def _package(tmp_path, files: dict) -> Path:
    root = tmp_path / "qcar_lib"
    for name, src in files.items():
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(src)
    return root


def test_a_circle_through_a_function_level_import_is_found(tmp_path):
    # observer <-> observer_assumptions through a private helper, as before issue 26
    root = _package(tmp_path, {
        "__init__.py": "", "sim/__init__.py": "",
        "sim/observer.py": "from .observer_assumptions import check\ndef _rows():\n    return 1\n",
        "sim/observer_assumptions.py": "def check():\n    from .observer import _rows\n    return _rows()\n",
        "sim/loop.py": "from . import observer\n"})
    graph, problems = import_graph(root)
    assert problems == []
    assert cycles(graph) == [["sim.observer", "sim.observer_assumptions"]]
    assert graph["sim.loop"] == {"sim.observer"}


def test_an_import_up_the_layers_is_found(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "", "model/__init__.py": "", "studies/__init__.py": "", "publish/__init__.py": "",
        "model/road.py": "def f():\n    from ..publish.outputs import write\n",
        "publish/outputs.py": "from ..studies import claims\ndef write():\n    pass\n",
        "studies/claims.py": "from ..model.road import f\nfrom ..publish import outputs\n",
        "multiverse.py": "from .studies.claims import f\n"})
    graph, problems = import_graph(root)
    assert problems == []
    assert upward_imports(graph) == ["model.road -> publish.outputs", "publish.outputs -> studies.claims"]
    assert cycles(graph) == [["model.road", "publish.outputs", "studies.claims"]]


def test_an_import_of_a_missing_module_or_name_is_found(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "", "sim/__init__.py": "",
        "sim/design.py": "X = 1\ndef run():\n    pass\n",
        "sim/simulate.py": "from .design import run, X\ndef f():\n    from .design import make\n    from .results import R\n"
                           "    from qcar_lib.sim import design, nothing\n"})
    assert import_graph(root)[1] == ["qcar_lib/sim/simulate.py:3: qcar_lib.sim.design has no name 'make'",
                                     "qcar_lib/sim/simulate.py:4: no module qcar_lib.sim.results",
                                     "qcar_lib/sim/simulate.py:5: qcar_lib.sim has no name 'nothing'"]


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
for m in pkgutil.walk_packages(qcar_lib.__path__, "qcar_lib."):
    importlib.import_module(m.name)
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
