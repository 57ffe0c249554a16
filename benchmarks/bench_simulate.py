"""Benchmark of the simulation core: single runs, batches, the machine's limit, and work-precision.

Run by ``make bench``. Writes ``results/benchmark.json`` (and the same bytes to the tracked
``benchmarks/benchmark.json``, the run docs/performance.md shows), the work-precision diagram
``build/bench/fig_bench_1_work_precision.{png,svg}`` and the Speed section of docs/performance.md (between
its ``<!-- speed:start -->`` / ``<!-- speed:end -->`` markers, rendered from that JSON by
:func:`bench_readme.speed_section`). Everything is measured in
this one run, on this machine, side by side: medians of repeated runs, and every ratio
from two numbers of the same run. The machine is shared, so the run records its load
(``os.getloadavg``) and measures the single run and the batch twice, once as it finds
the machine and once with a CPU hog (``while 1: pass``, one core) that it starts and stops.

Loop of the timing targets: plant + observer + PISMC (the Chapter 5 loop under the
default reading), RP1, 5 s, ``dt`` = 1 ms.

Work-precision (:mod:`work_precision`): every method integrates the same pre-assembled loop,
``z' = M z + N r(t) + E phi(Sz z)`` (:class:`qcar_lib.sim.loop.Loop`), restarted at the road's
kinks, sweeping its accuracy knob; error = the largest relative error of the criteria's peaks
and RMS values against a tight DOP853 reference.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
import tracemalloc
from datetime import date
from pathlib import Path

import numpy as np
from numba import get_num_threads, njit, prange

import work_precision as wpm
from bench_readme import README_DATA, SPEED_PAGE, speed_section, update_readme
from qcar_lib.sim import _kernel, integrator
from qcar_lib.publish import outputs, provenance
from qcar_lib.sim import simulate as _sim
from qcar_lib.model.options import OPTIONS
from qcar_lib.model.road import Bump, BumpRoad, rp1
from qcar_lib.sim.simulate import simulate, simulate_batch
from qcar_lib.sim.design import loop_for, make_design

T_END = 5.0
FIGURES_WARM_RUNS = 3  # warm `make figures` runs; the median one is reported (odd: a run, not a mean)


# ---------------------------------------------------------------- timing helpers
def median_time(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def machine():
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"platform": f"{platform.system()} {platform.machine()}", "cpu": cpu or "unknown",
            "cpu_count": os.cpu_count(), "numba_threads": get_num_threads(),
            "python": sys.version.split()[0], "numpy": np.__version__}


def load():
    return [round(v, 2) for v in os.getloadavg()]


# ---------------------------------------------------------------- the machine's limit
@njit(cache=True, parallel=True, fastmath={"reassoc", "contract"})
def _matvec_blocks(PhiT, zb, steps):  # pragma: no cover - compiled
    """The batch kernel's main work alone: ``z <- Phi z`` for (nblocks, nz, 128) states, ``steps`` times."""
    nblk, nz, w = zb.shape
    for blk in prange(nblk):
        z = zb[blk].copy()
        zn = np.empty((nz, w))
        for _ in range(steps):
            for i in range(nz):
                for b in range(w):
                    zn[i, b] = 0.0
            for k in range(nz):
                for i in range(nz):
                    c = PhiT[k, i]
                    for b in range(w):
                        zn[i, b] += c * z[k, b]
            for i in range(nz):
                for b in range(w):
                    z[i, b] = zn[i, b]
        zb[blk] = z


def flops_per_step(loop):
    """Floating point operations of one scenario-step of the compiled kernel (metrics only, no noise).

    Counted from :func:`qcar_lib.sim._kernel._step`, ``_block`` and ``_accumulate`` as they run
    (a fused multiply-add counts 2; the zero coefficients that ``_dot_lanes`` skips are not
    counted): road forcing 5 nz, ``Phi z`` 2 nz^2, sliding-variable stages 4 nz + 30 (three
    divisions among them), ``E psi`` forcing 6 nz, divergence check 3 nz, next sigma 2 nnz(Sz),
    four outputs sum_o (2 nnz(Yz[o]) + 8).
    """
    nz = loop.nz
    sigma = 2 * int(np.count_nonzero(loop.Sz))
    outputs_ = sum(2 * int(np.count_nonzero(row)) + 8 for row in np.reshape(loop.Yz, (4, nz)))
    f = 5 * nz + 2 * nz * nz + 3 * nz + sigma + outputs_
    if loop.nonlinear:
        f += 4 * nz + 30 + 6 * nz
    return f


