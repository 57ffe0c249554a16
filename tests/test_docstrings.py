"""Every public function of the model, simulation and study modules has a numpydoc Parameters section
naming each of its arguments, and a Returns section when it returns a value (issue 26).

A public function is a module-level function listed in the module's ``__all__`` or, without an
``__all__``, one whose name does not start with ``_``, and a public method (name not starting with
``_``) of a public class. ``self``/``cls`` are not arguments; ``*args``/``**kwargs`` are named as
``*args``/``**kwargs`` or bare. numpydoc lets one entry name several arguments
(``A, B, D : array_like``); each name counts. A function whose body returns no value (no
``return <value>``) needs no Returns section; a generator needs Yields.

The modules are found by file name anywhere under ``qcar_lib/`` so that moving them into
sub-packages does not silently drop them: a listed module that is not found fails the test.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the model, simulation and study modules whose public functions carry numpydoc sections (issue 26)
MODULES = (
    "model/quarter_car", "model/road", "model/iso8608", "model/iso2631", "sim/simulate", "sim/integrator",
    "sim/controllers", "sim/lqr", "sim/observer", "sim/observer_assumptions", "sim/sliding_mode", "sim/metrics",
    "sim/sim_result", "sim/budget", "sim/loop", "sim/design", "studies/chapter2", "studies/chapter3",
    "studies/chapter4", "studies/claims", "studies/chapter5/study", "studies/chapter5/runs",
    "studies/chapter5/figures", "studies/chapter5/notes", "studies/chapter5/replication_report",
    "studies/chapter5/controls", "studies/chapter5/rho_map", "studies/chapter5/verdicts", "studies/tuning",
    "studies/robustness/study", "studies/robustness/figures",
)

_SECTION = re.compile(r"^(?P<indent>[ \t]*)(?P<name>[A-Z][A-Za-z ]+)\n(?P=indent)-{3,}[ \t]*$", re.M)


def sections(doc: str) -> dict[str, str]:
    """The numpydoc sections of a docstring.

    Parameters
    ----------
    doc : str
        The docstring (as :func:`ast.get_docstring` returns it, dedented).

    Returns
    -------
    dict of str to str
        Section title (e.g. ``"Parameters"``) to its body (the text up to the next section).
    """
    heads = list(_SECTION.finditer(doc))
    return {m["name"].strip(): doc[m.end(): heads[i + 1].start() if i + 1 < len(heads) else len(doc)]
            for i, m in enumerate(heads)}


def documented_names(body: str) -> set[str]:
    """The argument names of a Parameters section body.

    Parameters
    ----------
    body : str
        The text of the section under its underline.

    Returns
    -------
    set of str
        Every name on an entry line (a line at the section's least indentation, ``name : type``, or
        ``a, b : type``, or a bare name), ``*`` and ``**`` stripped.
    """
    lines = [ln for ln in body.splitlines() if ln.strip()]
    if not lines:
        return set()
    indent = min(len(ln) - len(ln.lstrip()) for ln in lines)
    names = set()
    for ln in lines:
        if len(ln) - len(ln.lstrip()) != indent:
            continue
        head = ln.strip().split(" : ", 1)[0].rstrip(":").strip()
        names.update(n.strip().lstrip("*") for n in head.split(",") if n.strip())
    return names


def _arguments(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    if a.vararg:
        names.append(a.vararg.arg)
    if a.kwarg:
        names.append(a.kwarg.arg)
    decorators = {d.id if isinstance(d, ast.Name) else getattr(d, "attr", "") for d in fn.decorator_list}
    if method and names and "staticmethod" not in decorators:
        names = names[1:]  # self or cls
    return names


def _returns_value(fn) -> tuple[bool, bool]:
    """(returns a value, yields) over the function's own body (not nested functions or classes)."""
    ret = yld = False
    stack = list(fn.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            ret = True
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            yld = True
        stack.extend(ast.iter_child_nodes(node))
    return ret, yld


def _public_names(tree: ast.Module) -> set[str] | None:
    """The names of ``__all__ = [...]`` and any later ``__all__ += [...]``; None without an ``__all__``."""
    names = None
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            names = set(ast.literal_eval(node.value))
        elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name) and node.target.id == "__all__":
            names = (names or set()) | set(ast.literal_eval(node.value))
    return names


