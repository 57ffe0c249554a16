"""The full buildable factorial of the multiverse (A3), run once in this process and measured (issue 28).

Runs every reading of :func:`qcar_lib.studies.multiverse.readings.n_readings` through
:func:`qcar_lib.studies.multiverse.study.run` (in-process, one numba and one BLAS thread),
in blocks of whole sibling groups (readings that differ only in ``k_sign`` and
``disturbance_estimate``: the engine runs their passive and LQR loops once), and writes what it
measured to ``benchmarks/multiverse_full.json`` (``--all-claims``: the ``all_claims`` entry,
else ``default``): the date, the wall and CPU time, readings/s (wall) and readings per CPU
second (the per-core rate, what a quiet core gives), the load average before and after, the
statuses and the verdict counts over the built readings. The file is rewritten after every
block, with ``complete`` false until the last one: a run stopped early leaves a record of
what it did, never a number it did not measure. docs/multiverse.md shows the file
(``make docs``: :func:`qcar_lib.studies.multiverse.measured.full_run_markdown`).

    python benchmarks/multiverse_full.py [--all-claims] [--block 2000] [--limit N]

On a machine with several cores, ``--shards K --shard i`` (i = 0 .. K-1, K processes started
together) runs every K-th block in each process and records it in ``<out>.shard<i>.json``;
``--shards K --merge`` then writes the whole run's entry: the readings and CPU times summed,
the wall time from the earliest start to the latest end.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads: one thread per process

OUT = Path(__file__).resolve().parent / "multiverse_full.json"


def sibling_order():
    """Every reading once, whole sibling groups one after the other (group-major, strata inside)."""
    from qcar_lib.studies.multiverse import readings as mr

    ax = mr.axes()
    n_strata = math.prod(len(ax[s]) for s in mr.STRATA)
    per = mr.n_readings() // n_strata
    return [s * per + j for j in range(per) for s in range(n_strata)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--all-claims", action="store_true", help="also the refined-step runs of C8 and C9")
    ap.add_argument("--block", type=int, default=2000, help="readings per block (a multiple of 10)")
    ap.add_argument("--limit", type=int, default=None, help="stop after this many readings (a trial)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--shards", type=int, default=1, help="processes that share the run")
    ap.add_argument("--shard", type=int, default=0, help="this process's share, 0 .. shards-1")
    ap.add_argument("--merge", action="store_true", help="combine the shards' records into --out")
    args = ap.parse_args(argv)
    if args.merge:
        return merge(args)
    from qcar_lib.publish import outputs
    from qcar_lib.studies.claims import CLAIMS
    from qcar_lib.studies.multiverse import readings as mr
    from qcar_lib.studies.multiverse import study as mv

    order = sibling_order()
    total = len(order)
    if args.limit is not None:
        order = order[:args.limit]
    blocks = [order[b:b + args.block] for b in range(0, len(order), args.block)][args.shard::args.shards]
    out = args.out if args.shards == 1 else _shard_path(args.out, args.shard)
    key = "all_claims" if args.all_claims else "default"
    record = json.loads(out.read_text(encoding="utf-8")) if out.exists() and args.shards == 1 else {}
    entry = {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
             "command": "python benchmarks/multiverse_full.py" + (" --all-claims" if args.all_claims else ""),
             "all_claims": bool(args.all_claims), "readings_total": total, "readings_done": 0,
             "complete": False, "cpu_count": os.cpu_count(),
             "load_average_before": [round(v, 2) for v in os.getloadavg()], "shards": args.shards,
             "start_unix_s": time.time()}
    statuses = {s: 0 for s in mr.STATUSES}
    verdicts = {c: {} for c in CLAIMS}
    t0, c0 = time.perf_counter(), time.process_time()
    done, share = 0, sum(len(b) for b in blocks)
    for block in blocks:
        rows = mv.run(indices=block, local_workers=0, chunk_size=len(block),
                      all_claims=args.all_claims, progress=False)
        for r in rows:
            statuses[r["status"]] += 1
            if r["status"] == "built":
                for c in CLAIMS:
                    verdicts[c][r[c]] = verdicts[c].get(r[c], 0) + 1
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        done += len(rows)
        entry.update({"readings_done": done, "share": share,
                      "complete": done == share and args.limit is None,  # this process's whole share of the factorial
                      "end_unix_s": time.time(), "wall_time_s": round(wall, 1),
                      "cpu_time_s": round(cpu, 1), "readings_per_s": round(done / wall, 2),
                      "readings_per_cpu_s": round(done / cpu, 2),
                      "load_average_after": [round(v, 2) for v in os.getloadavg()],
                      "statuses": dict(statuses), "verdicts_over_built": {c: dict(sorted(v.items()))
                                                                           for c, v in verdicts.items()}})
        record[key] = entry
        outputs.atomic_write_text(out, json.dumps(record, indent=1, sort_keys=True) + "\n")
        print(f"{done}/{total} readings, {wall:.0f} s, {done / wall:.1f}/s wall, {done / cpu:.1f}/s per CPU s, "
              f"load {os.getloadavg()[0]:.2f}", flush=True)
    return 0


def _shard_path(out: Path, i: int) -> Path:
    return out.with_name(f"{out.stem}.shard{i}.json")


def merge(args) -> int:
    """One entry for the whole run from the shards' records (each must be complete)."""
    from qcar_lib.publish import outputs

    key = "all_claims" if args.all_claims else "default"
    parts = [json.loads(_shard_path(args.out, i).read_text(encoding="utf-8"))[key] for i in range(args.shards)]
    done = sum(p["readings_done"] for p in parts)
    wall = max(p["end_unix_s"] for p in parts) - min(p["start_unix_s"] for p in parts)
    cpu = sum(p["cpu_time_s"] for p in parts)
    first = min(parts, key=lambda p: p["start_unix_s"])
    last = max(parts, key=lambda p: p["end_unix_s"])
    sumd = lambda name: {k: sum(p[name].get(k, 0) for p in parts) for k in parts[0][name]}  # noqa: E731
    entry = {**first, "readings_done": done, "complete": done == first["readings_total"] and all(p["complete"] for p in parts),
             "wall_time_s": round(wall, 1), "cpu_time_s": round(cpu, 1), "readings_per_s": round(done / wall, 2),
             "readings_per_cpu_s": round(done / cpu, 2), "load_average_after": last["load_average_after"],
             "end_unix_s": last["end_unix_s"], "statuses": sumd("statuses"),
             "command": first["command"] + f" --shards {args.shards} (each --shard i), then --merge",
             "verdicts_over_built": {c: {v: sum(p["verdicts_over_built"][c].get(v, 0) for p in parts)
                                         for v in sorted({v for p in parts for v in p["verdicts_over_built"][c]})}
                                     for c in parts[0]["verdicts_over_built"]}}
    record = json.loads(args.out.read_text(encoding="utf-8")) if args.out.exists() else {}
    record[key] = entry
    outputs.atomic_write_text(args.out, json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(f"{done}/{entry['readings_total']} readings, {wall:.0f} s wall, {done / wall:.1f}/s, complete {entry['complete']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
