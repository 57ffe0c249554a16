"""The multiverse of readings: every combination of interpretation choices, judged claim by claim.

The thesis leaves many points open; each is an option of
:data:`qcar_lib.model.options.OPTIONS`. A *multiverse analysis* (Steegen, Tuerlinckx,
Gelman and Vanpaemel, 2016, "Increasing transparency through a multiverse
analysis", Perspectives on Psychological Science 11(5)) runs the whole analysis
under every combination of defensible choices and reports the distribution of
outcomes. Here one *reading* is one value for every axis of
:func:`qcar_lib.studies.multiverse.readings.axes`: each
interpretation option with a list of choices, crossed with the numerical choices
nobody can read from the text (:data:`qcar_lib.studies.multiverse.readings.NUMERIC_LEVELS`). A reading is designed
and simulated exactly as Chapter 5 does (:func:`qcar_lib.studies.chapter5.study.compute`,
the Fig 5.1 road, RP1 and RP2 with passive, LQR and PISMC: nine closed loops,
batched per controller, plus PISMC started off the surface for C4), and C1-C10
are judged by the ledger's own rules (:func:`qcar_lib.studies.claims.judge_all`). By
default the runs that need a step refined to the boundary layer -- the rho cases
of Section 5.1.3 (C8) and the switching-function runs at rho = 1e5 (C9), about
twice the cost of the rest of a reading -- are left out, and the ledger judges
C8 and C9 "not testable" (its rule for a missing run); ``all_claims=True``
(``--all-claims``) runs them too. Each row records which.

Each reading is a pure function of its options, so a run gives the same rows
whatever the number of workers or where they ran. Runs go in-process, on a
:class:`distributed.LocalCluster`, or on any existing Dask cluster (give its
scheduler's address)::

    python -m qcar_lib.multiverse --limit 320 --local-workers 2
    python -m qcar_lib.multiverse --scheduler tcp://10.0.0.5:8786 --output runs/all.parquet

(``python -m qcar_lib.multiverse``, the console script ``qcar-multiverse`` and
``python -m qcar_lib.multiverse`` are the same command.) A task that the cluster loses (a
worker killed, a machine gone) is resubmitted up to ``retries`` times; a reading still lost
after that is reported apart (status ``task failed``) and the command exits with status 3.
Every fraction of a verdict is over the readings that were built (designed, stable and
simulated); the values that cannot be built by construction are not sampled at all
(:func:`qcar_lib.studies.multiverse.readings.unbuildable_by_construction`). See docs/multiverse.md.

Order: readings are numbered in the mixed radix of
:func:`qcar_lib.studies.multiverse.readings.axes` and visited in a seeded, stratified
order (:func:`qcar_lib.studies.multiverse.readings.reading_order`): position ``k`` falls in the
``k mod S``-th cell of the strata (``k_sign`` x ``disturbance_estimate``, the two
options that decide the performance claims) and takes the next reading of a
seeded random permutation of that cell, so the first ``N`` readings of the
order are a balanced random sample of those cells and a ``--limit`` run is a
fair sample of the whole.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

from ...model._validate import require_index
from .readings import (FAILED, STATUSES, STRATA, TASK_FAILED, axes, evaluate_chunk, failed_rows, n_readings,
                                   reading_order, unbuildable_by_construction)
from ..claims import CLAIMS, VERDICTS
from ...model.quarter_car import QuarterCarParams

__all__ = ["run", "default_chunk_size", "check_scheduler", "CHUNK_MAX", "summarize", "failure_causes", "influence", "smallest_conditions", "write_parquet", "read_parquet",
           "SchedulerUnreachable", "TasksFailed", "EXIT_TASKS_FAILED"]

#: exit status of the command when readings were lost to the cluster after every retry
EXIT_TASKS_FAILED = 3


class SchedulerUnreachable(ConnectionError):
    """The Dask scheduler given by address could not be reached."""


class TasksFailed(RuntimeError):
    """Readings whose Dask task the cluster lost (a worker died) even after every retry.

    Attributes
    ----------
    rows : list of dict
        Every row of the run, in order; the lost readings have status ``task failed``.
    lost : int
        How many readings were lost.
    """

    def __init__(self, message: str, rows: list, lost: int):
        super().__init__(message)
        self.rows, self.lost = rows, lost


def _chunks(seq, size: int):
    for k in range(0, len(seq), size):
        yield seq[k:k + size]


class _Bar:
    """A one-line progress bar on stderr: done/total readings, the rate (readings/s) and the time left.

    Drawn only when ``enabled`` and the stream is a terminal (a log file or a pipe gets no
    carriage-return lines), at most every ``every`` seconds and at the end.

    Parameters
    ----------
    total : int
        Readings to run.
    enabled : bool
        Whether a bar is wanted (``--quiet`` turns it off).
    stream : file, optional
        Where it is drawn (default ``sys.stderr``, looked up when drawn).
    every : float
        Seconds between two redraws.
    """

    def __init__(self, total: int, enabled: bool, stream=None, every: float = 0.25):
        self.total, self.done, self.t0, self.every = int(total), 0, time.perf_counter(), float(every)
        self.stream = stream
        out = self.stream if self.stream is not None else sys.stderr
        isatty = getattr(out, "isatty", None)
        self.enabled = bool(enabled) and bool(isatty and isatty())
        self._drawn = -float("inf")

    def line(self) -> str:
        """The bar's text: ``[###   ] done/total readings, rate readings/s, elapsed, time left``."""
        frac = self.done / self.total if self.total else 1.0
        el = time.perf_counter() - self.t0
        rate = self.done / el if el > 0 else float("nan")
        left = (self.total - self.done) / rate if self.done and rate > 0 else float("nan")
        return (f"[{'#' * int(30 * frac):<30}] {self.done:,}/{self.total:,} readings, {rate:,.1f} readings/s, "
                f"{_clock(el)} elapsed, about {_clock(left)} left")

    def update(self, n: int):
        """Count ``n`` more readings done; redraw when due."""
        self.done += int(n)
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._drawn < self.every and self.done < self.total:
            return
        self._drawn = now
        out = self.stream if self.stream is not None else sys.stderr
        print("\r" + self.line() + " ", end="", file=out, flush=True)
        if self.done >= self.total:
            print(file=out, flush=True)


