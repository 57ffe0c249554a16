"""The multiverse's command: ``python -m qcar_lib.multiverse`` (console script ``qcar-multiverse``).

The command line of :mod:`qcar_lib.studies.multiverse.study` (``python -m qcar_lib.multiverse`` is the same
command): its arguments, checked before any reading (a bad ``--output`` or ``--timeout`` is refused
at once, naming the value), then :func:`qcar_lib.studies.multiverse.study.run`, the Parquet file of the rows and
the summary beside it. How to run it here and on a cluster, and what its counts mean:
docs/multiverse.md.

Exit status: 0 done (every reading run, built or not, each with its status); 2 bad input or an
unreachable scheduler, before any reading; 3 (:data:`qcar_lib.studies.multiverse.study.EXIT_TASKS_FAILED`)
readings lost to the cluster after every retry (the rows and summary are written, the lost
readings with status ``task failed``); 130 (:data:`EXIT_INTERRUPTED`) stopped by Ctrl-C (the finished
chunks stay in the dataset; ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

from .studies.multiverse.study import (EXIT_TASKS_FAILED, SchedulerUnreachable, TasksFailed, check_scheduler, influence,
                                       run, smallest_conditions, summarize, write_parquet)
from .studies.multiverse.readings import TASK_FAILED, axes, n_readings, unbuildable_by_construction
from .studies.claims import CLAIMS

__all__ = ["main", "check_output", "dataset_folder", "summary_line", "claim_line"]

#: exit status of a run stopped by Ctrl-C (128 + SIGINT, as a shell reports it); the finished chunks are kept
EXIT_INTERRUPTED = 130


#: the key of the schema metadata that marks a Parquet file the multiverse wrote (:func:`write_parquet`)
WRITTEN_BY = b"qcar_lib.multiverse"


#: the key (and value) of the mark in a summary the command wrote: another program's summary is not replaced
SUMMARY_MARK = "written_by"


def _summary_ours(summary: Path) -> bool:
    """Whether the existing file ``summary`` is a summary the multiverse command wrote (its mark, or, written
    before the mark, the keys of one: ``n_readings``, ``claims`` and ``dataset``)."""
    try:
        held = json.loads(summary.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    if not isinstance(held, dict):
        return False
    return held.get(SUMMARY_MARK) == WRITTEN_BY.decode() or {"n_readings", "claims", "dataset"} <= set(held)


def _ours(p: Path) -> bool:
    """Whether the existing ``p`` is a Parquet file the multiverse wrote (its mark, or its summary beside it)."""
    try:
        import pyarrow.parquet as pq

        meta = pq.read_schema(p).metadata or {}
        if WRITTEN_BY in meta:
            return True
    except Exception:  # not Parquet at all
        return False
    summary = p.with_name(p.stem + ".summary.json")
    return summary.is_file() and _summary_ours(summary)  # written before the mark: its summary beside it


def check_output(path, restart: bool = False, resume: bool = False) -> Path:
    """Refuse an ``--output`` that could not be written, before any reading is run.

    The file must be a regular file or not exist yet, its summary (``<stem>.summary.json``)
    likewise, its dataset folder (:func:`dataset_folder`) a folder or nothing yet, and its folder must be a folder that can be made and written: the nearest
    existing ancestor is a folder where a file can be created (tried, then removed).

    An existing file the multiverse did not write (no mark in its schema, no summary beside it), or a
    summary it did not write (no :data:`SUMMARY_MARK`), is not replaced, unless ``restart``: another
    program's ``r.parquet`` or ``r.summary.json`` was overwritten silently. A finished run's own files
    (the marked Parquet file or summary) are not replaced either, unless ``restart`` or ``resume`` of
    the run still held in the dataset folder: with that folder deleted, a new run replaced them.

    Parameters
    ----------
    path : str or os.PathLike
        The Parquet file the rows go to.
    restart : bool
        ``--restart``: replace whatever is there.
    resume : bool
        ``--resume``: continue the run in the dataset folder (whose identity the dataset checks), which
        then replaces its own finished files; with no dataset folder there is nothing to resume.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        Naming ``--output``, the value and what was expected.
    """
    shown = f"{str(path)!r:.300}"
    if not str(path).strip():
        raise ValueError(f"--output = {shown}: expected the path of a Parquet file, e.g. build/multiverse/rows.parquet")
    if str(path).endswith("/"):  # 'x.parquet/' names a folder; Path() dropped the slash and took it as x.parquet
        raise ValueError(f"--output = {shown} ends in a slash, the path of a folder; expected the path of a Parquet "
                         f"file, e.g. {str(Path(path) / 'rows.parquet')!r:.300}")
    p = Path(path)
    if p.name.lower() == ".parquet":  # a suffix with no name: the suggestion was '.parquet.parquet'
        raise ValueError(f"--output = {shown}: the file has no name before .parquet (its summary and dataset are "
                         f"named by it); expected a name ending in .parquet, e.g. {str(p.with_name('rows.parquet'))!r:.300}")
    # rows.csv held Parquet bytes, silently; a.pq, and a.PARQUET, shared a.parquet's sidecars: exactly ".parquet"
    if p.suffix != ".parquet":
        raise ValueError(f"--output = {shown}: the rows are written as Parquet, and the summary <stem>.summary.json "
                         "and the dataset <stem>.parts/ beside them are named by the stem (another suffix, or "
                         "another spelling of .parquet, would share them); expected a name ending in .parquet "
                         "(lower case), e.g. "
                         f"{str(p.with_suffix('.parquet') if p.suffix else p.with_name(p.name + '.parquet'))!r:.300}")
    summary = p.with_name(p.stem + ".summary.json")
    parts = dataset_folder(p)
    if parts.exists() and not parts.is_dir():
        raise ValueError(f"--output = {shown}: its dataset folder {str(parts)!r:.300} is a file; expected a folder "
                         "(the part files of the run) or nothing there yet")
    for f, what in ((p, "the Parquet file"), (summary, "its summary")):
        if f.is_dir():  # the summary's example was the folder itself: another --output, whose summary is free
            other = next(q for q in (p.with_name(f"{p.stem}_{i}.parquet") for i in range(2, 10 ** 6))
                         if not q.with_name(q.stem + ".summary.json").exists())
            raise ValueError(f"--output = {shown}: {what} {str(f)!r:.300} is a folder; expected the path of a file, "
                             f"e.g. {str(f / 'rows.parquet') if f == p else str(other)!r:.300}"
                             f"{'' if f == p else ' (another --output; or move that folder)'}")
        if f.exists() and not f.is_file():
            raise ValueError(f"--output = {shown}: {what} {str(f)!r:.300} exists and is not a regular file "
                             "(a device, a socket); expected a new file or one to replace")
    if p.is_file() and not restart and not _ours(p):
        raise ValueError(f"--output = {shown} exists and the multiverse did not write it (no {WRITTEN_BY.decode()} "
                         "mark in its schema, no summary beside it); expected a new file or one a run wrote: "
                         "another --output, or --restart to replace it")
    if summary.is_file() and not restart and not _summary_ours(summary):
        raise ValueError(f"--output = {shown}: its summary {str(summary)!r:.300} exists and the multiverse did not "
                         f"write it (no {SUMMARY_MARK!r} mark); expected a new file or one a run wrote: another "
                         "--output, or --restart to replace it")
    finished = [str(f) for f in (p, summary) if f.is_file()]  # a run's own files (the foreign ones refused above)
    if finished and not restart and not parts.is_dir():  # with the folder there, the dataset refuses a new run
        raise ValueError(f"--output = {shown}: {' and '.join(repr(f)[:300] for f in finished)} hold(s) a finished "
                         f"run's results and its dataset folder {str(parts)!r:.300} is gone, so "
                         f"{'--resume has no run to continue' if resume else 'a new run would replace them'}; "
                         "expected another --output, or --restart to replace them")
    folder = p.parent
    while not folder.exists() and folder != folder.parent:
        if folder.is_symlink():  # a dangling link: nothing can be made under it
            break
        folder = folder.parent
    if not folder.is_dir():
        raise ValueError(f"--output = {shown}: {str(folder)!r:.300} is {'a file' if folder.exists() else 'missing'}, "
                         "so nothing can be written under it; expected a path in a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".qcar-output-check-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"--output = {shown}: cannot write in {str(folder)!r:.300} ({exc.strerror or exc}); "
                         "expected a folder this process can write") from None
    return p


def dataset_folder(output) -> Path:
    """The folder of the partitioned dataset of ``--output``: ``<stem>.parts`` beside it.

    Examples
    --------
    >>> dataset_folder("build/multiverse/readings.parquet").as_posix()
    'build/multiverse/readings.parts'
    """
    p = Path(output)
    return p.with_name(p.stem + ".parts")


def _scheduler(text: str) -> str:
    try:
        return check_scheduler(text, "--scheduler")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _jsonable(obj):
    from .publish.outputs import to_jsonable

    return to_jsonable(obj)


def _int_at_least(low: int, what: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r:.200}: expected an integer >= {low} ({what})") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{text!r:.200}: expected an integer >= {low} ({what})")
        return value
    return parse


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r:.200}: expected a finite number of seconds > 0")
    return value


EXIT_TERMINATED = 143


class _Terminated(KeyboardInterrupt):
    """SIGTERM, taken as Ctrl-C is (the finished chunks kept, one line), with exit status 143."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def main(argv=None) -> int:
    """The command line (``python -m qcar_lib.multiverse``); SIGTERM handled as Ctrl-C, exit 143 (see :func:`_main`)."""
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():  # a signal handler can only be set there
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _main(argv)
    except _Terminated:  # before the run or after its files: nothing half-done to report
        print("multiverse: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv=None) -> int:
    """The command line (``python -m qcar_lib.multiverse``, ``qcar-multiverse``); returns the exit status.

    0: every reading run (built or not, each with its status); 2: bad input or an unreachable
    scheduler, before any reading; 3 (:data:`EXIT_TASKS_FAILED`): readings lost to the cluster
    after every retry (the rows and summary are written, the lost ones with status ``task failed``);
    130 (:data:`EXIT_INTERRUPTED`): stopped by Ctrl-C, the finished chunks kept for ``--resume``;
    143 (:data:`EXIT_TERMINATED`): stopped by SIGTERM, the same, said in the same one line.
    """
    from .studies.multiverse import study as appendix_a3

    ap = argparse.ArgumentParser(prog="python -m qcar_lib.multiverse", description=appendix_a3.__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Exit status: 0 done; 2 bad input or no scheduler; "
                                        f"{EXIT_TASKS_FAILED} readings lost to the cluster after every retry; "
                                        f"{EXIT_INTERRUPTED} interrupted (--resume continues). "
                                        "See docs/multiverse.md.")
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--limit", type=_int_at_least(1, "readings"), default=None,
                      help="the first N readings of the seeded, stratified order (default: the full factorial)")
    size.add_argument("--full", action="store_true",
                      help=f"the whole buildable factorial ({n_readings():,} readings; the values that cannot be "
                           "built by construction stay out and are counted in the summary)")
    ap.add_argument("--seed", type=_int_at_least(0, "seed of the order"), default=2005,
                    help="seed of the order (default 2005)")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", type=_scheduler,
                       help="address of an existing Dask scheduler (host:port or tcp://host:port)")
    where.add_argument("--local-workers", type=_int_at_least(0, "worker processes"), metavar="N", default=None,
                       help="N worker processes on this machine (0: in-process, no Dask); default: one per core")
    ap.add_argument("--chunk-size", type=_int_at_least(1, "readings per task"), default=None,
                    help="readings per Dask task and per part file (default: a quarter of each worker's share, "
                         f"in whole sibling groups, at most {appendix_a3.CHUNK_MAX})")
    ap.add_argument("--output", default="build/multiverse/readings.parquet",
                    help="Parquet file of the rows; the summary JSON goes beside it (<stem>.summary.json), the "
                         "partitioned dataset, written as chunks finish, in <stem>.parts/")
    again = ap.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the run whose part files are in <stem>.parts/ (refused if it is another run)")
    again.add_argument("--restart", action="store_true",
                       help="discard the run in <stem>.parts/ and start over")
    ap.add_argument("--all-claims", action="store_true",
                    help="also run the refined-step cases of C8 and C9 (about 3x the time; else not testable)")
    ap.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true",
                    help="no progress bar (there is none when stderr is not a terminal either)")
    ap.add_argument("--timeout", type=_seconds, default=10.0, help="seconds to wait for the scheduler (default 10)")
    ap.add_argument("--retries", type=_int_at_least(0, "resubmissions of a task the cluster lost"), default=3,
                    help="resubmissions of a task the cluster lost, e.g. to a killed worker (default 3)")
    args = ap.parse_args(argv)
    if args.limit is not None and args.limit > n_readings():  # 10**400 ran the whole factorial, for hours
        ap.error(f"--limit {f'{args.limit}':.60}: expected 1 to {n_readings()} readings (the whole factorial, "
                 "which --full runs and which takes hours on two cores)")
    try:
        out = check_output(args.output, restart=args.restart, resume=args.resume)  # before the first reading: a bad path loses nothing
    except ValueError as exc:
        ap.error(str(exc))
    total = n_readings() if args.limit is None else args.limit
    print(f"multiverse: {total} of {n_readings()} readings ({len(axes())} axes), seed {args.seed}", file=sys.stderr)
    for u in unbuildable_by_construction():
        print(f"multiverse: not sampled, cannot be built by construction: {u['option']}={u['value']} "
              f"(would add {u['readings_added']:,} readings)", file=sys.stderr)
    t0 = time.perf_counter()
    status = 0
    parts = dataset_folder(out)
    try:
        rows = run(limit=args.limit, seed=args.seed, scheduler=args.scheduler, local_workers=args.local_workers,
                   chunk_size=args.chunk_size, progress=not args.quiet, timeout=args.timeout,
                   all_claims=args.all_claims, retries=args.retries, dataset=parts, resume=args.resume,
                   restart=args.restart)
    except (SchedulerUnreachable, ValueError, TypeError, FileExistsError) as exc:
        print(f"multiverse: {exc}", file=sys.stderr)
        return 2
    except TasksFailed as exc:
        rows, status = exc.rows, EXIT_TASKS_FAILED
        print(f"multiverse: ERROR: {exc}", file=sys.stderr)
    except KeyboardInterrupt:  # Ctrl-C: the finished chunks are on disk; say so in one line, not a traceback
        return _interrupted(parts, out, total)
    spath = out.with_name(out.stem + ".summary.json")
    try:  # the summary first (the slow part: influence), then the two files: Ctrl-C here writes neither
        summary = summarize(rows)
        summary[SUMMARY_MARK] = WRITTEN_BY.decode()  # recognised by check_output: a user's summary is not replaced
        summary["seed"] = args.seed
        summary["full"] = args.limit is None
        summary["limit"] = args.limit
        summary["all_claims"] = args.all_claims
        summary["dataset"] = str(parts)
        summary["influence"] = {cid: influence(rows, cid) for cid in CLAIMS}
        summary["smallest_conditions"] = {cid: smallest_conditions(rows, cid) for cid in CLAIMS}
        text = json.dumps(_jsonable(summary), indent=2, allow_nan=False) + "\n"
    except KeyboardInterrupt:
        return _interrupted(parts, out, total)
    from .publish.outputs import atomic_write_text

    write_parquet(rows, out)
    atomic_write_text(spath, text)
    el = time.perf_counter() - t0
    print(f"multiverse: {len(rows)} readings in {el:.1f} s -> {out}, {spath}, {parts}/: {summary_line(summary)}",
          file=sys.stderr)
    for cid, c in summary["claims"].items():
        print(f"  {claim_line(cid, c, summary['n_built'], args.all_claims)}", file=sys.stderr)
    if status:
        print(f"multiverse: ERROR: {summary['n_task_failed']} reading(s) lost to the cluster (status "
              f"{TASK_FAILED!r}; not counted as built or not built); exit status {status}", file=sys.stderr)
    return status


