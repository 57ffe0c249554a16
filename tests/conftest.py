"""Shared fixtures, and the two tiers of the test suite.

The tiers
---------
* ``make check`` (``QCAR_TIER=check pytest -m "not integration"`` + the docstrings' Examples): unit
  tests in this process only, in a minute. No subprocess of python, make, dask, jupyter or a
  browser, no notebook kernel, no Dask cluster.
* ``make test`` (what CI runs, ``.ci/run``): everything, the notebooks under nbmake included.

How a test declares its tier: a test is in the fast tier unless it is marked ``integration``. The
mark is given here, automatically, to every notebook item (nbmake), to every test of a module in
:data:`INTEGRATION_MODULES` and to every test that uses a fixture of :data:`INTEGRATION_FIXTURES`;
any other test that starts a process, a kernel or a cluster says so itself::

    @pytest.mark.integration  # runs `make figures`
    def test_something(tmp_path): ...

(or ``pytestmark = pytest.mark.integration`` for a whole new module). A test that forgets is caught:
under ``QCAR_TIER=check`` the autouse fixture :func:`_fast_tier_guard` makes ``subprocess.Popen``
of those programs, a notebook kernel's start (nbclient, papermill, jupyter_client) and
``distributed.LocalCluster`` raise :class:`TierError`, naming the test and the mark to add
(tests/test_tiers.py shows it catching one).

Shared, once per session
------------------------
``executed_notebooks`` runs each notebook of ``notebooks/`` in quick mode with papermill in a
subprocess, on the kernel named in the notebook's own metadata (the standard ``python3``, which
``pip install -e .`` provides through ipykernel; no ``make``, no ``qcar`` kernel registration),
two at a time, each into its own output folder. Tests of the executed copies and of the site use it.
``chapter5_literal`` is ``chapter5.compute()`` under the literal reading, built once for every
module that reads it (read-only: a test that changes it must copy it).
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))

# numba's compiled kernels: one cache folder shared by every process of a test run and kept across
# runs (the Makefile exports the same folder; without it numba writes next to the sources, keyed on
# their timestamps, and every fresh clone compiles again); set before anything imports numba
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".venv" / "numba-cache"))

#: ``QCAR_TIER=check``: the fast tier, whose guard refuses processes, kernels and clusters
FAST_TIER = os.environ.get("QCAR_TIER", "") == "check"

#: modules whose every test is an integration test (each runs processes, kernels or a browser)
INTEGRATION_MODULES = frozenset({
    "test_make",  # the real Makefile in a subprocess, on a fixture notebook
    "test_site_browser",  # a headless browser on the rendered site
    "test_notebook_figures",  # every notebook executed (executed_notebooks)
    "test_trust",  # the notebook runner's command line, make figures, kernels
    "test_start_cost",  # import costs measured in fresh interpreters
})
#: fixtures that run notebooks or processes: a test using one is an integration test
INTEGRATION_FIXTURES = frozenset({"executed_notebooks", "chapter5_outputs", "good_run", "spaced_checkout"})
#: programs the fast tier may not start (``git ls-files``, a millisecond's read, is allowed)
GUARDED_PROGRAMS = ("python", "make", "dask", "jupyter", "papermill", "ipykernel", "chromium", "chrome",
                    "google-chrome", "sh", "bash")


class TierError(RuntimeError):
    """A test of the fast tier (``make check``) started a process, a kernel or a cluster."""


def _is_integration(item) -> bool:
    if item.path.suffix == ".ipynb":  # nbmake
        return True
    module = item.path.stem
    return module in INTEGRATION_MODULES or bool(INTEGRATION_FIXTURES & set(getattr(item, "fixturenames", ())))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _is_integration(item):
            item.add_marker(pytest.mark.integration)


def _program(args) -> str:
    first = args if isinstance(args, (str, bytes, os.PathLike)) else (list(args)[:1] or [""])[0]
    first = os.fsdecode(first).split()[0] if os.fsdecode(first).strip() else ""
    return os.path.basename(first)


def _refuse(what: str, nodeid: str):
    raise TierError(f"{nodeid}: {what} in the fast tier (make check, QCAR_TIER=check). Mark the test "
                    "@pytest.mark.integration (tests/conftest.py says how), or keep it in this process.")


def install_guard(monkeypatch, nodeid: str) -> None:
    """Make processes of :data:`GUARDED_PROGRAMS`, notebook kernels and Dask clusters raise :class:`TierError`."""
    real_popen = subprocess.Popen

    class GuardedPopen(real_popen):
        def __init__(self, args, *a, **kw):
            prog = _program(args)
            if prog.startswith(GUARDED_PROGRAMS) or prog == os.path.basename(sys.executable):
                _refuse(f"a subprocess of {prog!r} ({str(args)[:200]})", nodeid)
            super().__init__(args, *a, **kw)

    monkeypatch.setattr(subprocess, "Popen", GuardedPopen)

    def refusing(what):
        def refuse(*a, **kw):
            _refuse(what, nodeid)
        return refuse

    for mod, attrs in (("nbclient.client", ("NotebookClient.start_new_kernel", "NotebookClient.async_start_new_kernel",
                                            "NotebookClient.execute")),
                       ("papermill", ("execute_notebook",)),
                       ("jupyter_client.manager", ("KernelManager.start_kernel", "KernelManager._async_start_kernel")),
                       ("distributed.deploy.local", ("LocalCluster.__init__",))):
        try:
            module = __import__(mod, fromlist=["_"])
        except ImportError:
            continue
        for attr in attrs:
            owner_name, _, name = attr.rpartition(".")
            owner = getattr(module, owner_name) if owner_name else module
            if hasattr(owner, name):
                monkeypatch.setattr(owner, name, refusing(f"{mod}.{attr}"))


@pytest.fixture(autouse=True)
def _fast_tier_guard(request, monkeypatch):
    """Under ``QCAR_TIER=check``, for a test not marked ``integration``: :func:`install_guard`."""
    if FAST_TIER and not request.node.get_closest_marker("integration"):
        install_guard(monkeypatch, request.node.nodeid)
    yield


def reader_env(out_dir: Path) -> dict:
    """The environment of a reader's shell: no venv on PATH, no Jupyter paths set by make."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JUPYTER_", "PYTEST_", "VIRTUAL_ENV")) and k not in {"MPLBACKEND"}}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if Path(sys.executable).parent != Path(p))
    env.update(QCAR_QUICK="1", QCAR_OUTPUT_DIR=str(out_dir), NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


def run_notebook(src: Path, dest_dir: Path, extra_args=()) -> dict:
    """``python -m papermill`` on ``src`` (kernel from its metadata); returns paths and the process."""
    out = dest_dir / src.stem
    out.mkdir(parents=True, exist_ok=True)
    executed = out / src.name
    proc = subprocess.run([sys.executable, "-m", "papermill", str(src), str(executed), "--cwd", str(src.parent),
                           "--no-progress-bar", *extra_args], env=reader_env(out / "output"), capture_output=True,
                          text=True, timeout=1200)
    return {"executed": executed, "output": out / "output", "returncode": proc.returncode,
            "log": proc.stdout[-3000:] + proc.stderr[-3000:]}


@pytest.fixture(scope="session")
def executed_notebooks(tmp_path_factory):
    """stem -> {"executed": path of the executed copy, "output": its figures/results root, ...}."""
    dest = tmp_path_factory.mktemp("executed")
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = dict(zip([nb.stem for nb in NOTEBOOKS], pool.map(lambda nb: run_notebook(nb, dest), NOTEBOOKS)))
    return runs


@pytest.fixture(scope="session")
def chapter5_literal():
    """``chapter5.compute()``: the Chapter 5 runs and verdicts under the literal reading, built once."""
    from qcar_lib import chapter5

    return chapter5.compute()


# tests/fixtures holds notebooks that tests/test_make.py runs through make; nbmake must not collect them
collect_ignore_glob = ["fixtures/*"]
