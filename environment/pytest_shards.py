"""Run one pytest session as N pytest processes that share the work (``make check``, ``make test``).

As a script (what the Makefile runs)::

    python environment/pytest_shards.py --processes 2 -- tests --doctest-modules qcar_lib -q

starts N pytest processes on the same arguments, each with this module as a plugin
(``-p pytest_shards``). Every process collects every test; before a test runs, its process claims the
test's *group* with ``os.open(O_CREAT | O_EXCL)`` in a folder the processes share: the first process
to reach a group runs all of it, the others pass over it without a report. So each test runs exactly
once, the processes balance themselves (a process busy with a long group leaves the next ones to the
other), and no new dependency is needed (pytest-xdist's ``loadgroup`` did not group under pytest 9.2:
docs/performance.md).

A group is a test file, except that the notebooks nbmake executes and every file that reads their
executed copies (``executed_notebooks``, this process's runs) are one group (:data:`SHARED_GROUPS`),
which comes first. The expensive session fixtures of Chapter 5 are built once per run whichever
process asks first, and loaded by the other from a shared folder (:func:`shared_value`, used by
tests/conftest.py); the files that use them come next, so that the longest work starts first.

The first process prints to the terminal as it runs; the others' output is printed, whole, when they
end, then one line per process and a merged closing line (``N passed, ... in S s``); the exit status
is the first non-zero status of a process (pytest's codes), so make reports a failure of any of them.
Each process has its own ``--basetemp`` in a fresh temporary folder (removed when every process
passed, kept and named otherwise).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

#: environment variables a process of a sharded run is given: its number ("i/N") and the claims folder
SHARD_ENV, CLAIMS_ENV = "QCAR_SHARD", "QCAR_SHARD_CLAIMS"

#: group name -> fixtures: a file whose tests use one of them is in that group (the first that matches);
#: the notebooks nbmake executes are in "notebooks" too (``executed_notebooks`` hands out this process's runs)
SHARED_GROUPS = (("notebooks", frozenset({"executed_notebooks"})),)
#: files using these session fixtures run first (each file its own group): the fixtures are the longest
#: single pieces of work, built once per run through :func:`shared_value` (tests/conftest.py)
EARLY_FIXTURES = frozenset({"chapter5_literal", "chapter5_grid", "chapter5_robustness", "chapter5_rho_map",
                            "chapter5_parts"})
#: where the processes of one run keep the session fixtures they share (:func:`shared_value`)
SHARED_ENV = "QCAR_SHARD_SHARED"


def shared_value(name: str, build, poll: float = 0.1, wait_limit: float = 3600.0):
    """``build()``, computed once per sharded run: the first process to ask builds it, the others load it.

    The first process to ask creates ``<name>.lock`` (``O_CREAT | O_EXCL``, holding its pid) in the
    folder of :data:`SHARED_ENV`, builds the value and writes ``<name>.pickle`` (whole, then renamed);
    another process asking meanwhile waits for it and unpickles it (an exact copy: floats, strings,
    lists and dicts round-trip to the bit). If the builder raises (``<name>.failed``) or dies, the
    waiting process builds the value itself (and raises its own error). Outside a sharded run, or for
    a name without a folder, it is ``build()``.

    Parameters
    ----------
    name : str
        The value's name (a file name in the shared folder).
    build : callable
        No arguments; returns a picklable value.
    poll : float
        Seconds between two looks while waiting.
    wait_limit : float
        Seconds to wait for a live builder before giving up (``TimeoutError`` naming the lock).

    Returns
    -------
    object
        The value.
    """
    import pickle

    folder = os.environ.get(SHARED_ENV, "")
    if not folder:
        return build()
    folder = Path(folder)
    done, failed, lock = (folder / f"{name}{ext}" for ext in (".pickle", ".failed", ".lock"))
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        give_up = time.monotonic() + wait_limit
        while not (done.exists() or failed.exists()):
            try:
                pid = int(lock.read_text() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid and not _alive(pid):
                return build()
            if time.monotonic() > give_up:
                raise TimeoutError(f"shared_value: {name!r}: waited {wait_limit:g} s for process {pid} to build it "
                                   f"({lock}); expected {done.name} or {failed.name} to appear")
            time.sleep(poll)
        return pickle.loads(done.read_bytes()) if done.exists() else build()
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    try:
        value = build()
    except BaseException:
        failed.touch()
        raise
    part = folder / f"{name}.pickle.part"
    part.write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
    os.replace(part, done)
    return value


def _alive(pid: int) -> bool:
    from qcar_lib.pipeline.run_notebooks import _pid_alive  # the notebook runner's own check of a lock's owner

    return _pid_alive(pid)


# ------------------------------------------------------------------ the plugin (in each pytest process)

def _group_of_files(items) -> dict:
    """path -> group name: a shared group of :data:`SHARED_GROUPS`, else the file's own path."""
    fixtures_of: dict = {}
    for item in items:
        fixtures_of.setdefault(item.path, set()).update(getattr(item, "fixturenames", ()))
    groups = {}
    for path, names in fixtures_of.items():
        groups[path] = str(path)
        if path.suffix == ".ipynb":
            groups[path] = "notebooks"
            continue
        for group, fixtures in SHARED_GROUPS:
            if fixtures & names:
                groups[path] = group
                break
    return groups


