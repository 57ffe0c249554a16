"""Run one notebook with papermill, staged and published all-or-nothing, and keep a manifest of what it published.

THE way to run a notebook, with or without other parameters (``make figures`` calls it)::

    python -m qcar_lib.pipeline.run_notebooks notebooks/02_pismc.ipynb build/notebooks/02_pismc.ipynb \\
        [--kernel python3] [-p NAME VALUE ...] [--manifest build/manifest/02_pismc.json]

1. **Parameters first.** Every ``-p`` name must be a parameter of the notebook (its
   ``qcar_lib.pipeline.notebook_params`` registry and papermill's ``inspect_notebook`` of its parameters
   cell); values are parsed strictly by the parameter's type (``-p quick false`` is
   ``False``, ``-p dt 1e-3`` is ``0.001``) and validated, all before a kernel starts.
2. **Staged.** The kernel writes its figures and results into a private folder
   ``<out>/.staging-<stem>-*`` (``<out>`` is ``$QCAR_OUTPUT_DIR`` or the repository root);
   papermill writes the executed notebook there too.
3. **Failure, interruption, a dead kernel** (a raised cell, SIGINT, SIGTERM,
   ``DeadKernelError``): one ``FAILED <notebook>: ...`` line on stderr, exit status 1
   (130/143 for SIGINT/SIGTERM), the staging folder is removed, nothing is published and the
   old manifest is left alone; a partly executed copy goes to ``build/failed/<stem>.ipynb``.
4. **Published all-or-nothing.** Every staged file is checked (each results JSON
   parses), then moved into ``figures/``, ``results/``, the executed-notebook path and
   finally the manifest; the file each one replaces is kept aside until the end, and if any
   move fails every moved file is put back (SIGINT/SIGTERM are held during the moves).
5. **Manifest** ``<out>/build/manifest/<stem>.json``: the sha256 of every published file,
   the provenance block (reading, non-default parameters, quick/full, code version), the
   ``-p`` parameters, and wall-clock timings (the only field that differs between runs).

``--verify NB...`` (run by ``make figures`` first) deletes the manifest of every notebook
whose published files are missing, changed or foreign (another reading, quick mode, other
code) so that make reruns it, and removes staging folders whose process is gone.
``--summary NB...`` counts what is really there; exit status 1 unless every notebook is
built and verified. ``--lock FILE -- CMD...`` runs CMD holding an exclusive lock (two
``make figures`` at once: the second waits, then finds the first's outputs).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from ..publish.outputs import FIGURE_TIMINGS_ENV, output_dir
from .run_engine import KernelStartFailed, engine, kernel_arguments

__all__ = ["main", "publish", "verify", "manifest_path", "Interrupted", "skip_unused_format_checkers"]

STAGING_PREFIX = ".staging-"
OWNER_FILE = ".owner-pid"


class Interrupted(BaseException):
    """SIGTERM (or SIGHUP) received while a notebook runs."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


def skip_unused_format_checkers() -> bool:
    """Keep ``jsonschema`` from building its IRI checker in this process (about 2 s of CPU per runner).

    papermill imports nbformat, which imports jsonschema; jsonschema's ``_format`` module imports
    the optional ``rfc3987_syntax``, whose grammar (lark) is built at import. Only the format checker
    of ``"iri"``/``"iri-reference"`` strings uses it, and nothing here checks formats: nbformat
    validates notebooks without a format checker. Marking the module absent (``sys.modules[name] =
    None``, which makes its import raise ImportError, the case jsonschema handles) leaves every
    validation as it was. Called by :func:`main` before papermill is imported (not at import of this
    module); returns True when it took effect (False when jsonschema was already imported).
    """
    if "jsonschema._format" in sys.modules or "rfc3987_syntax" in sys.modules:
        return False
    sys.modules["rfc3987_syntax"] = None
    return True


def manifest_path(stem: str, out: Path | None = None) -> Path:
    return (out or output_dir()) / "build" / "manifest" / f"{stem}.json"


# ---------------------------------------------------------------- parameters


def _loose(value: str):
    """``-p`` value of a notebook without a registry: papermill's own rule (True/False/None/int/float/str)."""
    from papermill.cli import _resolve_type

    return _resolve_type(value)


def check_cli_parameters(src: Path, raw: list) -> dict:
    """Parse ``-p`` pairs for notebook ``src``; raises ParameterError before any kernel starts."""
    import papermill as pm

    from .notebook_params import REGISTRY, ParameterError, coerce_all

    twice = sorted({k for k, v in raw if len({str(v2) for k2, v2 in raw if k2 == k}) > 1})
    if twice:  # dict() kept the last silently: `-p mb 300 -p mb 310` ran with 310
        raise ParameterError(f"-p {twice} given more than once with different values "
                             f"({_shown([(k, v) for k, v in raw if k in twice])}); give each once")
    declared = set(pm.inspect_notebook(str(src)))
    given = dict(raw)
    unknown = sorted(set(given) - declared)
    if src.stem in REGISTRY:
        values = coerce_all(src.stem, given, complete=True)  # names, types, rules
    else:
        values = {k: _loose(v) for k, v in given.items()}
    if unknown:
        raise ParameterError(f"-p {unknown} are not parameters of {src.name} (papermill finds {sorted(declared)})")
    return values