def machine_flop_rate(nz, repeat=3):
    """Achieved flop rate of a numba kernel of the batch's shape (``Phi z`` on 128-wide blocks), flop/s."""
    rng = np.random.default_rng(0)
    PhiT = np.ascontiguousarray(rng.standard_normal((nz, nz)) * (0.3 / nz))
    zb = rng.standard_normal((2 * get_num_threads() * 8, nz, 128))
    steps = 2000
    _matvec_blocks(PhiT, zb.copy(), 2)
    t, _ = median_time(lambda: _matvec_blocks(PhiT, zb, steps), repeat)
    return zb.shape[0] * 128 * steps * 2 * nz * nz / t


# ---------------------------------------------------------------- a single run's floor
_b = _kernel._borrow


# not cached on disk: numba keys a cached function on its own file only, so a changed
# qcar_lib/sim/_kernel.py (whose step this inlines) would leave a stale chain behind; compiled per run
@njit(cache=False, fastmath=_kernel._FLAGS, error_model="numpy")
def _step_chain(Mo, ra, rm, rb):  # pragma: no cover - compiled
    """A single run's chain and nothing else: the kernel's step for one scenario, the copy, the next sigma.

    The step ``_block`` takes for one scenario (:func:`qcar_lib.sim._kernel._step_padded` when the
    loop has padded arrays, else :func:`qcar_lib.sim._kernel._step` at width 1), inlined as there,
    on borrowed views as there, without the outputs' sums, the divergence check, the stored
    trajectory and every line of Python around the kernel. Returns the end state:
    :func:`step_chain_floor` checks that it is a single run's to the bit (the same arithmetic
    in the same order).
    """
    M = _kernel.borrowed_arrays(Mo)
    nz = M[0].shape[1]
    padded = _kernel.takes_padded_step(M, 1, 0)  # _block's own rule: one scenario, no noise
    ns = _kernel._NP if padded else nz
    start = np.zeros(ns)  # two allocations, as in _block
    end = np.zeros(ns)
    zb_pad, zn_pad = _b(start), _b(end)
    zb = _b(start[0:nz].reshape((nz, 1)))
    zn = _b(end[0:nz].reshape((nz, 1)))
    s = np.zeros((10, 1))
    a0, a1, a2, sig = _b(s[0]), _b(s[1]), _b(s[2]), _b(s[3])
    nk = _b(s[4:5])  # no noise: p = 0, never read
    work = (_b(s[5]), _b(s[6]), _b(s[7]), _b(s[8]), _b(s[9]))
    d = M[14][0]
    for j in range(ra.shape[0]):
        a0[0] = ra[j]
        a1[0] = rm[j]
        a2[0] = rb[j]
        if padded:
            _kernel._step_padded(zb_pad, zn_pad, sig, a0, a1, a2, 0, d, M)
        else:
            _kernel._step(zb, zn, sig, a0, a1, a2, nk, 1, 0, 0, d, M, work)
        for i in range(nz):
            zb[i, 0] = zn[i, 0]
        sig[0] = 0.0
        _kernel._dot_lanes(sig, M[13], 0, zb, nz, 1)
    out = zb[:, 0].copy()
    s[0, 0] += 0.0  # the scratch outlives its borrowed views
    start[0] += 0.0
    end[0] += 0.0
    return out