def pytest_configure(config):
    config._qcar_shard = os.environ.get(SHARD_ENV, "")
    config._qcar_claims = os.environ.get(CLAIMS_ENV, "")
    config._qcar_groups = {}


def _sharded(config) -> bool:
    return bool(getattr(config, "_qcar_shard", "") and getattr(config, "_qcar_claims", ""))


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """Under a sharded run: the shared groups first, then the files using :data:`EARLY_FIXTURES`, then the rest,
    each in its order."""
    if not _sharded(config):
        return
    groups = _group_of_files(items)
    config._qcar_groups = groups
    early = {it.path for it in items if EARLY_FIXTURES & set(getattr(it, "fixturenames", ()))}
    first_seen = {}
    for item in items:
        first_seen.setdefault(groups[item.path], len(first_seen))

    def rank(it):
        shared = groups[it.path] in {name for name, _ in SHARED_GROUPS}
        return 0 if shared else 1 if it.path in early else 2

    items.sort(key=lambda it: (rank(it), first_seen[groups[it.path]]))


def _claim(config, group: str) -> bool:
    """True when this process owns ``group`` (it claimed it now or before), False when another does."""
    owned = config.__dict__.setdefault("_qcar_owned", {})
    if group not in owned:
        name = hashlib.sha1(group.encode()).hexdigest()
        try:
            os.close(os.open(os.path.join(config._qcar_claims, name), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            owned[group] = True
        except FileExistsError:
            owned[group] = False
    return owned[group]


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    """Pass over a test whose group another process claimed: no report, its fixtures torn down as pytest would."""
    config = item.config
    if not _sharded(config):
        return None
    group = config._qcar_groups.get(item.path, str(item.path))
    if _claim(config, group):
        return None
    # what runtestprotocol does after a test: tear down what the next test does not share
    item.session._setupstate.teardown_exact(nextitem)
    return True


# ------------------------------------------------------------------ the launcher (what make runs)

_COUNTS = re.compile(r"(\d+) (passed|failed|errors?|skipped|deselected|xfailed|xpassed|warnings?)")


def merged_summary(lines_of: list, wall: float) -> str:
    """One closing line from each process's: counts summed (``deselected``: every process deselects the same)."""
    total: dict = {}
    for lines in lines_of:
        closing = next((ln for ln in reversed(lines) if re.search(r"\d+ (passed|failed|errors?)\b", ln)), "")
        for n, word in _COUNTS.findall(closing):
            word = {"error": "errors", "warning": "warnings"}.get(word, word)
            total[word] = max(total.get(word, 0), int(n)) if word == "deselected" else total.get(word, 0) + int(n)
    order = ("failed", "passed", "skipped", "deselected", "xfailed", "xpassed", "warnings", "errors")
    parts = [f"{total[w]} {w}" for w in order if total.get(w)]
    return f"{', '.join(parts) or 'no tests ran'} in {wall:.2f}s ({len(lines_of)} pytest processes)"


def auto_processes(cores: int | None = None, load: float | None = None) -> tuple[int, str]:
    """How many pytest processes: one per core that the 1-minute load average leaves free (at least one).

    A second process pays its own start, collection and in-process fixtures (about 20 s of CPU for
    ``make check``); it shortens the run only when a core is free for it. Measured here
    (docs/performance.md): with other users' work on both cores, two processes took longer than one.

    Parameters
    ----------
    cores : int, optional
        CPU cores (default: ``os.cpu_count()``).
    load : float, optional
        The 1-minute load average (default: ``os.getloadavg()[0]``).

    Returns
    -------
    n : int
        ``max(1, min(cores, round(cores - load)))``.
    why : str
        The cores and the load, for the run's first line.
    """
    cores = cores if cores is not None else (os.cpu_count() or 1)
    load = load if load is not None else os.getloadavg()[0]
    n = max(1, min(cores, round(cores - load)))
    return n, f"auto: {cores} cores, load average {load:.2f}"


def _tee(stream, log) -> None:
    for line in stream:
        sys.stdout.write(line)
        sys.stdout.flush()
        log.write(line)
    log.flush()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", default="auto",
                        help="pytest processes: a whole number >= 1, or 'auto' (default: auto_processes())")
    parser.add_argument("pytest_args", nargs=argparse.REMAINDER, help="-- then pytest's arguments")
    args = parser.parse_args(argv)
    if args.processes == "auto":
        n, why = auto_processes()
    elif args.processes.isdigit() and int(args.processes) >= 1:
        n, why = int(args.processes), "asked for"
    else:
        parser.error(f"--processes = {args.processes[:100]!r}: expected a whole number >= 1 or 'auto'")
    pytest_args = args.pytest_args[1:] if args.pytest_args[:1] == ["--"] else args.pytest_args
    sys.stdout.write(f"pytest_shards: {n} pytest process{'es' if n > 1 else ''} ({why})\n")
    sys.stdout.flush()
    work = Path(tempfile.mkdtemp(prefix="qcar-shards-"))
    claims, shared = work / "claims", work / "shared"
    claims.mkdir()
    shared.mkdir()
    here = str(Path(__file__).resolve().parent)
    procs, logs, shown = [], [], []
    start = time.perf_counter()
    try:
        for i in range(n):
            env = {**os.environ, SHARD_ENV: f"{i}/{n}", CLAIMS_ENV: str(claims), SHARED_ENV: str(shared),
                   "PYTHONPATH": os.pathsep.join([here, *filter(None, [os.environ.get("PYTHONPATH")])])}
            cmd = [sys.executable, "-m", "pytest", "-p", "pytest_shards", f"--basetemp={work / f'tmp{i}'}",
                   *pytest_args]
            log = open(work / f"process{i}.log", "w+")
            logs.append(log)
            if i == 0:  # shown as it runs, and kept for the merged closing line
                proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                shown.append(threading.Thread(target=_tee, args=(proc.stdout, log), daemon=True))
                shown[-1].start()
            else:
                proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
            procs.append(proc)
        codes = [p.wait() for p in procs]
        for t in shown:
            t.join()
    except KeyboardInterrupt:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            p.wait()
        raise
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
    wall = time.perf_counter() - start
    texts = []
    for i, log in enumerate(logs):
        log.seek(0)
        texts.append(log.read())
        log.close()
        if i:
            sys.stdout.write(f"\n---------- pytest process {i + 1} of {n} (its output) ----------\n{texts[-1]}")
    sys.stdout.write("\n")
    for i, code in enumerate(codes):
        sys.stdout.write(f"pytest process {i + 1} of {n}: exit status {code}"
                         f"{'' if code == 0 else ' (FAILED: see its output above)'}\n")
    sys.stdout.write(merged_summary([t.splitlines() for t in texts], wall) + "\n")
    status = next((c for c in codes if c != 0), 0)
    if status == 0:
        shutil.rmtree(work, ignore_errors=True)
    else:
        sys.stdout.write(f"pytest_shards: a process failed; its temporary folders are kept in {work}\n")
    sys.stdout.flush()
    return status


if __name__ == "__main__":
    sys.exit(main())
