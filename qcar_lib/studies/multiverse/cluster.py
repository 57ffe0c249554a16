"""How the multiverse scales: a Dask task's own cost, and one sample run in-process and on clusters.

:func:`task_overhead` measures what a task costs beyond its readings (an empty chunk's round trip
through the scheduler, per task); :func:`measure` runs one fixed sample of readings in this
process, on a :class:`distributed.LocalCluster` of 1 and of 2 workers, and on a scheduler with
separate worker processes (the ``dask scheduler`` and ``dask worker`` commands started as
subprocesses on 127.0.0.1), each timed with the machine's load (``os.getloadavg``) before and after.
The efficiency of a run on ``W`` workers is its speedup over the same kind of run on one worker,
divided by ``W``. :func:`cluster_markdown` renders the measured numbers for docs/multiverse.md
(``make docs``); benchmarks/bench_multiverse_cluster.py runs :func:`measure` and writes them to
benchmarks/multiverse_cluster.json.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["task_overhead", "measure", "predictions", "cluster_markdown", "committed_block", "MEASURED"]

#: where benchmarks/bench_multiverse_cluster.py writes its measurement, relative to the checkout
MEASURED = "benchmarks/multiverse_cluster.json"

def task_overhead(client, n_tasks: int = 400) -> float:
    """Seconds a Dask task costs beyond its readings: ``n_tasks`` empty chunks, submitted and gathered.

    Parameters
    ----------
    client : distributed.Client
        A client of the cluster to measure.
    n_tasks : int
        Empty tasks to time.

    Returns
    -------
    float
        Wall-clock seconds per task (s).
    """
    from distributed import wait

    from .readings import evaluate_chunk

    wait(client.map(evaluate_chunk, [[] for _ in range(8)], pure=False))  # warm: the function shipped
    t0 = time.perf_counter()
    futures = client.map(evaluate_chunk, [[] for _ in range(n_tasks)], pure=False)
    client.gather(futures)
    return (time.perf_counter() - t0) / n_tasks


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _timed(label: str, workers: int, fn) -> dict:
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    n = fn()
    el = time.perf_counter() - t0
    return {"run": label, "workers": workers, "readings": n, "seconds": el, "readings_per_s": n / el,
            "load_before": load0, "load_after": os.getloadavg()[0]}


def _separate_processes(n_workers: int, limit: int, chunk_size: int, seed: int) -> dict:
    """``dask scheduler`` and ``n_workers`` ``dask worker`` processes on 127.0.0.1; the sample run on them."""
    from distributed import Client

    from .study import ONE_THREAD, run

    dask = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, **ONE_THREAD}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--dashboard-address", ":0", "--no-show"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs += [subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--nworkers", "1",
                                    "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL) for _ in range(n_workers)]
        with Client(address, timeout=60) as client:
            client.wait_for_workers(n_workers, timeout=120)
            run(limit=8, seed=seed, scheduler=address, chunk_size=1)  # warm: imports and compiles on the workers
        return _timed("dask scheduler + dask worker processes", n_workers,
                      lambda: len(run(limit=limit, seed=seed, scheduler=address, chunk_size=chunk_size)))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def measure(limit: int = 1000, seed: int = 2005, chunk_size: int | None = None) -> dict:
    """The sample of ``limit`` readings run in-process, on LocalClusters of 1 and 2, and on separate processes.

    Parameters
    ----------
    limit : int
        Readings of the sample (the first of the seeded order).
    seed : int
        Seed of the order.
    chunk_size : int, optional
        Readings per task (default :func:`~qcar_lib.studies.multiverse.study.default_chunk_size`).

    Returns
    -------
    dict
        ``runs`` (each: ``run``, ``workers``, ``readings``, ``seconds``, ``readings_per_s``,
        ``load_before``, ``load_after``, ``speedup`` over the one-worker run of its kind and
        ``efficiency`` = speedup / workers), ``task_overhead_s`` (per task, LocalCluster of one
        worker), ``per_reading_s`` (in-process), ``cpu_count``, ``limit``, ``seed``, ``when`` (UTC)
        ``n_full_factorial`` (what :func:`predictions` scales to) and ``code`` (the hash of the package's
        sources measured, :func:`qcar_lib.publish.provenance.library_hash`).
    """
    from distributed import Client, LocalCluster

    from . import readings
    from ...publish.provenance import library_hash
    from .study import CHUNK_MAX, _chunks, _run_on_cluster, _sibling_sorted, default_chunk_size, one_thread_environ, run

    with one_thread_environ(overwrite=True):  # inherited by the LocalCluster's worker processes
        run(limit=8, seed=seed, local_workers=0)  # warm: compiles in this process
        runs = [_timed("in-process", 1, lambda: len(run(limit=limit, seed=seed, local_workers=0,
                                                           chunk_size=chunk_size)))]
        overhead = None
        for w in (1, 2):
            with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
                    Client(cl) as client:
                size = chunk_size or default_chunk_size(limit, w)
                if w == 1:
                    overhead = task_overhead(client)
                _run_on_cluster(client, [[int(i)] for i in readings.reading_order(seed)[:8]], None, False, 0)  # warm
                # the chunks run() makes: sibling groups together
                chunks = list(_chunks(_sibling_sorted(readings.reading_order(seed)[:limit].tolist()), size))
                runs.append(_timed("LocalCluster", w,
                                   lambda: len(_run_on_cluster(client, chunks, None, False, 0))))
        for w in (1, 2):
            runs.append(_separate_processes(w, limit, chunk_size or default_chunk_size(limit, w), seed))
    for r in runs:
        one = next(x for x in runs if x["run"] == r["run"] and x["workers"] == 1)
        r["speedup"] = one["seconds"] / r["seconds"]
        r["efficiency"] = r["speedup"] / r["workers"]
    return {"limit": limit, "seed": seed, "chunk_size": chunk_size, "chunk_max": CHUNK_MAX, "cpu_count": os.cpu_count(),
            "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "runs": runs, "task_overhead_s": overhead,
            "per_reading_s": runs[0]["seconds"] / runs[0]["readings"], "n_full_factorial": readings.n_readings(),
            "code": library_hash()}


def predictions(data: dict, workers=(1, 2, 8, 32, 128)) -> dict:
    """The buildable factorial's time on ``W`` cores of this speed, from the measured per-core rate.

    The per-core rate is the best one-worker rate measured (in-process or a cluster of one); the
    time on ``W`` cores is ``n / (rate * W * e)``, once with every core at that rate (``e = 1``) and
    once at the lowest 2-worker efficiency measured (``e``: what the busiest run here gave).

    Parameters
    ----------
    data : dict
        :func:`measure` output.
    workers : sequence of int
        Core counts.

    Returns
    -------
    dict
        ``per_core_readings_per_s``, ``lowest_efficiency``, ``ideal_s`` and ``at_lowest_efficiency_s``
        (core count -> s).
    """
    rate = max(r["readings_per_s"] for r in data["runs"] if r["workers"] == 1)
    eff = min(r["efficiency"] for r in data["runs"] if r["workers"] > 1)
    n = data["n_full_factorial"]
    return {"per_core_readings_per_s": rate, "lowest_efficiency": eff,
            "ideal_s": {w: n / (rate * w) for w in workers},
            "at_lowest_efficiency_s": {w: n / (rate * w * (eff if w > 1 else 1.0)) for w in workers}}


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def cluster_markdown(data: dict) -> str:
    """The measured numbers of :func:`measure` as the docs/multiverse.md block (a table and a sentence).

    Parameters
    ----------
    data : dict
        :func:`measure` output (benchmarks/multiverse_cluster.json).

    Returns
    -------
    str
        Markdown.
    """
    lines = [f"Measured {data['when']} on this machine ({data['cpu_count']} cores, shared) by "
             f"`benchmarks/bench_multiverse_cluster.py`: the first {data['limit']:,} readings of the order "
             f"(seed {data['seed']}), default claims"
             + (f", code `{data['code'][:12]}` (sha256 of the package's sources)." if data.get("code") else "."), "",
             "| run | workers | seconds | readings/s | speedup | efficiency | load (1 min) before → after |",
             "|---|---|---|---|---|---|---|"]
    for r in data["runs"]:
        lines.append(f"| {r['run']} | {r['workers']} | {r['seconds']:.1f} | {r['readings_per_s']:.1f} | "
                     f"{r['speedup']:.2f} | {r['efficiency']:.0%} | {r['load_before']:.2f} → {r['load_after']:.2f} |")
    pr = predictions(data)
    over = data["task_overhead_s"]
    span = ", ".join(f"{_duration(pr['ideal_s'][w])}–{_duration(pr['at_lowest_efficiency_s'][w])} on {w}"
                     for w in (2, 8, 32, 128))
    lines += ["", f"A Dask task costs {1e3 * over:.1f} ms beyond its readings (an empty chunk's round trip, "
              f"LocalCluster of one worker) against {1e3 * data['per_reading_s']:.1f} ms per reading in-process, "
              f"so a chunk of {data['chunk_max']} readings (the most a task takes by default) would spend "
              f"{over / (over + data['chunk_max'] * data['per_reading_s']):.1%} of its time on the task itself. "
              f"At the best one-worker rate measured, {pr['per_core_readings_per_s']:.1f} readings/s per core, the "
              f"{data['n_full_factorial']:,} readings of the buildable factorial would take "
              f"{_duration(pr['ideal_s'][1])} on one core and {span} cores of this speed: the first figure with "
              f"every core at that rate, the second at the lowest 2-worker efficiency measured here "
              f"({pr['lowest_efficiency']:.0%}). This machine's 2 cores are shared with other work (the load "
              "above), so its efficiencies are lower bounds; a dedicated machine's own is not measured here."]
    return "\n".join(lines)


def committed_block(root=None) -> str:
    """The docs/multiverse.md block from the committed measurement (:data:`MEASURED`).

    Parameters
    ----------
    root : str or os.PathLike, optional
        The checkout (default: this one).

    Returns
    -------
    str
        :func:`cluster_markdown` of the measurement.
    """
    import json

    from ...publish.outputs import repo_root

    root = Path(root) if root is not None else repo_root()
    return cluster_markdown(json.loads((root / MEASURED).read_text(encoding="utf-8")))