def _single_run_parts(loop, road, what):
    """A single run of ``loop`` on ``road`` and what its kernel reads: ``(run, K, M, (ra, rm, rb))``.

    The run at the default step (as every timed run here; ``run.dt`` the step it took, refined
    if the loop's boundary layer needs it), the kernel's arrays ``K`` (and ``M``, in
    ``_kernel.ARRAYS`` order) and the road rate at each step's start, middle and end. A road
    that leaves the loop at rest is refused: an end state of zeros would match anything.
    """
    run = simulate(loop, road, t_end=T_END, dt=OPTIONS["dt"][1])
    if not np.any(run.z[-1]):
        raise ValueError(f"road {road!r} leaves the loop at rest until t = {T_END} s: an end state of zeros "
                         f"cannot show that {what} the single run's arithmetic")
    P = _sim._shared_matrices(loop)
    K = _sim._kernel_arrays(integrator.stepper_cached(P, loop.delta, run.dt), P, loop.delta, True)
    t = integrator.grid(T_END, run.dt, road.edges)
    rates = _sim._step_rates(_sim._rate_evaluator([road]), t, 0, t.size - 1, run.dt)
    return run, K, tuple(K[k] for k in _kernel.ARRAYS), tuple(np.ascontiguousarray(x[0]) for x in rates)


def step_chain_floor(loop, road, repeat=41):
    """Median time (s) of :func:`_step_chain` over the run's grid: the floor of a single run with this step.

    A single run is one chain of dependent steps; this times that chain alone (see
    :func:`_step_chain`), after checking that its end state is :func:`simulate`'s to the bit.
    """
    run, K, M, (ra, rm, rb) = _single_run_parts(loop, road, "the chain is")
    ref = run.z[-1]
    end = _step_chain(M, ra, rm, rb)
    if not np.array_equal(end, ref):
        raise RuntimeError(f"the step chain's end state differs from simulate's by {np.max(np.abs(end - ref)):.3g}: "
                           "it would not time a single run's arithmetic")
    t_chain, _ = median_time(lambda: _step_chain(M, ra, rm, rb), repeat)
    return t_chain


def single_run_kernel(loop, road, repeat=41):
    """Median time (s) of a single run's kernel call alone: ``_kernel.run_one`` on the arguments ``simulate`` gives it.

    The steps, the divergence check, the state's copies and the stored trajectory, without the
    work around the call (validation, grid, road rates, the outputs computed from the stored
    states, assembling the result). The arguments are captured from one :func:`simulate` call;
    before each timed call the state and the running sums are reset to what that call started
    from (a few microseconds, included). The first replay must write the trajectory
    :func:`simulate` stored, every step of it; a road that leaves the loop at rest is refused
    (a trajectory of zeros would prove nothing).
    """
    seen = []
    run_one = _kernel.run_one

    def capture(*args):
        b, m, z, M, R, noise, first, store, Z, zoff, acc = args[:11]
        seen.append((b, m, z.copy(), M, R, noise, first, store, Z, zoff, acc, tuple(a.copy() for a in acc))
                    + args[11:])
        return run_one(*args)

    _kernel.run_one = capture
    try:
        stored = simulate(loop, road, t_end=T_END).z.copy()  # a copy: the replays write into simulate's arrays
    finally:
        _kernel.run_one = run_one
    if len(seen) != 1:
        raise RuntimeError(f"simulate called the single-run kernel {len(seen)} times; expected once (one chunk)")
    if not np.any(stored[-1]):
        raise ValueError(f"road {road!r} leaves the loop at rest until t = {T_END} s: a trajectory of zeros "
                         "cannot show that the replayed call is the single run")
    b, m, z0, M, R, noise, first, store, Z, zoff, acc, acc0, bound_idx, bound = seen[0]
    z = z0.copy()

    def call():
        z[:] = z0
        for a, a0 in zip(acc, acc0):
            a[:] = a0
        run_one(b, m, z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound)

    Z[0, 1:] = np.nan  # the replay must write the trajectory itself
    call()
    if not np.array_equal(Z[0], stored):
        raise RuntimeError("the captured kernel call does not end where simulate does: it would not time a single run")
    t, _ = median_time(call, repeat)
    return t


