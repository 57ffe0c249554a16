"""Compile the simulator's kernels once, into numba's cache, before any parallel work.

``make figures``, ``make test`` and ``make check`` run this first (the Makefile's ``warm`` step, a
stamp under ``.venv/numba-cache``, redone when ``qcar_lib`` changes). numba's cache folder is
``NUMBA_CACHE_DIR`` (the Makefile exports ``.venv/numba-cache`` of the checkout), so every later
process -- two notebooks at a time, the test session and its subprocesses -- loads the compiled
kernels instead of compiling them again, each on its own. Every entry point of
:mod:`qcar_lib.sim._kernel` is reached on the three controllers of Chapter 5, observed and not: a
single run (``run_one``), a batch of roads on the calling thread (``run_blocks_serial``) and in
threads (``run_blocks``), and a batch of loops (``run_loops``; threads only with more than one
numba thread). The runs are short (0.2 s of simulated time): compiling is the cost, not running.
:func:`warm_direct_calls` reaches the variants that no simulation reaches but the tests, the
benchmarks and Chapter 5 call directly (writable road columns, a kernel helper called from Python,
the C9 fixed-step recursion): a test session then compiles nothing (tests/conftest.py reports
every kernel a session compiled; benchmarks/bench_simulate.py's own chains are compiled per run
by design, ``cache=False``).

Usage: ``python environment/warm_kernels.py`` (prints the seconds it took).
"""

from __future__ import annotations

import os
import time
import warnings

from pathlib import Path

t0 = time.perf_counter()
# the Makefile's folder when run by hand too (before numba is imported): without it numba would
# compile into the __pycache__ folders beside the sources, which the other processes of make and the tests do not read
os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".venv" / "numba-cache"))

from qcar_lib.sim.design import loop_for, make_design, thesis_roads  # noqa: E402
from qcar_lib.model.road import rp1  # noqa: E402
from qcar_lib.sim.budget import RoadOutsideSpan  # noqa: E402
from qcar_lib.sim.simulate import simulate, simulate_batch  # noqa: E402

T_END = 0.2  # s of simulated time per warm run


def main() -> float:
    """Reach every compiled entry point once; returns the wall time since the start, s."""
    with warnings.catch_warnings():
        # the warm runs end (T_END) before the roads start: compiling is the point, not the response
        warnings.simplefilter("ignore", RoadOutsideSpan)
        return _warm()


def _warm() -> float:
    design = make_design()
    road = thesis_roads()["RP1"]
    few = [rp1(h) for h in (0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16)]  # >= 8 roads: one block
    many = [rp1(0.01 + 1e-4 * i) for i in range(600)]  # enough blocks for the threaded walk
    for controller in ("passive", "lqr", "pismc"):
        for observed in ((False, True) if controller != "passive" else (True,)):
            loop = loop_for(design, controller, observed=observed)
            simulate(loop, road, t_end=T_END)
            simulate_batch(loop, few, t_end=T_END)
            simulate_batch(loop, few, t_end=T_END, metrics_only=True)
            simulate_batch(loop, many, t_end=T_END, metrics_only=True)
    loops = [loop_for(design, "pismc")] * 64  # a batch of loops (one per parallel iteration)
    simulate_batch(loops, road, t_end=T_END, metrics_only=True)
    simulate_batch(loops[:2], road, t_end=T_END)
    warm_direct_calls(design, road)
    return time.perf_counter() - t0


def warm_direct_calls(design, road) -> None:
    """The compiled functions' variants called from Python, not through :func:`simulate` (see the module's docstring)."""
    import numpy as np

    from qcar_lib.sim import _kernel, _road_rates, _signals, integrator
    from qcar_lib.sim import simulate as _sim
    from qcar_lib.studies.chapter5.runs import simulate_switching

    ts = np.arange(0.0, 0.2, 1e-3)
    a, t1, t2 = np.full((2, 1), 0.1), np.full((2, 1), 0.05), np.full((2, 1), 0.1)  # writable columns (the tests')
    _road_rates.bump_family_rates(np.empty((ts.size, 2)), a, t1, t2, ts, False)
    _road_rates.bump_family_rates_threads(np.empty((ts.size, 2)), a, t1, t2, ts, False, 2)
    _road_rates._bump_rates_stripe(np.empty((ts.size, 2)), a, t1, t2, ts, False, 0, 1)
    _signals._peak_and_squares(np.zeros(9))
    loop = loop_for(design, "pismc")
    P = _sim._shared_matrices(loop)  # the kernel's arrays as benchmarks/bench_simulate.py builds them
    K = _sim._kernel_arrays(integrator.stepper_cached(P, loop.delta, 1e-3), P, loop.delta, True)
    _kernel.takes_padded_step(tuple(K[k] for k in _kernel.ARRAYS), 1, 0)
    simulate_switching(loop, road, T_END, switching="layer")  # C9's recursion (chapter5.compute)


if __name__ == "__main__":
    s = main()
    print(f"warm: the simulator's kernels are compiled (or loaded from {os.environ.get('NUMBA_CACHE_DIR', 'the __pycache__ folders beside the sources')}) in {s:.1f} s")