def _shown(value) -> str:
    text = repr(str(value))
    return text if len(text) <= 300 else text[:300] + f"... ({len(text)} characters)"


def check_notebook_argument(arg) -> Path:
    """The notebook to run, resolved from the working directory; ParameterError unless it is a notebook.

    Parameters
    ----------
    arg : str
        The path given on the command line.

    Returns
    -------
    pathlib.Path
        The absolute path of an existing ``.ipynb`` file that reads as a Jupyter notebook.
    """
    from .notebook_params import ParameterError

    src = Path(arg).resolve()
    expected = "expected the path of a notebook (.ipynb), e.g. notebooks/02_pismc.ipynb from the checkout"
    if not src.exists():
        hint = ""
        with contextlib.suppress(RuntimeError):
            from ..publish.outputs import repo_root

            cand = repo_root() / arg
            if cand.is_file():
                hint = f"; did you mean {cand} (the checkout's)?"
        raise ParameterError(f"notebook = {_shown(arg)} does not exist (resolved from the working directory "
                             f"{Path.cwd()}: {src}); {expected}{hint}")
    if not src.is_file():
        raise ParameterError(f"notebook = {_shown(arg)} is a folder; {expected}")
    if src.suffix != ".ipynb":
        raise ParameterError(f"notebook = {_shown(arg)} is not a .ipynb file; {expected}")
    try:
        import nbformat

        nbformat.read(str(src), as_version=4)
    except Exception as exc:  # not JSON, not a notebook, unreadable
        raise ParameterError(f"notebook = {_shown(arg)} does not read as a Jupyter notebook ({type(exc).__name__}: "
                             f"{str(exc).strip().splitlines()[0][:200] if str(exc).strip() else ''}); {expected}") from None
    return src


def check_inside_output(name: str, given, default: Path, suffix: str) -> Path:
    """Where the runner writes a file (the executed notebook, the manifest), checked before any kernel starts.

    A side run (``$QCAR_OUTPUT_DIR`` set) writes nothing outside its output folder: a path
    given outside it is refused, so that the default build is never replaced by a side run.

    Parameters
    ----------
    name : str
        The argument's name, for the message (``output``, ``--manifest``).
    given : str or None
        The path given; None for ``default``.
    default : pathlib.Path
        The path used when none is given (under the output folder).
    suffix : str
        The file name's required ending (``.ipynb``, ``.json``).

    Returns
    -------
    pathlib.Path
        The absolute path.
    """
    from .notebook_params import ParameterError

    path = Path(given).resolve() if given is not None else default
    if path.suffix != suffix:
        raise ParameterError(f"{name} = {_shown(given)} does not end in {suffix}; expected the path of the "
                             f"{suffix} file to write")
    if path.is_dir():
        raise ParameterError(f"{name} = {_shown(given)} is a folder; expected the path of the {suffix} file to write")
    base = path.parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise ParameterError(f"{name} = {_shown(given)} cannot be written ({base} is "
                             f"{'a file' if not base.is_dir() else 'not writable'}); expected a path in a folder "
                             "this user can write")
    if os.environ.get("QCAR_OUTPUT_DIR") and given is not None:
        out = output_dir()
        if out not in path.parents:
            raise ParameterError(f"{name} = {_shown(given)} is outside QCAR_OUTPUT_DIR = {_shown(out)}: a side run "
                                 f"writes nothing outside its output folder; omit it (the default is {default}) or "
                                 "give a path under that folder")
    return path


def check_not_source(out_nb: Path, src: Path) -> None:
    """Refuse an executed-notebook path that is the notebook run, or any file under the checkout's ``notebooks/``.

    papermill writes its executed copy (with an injected-parameters cell) to that path: given the
    input twice (``run_notebooks nb.ipynb nb.ipynb -p mb 300``) it replaced the source, and the next
    plain run silently used ``mb = 300``. Checked before any kernel starts.

    Parameters
    ----------
    out_nb : pathlib.Path
        The resolved path the executed notebook would be written to.
    src : pathlib.Path
        The resolved path of the notebook run.

    Returns
    -------
    None
        Raises ``ParameterError`` naming both paths when ``out_nb`` is ``src`` (also through a link)
        or lies under ``<checkout>/notebooks/``.
    """
    from .notebook_params import ParameterError

    same = out_nb == src or (out_nb.exists() and os.path.samefile(out_nb, src))
    sources = None
    with contextlib.suppress(RuntimeError):
        from ..publish.outputs import repo_root

        sources = (repo_root() / "notebooks").resolve()
    if same or (sources is not None and sources in out_nb.parents):
        what = "is the notebook run" if same else f"is under the checkout's notebooks folder {sources}"
        raise ParameterError(f"output = {_shown(out_nb)} {what} (input = {_shown(src)}): the executed copy would "
                             "replace a source notebook, and the next run would use its parameters; omit output "
                             "(the default is build/notebooks/<name>) or give a path outside notebooks/")