# ---------------------------------------------------------------- a step's two recurrences
@njit(cache=False, fastmath=_kernel._FLAGS, error_model="numpy")
def _sigma_rows(Mo, Z):  # pragma: no cover - compiled
    """``(3, steps)``: sigma, and the start state's share of sigma at the middle and the end, of every step.

    From the stored start states ``Z[j]``, each summed by the kernel's own ``_dot_lanes`` (in
    order, zero coefficients skipped, as ``_block`` and ``_step_padded`` sum them): the same numbers.
    """
    n, nz = Z.shape[0] - 1, Z.shape[1]
    out = np.zeros((3, n))
    acc = np.zeros(1)
    for j in range(n):
        zj = Z[j].reshape((nz, 1))
        for r, row in enumerate((Mo[13], Mo[9], Mo[8])):  # Sz, sigma_mid, sigma_end
            acc[0] = 0.0
            _kernel._dot_lanes(acc, row, 0, zj, nz, 1)
            out[r, j] = acc[0]
    return out


@njit(cache=False, fastmath=_kernel._FLAGS, error_model="numpy")
def _psi_chain(stages, d, ra, rm, rb, rows, eps):  # pragma: no cover - compiled
    """Kutta's three psi stages of every step and nothing else (``_kernel._psi_stages``): ``(3, steps)``.

    Step ``j`` reads its sigma rows from ``rows`` plus ``eps`` times the previous step's last
    psi: with ``eps = 0`` passed at run time the same numbers as the run's, but each step waits
    on the one before, as in the kernel, where the next sigma comes from the new state.
    """
    n = ra.shape[0]
    psi = np.empty((3, n))
    pb = 0.0
    for j in range(n):
        psa, psm, psb = _kernel._psi_stages(rows[0, j] + eps * pb, rows[1, j] + eps * pb, rows[2, j] + eps * pb,
                                            ra[j], rm[j], rb[j], stages, d)
        psi[0, j], psi[1, j], psi[2, j] = psa, psm, psb
        pb = psb
    return psi


@njit(cache=False, fastmath=_kernel._FLAGS, error_model="numpy")
def _state_chain(Mo, ra, rm, rb, psi):  # pragma: no cover - compiled
    """The state's update of every step and nothing else: ``z <- Phi z + forcing``, psi given (``(3, steps)``).

    The kernel's own update of the padded layout (``_kernel._update_padded``, inlined as in
    ``_step_padded``), with the psi values taken from ``psi`` instead of computed: the run's end
    state, to the bit, when ``psi`` is the run's.
    """
    M = _kernel.borrowed_arrays(Mo)
    nz = M[0].shape[1]
    start = np.zeros(_kernel._NP)  # two allocations, as in _block
    end = np.zeros(_kernel._NP)
    zb, zn = _b(start), _b(end)
    for j in range(ra.shape[0]):
        _kernel._update_padded(zb, zn, ra[j], rm[j], rb[j], psi[0, j], psi[1, j], psi[2, j], M[20], M[21], 0)
        for i in range(_kernel._NP):
            zb[i] = zn[i]
    out = zb[:nz].copy()
    start[0] += 0.0  # the buffers outlive their borrowed views
    end[0] += 0.0
    return out


def recurrence_floors(loop, road, repeat=41):
    """Median times (s) of a single run's two recurrences alone: ``(psi stages, state update)``.

    A step of the scheme has two chains that each step continues: Kutta's three psi stages
    (three divisions, one after the other: :func:`_psi_chain`) and the state's update
    ``Phi z`` (a sum over the state for every entry: :func:`_state_chain`). The first bounds a
    step whatever the order of its sums; the second with the sums in the written order (the
    order that keeps a single run and a batch lane equal to the bit). Both run on the run's
    own numbers: the sigma rows of its stored states (:func:`_sigma_rows`) into the psi
    chain, its psi values into the state chain, whose end state must be :func:`simulate`'s
    to the bit (else refused, as a road that leaves the loop at rest is). Needs a nonlinear
    loop on the padded single-run layout (at most ``_kernel._NP`` states).
    """
    run, K, M, (ra, rm, rb) = _single_run_parts(loop, road, "the chains are")
    ref = run.z[-1]
    if not (K["nonlin"] and _kernel.takes_padded_step(M, 1, 0)):
        raise ValueError(f"loop {loop.label!r}: the recurrence floors need a nonlinear loop of at most "
                         f"{_kernel._NP} states (the padded single-run step); got nonlinear={K['nonlin']}, "
                         f"{loop.nz} states")
    rows = _sigma_rows(M, np.ascontiguousarray(run.z))
    stages, d = np.ascontiguousarray(K["stages"][0]), float(K["delta"][0])
    psi = _psi_chain(stages, d, ra, rm, rb, rows, 0.0)
    end = _state_chain(M, ra, rm, rb, psi)
    if not np.array_equal(end, ref):
        raise RuntimeError(f"the recurrences' end state differs from simulate's by {np.max(np.abs(end - ref)):.3g}: "
                           "they would not time a single run's arithmetic")
    t_psi, _ = median_time(lambda: _psi_chain(stages, d, ra, rm, rb, rows, 0.0), repeat)
    t_state, _ = median_time(lambda: _state_chain(M, ra, rm, rb, psi), repeat)
    return t_psi, t_state