def _rows_on_disk(parts: Path):
    """Rows in the part files of ``parts`` (from their footers), or None if one cannot be read."""
    import pyarrow.parquet as pq

    try:
        return sum(pq.read_metadata(p).num_rows for p in parts.glob("part-*.parquet")) if parts.is_dir() else 0
    except Exception:  # a part the next --resume sets aside: the count is unknown, not an error here
        return None


def _interrupted(parts: Path, out: Path, total: int) -> int:
    """The one line of a run stopped by Ctrl-C; returns :data:`EXIT_INTERRUPTED`.

    Exit 130 even when every reading is in the dataset: the command's products, the Parquet file
    and its summary, were not written, and 0 would tell a caller they were; the line says that
    ``--resume`` writes them without running any reading again.
    """
    terminated = isinstance(sys.exc_info()[1], _Terminated)
    how = "terminated (SIGTERM)" if terminated else "interrupted"
    chunks = len(list(parts.glob("part-*.parquet"))) if parts.is_dir() else 0
    rows = _rows_on_disk(parts)
    if rows is not None and rows >= total:
        print(f"multiverse: {how} after every reading was run: all {total} readings are in {chunks} chunk(s) "
              f"in {str(parts)!r:.300}, but {str(out)!r:.300} and its summary were not written; run the same "
              "command with --resume to write them (no reading is run again)", file=sys.stderr)
    else:
        print(f"multiverse: {how}; {chunks} finished chunk(s) kept in {str(parts)!r:.300} "
              f"({'' if rows is None else f'{rows} of {total} readings; '}nothing written to {str(out)!r:.300}); "
              "run the same command with --resume to continue", file=sys.stderr)
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