def check_manifest_not_output(manifest: Path, out_nb: Path, src: Path, out: Path | None = None) -> None:
    """Refuse a ``--manifest`` path that is (resolves to) a file the run writes or reads.

    ``--manifest <out>/results/03_observer.json`` replaced the notebook's results JSON by the
    manifest, and the run said "done", exit 0. Refused, before any kernel starts, when the manifest
    lies in the output folder's ``figures/`` or ``results/`` (where the run publishes), is the
    executed notebook or its failed copy, is the notebook run, or lies under the checkout's
    ``notebooks/``.

    Parameters
    ----------
    manifest : pathlib.Path
        The manifest path (resolved by :func:`check_inside_output`).
    out_nb : pathlib.Path
        The resolved path of the executed notebook.
    src : pathlib.Path
        The resolved path of the notebook run.
    out : pathlib.Path, optional
        The output folder (default :func:`output_dir`).

    Returns
    -------
    None
        Raises ``ParameterError`` naming ``--manifest`` and the file or folder it would replace.
    """
    from .notebook_params import ParameterError

    out = (out or output_dir()).resolve()
    m = manifest.resolve()
    files = {"the executed notebook (output)": out_nb, "the notebook run (input)": src,
             "the failed copy of the executed notebook": out / "build" / "failed" / out_nb.name}
    folders = {"the run's published results": out / "results", "the run's published figures": out / "figures"}
    with contextlib.suppress(RuntimeError):
        from ..publish.outputs import repo_root

        folders["the checkout's source notebooks"] = (repo_root() / "notebooks").resolve()
    for what, f in files.items():
        if m == f.resolve() or (m.exists() and f.exists() and os.path.samefile(m, f)):
            raise ParameterError(f"--manifest = {_shown(manifest)} is {what} {_shown(f)}: the manifest would "
                                 "replace it; omit --manifest (the default is build/manifest/<name>.json) or give "
                                 "another path")
    for what, d in folders.items():
        if d in m.parents:
            raise ParameterError(f"--manifest = {_shown(manifest)} lies in {what} {_shown(d)}: the manifest would "
                                 "replace a file there; omit --manifest (the default is build/manifest/<name>.json) "
                                 "or give a path outside it")


# the checkout's default build: a side run (another reading) never writes there
DEFAULT_BUILD = ("figures", "results", "build/notebooks", "build/manifest")


def check_side_run_folder(reading: dict) -> None:
    """Refuse a side run (``--reading``) whose ``$QCAR_OUTPUT_DIR`` resolves to the checkout or its default build.

    ``QCAR_OUTPUT_DIR=$PWD`` or ``make figures OUT=./`` passed the check that the variable is set, and
    the side run's figures replaced the default build's.

    Parameters
    ----------
    reading : dict
        The ``--reading`` options given ({} for none: nothing is checked).

    Returns
    -------
    None
        Raises ``ParameterError`` naming ``QCAR_OUTPUT_DIR``, its value and the folder it resolves to.
    """
    from .notebook_params import ParameterError

    env = os.environ.get("QCAR_OUTPUT_DIR")
    if not reading:
        return
    if not env:
        raise ParameterError(f"--reading {_shown(' '.join(f'{k}={v}' for k, v in reading.items()))} needs "
                             "QCAR_OUTPUT_DIR set: a run under another reading is a side run, in its own folder, so "
                             "that the default build is left as it is (docs/side_runs.md)")
    out = output_dir()
    root = None
    with contextlib.suppress(RuntimeError):
        from ..publish.outputs import repo_root

        root = repo_root().resolve()
    if root is None:
        return
    homes = [root] + [root / d for d in DEFAULT_BUILD]
    if out == root or any(out == h or h in out.parents for h in homes[1:]):
        raise ParameterError(f"QCAR_OUTPUT_DIR = {_shown(env)} resolves to {out}, the checkout's default build "
                             f"({root}, or its {', '.join(d + '/' for d in DEFAULT_BUILD)}): a run under another "
                             "reading is a side run and would replace the default figures and results; give a "
                             "folder of its own, e.g. QCAR_OUTPUT_DIR=/tmp/side (docs/side_runs.md)")


# ---------------------------------------------------------------- publishing


def _staged_files(staging: Path) -> list:
    skip = {".executed", ".backup", "build"}
    return sorted(p for p in staging.rglob("*") if p.is_file() and p.relative_to(staging).parts[0] not in skip
                  and p.name != OWNER_FILE)


def _check_staged(staging: Path, stem: str, declared_results: bool) -> None:
    files = _staged_files(staging)
    for f in files:
        if f.suffix == ".json":
            try:
                json.loads(f.read_text(encoding="utf-8"))
            except ValueError as exc:
                raise RuntimeError(f"staged {f.relative_to(staging)} is not valid JSON: {exc}") from None
        if f.stat().st_size == 0:
            raise RuntimeError(f"staged {f.relative_to(staging)} is empty")
    if declared_results and not (staging / "results" / f"{stem}.json").exists():
        raise RuntimeError(f"{stem} ran but wrote no results/{stem}.json")