# ---------------------------------------------------------------- make figures, timed
def _seconds(start: str, end: str) -> float:
    """Seconds between two of papermill's ISO timestamps."""
    from datetime import datetime

    return (datetime.fromisoformat(end) - datetime.fromisoformat(start)).total_seconds()


def figures_run():
    """``make figures`` on this venv into an empty scratch folder (``OUT``), timed: wall, CPU, per notebook.

    The same command as the README's (the Makefile's notebooks, two at a time), writing under
    ``build/bench/figures-run`` instead of the project (deleted before and after), so the
    project's own outputs are untouched. CPU is the children's (``getrusage``) over the run;
    each notebook's duration and its cells' are papermill's own records in the executed copy
    (the rest of a notebook's duration is its kernel's start and shutdown and papermill's own work;
    the runner publishes the outputs after that, outside the duration).
    """
    import resource
    import shutil

    root = outputs.repo_root()
    out = outputs.output_dir() / "build" / "bench" / "figures-run"
    shutil.rmtree(out, ignore_errors=True)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "QCAR_QUICK")}
    ld = load()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(["make", "-C", str(root), "--no-print-directory", "figures", f"OUT={out}"],
                          env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise RuntimeError(f"make figures failed in the benchmark (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    notebooks = {}
    for nb in sorted((out / "build" / "notebooks").glob("*.ipynb")):
        doc = json.loads(nb.read_text(encoding="utf-8"))
        cells = [c["metadata"].get("papermill", {}).get("duration") or 0.0 for c in doc["cells"] if c["cell_type"] == "code"]
        timings = json.loads((out / "build" / "manifest" / f"{nb.stem}.json").read_text(encoding="utf-8"))["timings_s"]
        pm, ran = doc["metadata"]["papermill"], [c["metadata"]["papermill"] for c in doc["cells"]
                                                 if c["metadata"].get("papermill", {}).get("end_time")]
        notebooks[nb.stem] = {"duration_s": pm["duration"], "cells_s": sum(cells),
                              "longest_cell_s": max(cells, default=0.0),
                              # papermill's clock: from its start to the first cell's, from the last cell's end to its own
                              "kernel_start_s": _seconds(pm["start_time"], ran[0]["start_time"]),
                              "kernel_exit_s": _seconds(ran[-1]["end_time"], pm["end_time"]),
                              # the runner's own records (run_notebooks' manifest: its wall time from papermill's call to
                              # the outputs checked, before publishing; the figures' saving times its kernel logged)
                              "runner_wall_s": timings["wall"], "saving_figures_s": timings["saving_figures_s"],
                              "figure_files_saved": timings["figure_files_saved"]}
    shutil.rmtree(out, ignore_errors=True)
    return {"wall_s": wall, "cpu_user_s": r1.ru_utime - r0.ru_utime, "cpu_system_s": r1.ru_stime - r0.ru_stime,
            "load_at_start": ld, "load_at_end": load(), "jobs": 2, "notebooks": notebooks}


#: what every notebook's kernel does before its own work: the imports of a notebook's first cells,
#: python-control (every notebook builds a design), the default design and one simulation (numba's
#: first load of a compiled kernel)
_NOTEBOOK_START = ("import numpy, matplotlib, IPython.display, control; "
                   "from qcar_lib.publish import outputs, md_tables as report, plotting; from qcar_lib.model import quarter_car as model, options; from qcar_lib.pipeline import notebook_params as params; from qcar_lib.studies import claims; "
                   "from qcar_lib.sim.design import make_design, loop_for; from qcar_lib.model.road import rp1; "
                   "from qcar_lib.sim.simulate import simulate; "
                   "d = make_design(); simulate(loop_for(d, 'pismc'), rp1(), t_end=5.0)")


def notebook_start_cost(repeat=5):
    """Median wall time of a fresh process doing what every notebook's kernel does first (:data:`_NOTEBOOK_START`),
    and of a bare ``python -c pass``: the difference is the fixed cost each notebook pays in its cells."""
    env = {**os.environ, **{k: "1" for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                             "MKL_NUM_THREADS")}}  # one thread each, as the Makefile's ONE_THREAD

    def run(code):
        subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)

    t_start, _ = median_time(lambda: run(_NOTEBOOK_START), repeat)
    t_bare, _ = median_time(lambda: run("pass"), repeat)
    return {"notebook_start_s": t_start, "bare_python_s": t_bare, "repeat": repeat}