def public_functions(source: str) -> list[tuple[str, ast.FunctionDef, bool]]:
    """The public functions and methods of a module's source.

    Parameters
    ----------
    source : str
        Python source of one module.

    Returns
    -------
    list of (str, ast.FunctionDef, bool)
        Qualified name, the function's node, and whether it is a method.
    """
    tree = ast.parse(source)
    exported = _public_names(tree)

    def public(name: str) -> bool:
        return name in exported if exported is not None else not name.startswith("_")

    out = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and public(node.name):
            out.append((node.name, node, False))
        elif isinstance(node, ast.ClassDef) and public(node.name):
            for sub in node.body:
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)) and not sub.name.startswith("_"):
                    decorators = {getattr(d, "id", getattr(d, "attr", "")) for d in sub.decorator_list}
                    if "property" in decorators or "setter" in decorators or "cached_property" in decorators:
                        continue  # an attribute, documented as such
                    out.append((f"{node.name}.{sub.name}", sub, True))
    return out


def docstring_problems(source: str, module: str = "<source>") -> tuple[list[str], dict]:
    """What the public functions of ``source`` lack, and the counts.

    Parameters
    ----------
    source : str
        Python source of one module.
    module : str
        Its name, for the messages.

    Returns
    -------
    problems : list of str
        One line per missing section or undocumented argument; empty when every public function is
        documented.
    counts : dict
        ``with_args`` (public functions taking arguments), ``with_parameters`` (of those, with a
        Parameters section naming every argument).
    """
    problems, with_args, with_params = [], 0, 0
    for qual, fn, method in public_functions(source):
        where = f"{module}.{qual} (line {fn.lineno})"
        doc = ast.get_docstring(fn) or ""
        secs = sections(doc)
        args = _arguments(fn, method)
        if args:
            with_args += 1
            if "Parameters" not in secs:
                problems.append(f"{where}: no Parameters section (arguments {', '.join(args)})")
            else:
                missing = [a for a in args if a not in documented_names(secs["Parameters"])]
                if missing:
                    problems.append(f"{where}: Parameters does not name {', '.join(missing)}")
                else:
                    with_params += 1
        ret, yld = _returns_value(fn)
        if yld and "Yields" not in secs:
            problems.append(f"{where}: a generator without a Yields section")
        elif ret and not yld and "Returns" not in secs:
            problems.append(f"{where}: returns a value but has no Returns section")
    return problems, {"with_args": with_args, "with_parameters": with_params}


def module_path(stem: str) -> Path:
    """The file of module ``stem`` (its path under qcar_lib/, without .py), or a clear error."""
    path = ROOT / "qcar_lib" / f"{stem}.py"
    if not path.is_file():
        raise FileNotFoundError(f"module {stem!r}: no qcar_lib/{stem}.py; update MODULES in {Path(__file__).name}")
    return path


@pytest.mark.parametrize("stem", MODULES)
def test_public_functions_have_parameters_and_returns_sections(stem):
    problems, _ = docstring_problems(module_path(stem).read_text(), stem)
    assert not problems, "\n".join(problems)


BROKEN = '''
__all__ = ["documented", "no_parameters", "missing_one", "no_returns", "Thing"]

def documented(x, *, y=1):
    """Fine.

    Parameters
    ----------
    x, y : float
        m.

    Returns
    -------
    float
    """
    return x + y

def no_parameters(x):
    """Says nothing of x.

    Returns
    -------
    float
    """
    return x

def missing_one(a, b):
    """Names a only.

    Parameters
    ----------
    a : float
        The only one.

    Returns
    -------
    float
    """
    return a * b

def no_returns(a):
    """Returns a value, but says not what.

    Parameters
    ----------
    a : float
        Something.
    """
    return a

def _private(a):
    return a

def writes(path):
    """No return value, so no Returns section needed.

    Parameters
    ----------
    path : str
        Where.
    """
    print(path)

class Thing:
    def method(self, k):
        """No Parameters for k."""
        return k

__all__ += ["added_later"]

def added_later(z):
    """Public through the later __all__ += ..., undocumented."""
    return z
'''


def test_the_check_rejects_functions_without_parameters_or_returns():
    problems, counts = docstring_problems(BROKEN, "broken")
    text = "\n".join(problems)
    assert "broken.no_parameters" in text and "no Parameters section (arguments x)" in text
    assert "broken.missing_one" in text and "does not name b" in text
    assert "broken.no_returns" in text and "no Returns section" in text
    assert "broken.Thing.method" in text
    assert "broken.documented" not in text and "_private" not in text
    assert "writes" not in text  # not in __all__ (and returns nothing)
    assert "broken.added_later" in text  # public through __all__ += [...]
    assert len(problems) == 7  # Thing.method and added_later lack both sections
    assert counts == {"with_args": 6, "with_parameters": 2}


def test_the_check_reads_numpydoc_entries():
    body = "\nA, B, D : array_like, shapes (5, 5)\n    Text : not a name.\n*args\n    More.\n**kw : dict\n"
    assert documented_names(body) == {"A", "B", "D", "args", "kw"}