def _device(path: Path) -> int:
    return os.stat(path).st_dev


def _beside(dst: Path, tag: str) -> Path:
    """A fresh hidden name in ``dst``'s own folder (so on its filesystem), for a file staged or set aside there."""
    fd, name = tempfile.mkstemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=f".qcar-{tag}")
    os.close(fd)
    return Path(name)


def publish(moves: list, backup: Path, remove=()) -> None:
    """Move each ``(src, dst)`` into place, all or nothing; ``remove`` lists old files to take away.

    The file each move replaces (and each file in ``remove``) is first moved to
    ``backup``; if any step fails, the moved files are taken out and every backup is
    put back, and the error is raised again.

    Every rename stays on one filesystem (a rename across two fails with EXDEV): a file whose
    destination is on another filesystem than the staging folder (an output folder on a RAM disk,
    ``figures/`` a link to another disk) is first copied beside its destination, under a hidden
    name, and renamed there; a file it replaces is set aside beside it too. Those hidden files are
    removed at the end, whatever happens.

    Parameters
    ----------
    moves : list of (path, path)
        Staged file and where it goes.
    backup : pathlib.Path
        Folder (in the staging folder) for the files replaced, when on the staging folder's filesystem.
    remove : iterable of path
        Old files to take away (set aside, put back if anything fails).
    """
    backup.mkdir(parents=True, exist_ok=True)
    here = _device(backup)
    done = []  # (dst, saved-or-None, placed)
    beside = []  # hidden files made beside a destination: removed at the end

    def set_aside(dst: Path, key: str) -> Path:
        if _device(dst.parent) == here:
            return backup / key
        saved = _beside(dst, "aside")
        beside.append(saved)
        return saved

    try:
        for k, dst in enumerate(remove):
            dst = Path(dst)
            if dst.exists():
                saved = set_aside(dst, f"r{k}")
                os.replace(dst, saved)
                done.append((dst, saved, False))
        for k, (src, dst) in enumerate(moves):
            dst = Path(dst)
            dst.parent.mkdir(parents=True, exist_ok=True)
            if _device(dst.parent) != _device(src):  # stage on the destination's filesystem
                staged = _beside(dst, "stage")
                beside.append(staged)
                shutil.copyfile(src, staged)
                os.chmod(staged, os.stat(src).st_mode & 0o7777)
                src = staged
            saved = None
            if dst.exists():
                saved = set_aside(dst, f"m{k}")
                os.replace(dst, saved)
            done.append((dst, saved, True))
            os.replace(src, dst)
    except BaseException:
        for dst, saved, placed in reversed(done):
            with contextlib.suppress(OSError):
                if placed and dst.exists():
                    os.unlink(dst)
                if saved is not None:
                    os.replace(saved, dst)
        raise
    finally:
        for f in beside:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(f)


@contextlib.contextmanager
def _signals_held():
    sigs = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_orphan_staging(out: Path) -> list:
    """Remove ``.staging-*`` folders of ``out`` whose owning process is gone; returns their names."""
    gone = []
    for d in sorted(out.glob(STAGING_PREFIX + "*")):
        try:
            pid = int((d / OWNER_FILE).read_text())
        except (OSError, ValueError):
            pid = None
        if pid is None or not _pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            gone.append(d.name)
    return gone


def _fail(name: str, what: str, staging: Path, executed: Path | None, failed_copy: Path) -> None:
    note = ""
    if executed is not None and executed.exists():
        failed_copy.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):
            shutil.copyfile(executed, failed_copy)
            note = f"\n  partly executed copy: {failed_copy}"
    shutil.rmtree(staging, ignore_errors=True)
    print(f"FAILED {name}: {what}{note}\n  nothing published: the figures, results and manifest of the last "
          "good run are kept", file=sys.stderr, flush=True)