# ---------------------------------------------------------------- single run and batch
def single_and_batch(loop, road, n_batch, hog=False):
    """Median single-run time, per-simulation batch cost and batch throughput, in one setting."""
    proc = subprocess.Popen([sys.executable, "-c", "while 1: pass"]) if hog else None
    try:
        time.sleep(0.5 if hog else 0.0)
        ld = load()
        simulate(loop, road, t_end=T_END)
        t_single, _ = median_time(lambda: simulate(loop, road, t_end=T_END), 41)
        # the same run keeping only peaks and RMS values, as the batch does
        t_single_m, _ = median_time(lambda: simulate_batch(loop, road, t_end=T_END, metrics_only=True), 41)
        roads = [BumpRoad([Bump(h, 2.25, 2.5)]) for h in np.linspace(0.02, 0.12, n_batch)]
        simulate_batch(loop, roads[:600], t_end=T_END, metrics_only=True)  # threads and kernels warm
        t_b, _ = median_time(lambda: simulate_batch(loop, roads, t_end=T_END, metrics_only=True), 3)
        t_chain = step_chain_floor(loop, road)
        t_kernel = single_run_kernel(loop, road)
        t_psi, t_state = recurrence_floors(loop, road)
    finally:
        if proc is not None:
            proc.kill()
            proc.wait()
    return {"load_at_start": ld, "load_at_end": load(), "cpu_hog": hog, "single_run_median_s": t_single,
            "single_run_metrics_only_median_s": t_single_m, "single_run_kernel_median_s": t_kernel,
            "step_chain_median_s": t_chain, "step_chain_over_batch_per_simulation": t_chain / (t_b / n_batch),
            "psi_chain_median_s": t_psi, "state_chain_median_s": t_state,
            "batch_size": n_batch, "batch_time_s": t_b, "batch_per_simulation_s": t_b / n_batch,
            "batch_simulations_per_s": n_batch / t_b, "single_over_batch_per_simulation": t_single / (t_b / n_batch)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--readme", default=str(SPEED_PAGE), help="page with the speed block to update ('' for none)")
    args = ap.parse_args(argv)
    design = make_design()
    road = rp1()
    loop = loop_for(design, "pismc")
    info = machine()
    load_start = load()
    t0 = time.perf_counter()

    # single run: first call (stepper not yet cached) and the cached median
    simulate(loop, road, t_end=T_END, dt=0.002)  # kernels loaded

    def first_call():
        integrator._STEPPER_CACHE.clear()  # a loop not seen before: its matrix exponentials computed
        return simulate(loop, road, t_end=T_END)

    t_first, _ = median_time(first_call, 9)
    t_np, _ = median_time(lambda: simulate(loop, road, t_end=T_END, engine="interpreted"), 3)

    quiet = single_and_batch(loop, road, 10000, hog=False)
    loaded = single_and_batch(loop, road, 10000, hog=True)

    sims_per_s, peak_mb = {}, {}
    for n in (1, 100, 10000):
        roads = [BumpRoad([Bump(h, 2.25, 2.5)]) for h in np.linspace(0.02, 0.12, n)]
        t_b, _ = median_time(lambda: simulate_batch(loop, roads, t_end=T_END, metrics_only=True), 3)
        tracemalloc.start()
        simulate_batch(loop, roads, t_end=T_END, metrics_only=True)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        sims_per_s[str(n)] = n / t_b
        peak_mb[str(n)] = peak / 2 ** 20

    fl = flops_per_step(loop) * round(T_END / design.interp.dt)
    rate = machine_flop_rate(loop.nz)
    achieved = fl * quiet["batch_simulations_per_s"]

    # first a run that also fills any cache the code changes left cold (numba's compiled kernels,
    # per source file); then the warm runs the target is about, three of them on a shared machine:
    # the one with the median wall time is reported in full, the others' wall times beside it
    figures_first = figures_run()
    warm = [figures_run() for _ in range(FIGURES_WARM_RUNS)]
    figures = sorted(warm, key=lambda f: f["wall_s"])[len(warm) // 2]
    figures["first_run_wall_s"] = figures_first["wall_s"]
    figures["warm_runs_wall_s"] = [f["wall_s"] for f in warm]
    figures["warm_runs_load_at_start"] = [f["load_at_start"][0] for f in warm]
    figures["notebook_start"] = notebook_start_cost()

    load_wp = load()
    wp, ref_check = wpm.work_precision(design, road)
    speed, speed_detail = wpm.speedups(wp)
    speed_batch, _ = wpm.speedups(wp, ours=wpm.BATCH_CURVE)
    speed_first, _ = wpm.speedups(wp, ours=wpm.FIRST_CALL)
    fig_paths = wpm.plot_work_precision(wp, outputs.output_dir() / "build" / "bench")

    out = {
        "date": date.today().isoformat(),
        "code_version": provenance.code_version(),
        "machine": info,
        "load_average_1_5_15_min": {"start": load_start, "end": load()},
        "loop": "plant + observer + PISMC (default reading), RP1, 5 s, dt = 1 ms",
        "single_run": {"first_call_s": t_first, "median_s": quiet["single_run_median_s"],
                       "median_loaded_s": loaded["single_run_median_s"], "interpreted_engine_median_s": t_np},
        "quiet": quiet,
        "loaded_one_core_hog": loaded,
        "batch_sims_per_second": sims_per_s,
        "batch_peak_memory_mb": peak_mb["10000"],
        "batch_peak_memory_mb_by_size": peak_mb,
        "limit": {"flop_per_simulation": fl, "flop_per_step": flops_per_step(loop),
                  "machine_flop_rate_same_shape_kernel": rate, "batch_flop_rate": achieved,
                  "fraction_of_machine_rate": achieved / rate,
                  "simulations_per_s_at_machine_rate": rate / fl},
        "make_figures": figures,
        "work_precision": wp,
        "work_precision_reference": {"method": "DOP853", "rtol": wpm.REF_RTOL, "atol": wpm.REF_ATOL,
                                     "check_vs_simulate_reference": ref_check},
        "work_precision_load_at_start": load_wp,
        "speedup_at_equal_accuracy": speed,
        "speedup_at_equal_accuracy_detail": speed_detail,
        "speedup_at_equal_accuracy_batch": speed_batch,
        "speedup_at_equal_accuracy_first_call": speed_first,
        "figures": [str(p.relative_to(outputs.output_dir())) for p in fig_paths],
        "targets": {"single_over_batch_per_simulation": 3.0, "single_run_median_s": 2e-3,
                    "batch_sims_per_second_10000": 10000, "batch_peak_memory_mb": 1024, "make_figures_wall_s": 30.0},
        "bench_wall_time_s": time.perf_counter() - t0,
    }
    path = outputs.write_results("benchmark", out)
    data = path.read_text(encoding="utf-8")
    text = speed_section(json.loads(data))  # from the file, exactly as the page's test renders it
    print(text)
    if args.readme:
        outputs.atomic_write_text(README_DATA, data)  # the tracked copy: the run the page shows (whole or not at all)
        update_readme(Path(args.readme), text)


if __name__ == "__main__":
    main()