def _clock(seconds: float) -> str:
    """``h:mm:ss`` (``m:ss`` under an hour); ``?`` when not known yet.

    Examples
    --------
    >>> _clock(3725.2), _clock(61), _clock(float("nan"))
    ('1:02:05', '1:01', '?')
    """
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


#: a Dask scheduler's address: ``host:port`` or ``tcp://host:port`` (an IPv6 host in brackets)
_ADDRESS = re.compile(r"^(?:tcp://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
                      r":(\d{1,5})$")


def check_scheduler(address: str, name: str = "scheduler") -> str:
    """Refuse a scheduler address that is not ``host:port`` or ``tcp://host:port``, before anything runs.

    Parameters
    ----------
    address : str
        The address given.
    name : str
        How the caller calls it in a message (``--scheduler`` for the command).

    Returns
    -------
    str
        ``address``.

    Raises
    ------
    ValueError
        Naming ``name``, the value and what was expected.

    Examples
    --------
    >>> check_scheduler("tcp://127.0.0.1:8786"), check_scheduler("node7:8786")
    ('tcp://127.0.0.1:8786', 'node7:8786')
    """
    m = _ADDRESS.match(address) if isinstance(address, str) else None
    scheme = address.split("://", 1)[0].lower() if isinstance(address, str) and "://" in address else None
    if m is None and scheme in ("tls", "ucx", "ws", "wss", "inproc"):  # passed, then Dask's error named neither
        raise ValueError(f"{name} = {address!r:.300}: a {scheme}:// scheduler needs a security or transport "
                         "configuration (certificates for tls://) that this command does not take; expected "
                         "host:port or tcp://host:port, e.g. tcp://127.0.0.1:8786")
    if m is None or not 0 < int(m.group(1)) < 65536:
        raise ValueError(f"{name} = {address!r:.300}: expected the address of a Dask scheduler, host:port or "
                         "tcp://host:port with a port 1-65535, e.g. tcp://127.0.0.1:8786")
    return address


def _connect(scheduler: str | None, local_workers: int | None, timeout: float):
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=timeout), None
        except (OSError, TimeoutError) as exc:
            raise SchedulerUnreachable(
                f"could not reach the Dask scheduler at {scheduler!r} within {timeout:g} s "
                f"({type(exc).__name__}: {exc}); start one with `dask scheduler` and workers with "
                f"`dask worker {scheduler}`, or run locally with --local-workers N") from exc
    # one thread per worker process: each reading is serial numpy/numba work. The worker processes
    # inherit the environment when they are spawned, here; this process's own environment is put
    # back at once (numba refuses a compile whose NUMBA_NUM_THREADS differs from its launched threads)
    with one_thread_environ(overwrite=False), _workers_ignore_sigint():
        cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
    return Client(cluster), cluster


