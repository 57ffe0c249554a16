"""The full buildable factorial of the multiverse (A3), run once in this process and measured (issue 28).

Runs every reading of :func:`qcar_lib.studies.multiverse.readings.n_readings` through
:func:`qcar_lib.studies.multiverse.study.run` (in-process, one numba and one BLAS thread),
in blocks of whole sibling groups (readings that differ only in ``k_sign`` and
``disturbance_estimate``: the engine runs their passive and LQR loops once), and writes what it
measured to ``benchmarks/multiverse_full.json`` (``--all-claims``: the ``all_claims`` entry,
else ``default``): the date, the wall and CPU time, readings/s (wall) and readings per CPU
second (the per-core rate, what a quiet core gives), the load average before and after, the
statuses and the verdict counts over the built readings. The record is rewritten after every
block, with ``complete`` false until the last one: a run stopped early leaves a record of
what it did, never a number it did not measure. The committed record is replaced only by a
whole run: until its last block the record goes to ``build/benchmarks/multiverse_full.progress.json``,
and a ``--limit`` trial writes ``build/benchmarks/multiverse_full.trial.json`` (it refuses
``--out benchmarks/multiverse_full.json``). Every argument is checked before any reading runs
(exit 2, one line naming it, its value and the accepted range; an unwritable ``--out`` too). docs/multiverse.md shows the file
(``make docs``: :func:`qcar_lib.studies.multiverse.measured.full_run_markdown`).

    python benchmarks/multiverse_full.py [--all-claims] [--block 2000] [--limit N]
    python benchmarks/multiverse_full.py --command [--all-claims] [--limit N]

``--command`` times the one command a user runs, ``python -m qcar_lib.multiverse --full`` (its
Dask workers, one per core), in a child process writing under ``build/benchmarks/full/``, and
records its wall time, the CPU time of its reaped processes and its summary's counts (the
entry's ``command`` names it).

On a machine with several cores, ``--shards K --shard i`` (i = 0 .. K-1, K processes started
together) runs every K-th block in each process and records it in ``<out>.shard<i>.json``;
``--shards K --merge`` then writes the whole run's entry: the readings and CPU times summed,
the wall time from the earliest start to the latest end. Each shard's entry carries its run's
identity (``run``: shards K, shard i, block, limit, all_claims, readings_total) and the starts of
the blocks it ran (``blocks_done``); ``--merge`` refuses shards whose identities differ (naming
the files and the field), a file that is not shard i of K, and a block recorded twice, and the
merged entry is complete only when the blocks cover the run exactly once.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads: one thread per process

OUT = Path(__file__).resolve().parent / "multiverse_full.json"
#: where a ``--limit`` trial writes by default: never over the committed record of the whole run
TRIAL_OUT = Path(__file__).resolve().parents[1] / "build" / "benchmarks" / "multiverse_full.trial.json"
#: the record of a whole run written into :data:`OUT`, after every block until the last (then it replaces OUT)
PROGRESS_OUT = TRIAL_OUT.with_name("multiverse_full.progress.json")
#: where ``--command`` has the command write its Parquet file, summary and parts
COMMAND_DIR = TRIAL_OUT.parent / "full"


def sibling_order():
    """Every reading once, whole sibling groups one after the other (group-major, strata inside)."""
    from qcar_lib.studies.multiverse import readings as mr

    ax = mr.axes()
    n_strata = math.prod(len(ax[s]) for s in mr.STRATA)
    per = mr.n_readings() // n_strata
    return [s * per + j for j in range(per) for s in range(n_strata)]


def _int_in(name: str, low: int, high: int | None = None):
    """An argparse type: a whole number in ``low .. high``, else one line naming the argument, value and range."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low or (high is not None and value > high):
            shown = f"{low} <= {name} <= {high}" if high is not None else f"{name} >= {low}"
            raise argparse.ArgumentTypeError(f"{text!r:.200}: expected a whole number, {shown}")
        return value
    parse.__name__ = name  # argparse names the type in its own messages
    return parse


def _writable(path: Path, name: str) -> str | None:
    """Why ``path`` cannot be (re)written as a record, or None: checked before any reading runs."""
    shown = f"{name} = {str(path)!r:.300}"
    if path.exists() and not path.is_file():
        return f"{shown} exists and is not a regular file; expected a JSON file to write"
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        return f"{shown}: {str(folder)!r:.300} is not a folder; expected a path in a folder"
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".qcar-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return f"{shown}: cannot write in {str(folder)!r:.300} ({exc.strerror or exc}); expected a writable folder"
    return None


