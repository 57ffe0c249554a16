"""What a process pays before it works: the imports `make figures` avoids (issue 14).

Each check runs in a fresh interpreter (an import already made by pytest would hide it) and is
shown to reject the case it guards against: the same code without the guard imports the module.
"""

import subprocess
import sys

import pytest


def _imported(code: str) -> set:
    """The module names present in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys; print(' '.join(sorted(k for k, v in "
                          "sys.modules.items() if v is not None)))"], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


@pytest.mark.parametrize("guarded", [True, False])
def test_the_notebook_runner_does_not_build_jsonschema_iri_grammar(guarded):
    code = ("from qcar_lib.pipeline import run_notebooks\n"
            + ("run_notebooks.skip_unused_format_checkers()\n" if guarded else "")
            + "import papermill, nbformat\n"
              "nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell('1')])\n"
              "nbformat.validate(nb)\n")  # notebooks are still validated (no format checker involved)
    mods = _imported(code)
    assert "papermill" in mods and "jsonschema" in mods
    # the guard keeps rfc3987_syntax (and its lark grammar, ~2 s) out; without it, it is imported
    assert ("rfc3987_syntax" in mods) is (not guarded)


def test_the_runner_main_applies_the_guard_before_papermill():
    # --summary of no notebook that exists: main runs, imports nothing heavy, the guard is set
    code = ("import sys\nfrom qcar_lib.pipeline import run_notebooks\n"
            "run_notebooks.main(['--summary', 'no_such_notebook.ipynb'])\n"
            "assert sys.modules.get('rfc3987_syntax', 0) is None, 'guard not applied by main'\n")
    subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)


CORE = "import qcar_lib.model.quarter_car, qcar_lib.sim.simulate, qcar_lib.sim.design, qcar_lib.sim.lqr, qcar_lib.sim.observer\n"


@pytest.mark.parametrize("extra", ["", "import control\n"])
def test_the_core_imports_without_python_control(extra):
    # control pulls in scipy.signal and matplotlib.pyplot (~0.8 s per kernel); the functions that use
    # it import it when called. The second case is the detector's own check: an import of control is seen.
    mods = _imported(CORE + extra)
    assert "qcar_lib.sim.design" in mods
    assert ("control" in mods) is bool(extra), sorted(m for m in mods if m.startswith(("control", "scipy.signal")))


def test_a_design_still_uses_python_control_when_it_runs():
    mods = _imported(CORE + "qcar_lib.sim.design.make_design()\n")
    assert "control" in mods  # LQR (ct.lqr) and the observer's placement (ct.place) run on demand


@pytest.mark.parametrize("extra", ["", "import qcar_lib.publish.plotting\n"])
def test_the_notebook_runner_imports_without_matplotlib(extra):
    # make figures starts the runner nine times (each notebook, --verify, --summary): ~0.3 s each
    mods = _imported("import qcar_lib.pipeline.run_notebooks\n" + extra)
    assert ("matplotlib" in mods) is bool(extra)
