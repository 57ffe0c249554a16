"""The explorer's latency (issue 27): from a changed value to the figure redrawn, against the targets.

Run by ``make bench`` (one BLAS/numba thread, as ``make explore``'s kernel). The app of
``qcar_lib.studies.explorer`` is driven in this process as the kernel drives it: each move sets one
control, the render runs (design, simulations, verdicts, drawing the Agg figure with its artists
updated in place, transfer: the PNG encoding and the image widget's new value). The split and the
total are timed per move; median and 95th percentile are reported against the targets
(median <= 150 ms, p95 <= 300 ms) with the machine's load (``os.getloadavg``) and this process's
CPU time per move (``cpu_total``: what a move costs whatever the load). Writes
``results/bench_explorer.json``. The browser's own share (the PNG over the websocket and its
decoding) is not in these numbers: tests/test_explorer_browser.py checks the page in a real
browser but does not time it.

    python benchmarks/bench_explorer.py [--rounds N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import warnings

import numpy as np

TARGET_MEDIAN_MS = 150.0
TARGET_P95_MS = 300.0

#: the moves of one round: (control, value), each a change from the previous setting
MOVES = [("rho", 10.0), ("rho", 1e3), ("rho", 1e5), ("delta", 30.0), ("delta", 15.0), ("k_sign", "lqr"),
         ("k_sign", "as_printed"), ("mb", 320.0), ("mb", 290.0), ("sensors", "full_state"),
         ("sensors", "acceleration_travel_and_body_displacement"), ("rho", 3.0), ("bump_height", 0.05),
         ("bump_height", 0.1), ("gamma", 3.0), ("gamma", 1.5)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of the moves (16 each)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    from qcar_lib.studies import explorer, explorer_app
    from qcar_lib.publish import outputs

    threads = explorer.limit_blas_threads(1)
    app = explorer_app.Explorer(schedule=lambda cb: cb())  # each move renders at once (no burst here)
    for name, value in MOVES:  # warm-up: JIT and caches
        app.set(**{name: value})
    rows = []
    for _ in range(args.rounds):
        for name, value in MOVES:
            app.set(**{name: value})
            if app.error:
                raise SystemExit(f"bench move {name}={value!r} was refused: {app.error}")
            rows.append({"move": f"{name}={value}", **{k: 1e3 * v for k, v in app.timings.items()}})
    # cpu_total: this process's CPU seconds per move, what the move costs whatever the machine's load
    parts = ("design", "simulations", "verdicts", "drawing", "transfer", "total", "cpu_total")
    stats = {p: {"median_ms": statistics.median(r[p] for r in rows),
                 "p95_ms": float(np.percentile([r[p] for r in rows], 95))} for p in parts}
    load = os.getloadavg()
    ok = stats["total"]["median_ms"] <= TARGET_MEDIAN_MS and stats["total"]["p95_ms"] <= TARGET_P95_MS
    print(f"explorer latency over {len(rows)} moves (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, "
          f"{os.cpu_count()} cores, BLAS threads {threads}):")
    print(f"  {'part':<12}{'median ms':>10}{'p95 ms':>10}")
    for p in parts:
        print(f"  {p:<12}{stats[p]['median_ms']:>10.1f}{stats[p]['p95_ms']:>10.1f}")
    print(f"  targets: median <= {TARGET_MEDIAN_MS:g} ms, p95 <= {TARGET_P95_MS:g} ms: {'met' if ok else 'NOT met'}")
    outputs.write_results("bench_explorer", {"moves": len(rows), "load_average": list(load), "cpu_count": os.cpu_count(),
                                             "blas_threads": threads, "stats": stats,
                                             "targets_ms": {"median": TARGET_MEDIAN_MS, "p95": TARGET_P95_MS},
                                             "targets_met": ok})
    return 0  # a report, not a gate: a busy machine must not fail `make bench` (the verdict is printed and saved)


if __name__ == "__main__":
    sys.exit(main())