#: the claims whose runs only ``--all-claims`` makes (the refined-step cases; else "not testable")
ALL_CLAIMS_ONLY = ("C8", "C9")


def claim_line(cid: str, claim: dict, n_built: int, all_claims: bool) -> str:
    """One claim's share of the built readings in words; a claim judged in none says so instead of "0.0 %".

    Parameters
    ----------
    cid : str
        Claim id, e.g. ``"C1"``.
    claim : dict
        Its entry of :func:`summarize`'s ``claims`` (``fraction_reproduced``, ``fraction_not_testable``).
    n_built : int
        Built readings (the denominator of every fraction).
    all_claims : bool
        Whether the run made C8's and C9's runs (``--all-claims``).

    Returns
    -------
    str
        The line.

    Examples
    --------
    >>> claim_line("C1", {"fraction_reproduced": 0.25, "fraction_not_testable": 0.0}, 8, False)
    'C1: reproduced in 25.0% of the 8 built readings'
    >>> claim_line("C8", {"fraction_reproduced": 0.0, "fraction_not_testable": 1.0}, 8, False)
    'C8: not testable in any of the 8 built readings (its runs are made with --all-claims)'
    """
    if n_built and claim.get("fraction_not_testable") == 1.0:
        why = " (its runs are made with --all-claims)" if cid in ALL_CLAIMS_ONLY and not all_claims else ""
        return f"{cid}: not testable in any of the {n_built} built readings{why}"
    return f"{cid}: reproduced in {claim['fraction_reproduced']:.1%} of the {n_built} built readings"


def summary_line(summary: dict) -> str:
    """The counts of one run in a sentence: ran, built, not built (unstable among them), lost to the cluster,
    left out by construction.

    Parameters
    ----------
    summary : dict
        :func:`summarize` output.

    Returns
    -------
    str
        The sentence.

    Examples
    --------
    >>> summary_line({"n_readings": 10, "n_built": 6, "n_failed": 3, "n_unstable": 1, "n_task_failed": 1,
    ...               "n_left_out_by_construction": 40})
    '10 ran: 6 built, 3 not built (1 of them unstable), 1 lost to the cluster; 40 left out by construction'
    """
    left = summary.get("n_left_out_by_construction")
    return (f"{summary['n_readings']:,} ran: {summary['n_built']:,} built, {summary['n_failed']:,} not built "
            f"({summary['n_unstable']:,} of them unstable), {summary['n_task_failed']:,} lost to the cluster"
            + (f"; {left:,} left out by construction" if left is not None else ""))


if __name__ == "__main__":
    sys.exit(main())