@contextlib.contextmanager
def _workers_ignore_sigint():
    """SIGINT ignored while the worker processes start, so that they inherit it ignored (Python installs no
    KeyboardInterrupt handler in a process started with SIGINT ignored), then put back.

    A terminal's Ctrl-C goes to the whole process group: every worker printed its traceback (40-80
    lines) before the command's one line. Now only this process takes it, and closes the cluster.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


#: the environment of every worker process: one numba, OpenMP and BLAS thread (a reading is serial work)
ONE_THREAD = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def one_thread_environ(overwrite: bool = False):
    """:data:`ONE_THREAD` in ``os.environ`` inside the block (for the worker processes started there), then put back.

    Parameters
    ----------
    overwrite : bool
        Set every variable to 1 (else only those not set already).

    Returns
    -------
    contextlib.AbstractContextManager
        The block's context.
    """
    saved = {var: os.environ.get(var) for var in ONE_THREAD}
    try:
        for var, value in ONE_THREAD.items():
            if overwrite:
                os.environ[var] = value
            else:
                os.environ.setdefault(var, value)
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


#: readings per task at most, by default (:func:`default_chunk_size`): chosen from the measured cost of a
#: Dask task against a reading's (benchmarks/bench_multiverse_cluster.py, docs/multiverse.md); a run's
#: readings are chunked in the engine's order (:func:`_design_sorted`: half a design's 120 readings a chunk)
CHUNK_MAX = 60
#: tasks per worker at least, by default, so that a run's tail is balanced across the workers
TASKS_PER_WORKER = 4


def _group_size() -> int:
    """Readings of one sibling group: one per cell of the strata (``k_sign`` x ``disturbance_estimate``)."""
    ax = axes()
    return math.prod(len(ax[s]) for s in STRATA)


def default_chunk_size(n: int, workers: int) -> int:
    """Readings per task when none is given: ``n / (TASKS_PER_WORKER * workers)``, within 1..CHUNK_MAX.

    From one sibling group up, a chunk is rounded up to whole groups (the readings that differ only
    in the strata, whose passive and LQR runs the engine shares within a chunk).

    Parameters
    ----------
    n : int
        Readings to run.
    workers : int
        Worker processes (1 in-process).

    Returns
    -------
    int
        Readings per chunk.

    Examples
    --------
    >>> default_chunk_size(184320, 2), default_chunk_size(400, 2), default_chunk_size(40, 2), default_chunk_size(0, 1)
    (60, 50, 5, 1)
    """
    size = max(1, math.ceil(n / (TASKS_PER_WORKER * max(int(workers), 1))))
    g = _group_size()
    if size >= g:
        size = math.ceil(size / g) * g
    return int(min(CHUNK_MAX, size))


def _sibling_sorted(indices: list) -> list:
    """``indices`` with each sibling group's readings together (groups in the order they first appear).

    Readings that differ only in the strata (the most significant digits of a reading's number)
    share their passive and LQR runs when they are in one chunk
    (:mod:`qcar_lib.studies.multiverse.engine`); the rows are put back in the run's order after.

    Examples
    --------
    >>> per = n_readings() // _group_size()
    >>> _sibling_sorted([3, per + 7, 7, per + 3]) == [3, per + 3, 7, per + 7]
    True
    """
    per = n_readings() // _group_size()
    first: dict[int, int] = {}
    for k, i in enumerate(indices):
        first.setdefault(int(i) % per, k)
    return sorted(indices, key=lambda i: (first[int(i) % per], int(i)))


def _design_sorted(indices: list) -> list:
    """``indices`` in the engine's visit order (:func:`qcar_lib.studies.multiverse.readings.evaluate_rows`):
    by design first, the options a design does not read last, so that consecutive chunks share designs and runs.

    Examples
    --------
    >>> from qcar_lib.studies.multiverse.readings import reading, reading_index
    >>> a = reading(0)
    >>> b = reading_index({**a, "t_end": 10.0})
    >>> _design_sorted([reading_index({**a, "k_sign": "lqr"}), b, 0]) == [b, 0, reading_index({**a, "k_sign": "lqr"})]
    True

    (``k_sign`` is read by the design, so the LQR-sign reading comes last; the span is not, and the
    longest span comes first: its C8 and C9 runs serve the shorter spans as prefixes.)
    """
    from .readings import _visit_key

    ax = axes()
    return sorted(indices, key=lambda i: (_visit_key(int(i), ax), int(i)))


def run(limit: int | None = None, seed: int = 2005, scheduler: str | None = None,
        local_workers: int | None = None, chunk_size: int | None = None, params: dict | None = None,
        progress: bool = False, timeout: float = 10.0, indices=None, all_claims: bool = False,
        retries: int = 3, dataset=None, resume: bool = False, restart: bool = False) -> list[dict]:
    """Evaluate the first ``limit`` readings of the order (all when None); rows in that order.

    Parameters
    ----------
    limit : int, optional
        How many readings, from the start of :func:`reading_order` (``None``: the full factorial).
    seed : int
        Seed of the order.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``); wins over ``local_workers``.
    local_workers : int, optional
        ``0`` runs in this process without Dask; ``N > 0`` starts a ``LocalCluster`` of ``N``
        worker processes; ``None`` sizes the local cluster to the machine (``os.cpu_count()``).
    chunk_size : int, optional
        Readings per chunk: one Dask task, one part file of ``dataset`` (default
        :func:`default_chunk_size`).
    params : dict, optional
        Vehicle parameters for every reading (default Table 2.1).
    progress : bool
        Show a progress bar on stderr when it is a terminal (:class:`_Bar`: done/total, readings/s,
        time left).
    timeout : float
        Seconds to wait for a scheduler before :class:`SchedulerUnreachable`.
    indices : sequence of int, optional
        Explicit reading numbers instead of the order (tests, reruns of chosen readings).
    all_claims : bool
        Also run the refined-step cases of C8 and C9 (about 3x the time; else they are "not testable").
    retries : int
        How many times a Dask task that the cluster lost (its worker died: ``KilledWorker``, a
        lost connection) is resubmitted. A reading never fails its task (:func:`evaluate`
        records its own errors), so a failed task is always the cluster's.
    dataset : str or os.PathLike, optional
        A folder for the partitioned Parquet dataset (:class:`~qcar_lib.studies.multiverse.store.Dataset`):
        each chunk's rows are written there as it finishes.
    resume : bool
        Continue the run held in ``dataset``: only the readings of no whole part file are run
        (a dataset of another run is refused, naming what differs).
    restart : bool
        Discard the run held in ``dataset`` and start over.

    Returns
    -------
    list of dict
        One row per reading (:func:`evaluate`), in the order visited, whatever the workers and
        however many times the run was resumed.

    Raises
    ------
    TasksFailed
        When tasks were still lost after ``retries`` resubmissions (its ``rows`` holds every row,
        the lost readings with status ``task failed``; they are not written to ``dataset``, so a
        resumed run runs them again).
    SchedulerUnreachable
        When the scheduler at ``scheduler`` does not answer within ``timeout``.
    """
    explicit = indices is not None
    if indices is None:
        total = n_readings()
        if limit is not None:
            if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
                raise ValueError(f"limit must be a positive integer (readings); got {limit!r}")
            limit = min(int(limit), total)
        indices = reading_order(seed)[:limit].tolist()
    else:
        indices = [require_index("indices[i]", i, n_readings()) for i in indices]
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer))
                                   or chunk_size < 1):
        raise ValueError(f"chunk_size must be a positive integer; got {chunk_size!r}")
    if local_workers is not None and (isinstance(local_workers, bool) or not isinstance(local_workers, (int, np.integer))
                                      or local_workers < 0):
        raise ValueError(f"local_workers must be an integer >= 0; got {local_workers!r}")
    if not isinstance(all_claims, bool):
        raise TypeError(f"all_claims must be True or False; got {all_claims!r}")
    if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or retries < 0:
        raise ValueError(f"retries must be an integer >= 0 (resubmissions of a lost task); got {retries!r:.200}")
    if (isinstance(timeout, bool) or not isinstance(timeout, (int, float, np.integer, np.floating))
            or not math.isfinite(timeout) or timeout <= 0):
        raise ValueError(f"timeout must be a finite number of seconds > 0; got {timeout!r:.200}")
    if scheduler:
        check_scheduler(scheduler)
    if params is not None:
        QuarterCarParams(**params)  # refuse bad vehicle parameters before any work starts
    store = None
    done: dict[int, dict] = {}
    if dataset is not None:
        from .store import Dataset, run_identity

        store = Dataset(dataset, run_identity(indices, seed, limit, all_claims, params, explicit),
                        resume=resume, restart=restart)
        wanted = set(indices)
        done = {int(r["index"]): r for r in store.done() if int(r["index"]) in wanted}
    todo = _design_sorted([i for i in indices if i not in done])
    in_process = not scheduler and local_workers == 0
    workers = 1 if in_process else (local_workers or os.cpu_count() or 1)
    size = int(chunk_size) if chunk_size is not None else default_chunk_size(len(todo), workers)
    chunks = list(_chunks(todo, size))
    bar = _Bar(len(indices), progress)
    bar.update(len(done))

    def finished(rows: list[dict]) -> None:
        if store is not None:
            store.write(rows)
        bar.update(len(rows))

    try:
        if not chunks:  # a resumed run with every chunk on disk
            fresh = []
        elif in_process:
            fresh = []
            for ch in chunks:
                got = evaluate_chunk(ch, params, all_claims)
                finished(got)
                fresh.extend(got)
        else:
            client, cluster = _connect(scheduler, local_workers if local_workers is not None else workers, timeout)
            try:
                # evaluate_chunk lives in qcar_lib.studies.multiverse.readings, so cloudpickle ships it by reference
                # to the installed module (under `python -m qcar_lib.multiverse` this module is __main__, whose
                # functions it would ship by value, globals and all)
                fresh = _run_on_cluster(client, chunks, params, all_claims, int(retries), finished)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    except TasksFailed as exc:
        exc.rows = _in_order(indices, done, exc.rows)
        raise
    return _in_order(indices, done, fresh)


def _in_order(indices: list, done: dict, fresh: list[dict]) -> list[dict]:
    """The rows of ``indices`` in that order, from the resumed ones and the fresh ones."""
    by = dict(done)
    by.update((int(r["index"]), r) for r in fresh)
    return [by[int(i)] for i in indices]


def _run_on_cluster(client, chunks: list, params, all_claims: bool, retries: int, finished=None) -> list[dict]:
    """Every chunk on the cluster; a task the cluster lost is resubmitted up to ``retries`` times.

    ``finished(rows)`` is called with each chunk's rows as its task finishes (a part file, the bar).
    """
    from distributed import as_completed

    done: dict[int, list] = {}
    why: dict[int, str] = {}
    pending = list(range(len(chunks)))
    for attempt in range(retries + 1):
        # new keys each time (pure=False): a resubmission is a new task, wherever it lands
        futures = client.map(evaluate_chunk, [chunks[k] for k in pending], params=params, all_claims=all_claims,
                             pure=False)
        which = {fut.key: k for k, fut in zip(pending, futures)}
        lost = []
        for fut in as_completed(futures):
            k = which[fut.key]
            if fut.status == "finished":
                try:
                    done[k] = fut.result()
                except BaseException as err:  # noqa: BLE001 - lost between finishing and fetching its result
                    why[k] = f"{type(err).__name__}: {err}"
                    lost.append(k)
                    continue
                if finished is not None:
                    finished(done[k])
                continue
            try:  # a worker lost (KilledWorker), a connection cut, a task cancelled by the scheduler
                exc = fut.exception()
            except BaseException as err:  # noqa: BLE001 - cancelled: exception() itself raises
                exc = err
            why[k] = f"{type(exc).__name__}: {exc}"
            lost.append(k)
        del futures
        lost.sort()
        if lost and attempt < retries:
            print(f"multiverse: {sum(len(chunks[k]) for k in lost)} reading(s) in {len(lost)} task(s) lost to the "
                  f"cluster ({why[lost[0]][:200]}); resubmitting them (retry {attempt + 1} of {retries})",
                  file=sys.stderr, flush=True)
        pending = lost
        if not pending:
            break
    rows = []
    for k, ch in enumerate(chunks):
        if k in done:
            rows.extend(done[k])
        else:
            rows.extend(failed_rows(ch, f"task failed after {retries} retries: {why[k]}", all_claims))
    if pending:
        n_lost = sum(len(chunks[k]) for k in pending)
        raise TasksFailed(f"{n_lost} reading(s) lost to the cluster after {retries} retries "
                          f"({why[pending[0]][:200]}); their rows have status {TASK_FAILED!r}, not a result: "
                          "rerun (more workers, more memory, or --retries N)", rows, n_lost)
    return rows


# ---------------------------------------------------------------- analysis


def _status(row: dict) -> str:
    """A row's status (:data:`~qcar_lib.studies.multiverse.readings.STATUSES`); rows written before the column
    existed: built when they have no error."""
    st = row.get("status")
    if st:
        return st
    return "built" if not row.get("error") else ("task failed" if row["error"].startswith("task failed") else "failed")


def summarize(rows: list[dict]) -> dict:
    """Counts of each status and verdict, and every fraction over the readings that were built.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.

    Returns
    -------
    dict
        ``n_readings`` (rows), ``n_built`` (designed, stable, simulated and judged),
        ``n_failed`` (not built: a design or simulation that raised, or an unstable loop),
        ``n_unstable`` (of those, the unstable loops), ``n_task_failed`` (lost to the cluster,
        reported apart: not a reading's result), ``status_counts``, ``n_full_factorial``,
        ``unbuildable_by_construction`` (the values kept out of the sampled space),
        ``n_left_out_by_construction`` (the readings those values would add to the factorial), and
        ``claims``: claim -> ``{"fraction_reproduced", "fraction_partly_reproduced",
        "fraction_not_reproduced", "fraction_not_testable", "counts": {verdict: n}}``, each
        fraction of ``n_built`` (they add up to 1; NaN when nothing was built). ``counts`` counts
        every row (the rows not built under ``failed``).
    """
    n = len(rows)
    status = {s: 0 for s in STATUSES}
    for r in rows:
        st = _status(r)
        status[st] = status.get(st, 0) + 1
    built = status["built"]
    left_out = unbuildable_by_construction()
    out = {"n_readings": n, "n_built": built, "n_failed": n - built - status[TASK_FAILED],
           "n_unstable": status["unstable"], "n_task_failed": status[TASK_FAILED], "status_counts": status,
           "n_full_factorial": n_readings(), "unbuildable_by_construction": left_out,
           "n_left_out_by_construction": int(sum(u["readings_added"] for u in left_out)), "claims": {}}
    for cid in CLAIMS:
        counts = {v: 0 for v in VERDICTS + (FAILED,)}
        for r in rows:
            counts[r[cid]] = counts.get(r[cid], 0) + 1
        frac = {f"fraction_{v.replace(' ', '_')}": (counts[v] / built if built else float("nan")) for v in VERDICTS}
        out["claims"][cid] = {**frac, "counts": counts}
    return out


def failure_causes(rows: list[dict]) -> dict:
    """Failed readings counted by cause: the exception type and its message up to the first number.

    The words that only led up to the number (``got``, ``at t =``) go with it, so that a cause
    reads as a sentence.

    Examples
    --------
    >>> failure_causes([{"error": "ValueError: K leaves A + B K unstable (poles [1.0])"},
    ...                 {"error": "SimulationDiverged: loop 'lqr' diverged at t = 3.1 s"},
    ...                 {"error": "SimulationDiverged: loop 'lqr' diverged at t = 3.2 s"}, {"error": ""},
    ...                 {"error": "ValueError: pole placement failed: got [-1.0]"}])
    {"SimulationDiverged: loop 'lqr' diverged": 2, 'ValueError: K leaves A + B K unstable': 1, 'ValueError: pole placement failed': 1}
    """
    import re

    out: dict[str, int] = {}
    for r in rows:
        if r.get("error"):
            cause = re.split(r"[\d(\[]", r["error"], maxsplit=1)[0]
            cause = re.sub(r"(?:\s*(?:\bgot\b|\bat t\b|\bat\b|=|:|,|;))+\s*$", "", cause).strip()
            out[cause] = out.get(cause, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


def influence(rows: list[dict], claim: str, names=None) -> dict:
    """Which options move a claim's verdict: the main-effect variance share of each axis.

    For the indicator ``y = 1`` when the claim is reproduced (0 otherwise; rows not built
    left out), each axis's share is ``eta^2 = sum_j n_j (E[y | axis = j] - E[y])^2 /
    sum (y - E[y])^2`` (one-way ANOVA's between-group over total sum of squares).
    Interactions are not separated, so shares need not add up to 1. All zero when
    ``y`` does not vary.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.
    claim : str
        ``"C1"`` ... ``"C10"``.
    names : sequence of str, optional
        Axes to score (default: every axis of :func:`axes` present in the rows).

    Examples
    --------
    >>> rows = [{"a": a, "b": b, "C1": "reproduced" if a else "not reproduced", "error": ""}
    ...         for a in (0, 1) for b in (0, 1)]
    >>> influence(rows, "C1", names=("a", "b"))
    {'a': 1.0, 'b': 0.0}
    """
    ok = [r for r in rows if _status(r) == "built"]
    if names is None:
        names = [k for k in axes() if ok and k in ok[0]]
    y = np.array([r[claim] == "reproduced" for r in ok], dtype=float)
    total = float(np.sum((y - y.mean()) ** 2)) if y.size else 0.0
    out = {}
    for name in names:
        if total == 0.0:
            out[name] = 0.0
            continue
        col = [r[name] for r in ok]
        between = 0.0
        for level in sorted(set(col), key=repr):  # a fixed order: the sum does not depend on the hash seed
            sel = np.array([c == level for c in col])
            between += sel.sum() * (y[sel].mean() - y.mean()) ** 2
        out[name] = float(between / total)
    return out


def smallest_conditions(rows: list[dict], claim: str, max_size: int = 3, min_support: int = 5) -> dict:
    """The smallest set of option choices under which ``claim`` is reproduced in every reading.

    Searches conjunctions ``option = value`` of 1, 2, ... ``max_size`` conditions,
    exhaustively, for one under which every (non-failed) reading with at least
    ``min_support`` matching readings reproduces the claim; among the smallest such
    sets, the one with the most support. This is a statement about the readings run
    (a sample when ``--limit`` is used), not a proof over the full factorial.

    Returns
    -------
    dict
        ``conditions`` (option -> value; empty when the claim holds in every reading;
        None when no set of up to ``max_size`` conditions suffices), ``support``
        (readings matching), ``fraction`` (reproduced among them) and ``note``.
    """
    ok = [r for r in rows if _status(r) == "built"]
    y = np.array([r[claim] == "reproduced" for r in ok], dtype=bool)
    if not ok:
        return {"conditions": None, "support": 0, "fraction": float("nan"), "note": "no reading completed"}
    if y.all():
        return {"conditions": {}, "support": len(ok), "fraction": 1.0, "note": "holds in every reading run"}
    if not y.any():
        return {"conditions": None, "support": 0, "fraction": 0.0, "note": "reproduced in no reading run"}
    names = [k for k in axes() if k in ok[0]]
    atoms = []
    for name in names:
        col = np.array([r[name] for r in ok], dtype=object)
        for level in axes()[name]:
            m = col == level
            if m.any():
                atoms.append(((name, level), m))
    for size in range(1, max_size + 1):
        best = None
        for combo in itertools.combinations(range(len(atoms)), size):
            if len({atoms[i][0][0] for i in combo}) < size:
                continue  # two values of one option never match together
            m = np.logical_and.reduce([atoms[i][1] for i in combo])
            sup = int(m.sum())
            if sup >= min_support and y[m].all() and (best is None or sup > best[1]):
                best = (combo, sup)
        if best is not None:
            conds = {atoms[i][0][0]: atoms[i][0][1] for i in best[0]}
            return {"conditions": conds, "support": best[1], "fraction": 1.0,
                    "note": f"smallest set found among the readings run ({size} condition(s))"}
    return {"conditions": None, "support": 0, "fraction": float(y.mean()),
            "note": f"no set of up to {max_size} conditions with at least {min_support} readings "
                    f"reproduces it everywhere"}


# ---------------------------------------------------------------- files


def write_parquet(rows: list[dict], path) -> Path:
    """Write the rows as one Parquet table (pyarrow), published as every other output is.

    Through :func:`qcar_lib.publish.outputs._atomic_path_write`: a temporary file in the same folder,
    the mode of an ordinary file (``0666`` less the umask), then an atomic rename.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.
    path : str or os.PathLike
        The file (its folder is made if missing).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ...publish.outputs import _atomic_path_write

    path = Path(path)
    table = pa.Table.from_pylist(rows)
    # marked as the multiverse's: the command replaces no other Parquet file (qcar_lib.multiverse.check_output)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"qcar_lib.multiverse": b"rows"})
    _atomic_path_write(path, lambda tmp: pq.write_table(table, tmp))
    return path


def read_parquet(path) -> list[dict]:
    """The rows of a file written by :func:`write_parquet`."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()