def _read_record(path: Path, name: str) -> dict:
    """The JSON record at ``path`` (``{}`` if there is none); one line naming it if it is not a record."""
    if not path.exists():
        return {}
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SystemExit(f"multiverse_full.py: error: {name} = {str(path)!r:.300} is not a JSON record "
                         f"({str(exc)[:200]}); expected a file this script wrote, or a new path")
    if not isinstance(record, dict):
        raise SystemExit(f"multiverse_full.py: error: {name} = {str(path)!r:.300} holds a JSON "
                         f"{type(record).__name__}, not a record (an object); expected a file this script wrote")
    return record


def parse_args(argv=None) -> argparse.Namespace:
    """The arguments, every one checked here (exit 2, one line) before any reading runs.

    A ``--limit`` run is a trial: its default ``--out`` is :data:`TRIAL_OUT` (under ``build/``), and
    it refuses the committed :data:`OUT`, which only a run of the whole factorial replaces.
    """
    from qcar_lib.studies.multiverse import readings as mr

    total = mr.n_readings()
    ap = argparse.ArgumentParser(prog="multiverse_full.py", description=__doc__.splitlines()[0])
    ap.add_argument("--all-claims", action="store_true", help="also the refined-step runs of C8 and C9")
    ap.add_argument("--block", type=_int_in("--block", 1), default=2000,
                    help="readings per block (>= 1; a multiple of 10 keeps sibling groups whole)")
    ap.add_argument("--limit", type=_int_in("--limit", 1, total), default=None,
                    help=f"stop after this many readings, 1 .. {total} (a trial: written to {TRIAL_OUT.name} "
                         "under build/ by default, never to the committed record)")
    ap.add_argument("--out", type=Path, default=None,
                    help=f"the record (default: benchmarks/{OUT.name}; with --limit, build/benchmarks/{TRIAL_OUT.name})")
    ap.add_argument("--shards", type=_int_in("--shards", 1), default=1, help="processes that share the run (>= 1)")
    ap.add_argument("--shard", type=_int_in("--shard", 0), default=0, help="this process's share, 0 .. shards-1")
    ap.add_argument("--merge", action="store_true", help="combine the shards' records into --out")
    ap.add_argument("--command", action="store_true",
                    help="time the command `python -m qcar_lib.multiverse --full` (one Dask worker per core) "
                         "instead of blocks in this process")
    args = ap.parse_args(argv)
    if args.command and (args.merge or args.shards != 1):
        ap.error("--command with --merge/--shards: the command shares its run among its own workers; "
                 "expected --command alone (with --all-claims, --limit, --out)")
    if args.shard >= args.shards:
        ap.error(f"--shard = {args.shard}: expected 0 <= --shard <= {args.shards - 1} (--shards = {args.shards})")
    if args.merge and args.shards < 2:
        ap.error(f"--merge with --shards = {args.shards}: expected --shards K >= 2, the K of the sharded run")
    if args.out is None:
        args.out = TRIAL_OUT if args.limit is not None else OUT
    elif args.limit is not None and args.out.resolve() == OUT:
        ap.error(f"--out = {str(args.out)!r:.300} with --limit {args.limit}: the committed record of the whole "
                 f"factorial is replaced only by a whole run; expected another path (default {str(TRIAL_OUT)!r})")
    n_blocks = math.ceil((total if args.limit is None else args.limit) / args.block)
    if not args.merge and args.shards > n_blocks:  # a shard with no block wrote nothing and exited 0
        ap.error(f"--shards = {args.shards}: the run has {n_blocks} block(s) of --block {args.block}; expected "
                 f"1 <= --shards <= {n_blocks} (a smaller --block gives more)")
    targets = [args.out] if args.merge or args.shards == 1 else [_shard_path(args.out, args.shard)]
    if not args.merge and args.shards == 1 and args.out.resolve() == OUT:
        targets.append(PROGRESS_OUT)  # where a whole run's record goes until its last block
    for target in targets:
        why = _writable(target, "--out")
        if why:
            ap.error(why)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.merge:
        return merge(args)
    if args.command:
        return run_command(args)
    try:
        return run(args)
    except KeyboardInterrupt:  # the record of every finished block is on disk; one line, not a traceback
        out = args.out if args.shards == 1 else _shard_path(args.out, args.shard)
        where = PROGRESS_OUT if out.resolve() == OUT else out
        print(f"multiverse_full.py: interrupted; the finished blocks' record is in {str(where)!r:.300} "
              f"(complete: false){'; the committed record is unchanged' if where != out else ''}", file=sys.stderr)
        return 130


