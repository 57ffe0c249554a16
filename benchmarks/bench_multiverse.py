"""The multiverse engine's rate (issue 28) beside the batch kernel's, measured in one run on a fixed sample.

Run by ``make bench`` (after bench_simulate.py, whose ``results/benchmark.json`` it extends with
a ``multiverse`` entry, keeping every other key) or alone::

    python benchmarks/bench_multiverse.py [--groups 500] [--repeats 3] [--docs]

The sample is fixed: the sibling groups (the ten readings that differ only in ``k_sign`` and
``disturbance_estimate``) of the first ``--groups`` readings of the seeded order, 5,000 readings
by default: the full factorial is made of such groups, so the rate predicts it. Measured, side by
side in this process (one numba thread, one BLAS thread): the engine
(:func:`qcar_lib.studies.multiverse.readings.evaluate_chunk`) on the sample, median of
``--repeats`` (the first repeat pays the design memos' misses); the simulations it ran
(every lane of every ``simulate``/``simulate_batch`` call, counted); the batch kernel's
simulations/s on the default PISMC loop (RP1, 5 s), stored and metrics only; the reference
path (:func:`~qcar_lib.studies.multiverse.readings.evaluate`, one reading at a time) on the
first 300 readings of the sample; and the engine with one and with two BLAS threads while a
CPU hog (``while 1: pass``) keeps the other core busy. The load average is recorded. With
``--docs`` the entry also goes to ``benchmarks/bench_multiverse.json`` and the
``multiverse-rate`` block of docs/multiverse.md.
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


def sample(groups: int) -> list[int]:
    """The sibling groups of the first ``groups`` readings of the seeded order (10 readings each)."""
    from qcar_lib.studies.multiverse import readings as mr

    ax = mr.axes()
    n_strata = math.prod(len(ax[s]) for s in mr.STRATA)
    per = mr.n_readings() // n_strata
    seen, out = set(), []
    for i in mr.reading_order(2005).tolist():
        if i % per in seen:
            continue
        seen.add(i % per)
        out += [s * per + i % per for s in range(n_strata)]
        if len(seen) == groups:
            return out
    return out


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
    ap.add_argument("--groups", type=int, default=500, help="sibling groups in the sample (10 readings each)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--reference", type=int, default=300, help="readings timed through evaluate, one at a time")
    ap.add_argument("--blas", type=int, default=300, help="readings of the BLAS comparison (0: skip it)")
    ap.add_argument("--docs", action="store_true", help="also write benchmarks/bench_multiverse.json and the docs block")
    args = ap.parse_args(argv)
    from qcar_lib.publish import outputs
    from qcar_lib.publish.md_tables import update_readme
    from qcar_lib.studies.multiverse import measured
    from qcar_lib.studies.multiverse import readings as mr

    load_before = [round(v, 2) for v in os.getloadavg()]
    idx = sample(args.groups)
    mr.evaluate_chunk(idx[:10])  # compile and import once: a run's start, not its rate
    runs = []
    for _ in range(args.repeats):
        with _Count() as count:
            wall, cpu, rows = _timed(lambda: mr.evaluate_chunk(idx))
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
             "sample": {"readings": len(idx), "built": built, "groups": args.groups,
                        "description": f"the sibling groups of the first {args.groups} readings of the seeded order"},
             "engine": {"repeats": args.repeats, "runs": runs, "readings_per_s": len(idx) / med["wall_s"],
                        "readings_per_cpu_s": len(idx) / med["cpu_s"],
                        "simulations_per_reading": med["simulations"] / len(idx),
                        "simulations_per_s": med["simulations"] / med["wall_s"]},
             "reference": {"readings": len(ref_idx), "readings_per_s": len(ref_idx) / ref_wall,
                           "readings_per_cpu_s": len(ref_idx) / ref_cpu},
             "kernel": kern}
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
