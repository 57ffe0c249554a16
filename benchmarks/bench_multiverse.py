"""The multiverse engine's rate (issue 28) beside the batch kernel's, measured in one run on a fixed sample.

Run by ``make bench`` (after bench_simulate.py, whose ``results/benchmark.json`` it extends with
a ``multiverse`` entry, keeping every other key) or alone::

    python benchmarks/bench_multiverse.py [--stretches 5] [--repeats 3] [--docs]

The sample is fixed: ``--stretches`` stretches of 1,000 consecutive readings of the full run's order
(``benchmarks/multiverse_full.py``'s ``sibling_order``: whole sibling groups, one after the other),
at seeded offsets, 5,000 readings by default, run in chunks of 500: the full factorial is visited
that way, so the rate predicts it. Measured, side by side in this process (one numba thread, one
BLAS thread): the engine (:func:`qcar_lib.studies.multiverse.readings.evaluate_chunk`) on the
sample, its memos of designs and runs cleared before each of ``--repeats`` repeats, median (the
first repeat also pays the observer's pole placements, which stay memoised in the process, as in a
full run, where the 768 placements are paid once: measured apart, ``placements``); the
simulations it ran (every lane of every ``simulate``/``simulate_batch`` call, counted); the same
sample over two processes started together (each half of the stretches: the rate of the full run's
``--shards 2``); with every claim (``all_claims=True``, C8 and C9 run) on the first ``--all-claims``
readings; the batch kernel's simulations/s on the default PISMC loop (RP1, 5 s), stored and metrics
only; the reference path (:func:`~qcar_lib.studies.multiverse.readings.evaluate`, one reading at a
time) on the first 300 readings of the sample; and the engine with one and with two BLAS threads
while a CPU hog (``while 1: pass``) keeps the other core busy. The load average is recorded. With
``--docs`` the entry also goes to ``benchmarks/bench_multiverse.json`` and the ``multiverse-rate``
block of docs/multiverse.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads

ROOT = Path(__file__).resolve().parents[1]


#: readings of one stretch of the sample, and of one chunk of the engine
STRETCH = 1000
CHUNK = 500


def sample(stretches: int) -> list[int]:
    """``stretches`` stretches of :data:`STRETCH` consecutive readings of the full run's order, at seeded offsets."""
    import numpy as np

    from multiverse_full import sibling_order

    order = sibling_order()
    rng = np.random.default_rng(2005)
    offsets = sorted(int(o) * STRETCH for o in rng.choice(len(order) // STRETCH, size=stretches, replace=False))
    return [i for o in offsets for i in order[o:o + STRETCH]]


def run_chunks(indices, all_claims: bool = False) -> list[dict]:
    """The engine on ``indices`` in chunks of :data:`CHUNK`, its design and run memos cleared first."""
    from qcar_lib.studies.multiverse import readings as mr

    mr.clear_memos()
    rows = []
    for b in range(0, len(indices), CHUNK):
        rows += mr.evaluate_chunk(indices[b:b + CHUNK], all_claims=all_claims)
    return rows


def placements_cost() -> dict:
    """The observer's pole placements of the full factorial: how many distinct inputs, and their time cold (s)."""
    import math as _m

    from qcar_lib.sim import observer
    from qcar_lib.studies.multiverse import readings as mr

    ax = mr.axes()
    bound = _m.prod(len(ax[a]) for a in mr.OBSERVER_AXES + ("observer_gain_structure",))
    return {"distinct_inputs_bound": bound, "memo_size": observer.PLACE_MEMO_SIZE}


def _worker(k: int, stretches: int) -> int:
    """One of the two processes of :func:`two_processes`: its half of the stretches; prints its times as JSON."""
    idx = sample(stretches)
    mine = [i for s in range(k, stretches, 2) for i in idx[s * STRETCH:(s + 1) * STRETCH]]
    from qcar_lib.studies.multiverse import readings as mr

    run_chunks(mine)  # compile, import and place the observers' poles once (kept in the process, as in a shard)
    t0 = time.time()
    wall, cpu, _ = _timed(lambda: run_chunks(mine))
    print(json.dumps({"readings": len(mine), "start": t0, "end": t0 + wall, "cpu_s": cpu}), flush=True)
    return 0


def two_processes(stretches: int) -> dict:
    """The sample over two processes started together (each half of the stretches): readings/s over both."""
    procs = [subprocess.Popen([sys.executable, __file__, "--worker", str(k), "--stretches", str(stretches)],
                              stdout=subprocess.PIPE, text=True) for k in (0, 1)]
    outs = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError(f"a worker of the two-process run failed: exit {[p.returncode for p in procs]}")
    n = sum(o["readings"] for o in outs)
    wall = max(o["end"] for o in outs) - min(o["start"] for o in outs)
    return {"processes": 2, "readings": n, "wall_s": wall, "readings_per_s": n / wall,
            "cpu_s": sum(o["cpu_s"] for o in outs)}


class _Count:
    """Counts the simulations (lanes) of every ``simulate``/``simulate_batch`` call while installed."""

    def __init__(self):
        from qcar_lib.sim import simulate as sim

        self.sim, self.real, self.n = sim, sim._simulate_batch, 0

    def __enter__(self):
        def counting(loops, roads, *a, **kw):
            n_l = len(loops) if isinstance(loops, (list, tuple)) else 1
            n_r = len(roads) if isinstance(roads, (list, tuple)) else 1
            self.n += max(n_l, n_r)
            return self.real(loops, roads, *a, **kw)

        self.sim._simulate_batch = counting
        return self

    def __exit__(self, *exc):
        self.sim._simulate_batch = self.real


def _timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t, time.process_time() - c, out


def kernel_rates(n: int = 1000, n_stored: int = 200, repeats: int = 3) -> dict:
    """The batch kernel's simulations/s on the default PISMC loop, RP1, 5 s: stored runs (``n_stored``, the
    trajectories kept, as the engine's runs) and metrics only (``n``)."""
    from qcar_lib.model.road import rp1
    from qcar_lib.sim.design import loop_for, make_design
    from qcar_lib.sim.simulate import simulate_batch

    loop = loop_for(make_design(), "pismc")
    roads = [rp1(0.1 * (1 + k / n)) for k in range(n)]
    out = {"simulations": n, "simulations_stored": n_stored, "loop": "plant + observer + PISMC, default reading", "road": "RP1 family", "t_end_s": 5.0}
    for name, mo, m in (("stored_sims_per_s", False, n_stored), ("metrics_only_sims_per_s", True, n)):
        simulate_batch(loop, roads[:8], t_end=5.0, metrics_only=mo)  # warm
        times = [_timed(lambda: simulate_batch(loop, roads[:m], t_end=5.0, metrics_only=mo))[0] for _ in range(repeats)]
        out[name] = m / statistics.median(times)
    return out


def blas_comparison(indices) -> dict:
    """The engine with one and with two BLAS threads, the other core kept busy by a CPU hog."""
    from qcar_lib.studies.explorer import limit_blas_threads
    from qcar_lib.studies.multiverse import readings as mr

    hog = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
    try:
        out = {"readings": len(indices)}
        for name, n in (("two_threads_readings_per_s", 2), ("one_thread_readings_per_s", 1)):
            limit_blas_threads(n)
            wall, _, _ = _timed(lambda: mr.evaluate_rows(indices))
            out[name] = len(indices) / wall
    finally:
        hog.kill()
        hog.wait()
        limit_blas_threads(1)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stretches", type=int, default=5, help=f"stretches of {STRETCH} readings in the sample")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--reference", type=int, default=300, help="readings timed through evaluate, one at a time")
    ap.add_argument("--blas", type=int, default=300, help="readings of the BLAS comparison (0: skip it)")
    ap.add_argument("--all-claims", type=int, default=1000, help="readings run with every claim (0: skip it)")
    ap.add_argument("--two", action="store_true", default=True, help=argparse.SUPPRESS)
    ap.add_argument("--no-two", dest="two", action="store_false", help="skip the two-process run")
    ap.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--docs", action="store_true", help="also write benchmarks/bench_multiverse.json and the docs block")
    args = ap.parse_args(argv)
    if args.worker is not None:
        return _worker(args.worker, args.stretches)
    from qcar_lib.publish import outputs
    from qcar_lib.publish.md_tables import update_readme
    from qcar_lib.studies.multiverse import measured
    from qcar_lib.studies.multiverse import readings as mr

    load_before = [round(v, 2) for v in os.getloadavg()]
    idx = sample(args.stretches)
    mr.evaluate_chunk(idx[:10])  # compile and import once: a run's start, not its rate
    runs = []
    for _ in range(args.repeats):
        with _Count() as count:
            wall, cpu, rows = _timed(lambda: run_chunks(idx))
        runs.append({"wall_s": wall, "cpu_s": cpu, "simulations": count.n})
        print(f"engine: {len(idx)} readings in {wall:.1f} s ({len(idx) / wall:.1f}/s), {count.n} simulations, "
              f"load {os.getloadavg()[0]:.2f}", flush=True)
    med = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
    built = sum(r["status"] == "built" for r in rows)
    ref_idx = idx[:args.reference]
    ref_wall, ref_cpu, _ = _timed(lambda: [mr.evaluate(i) for i in ref_idx])
    kern = kernel_rates()
    entry = {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "cpu_count": os.cpu_count(),
             "load_average_before": load_before, "n_readings": mr.n_readings(),
             "sample": {"readings": len(idx), "built": built, "stretches": args.stretches,
                        "description": f"{args.stretches} stretches of {STRETCH} consecutive readings of the full "
                                       f"run's order at seeded offsets, in chunks of {CHUNK}"},
             "engine": {"repeats": args.repeats, "runs": runs, "readings_per_s": len(idx) / med["wall_s"],
                        "readings_per_cpu_s": len(idx) / med["cpu_s"],
                        "first_repeat_wall_s": runs[0]["wall_s"],
                        "simulations_per_reading": med["simulations"] / len(idx),
                        "simulations_per_s": med["simulations"] / med["wall_s"]},
             "reference": {"readings": len(ref_idx), "readings_per_s": len(ref_idx) / ref_wall,
                           "readings_per_cpu_s": len(ref_idx) / ref_cpu},
             "kernel": kern, "placements": placements_cost()}
    if args.all_claims:
        ac = idx[:args.all_claims]
        wall, cpu, arows = _timed(lambda: run_chunks(ac, all_claims=True))
        entry["all_claims"] = {"readings": len(ac), "built": sum(r["status"] == "built" for r in arows),
                               "wall_s": wall, "readings_per_s": len(ac) / wall, "readings_per_cpu_s": len(ac) / cpu}
        print(f"all claims: {len(ac)} readings in {wall:.1f} s ({len(ac) / wall:.1f}/s)", flush=True)
    if args.two:
        entry["two_processes"] = two_processes(args.stretches)
        print(f"two processes: {entry['two_processes']['readings_per_s']:.1f} readings/s", flush=True)
    if args.blas:
        entry["blas"] = blas_comparison(idx[:args.blas])
    entry["load_average_after"] = [round(v, 2) for v in os.getloadavg()]
    try:
        data = outputs.read_results("benchmark")
    except FileNotFoundError:
        data = {}
    data.pop("provenance", None)
    data["multiverse"] = entry
    outputs.write_results("benchmark", data)
    text = measured.rate_markdown(entry)
    print(text)
    if args.docs:
        outputs.atomic_write_text(ROOT / measured.RATE_FILE, json.dumps(entry, indent=1, sort_keys=True) + "\n")
        update_readme(ROOT / "docs" / "multiverse.md", {"multiverse-rate": text})
    return 0


if __name__ == "__main__":
    sys.exit(main())