def run(args) -> int:
    """The blocks of ``args`` (from :func:`parse_args`), the record rewritten after each."""
    from qcar_lib.publish import outputs
    from qcar_lib.studies.claims import CLAIMS
    from qcar_lib.studies.multiverse import readings as mr
    from qcar_lib.studies.multiverse import study as mv

    order = sibling_order()
    total = len(order)
    if args.limit is not None:
        order = order[:args.limit]
    starts = list(range(0, len(order), args.block))[args.shard::args.shards]
    blocks = [order[b:b + args.block] for b in starts]
    out = args.out if args.shards == 1 else _shard_path(args.out, args.shard)
    key = "all_claims" if args.all_claims else "default"
    record = _read_record(out, "--out") if args.shards == 1 else {}
    progress = PROGRESS_OUT if out.resolve() == OUT else out  # a stopped run never replaces the committed record
    entry = {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
             "command": "python benchmarks/multiverse_full.py" + (" --all-claims" if args.all_claims else "")
                        + (f" --limit {args.limit}" if args.limit is not None else ""),
             "all_claims": bool(args.all_claims), "readings_total": total, "readings_done": 0,
             "complete": False, "cpu_count": os.cpu_count(),
             "load_average_before": [round(v, 2) for v in os.getloadavg()], "shards": args.shards,
             "start_unix_s": time.time(), "run": _identity(args, total), "blocks_done": []}
    statuses = {s: 0 for s in mr.STATUSES}
    verdicts = {c: {} for c in CLAIMS}
    t0, c0 = time.perf_counter(), time.process_time()
    done, share = 0, sum(len(b) for b in blocks)
    for start, block in zip(starts, blocks):
        rows = mv.run(indices=block, local_workers=0, chunk_size=len(block),
                      all_claims=args.all_claims, progress=False)
        for r in rows:
            statuses[r["status"]] += 1
            if r["status"] == "built":
                for c in CLAIMS:
                    verdicts[c][r[c]] = verdicts[c].get(r[c], 0) + 1
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        done += len(rows)
        entry["blocks_done"] = entry["blocks_done"] + [start]  # where each block starts in the run's order
        entry.update({"readings_done": done, "share": share,
                      "complete": done == share and args.limit is None,  # this process's whole share of the factorial
                      "end_unix_s": time.time(), "wall_time_s": round(wall, 1),
                      "cpu_time_s": round(cpu, 1), "readings_per_s": round(done / wall, 2),
                      "readings_per_cpu_s": round(done / cpu, 2),
                      "load_average_after": [round(v, 2) for v in os.getloadavg()],
                      "statuses": dict(statuses), "verdicts_over_built": {c: dict(sorted(v.items()))
                                                                           for c, v in verdicts.items()}})
        record[key] = entry
        outputs.atomic_write_text(progress, json.dumps(record, indent=1, sort_keys=True) + "\n")
        print(f"{done}/{total} readings, {wall:.0f} s, {done / wall:.1f}/s wall, {done / cpu:.1f}/s per CPU s, "
              f"load {os.getloadavg()[0]:.2f}", flush=True)
    if progress != out:  # the whole run done: now, and only now, it replaces the committed record
        outputs.atomic_write_text(out, json.dumps(record, indent=1, sort_keys=True) + "\n")
        progress.unlink()
    return 0


