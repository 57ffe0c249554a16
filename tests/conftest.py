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
``executed_notebooks``: each notebook of ``notebooks/`` executed once, in quick mode, on the kernel
named in the notebook's own metadata (the standard ``python3``, which ``pip install -e .`` provides
through ipykernel; no ``make``, no ``qcar`` kernel registration), each into its own output folder.
Under ``make test`` (``--nbmake notebooks``) those are nbmake's runs: the notebook items run first
and :func:`pytest_collection_modifyitems` wraps each one's run (:func:`_keeping_run`), which keeps
the executed copy and gives each its own ``QCAR_OUTPUT_DIR``. A notebook nbmake did not run in this session (e.g.
``pytest tests/test_narration.py``) is run by papermill in a subprocess, two at a time.
Tests of the executed copies and of the site use it.
``chapter5_literal`` is ``chapter5.compute()`` under the literal reading, built once for every
module that reads it (read-only: a test that changes it must copy it); ``chapter5_grid``,
``chapter5_robustness`` and ``chapter5_rho_map`` are its readings grid, full robustness sweep and
claims over rho, which the README's, docs/verdicts.md's and docs/claims_over_rho.md's generated
text are compared against (each computed once, as ``make docs`` computes them once). Under ``make
check``/``make test``'s pytest processes (``environment/pytest_shards.py``) those three are built once
per run, by the first process to ask, and loaded from its pickle by the other (:func:`_once_per_run`).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nbformat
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
    "test_adversarial",  # make, the notebook runner and the site in subprocesses
    "test_explorer_browser",  # Voila and a headless browser
    "test_trust_input",  # notebooks run twice in one kernel (nbclient), the runner's command line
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
    # the notebooks under nbmake run first: their executed copies are what ``executed_notebooks``
    # hands out later, so that each notebook runs once per session (a stable sort: the rest keep their order)
    items.sort(key=lambda i: not _is_repo_notebook(i))
    for item in items:
        if _is_repo_notebook(item):  # wrapped here: a runtest hook of this conftest sees tests/ only
            item.runtest = _keeping_run(item, item.runtest)


def _is_repo_notebook(item) -> bool:
    return item.path.suffix == ".ipynb" and item.path.parent == ROOT / "notebooks"


#: stem -> run (as :func:`run_notebook` returns it) of the notebooks nbmake executed in this session
NBMAKE_RUNS: dict = {}


def _keeping_run(item, runtest):
    """nbmake's ``runtest`` of a notebook of ``notebooks/``, into its own output folder, its executed copy kept."""
    def run():
        from nbmake import nb_run

        factory = getattr(item.config, "_tmp_path_factory", None)
        out = factory.mktemp(f"nbmake-{item.path.stem}") if factory else Path(tempfile.mkdtemp(prefix="nbmake-"))
        real, seen = nb_run.NotebookRun.execute, {}

        def execute(self):
            seen["res"] = res = real(self)
            return res

        saved = os.environ.get("QCAR_OUTPUT_DIR")
        os.environ["QCAR_OUTPUT_DIR"] = str(out / "output")  # the kernel starts in runtest and inherits it
        nb_run.NotebookRun.execute = execute
        try:
            runtest()
        finally:
            nb_run.NotebookRun.execute = real
            if saved is None:
                os.environ.pop("QCAR_OUTPUT_DIR", None)
            else:
                os.environ["QCAR_OUTPUT_DIR"] = saved
            res = seen.get("res")
            if res is not None:
                executed = out / item.path.name
                nbformat.write(res.nb, str(executed))
                NBMAKE_RUNS[item.path.stem] = {
                    "executed": executed, "output": out / "output", "returncode": 0 if res.error is None else 1,
                    "log": "" if res.error is None else str(res.error.summary)[-3000:] + str(res.error.trace)[-3000:],
                    "runner": "nbmake"}
    return run



def _program(args) -> str:
    """The program a Popen ``args`` starts: a list's first item as it is (a path may hold spaces),
    a command string's first word."""
    if isinstance(args, (str, bytes)):
        text = os.fsdecode(args)
        first = text.split()[0] if text.strip() else ""
    else:
        first = os.fsdecode(args if isinstance(args, os.PathLike) else ((list(args)[:1] or [""])[0]))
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
    todo = [nb for nb in NOTEBOOKS if nb.stem not in NBMAKE_RUNS]  # nbmake's runs of this session are reused
    dest = tmp_path_factory.mktemp("executed")
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = dict(zip([nb.stem for nb in todo], pool.map(lambda nb: run_notebook(nb, dest), todo)))
    return {nb.stem: NBMAKE_RUNS.get(nb.stem) or runs[nb.stem] for nb in NOTEBOOKS}