def run(src: Path, out_nb: Path, kernel: str, params: dict, manifest: Path | None = None) -> int:
    import papermill as pm

    from .notebook_params import REGISTRY
    from ..publish.provenance import code_version, file_hash

    code = code_version(src)  # before the run: a change during it makes the next verify rerun it
    target = output_dir()
    target.mkdir(parents=True, exist_ok=True)
    manifest = manifest or manifest_path(src.stem, target)
    staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{src.stem}-", dir=target))
    (staging / OWNER_FILE).write_text(str(os.getpid()))
    executed = staging / ".executed" / out_nb.name
    executed.parent.mkdir()
    failed_copy = target / "build" / "failed" / out_nb.name
    old_env = os.environ.get("QCAR_OUTPUT_DIR")
    old_log = os.environ.get(FIGURE_TIMINGS_ENV)
    os.environ["QCAR_OUTPUT_DIR"] = str(staging)  # the kernel inherits it
    os.environ[FIGURE_TIMINGS_ENV] = str(_figure_log(staging))  # and where to log its figures' saving times
    old_term = signal.signal(signal.SIGTERM, _raise_interrupted)
    old_hup = signal.signal(signal.SIGHUP, _raise_interrupted)
    print(f"running {src.name} ...", flush=True)
    t0 = time.perf_counter()
    try:
        try:
            for attempt in (1, 2):
                try:
                    pm.execute_notebook(str(src), str(executed), kernel_name=kernel, cwd=str(src.parent),
                                        parameters=params, progress_bar=False,
                                        extra_arguments=kernel_arguments(kernel), engine_name=engine())
                    break
                except KernelStartFailed as exc:
                    if attempt == 2:
                        raise
                    # the TCP port race of papermill issue #511: no cell ran, so a second start is safe
                    print(f"kernel of {src.name} did not start ({str(exc)[:300]}); no cell ran: starting it "
                          "again, once", file=sys.stderr, flush=True)
                    with contextlib.suppress(FileNotFoundError):
                        executed.unlink()
        except KernelStartFailed as exc:
            _fail(src.name, f"the kernel did not start, twice (no cell ran): {str(exc)[:300]}", staging, None,
                  failed_copy)
            return 1
        except pm.PapermillExecutionError as exc:
            _fail(src.name, f"cell {exc.cell_index} (execution count {exc.exec_count}) raised {exc.ename}: "
                  f"{exc.evalue}", staging, executed, failed_copy)
            return 1
        except KeyboardInterrupt:
            _fail(src.name, "interrupted (SIGINT)", staging, executed, failed_copy)
            return 130
        except Interrupted as exc:
            _fail(src.name, f"interrupted (signal {signal.Signals(exc.signum).name})", staging, executed,
                  failed_copy)
            return 128 + exc.signum
        except Exception as exc:  # DeadKernelError, a kernel that will not start, ...
            _fail(src.name, f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}"
                  " (the kernel died or could not run)", staging, executed, failed_copy)
            return 1
        finally:
            for name, value in (("QCAR_OUTPUT_DIR", old_env), (FIGURE_TIMINGS_ENV, old_log)):
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
        try:
            _check_staged(staging, src.stem, src.stem in REGISTRY)
        except RuntimeError as exc:
            _fail(src.name, str(exc), staging, executed, failed_copy)
            return 1
        files = _staged_files(staging)
        rel = [f.relative_to(staging) for f in files]
        entry = {
            "notebook": src.stem,
            "source": _rel(src),
            "executed": _rel(out_nb),
            "status": "ok",
            "kernel": kernel,
            "parameters": params,
            "outputs": {str(r): file_hash(f) for r, f in zip(rel, files)},
            "executed_sha256": file_hash(executed),
            "code_version": code,
            "provenance": _provenance(staging, src.stem),
            "timings_s": {"wall": round(time.perf_counter() - t0, 3), **_timings(staging, src.stem)},
        }
        old = _read_manifest(manifest)
        stale = [target / r for r in (old or {}).get("outputs", {}) if Path(r) not in set(rel)]
        tmp_manifest = staging / ".executed" / "manifest.json"
        tmp_manifest.write_text(json.dumps(entry, indent=2, sort_keys=True) + "\n")
        moves = [(f, target / r) for f, r in zip(files, rel)] + [(executed, out_nb), (tmp_manifest, manifest)]
        with _signals_held():
            try:
                # the old manifest is set aside first (a crash between moves leaves none: a rerun);
                # a failed move puts it back with every replaced file
                publish(moves, staging / ".backup", remove=[manifest] + stale)
            except OSError as exc:
                _fail(src.name, f"publishing failed, every moved file put back: {exc}", staging, None, failed_copy)
                return 1
    except KeyboardInterrupt:
        _fail(src.name, "interrupted (SIGINT)", staging, None, failed_copy)
        return 130
    except Interrupted as exc:
        _fail(src.name, f"interrupted (signal {signal.Signals(exc.signum).name})", staging, None, failed_copy)
        return 128 + exc.signum
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGHUP, old_hup)
        shutil.rmtree(staging, ignore_errors=True)
    with contextlib.suppress(OSError):
        failed_copy.unlink()
    print(f"done    {src.name} in {time.perf_counter() - t0:.1f} s ({len(files)} files published, "
          f"manifest {_rel(manifest)})", flush=True)
    return 0


def _rel(p: Path) -> str:
    p = Path(p).resolve()
    with contextlib.suppress(ValueError):
        return str(p.relative_to(output_dir()))
    return str(p)


def _provenance(staging: Path, stem: str):
    res = staging / "results" / f"{stem}.json"
    if res.exists():
        return json.loads(res.read_text()).get("provenance")
    return None


def _figure_log(staging: Path) -> Path:
    """Where a notebook's kernel logs its figures' saving times (``build/``: never published)."""
    return staging / "build" / "timings" / "figure_saves.tsv"


def _timings(staging: Path, stem: str) -> dict:
    """The notebook's own timings (``outputs.write_results``' ``timings_s``) and its figures' saving time.

    ``saving_figures_s`` sums what :func:`qcar_lib.publish.outputs.save_figure` logged, one line a file
    (drawing, encoding and writing it); ``figure_files_saved`` counts those lines.
    """
    f = staging / "build" / "timings" / f"{stem}.json"
    out = json.loads(f.read_text()) if f.exists() else {}
    log = _figure_log(staging)
    lines = log.read_text(encoding="utf-8").splitlines() if log.exists() else []
    out["saving_figures_s"] = round(sum(float(line.split("\t")[1]) for line in lines), 3)
    out["figure_files_saved"] = len(lines)
    return out