def run_command(args) -> int:
    """Time ``python -m qcar_lib.multiverse --full`` in a child process and record it (``--command``).

    The entry has the keys of :func:`run`'s: the wall time of the child, the CPU time of every
    process it reaped (its Dask nanny and workers included), the statuses and the verdict counts
    over the built readings, read from the summary the command wrote. A command that fails leaves
    the record as it was and returns its exit status.
    """
    from qcar_lib.publish import outputs
    from qcar_lib.studies.multiverse import readings as mr

    total = mr.n_readings()
    stem = "multiverse_all_claims" if args.all_claims else "multiverse"
    parquet = COMMAND_DIR / f"{stem}.parquet"
    COMMAND_DIR.mkdir(parents=True, exist_ok=True)
    shown = ["python", "-m", "qcar_lib.multiverse"] + (["--limit", str(args.limit)] if args.limit else ["--full"]) \
        + (["--all-claims"] if args.all_claims else [])
    cmd = [sys.executable, *shown[1:], "--output", str(parquet), "--restart", "--quiet"]
    record = _read_record(args.out, "--out")
    before = [round(v, 2) for v in os.getloadavg()]
    start, t0 = time.time(), time.perf_counter()
    print(f"multiverse_full.py: timing {' '.join(shown)} (output in {str(COMMAND_DIR)!r})", flush=True)
    from qcar_lib.pipeline import child_group

    try:  # the command (and its Dask workers) in its own process group, stopped whole with this process
        proc = child_group.run_in_group(cmd, stdout=subprocess.DEVNULL)
    except child_group.Stopped as exc:
        how = "interrupted" if exc.name == "SIGINT" else f"stopped by {exc.name}"
        print(f"multiverse_full.py: {how}; {' '.join(shown)} and its workers were stopped; the record "
              f"{str(args.out)!r:.300} is unchanged", file=sys.stderr)
        return exc.status
    wall = time.perf_counter() - t0
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = used.ru_utime + used.ru_stime
    if proc.returncode != 0:
        print(f"multiverse_full.py: error: {' '.join(shown)} exited {proc.returncode}; the record "
              f"{str(args.out)!r:.300} is unchanged", file=sys.stderr)
        return proc.returncode
    summary = json.loads(parquet.with_name(f"{stem}.summary.json").read_text(encoding="utf-8"))
    done = summary["n_readings"]
    record["all_claims" if args.all_claims else "default"] = {
        "date": datetime.fromtimestamp(start, timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "command": " ".join(shown), "all_claims": bool(args.all_claims), "readings_total": total,
        "readings_done": done, "complete": done == total and args.limit is None, "cpu_count": os.cpu_count(),
        "shards": os.cpu_count(), "workers": "one Dask worker process per core (the command's default)",
        "load_average_before": before, "load_average_after": [round(v, 2) for v in os.getloadavg()],
        "start_unix_s": start, "end_unix_s": time.time(), "wall_time_s": round(wall, 1),
        "cpu_time_s": round(cpu, 1), "readings_per_s": _rate(done, wall), "readings_per_cpu_s": _rate(done, cpu),
        "statuses": dict(summary["status_counts"]),
        "verdicts_over_built": {c: {v: n for v, n in sorted(entry["counts"].items()) if v != "failed"}
                                for c, entry in summary["claims"].items()}}
    outputs.atomic_write_text(args.out, json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(f"{done}/{total} readings, {wall:.0f} s wall ({wall / 60:.1f} min), {_rate(done, wall)}/s, "
          f"CPU {cpu:.0f} s, load {before[0]:.2f} -> {os.getloadavg()[0]:.2f}; recorded in {str(args.out)!r}")
    return 0


def _identity(args, total: int) -> dict:
    """The run a record belongs to: what --merge requires equal across shards (and ``shard`` = its index)."""
    return {"shards": args.shards, "shard": args.shard, "block": args.block, "limit": args.limit,
            "all_claims": bool(args.all_claims), "readings_total": total}


def _check_shards(args, paths, parts) -> None:
    """--merge: every shard of one run (same identity, shard i in file i) and its blocks each once; else exit 1."""
    fail = lambda why: SystemExit(f"multiverse_full.py: error: --merge: {why[:500]}; expected the K shard records "  # noqa: E731
                                  f"of one run (`--shards {args.shards} --shard i`, the same --block, --limit and "
                                  "--all-claims)")
    ids = [p.get("run") for p in parts]
    lacking = [q.name for q, i in zip(paths, ids) if not isinstance(i, dict)]
    if lacking:
        raise fail(f"{', '.join(lacking)} carr{'ies' if len(lacking) == 1 else 'y'} no run identity (written before "
                   "shards recorded theirs, or not by a sharded run)")
    for q, i, ident in zip(paths, range(len(paths)), ids):
        if ident.get("shards") != args.shards or ident.get("shard") != i:
            raise fail(f"{q.name} is shard {ident.get('shard')!r} of --shards {ident.get('shards')!r}, not shard {i} "
                       f"of --shards {args.shards}")
    for field in ("block", "limit", "all_claims", "readings_total"):
        values = {q.name: ident.get(field) for q, ident in zip(paths, ids)}
        if len({json.dumps(v) for v in values.values()}) > 1:
            raise fail(f"the shards differ in {field}: " + ", ".join(f"{n} {v!r}" for n, v in values.items()))
    seen = {}
    for q, part in zip(paths, parts):
        for start in part.get("blocks_done", []):
            if start in seen:
                raise fail(f"the block starting at reading {start} is in both {seen[start]} and {q.name}")
            seen[start] = q.name
    ident = ids[0]
    n = ident["readings_total"] if ident["limit"] is None else ident["limit"]
    expected = set(range(0, n, ident["block"]))
    if set(seen) - expected:
        raise fail(f"blocks starting at {sorted(set(seen) - expected)[:10]} are not blocks of the run "
                   f"(--block {ident['block']}, {n} readings)")


def _shard_path(out: Path, i: int) -> Path:
    return out.with_name(f"{out.stem}.shard{i}.json")


def _rate(n: int, seconds: float):
    """Readings per second, or None when the time measured is 0 (the shards' rounded CPU times can be)."""
    return round(n / seconds, 2) if seconds > 0 else None


def merge(args) -> int:
    """One entry for the whole run from the shards' records (each must be complete)."""
    from qcar_lib.publish import outputs

    key = "all_claims" if args.all_claims else "default"
    paths = [_shard_path(args.out, i) for i in range(args.shards)]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise SystemExit(f"multiverse_full.py: error: --merge --shards {args.shards}: {len(missing)} shard record(s) "
                         f"missing in {str(args.out.parent)!r:.300}: {', '.join(missing)[:300]}; expected every "
                         "--shard i of the run to have finished")
    records = [_read_record(p, f"shard {i}") for i, p in enumerate(paths)]
    lacking = [p.name for p, r in zip(paths, records) if not isinstance(r.get(key), dict)]
    if lacking:
        raise SystemExit(f"multiverse_full.py: error: --merge: no {key!r} entry in {', '.join(lacking)[:300]}; "
                         f"expected the shards of a run {'with' if args.all_claims else 'without'} --all-claims")
    parts = [r[key] for r in records]
    needed = ("readings_done", "readings_total", "complete", "start_unix_s", "end_unix_s", "cpu_time_s",
              "load_average_after", "statuses", "verdicts_over_built", "command")
    bad = [f"{p.name} (no {', '.join(k for k in needed if k not in part)})" for p, part in zip(paths, parts)
           if any(k not in part for k in needed)]
    if bad:
        raise SystemExit(f"multiverse_full.py: error: --merge: {'; '.join(bad)[:400]}; expected the records of "
                         "shards that ran at least one block")
    _check_shards(args, paths, parts)
    ident = parts[0]["run"]
    n_run = ident["readings_total"] if ident["limit"] is None else ident["limit"]
    covered = sorted(b for p in parts for b in p["blocks_done"]) == list(range(0, n_run, ident["block"]))
    record = _read_record(args.out, "--out")
    done = sum(p["readings_done"] for p in parts)
    wall = max(p["end_unix_s"] for p in parts) - min(p["start_unix_s"] for p in parts)
    cpu = sum(p["cpu_time_s"] for p in parts)
    first = min(parts, key=lambda p: p["start_unix_s"])
    last = max(parts, key=lambda p: p["end_unix_s"])
    sumd = lambda name: {k: sum(p[name].get(k, 0) for p in parts) for k in parts[0][name]}  # noqa: E731
    entry = {**first, "readings_done": done,
             "complete": covered and done == first["readings_total"] and all(p["complete"] for p in parts),
             "run": {**ident, "shard": None},
             "wall_time_s": round(wall, 1), "cpu_time_s": round(cpu, 1), "readings_per_s": _rate(done, wall),
             "readings_per_cpu_s": _rate(done, cpu), "load_average_after": last["load_average_after"],
             "end_unix_s": last["end_unix_s"], "statuses": sumd("statuses"),
             "command": first["command"] + f" --shards {args.shards} (each --shard i), then --merge",
             "verdicts_over_built": {c: {v: sum(p["verdicts_over_built"][c].get(v, 0) for p in parts)
                                         for v in sorted({v for p in parts for v in p["verdicts_over_built"][c]})}
                                     for c in parts[0]["verdicts_over_built"]}}
    entry.pop("share", None)  # a shard's own share, not the run's
    entry.pop("blocks_done", None)
    if not entry["complete"] and args.out.resolve() == OUT:
        unfinished = [p.name for p, part in zip(paths, parts) if not part["complete"]]
        raise SystemExit(f"multiverse_full.py: error: --merge: {done} of {entry['readings_total']} readings "
                         f"(unfinished: {', '.join(unfinished)[:300] or 'none'}); the committed record is replaced "
                         "only by a whole run; expected every shard complete, or another --out")
    record[key] = entry
    outputs.atomic_write_text(args.out, json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(f"{done}/{entry['readings_total']} readings, {wall:.0f} s wall, {entry['readings_per_s']}/s, "
          f"complete {entry['complete']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