@pytest.fixture(scope="session")
def chapter5_literal():
    """``chapter5.compute()``: the Chapter 5 runs and verdicts under the literal reading, built once."""
    from qcar_lib.studies.chapter5 import study as chapter5

    return chapter5.compute()


def _once_per_run(name: str, build):
    """``build()`` once per run: under ``make check``/``make test``'s pytest processes, the first process to
    ask builds it and the others load its pickle (``environment/pytest_shards.py``, ``shared_value``);
    in a plain pytest session, ``build()``."""
    shards = sys.modules.get("pytest_shards")  # the plugin of a sharded run (-p pytest_shards)
    return shards.shared_value(name, build) if shards is not None else build()


@pytest.fixture(scope="session")
def chapter5_grid(request):
    """``chapter5.readings_grid`` of :func:`chapter5_literal`, built once (read-only)."""
    from qcar_lib.studies.chapter5 import study as chapter5

    return _once_per_run("chapter5_grid", lambda: chapter5.readings_grid(
        base_result=request.getfixturevalue("chapter5_literal")))


@pytest.fixture(scope="session")
def chapter5_robustness(request, chapter5_grid):
    """``chapter5.robustness`` (the full sweep) of :func:`chapter5_literal` over :func:`chapter5_grid`, built once."""
    from qcar_lib.studies.chapter5 import study as chapter5

    return _once_per_run("chapter5_robustness", lambda: chapter5.robustness(
        base_result=request.getfixturevalue("chapter5_literal"), grid=chapter5_grid))


@pytest.fixture(scope="session")
def chapter5_rho_map(request):
    """``rho_map.rho_map`` on the runs of :func:`chapter5_literal` (the README's and docs/claims_over_rho.md's), built once."""
    from qcar_lib.studies.chapter5 import rho_map

    return _once_per_run("chapter5_rho_map", lambda: rho_map.rho_map(
        base_sims=request.getfixturevalue("chapter5_literal")["sims"]))


@pytest.fixture(scope="session")
def chapter5_parts(chapter5_literal, chapter5_grid, chapter5_robustness):
    """The keyword arguments ``res``, ``grid``, ``rob`` that the generated pages take (read-only)."""
    return {"res": chapter5_literal, "grid": chapter5_grid, "rob": chapter5_robustness}


def compiled_kernels(modules=None) -> list:
    """``module.function(signature)`` of every cached numba kernel compiled in this process, not loaded from the cache.

    ``modules``: the modules to look in (default: every imported module of qcar_lib). A kernel that
    is compiled here is one environment/warm_kernels.py does not reach (``cache=False`` kernels,
    compiled on every run by design, are not counted).
    """
    from numba.core.caching import NullCache
    from numba.core.dispatcher import Dispatcher

    if modules is None:
        modules = [m for n, m in list(sys.modules.items()) if n == "qcar_lib" or n.startswith("qcar_lib.")]
    found = []
    for mod in modules:
        for name, obj in list(vars(mod).items()):
            if isinstance(obj, Dispatcher) and not isinstance(obj._cache, NullCache):
                found += [f"{mod.__name__}.{name}{tuple(sig)}" for sig, n in obj.stats.cache_misses.items() if n]
    return sorted(found)


def pytest_terminal_summary(terminalreporter, config):
    """One line: the numba kernels this session compiled (none, when environment/warm_kernels.py reached them all)."""
    compiled = compiled_kernels() if "numba" in sys.modules else []
    if compiled:
        terminalreporter.write_line(f"numba: {len(compiled)} kernel variant(s) compiled in this session, not loaded "
                                    f"from the cache (environment/warm_kernels.py does not reach them): "
                                    + "; ".join(c[:200] for c in compiled), yellow=True)
    else:
        terminalreporter.write_line("numba: no kernel compiled in this session (every one loaded from the cache)")


# tests/fixtures holds notebooks that tests/test_make.py runs through make; nbmake must not collect them
collect_ignore_glob = ["fixtures/*"]


