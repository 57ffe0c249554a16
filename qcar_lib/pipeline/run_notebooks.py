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
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from ..publish.outputs import FIGURE_TIMINGS_ENV, output_dir
from .run_engine import engine, kernel_arguments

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


def publish(moves: list, backup: Path, remove=()) -> None:
    """Move each ``(src, dst)`` into place, all or nothing; ``remove`` lists old files to take away.

    The file each move replaces (and each file in ``remove``) is first moved to
    ``backup``; if any step fails, the moved files are taken out and every backup is
    put back, and the error is raised again.
    """
    backup.mkdir(parents=True, exist_ok=True)
    done = []  # (dst, saved-or-None)
    try:
        for k, dst in enumerate(remove):
            dst = Path(dst)
            if dst.exists():
                saved = backup / f"r{k}"
                os.replace(dst, saved)
                done.append((dst, saved, False))
        for k, (src, dst) in enumerate(moves):
            dst = Path(dst)
            dst.parent.mkdir(parents=True, exist_ok=True)
            saved = None
            if dst.exists():
                saved = backup / f"m{k}"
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
            pm.execute_notebook(str(src), str(executed), kernel_name=kernel, cwd=str(src.parent),
                                parameters=params, progress_bar=False, extra_arguments=kernel_arguments(kernel),
                                engine_name=engine())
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


def problems(nb: Path, out: Path | None = None, want_default: bool = True) -> list:
    """Why notebook ``nb``'s published state cannot be trusted (empty list: built and intact)."""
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
    if want_default and nb.stem in REGISTRY and not is_default(prov):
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


def verify(notebooks, out: Path | None = None) -> int:
    """Delete the manifest of each notebook that is not built and intact; returns how many were."""
    out = out or output_dir()
    for name in clean_orphan_staging(out):
        print(f"removed {name} (left by a run that is gone)")
    stale = 0
    for nb in map(Path, notebooks):
        why = problems(nb, out)
        if why:
            stale += 1
            mp = manifest_path(nb.stem, out)
            if mp.exists():
                mp.unlink()
                print(f"rerun   {nb.name}: " + "; ".join(why[:4]) + (f"; and {len(why) - 4} more" if len(why) > 4 else ""))
    return stale


def summary(notebooks, out: Path | None = None) -> int:
    out = out or output_dir()
    ok, counts = [], {"png": 0, "svg": 0, "json": 0, "md": 0}
    bad = []
    for nb in map(Path, notebooks):
        why = problems(nb, out)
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
          "each matching its manifest hash")
    if bad:
        print("NOT BUILT: " + "; ".join(bad), file=sys.stderr)
        return 1
    return 0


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
    ap.add_argument("--lock", nargs=argparse.REMAINDER, metavar=("FILE", "CMD"))
    args = ap.parse_args(argv)
    skip_unused_format_checkers()
    if args.lock:
        lockfile, cmd = Path(args.lock[0]), [c for c in args.lock[1:] if c != "--"]
        return _lock_and_run(lockfile, cmd)
    if args.verify:
        verify(args.verify)
        return 0
    if args.summary:
        return summary(args.summary)
    if not args.input:
        ap.error("the notebook to run is required")
    from .notebook_params import ParameterError

    src = Path(args.input).resolve()
    out_nb = Path(args.output).resolve() if args.output else output_dir() / "build" / "notebooks" / src.name
    try:
        params = check_cli_parameters(src, args.p)
    except ParameterError as exc:
        print(f"FAILED {src.name}: refused before running:\n{exc}", file=sys.stderr)
        return 2
    return run(src, out_nb, args.kernel, params, Path(args.manifest).resolve() if args.manifest else None)


if __name__ == "__main__":
    sys.exit(main())