def _read_manifest(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


# ---------------------------------------------------------------- verify and summary


def parse_reading(pairs) -> dict:
    """``--reading NAME=VALUE`` pairs as {name: value}; ParameterError unless each name is an option.

    Parameters
    ----------
    pairs : iterable of str
        ``NAME=VALUE`` strings, NAME an option of :data:`qcar_lib.model.options.OPTIONS`.

    Returns
    -------
    dict
        Option name -> its value as given (a string: each notebook parses it by its own rules).

    Examples
    --------
    >>> parse_reading(["k_sign=lqr"])
    {'k_sign': 'lqr'}
    """
    from ..model.options import OPTIONS
    from .notebook_params import ParameterError

    reading = {}
    for pair in pairs:
        name, sep, value = str(pair).partition("=")
        if not sep or name.strip() not in OPTIONS:
            raise ParameterError(f"--reading {_shown(pair)}: expected NAME=VALUE with NAME one of the options "
                                 f"{sorted(OPTIONS)} (qcar_lib.model.options)")
        name, value = name.strip(), value.strip()
        choices = OPTIONS[name][0]
        try:  # the value too: a notebook without the option ran as it is, and k_sign=bogus went unseen
            ok = value in choices if choices is not None else math.isfinite(float(value)) and float(value) > 0
        except ValueError:
            ok = False
        if not ok:
            raise ParameterError(f"--reading {_shown(pair)}: expected {name} = "
                                 + (f"one of {list(choices)}" if choices is not None else "a finite number > 0")
                                 + " (qcar_lib.model.options)")
        if name in reading and reading[name] != value:
            raise ParameterError(f"--reading gives {name} twice ({_shown(reading[name])} and {_shown(value)}); give it once")
        reading[name] = value
    return reading


def reading_parameters(nb: Path, reading: dict) -> list:
    """The ``-p`` pairs a reading gives notebook ``nb``: its options that the notebook has as parameters.

    A notebook without an option (01_model has no ``k_sign``) does not depend on it: it runs as it
    is, and its results agree with any value of that option (:func:`qcar_lib.publish.provenance.same_reading`).
    """
    if not reading:
        return []
    import papermill as pm

    declared = set(pm.inspect_notebook(str(nb)))
    return [(k, v) for k, v in reading.items() if k in declared]


def _expected_non_default(nb: Path, reading: dict) -> dict:
    """The ``non_default`` block a run of ``nb`` under ``reading`` records (JSON values)."""
    from ..publish.outputs import to_jsonable
    from .notebook_params import REGISTRY, defaults

    pairs = reading_parameters(nb, reading)
    if not pairs or nb.stem not in REGISTRY:
        return {}
    values = check_cli_parameters(nb, pairs)
    base = defaults(nb.stem)
    nd = {k: v for k, v in values.items() if k != "quick" and k in base and v != base[k]}
    return json.loads(json.dumps(to_jsonable(nd)))


def problems(nb: Path, out: Path | None = None, want_default: bool = True, reading: dict | None = None) -> list:
    """Why notebook ``nb``'s published state cannot be trusted (empty list: built and intact).

    Parameters
    ----------
    nb : pathlib.Path
        The source notebook.
    out : pathlib.Path, optional
        The output folder (default :func:`qcar_lib.publish.outputs.output_dir`).
    want_default : bool
        A run under other parameters or quick mode is a problem (``make figures``' own outputs).
    reading : dict, optional
        The reading the run must have been made under (``--reading``), instead of the default:
        its options that ``nb`` has are its only non-default parameters.

    Returns
    -------
    list of str
        One line per problem.
    """
    from .notebook_params import REGISTRY
    from ..publish.provenance import file_hash, is_default, library_hash

    out = out or output_dir()
    m = _read_manifest(manifest_path(nb.stem, out))
    if m is None:
        return ["no manifest (never built, failed, or the manifest is unreadable)"]
    why = []
    if m.get("status") != "ok":
        why.append(f"status {m.get('status')!r}")
    prov = m.get("provenance") or {}
    cv = m.get("code_version") or {}
    if reading and want_default and nb.stem in REGISTRY:
        want = _expected_non_default(nb, reading)
        if (prov.get("non_default") or {}) != want or prov.get("quick") or not prov.get("recorded", True):
            why.append(f"not made under the reading asked for: non-default parameters {prov.get('non_default')} "
                       f"(asked: {want}) quick={prov.get('quick')}")
    elif want_default and nb.stem in REGISTRY and not is_default(prov):
        why.append("made under a non-default reading, non-default parameters or quick mode: "
                   f"{ {k: v for k, v in (prov.get('non_default') or {}).items()} } quick={prov.get('quick')}")
    if cv.get("qcar_lib_sha256") != library_hash():
        why.append("qcar_lib changed since")
    if nb.exists() and cv.get("notebook_sha256") != file_hash(nb):
        why.append("the notebook changed since")
    for rel, sha in (m.get("outputs") or {}).items():
        f = out / rel
        if not f.exists():
            why.append(f"{rel} missing")
        elif file_hash(f) != sha:
            why.append(f"{rel} changed (not the file this run published)")
    ex = out / m.get("executed", "")
    if not m.get("executed") or not ex.exists():
        why.append(f"executed notebook {m.get('executed')} missing")
    elif file_hash(ex) != m.get("executed_sha256"):
        why.append(f"executed notebook {m.get('executed')} changed")
    return why


#: files in results/ that are no notebook's: ``make bench`` writes this one (benchmarks/bench_simulate.py)
NOT_NOTEBOOK_OUTPUTS = {"results/benchmark.json": "make bench"}
#: the folders whose every file must be listed by a manifest
PUBLISHED_FOLDERS = ("figures", "results")


def listed_outputs(out: Path | None = None) -> dict:
    """Every file a manifest of ``out`` lists: {relative path: (notebook, sha256)}.

    Examples
    --------
    >>> import tempfile
    >>> listed_outputs(Path(tempfile.mkdtemp()))
    {}
    """
    out = out or output_dir()
    listed = {}
    for mp in sorted((out / "build" / "manifest").glob("*.json")):
        m = _read_manifest(mp) or {}
        for rel, sha in (m.get("outputs") or {}).items():
            listed[rel] = (m.get("notebook", mp.stem), sha)
    return listed


def foreign_files(out: Path | None = None) -> list:
    """Files in ``figures/`` and ``results/`` of ``out`` that no manifest lists (no run published them).

    Parameters
    ----------
    out : pathlib.Path, optional
        The output folder (default :func:`qcar_lib.publish.outputs.output_dir`).

    Returns
    -------
    list of str
        Their paths relative to ``out``, sorted; a file a manifest lists is not in it, even if its
        bytes changed (:func:`problems` reports those). ``results/benchmark.json`` is make bench's.
    """
    out = out or output_dir()
    listed = listed_outputs(out)
    found = []
    for folder in PUBLISHED_FOLDERS:
        for f in sorted((out / folder).rglob("*")) if (out / folder).is_dir() else []:
            rel = f.relative_to(out).as_posix()
            if f.is_file() and rel not in listed and rel not in NOT_NOTEBOOK_OUTPUTS:
                found.append(rel)
    return found


def _say_foreign(out: Path, stream) -> list:
    found = foreign_files(out)
    if found:
        shown = ", ".join(found[:5]) + (f" and {len(found) - 5} more" if len(found) > 5 else "")
        print(f"foreign: {len(found)} file(s) in figures/ or results/ that no manifest lists (no run of "
              f"qcar_lib.pipeline.run_notebooks published them; the site does not show them): {shown}", file=stream)
    return found


def verify(notebooks, out: Path | None = None, reading: dict | None = None) -> int:
    """Delete the manifest of each notebook that is not built and intact; returns how many were.

    Files in ``figures/`` and ``results/`` that no manifest lists are reported (not deleted:
    they may be someone's own), as :func:`foreign_files` finds them.
    """
    out = out or output_dir()
    for name in clean_orphan_staging(out):
        print(f"removed {name} (left by a run that is gone)")
    _say_foreign(out, sys.stdout)
    stale = 0
    for nb in map(Path, notebooks):
        why = problems(nb, out, reading=reading)
        if why:
            stale += 1
            mp = manifest_path(nb.stem, out)
            if mp.exists():
                mp.unlink()
                print(f"rerun   {nb.name}: " + "; ".join(why[:4]) + (f"; and {len(why) - 4} more" if len(why) > 4 else ""))
    return stale


def summary(notebooks, out: Path | None = None, reading: dict | None = None) -> int:
    out = out or output_dir()
    ok, counts = [], {"png": 0, "svg": 0, "json": 0, "md": 0}
    bad = []
    for nb in map(Path, notebooks):
        why = problems(nb, out, reading=reading)
        if why:
            bad.append(f"{nb.stem} ({why[0]})")
            continue
        ok.append(nb.stem)
        for rel in _read_manifest(manifest_path(nb.stem, out))["outputs"]:
            ext = rel.rsplit(".", 1)[-1]
            counts[ext] = counts.get(ext, 0) + 1
    n = len(list(notebooks))
    print(f"figures: {len(ok)} of {n} notebooks built and verified (manifests in build/manifest/); "
          f"{counts['png']} PNG and {counts['svg']} SVG in figures/, {counts['json'] + counts['md']} files in results/, "
          "each matching its manifest hash" + (f"; under {reading_label(reading)}" if reading else ""))
    _say_foreign(out, sys.stderr)
    if bad:
        print("NOT BUILT: " + "; ".join(bad), file=sys.stderr)
        return 1
    return 0


def reading_label(reading: dict) -> str:
    return "the reading " + ", ".join(f"{k}={v}" for k, v in reading.items())


def _lock_and_run(lockfile: Path, cmd: list) -> int:
    """Run ``cmd`` holding an exclusive lock on ``lockfile``; pass SIGINT/SIGTERM/SIGHUP on to all of it.

    ``cmd`` runs in its own process group, and a signal to this process goes to the whole
    group (make, its shells, every notebook runner), so ``kill <make>`` stops the notebooks
    as Ctrl-C does, and each cleans up after itself.
    """
    import fcntl
    import subprocess

    lockfile.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lockfile, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        print(f"waiting: another `make figures` holds {lockfile} ...", flush=True)
        fcntl.flock(fd, fcntl.LOCK_EX)
    proc = subprocess.Popen(cmd, process_group=0)

    def forward(signum, frame):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signum)

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, forward)
    rc = proc.wait()
    os.close(fd)
    return rc if rc >= 0 else 128 - rc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input", nargs="?")
    ap.add_argument("output", nargs="?")
    ap.add_argument("--kernel", default="python3")
    ap.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    ap.add_argument("--manifest", default=None)
    ap.add_argument("--verify", nargs="+", metavar="NB")
    ap.add_argument("--summary", nargs="+", metavar="NB")
    ap.add_argument("--reading", action="append", default=[], metavar="NAME=VALUE",
                    help="an option of qcar_lib.model.options for every notebook that has it (a side run: docs/side_runs.md)")
    ap.add_argument("--lock", nargs=argparse.REMAINDER, metavar=("FILE", "CMD"))
    raw, lock_tail = list(sys.argv[1:] if argv is None else argv), []
    if "--lock" in raw and "--" in raw[raw.index("--lock"):]:  # the documented `--lock FILE -- CMD...`
        cut = raw.index("--", raw.index("--lock"))
        raw, lock_tail = raw[:cut], raw[cut + 1:]
    pairs, rest, i = [], [], 0
    while i < len(raw):  # `-p NAME VALUE` read by position: argparse took the value -1e5 for an option
        if raw[i] == "-p" and i + 2 < len(raw):
            pairs.append([raw[i + 1], raw[i + 2]])
            i += 3
            continue
        rest.append(raw[i])
        i += 1
    args = ap.parse_args(rest)
    args.p = pairs + args.p
    skip_unused_format_checkers()
    from ..publish.outputs import OutputDirError, writable_output_dir

    try:
        writable_output_dir()  # every mode writes there (the lock, the manifests, the outputs)
    except OutputDirError as exc:
        print(f"FAILED: refused before running: {exc}", file=sys.stderr)
        return 2
    if args.lock:
        lockfile, cmd = Path(args.lock[0]), [c for c in args.lock[1:] if c != "--"]
        if not cmd:
            cmd = lock_tail
        if not cmd:
            ap.error(f"--lock {str(lockfile)!r:.300}: expected a command after the lock file, e.g. --lock FILE -- make figures-locked")
        try:
            return _lock_and_run(lockfile, cmd)
        except OSError as exc:
            print(f"FAILED: --lock {str(lockfile)!r:.300} {' '.join(cmd)!r:.300}: {exc.strerror or exc} "
                  f"({str(exc.filename or lockfile)!r:.300}); expected a writable lock file and a command that exists",
                  file=sys.stderr)
            return 2
    from .notebook_params import ParameterError

    try:
        reading = parse_reading(args.reading)
        check_side_run_folder(reading)
    except ParameterError as exc:
        print(f"FAILED: refused before running:\n{exc}", file=sys.stderr)
        return 2
    for flag, given in (("--verify", args.verify), ("--summary", args.summary)):
        try:  # a missing notebook or a folder was checked as nothing, silently, exit 0
            for arg in given or ():
                check_notebook_argument(arg)
        except ParameterError as exc:
            print(f"FAILED {flag}: refused before checking anything: {exc}", file=sys.stderr)
            return 2
    if args.verify:
        verify(args.verify, reading=reading)
        return 0
    if args.summary:
        return summary(args.summary, reading=reading)
    if not args.input:
        ap.error("the notebook to run is required")

    try:
        src = check_notebook_argument(args.input)
        out_nb = check_inside_output("output", args.output, default=output_dir() / "build" / "notebooks" / src.name,
                                     suffix=".ipynb")
        check_not_source(out_nb, src)
        manifest = check_inside_output("--manifest", args.manifest, default=manifest_path(src.stem), suffix=".json")
        check_manifest_not_output(manifest, out_nb, src)
        given = reading_parameters(src, reading)
        for k in sorted(set(reading) - {k for k, _ in given}):
            print(f"note: {src.name} has no option {k}: it runs as it is (its results do not depend on it)", flush=True)
        clash = sorted({k for k, _ in given} & {k for k, _ in args.p})
        if clash:
            raise ParameterError(f"{clash} given both by --reading and by -p; give each once")
        params = check_cli_parameters(src, given + [tuple(p) for p in args.p])
    except ParameterError as exc:
        print(f"FAILED {Path(args.input).name}: refused before running:\n{exc}", file=sys.stderr)
        return 2
    return run(src, out_nb, args.kernel, params, manifest)


if __name__ == "__main__":
    sys.exit(main())
