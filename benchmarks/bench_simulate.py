"""Benchmark of the simulation core: single runs, batches, the machine's limit, and work-precision.

Run by ``make bench``. Writes ``results/benchmark.json``, the work-precision diagram
``figures/fig_bench_1_work_precision.{png,svg}`` and the README's Speed section (between
its ``<!-- speed:start -->`` / ``<!-- speed:end -->`` markers). Everything is measured in
this one run, on this machine, side by side: medians of repeated runs, and every ratio
from two numbers of the same run. The machine is shared, so the run records its load
(``os.getloadavg``) and measures the single run and the batch twice, once as it finds
the machine and once with a CPU hog (``while 1: pass``, one core) that it starts and stops.

Loop of the timing targets: plant + observer + PISMC (the Chapter 5 loop under the
default reading), RP1, 5 s, ``dt`` = 1 ms.

Work-precision: every method integrates the same pre-assembled loop,
``z' = M z + N r(t) + E phi(Sz z)`` (:class:`qcar_lib.loop.Loop`), restarted at the
road's kinks (bump start and end). Errors are the largest of the three criteria (body
acceleration, suspension travel, wheel deflection), each relative to its peak, against
``solve_ivp`` DOP853 at rtol 1e-13 (restarted at the kinks, dense output).
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import time
import tracemalloc
from datetime import date
from pathlib import Path

import control as ct
import numpy as np
from numba import get_num_threads, njit, prange
from scipy.integrate import solve_ivp

from qcar_lib import outputs
from qcar_lib.model import CRITERIA
from qcar_lib.controllers import saturation
from qcar_lib.road import Bump, BumpRoad, rp1
from qcar_lib.simulate import simulate, simulate_batch
from qcar_lib.design import loop_for, make_design

T_END = 5.0
README_START, README_END = "<!-- speed:start -->", "<!-- speed:end -->"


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


def flops_per_step(nz, nonlinear=True):
    """Floating point operations of one scenario-step of the compiled kernel (metrics only, no noise).

    Counted from :func:`qcar_lib._kernel._step`, ``_block`` and ``_accumulate`` (a fused
    multiply-add counts 2): road forcing 5 nz, ``Phi z`` 2 nz^2, sliding-variable stages
    4 nz + 30 (three divisions among them), ``E psi`` forcing 6 nz, divergence check 3 nz,
    next sigma 2 nz, four outputs 4 (2 nz + 8).
    """
    f = 5 * nz + 2 * nz * nz + 3 * nz + 2 * nz + 4 * (2 * nz + 8)
    if nonlinear:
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


# ---------------------------------------------------------------- the loop, as every competitor sees it
def loop_rhs(lp, road):
    """``f(t, z) = M z + N r(t) + E phi(Sz z)`` and its Jacobian, from the loop's own matrices."""
    M, N, E, Sz, d = lp.M, lp.N, lp.E, lp.Sz, lp.delta
    nl = lp.nonlinear

    def f(t, z):
        dz = M @ z + N * float(road.rate(t))
        if nl:
            dz += E * (float(Sz @ z) / (abs(float(Sz @ z)) + d))
        return dz

    def jac(t, z):
        if not nl:
            return M
        s = float(Sz @ z)
        return M + np.outer(E, Sz) * (d / (abs(s) + d) ** 2)

    return f, jac


def outputs(lp, road, t, Z):
    """The three criteria (3, len(t)) from the loop state on ``t``."""
    r = road.rate(t)
    phi = saturation(Z @ lp.Sz, lp.delta) if lp.nonlinear else np.zeros(t.size)
    Y = Z @ lp.Yz[:3].T + r[:, None] * lp.Yr[:3] + phi[:, None] * lp.Yphi[:3]
    return Y.T


def segments(road, t_end):
    edges = [e for e in getattr(road, "edges", ()) if 0 < e < t_end]
    knots = [0.0] + edges + [t_end]
    return list(zip(knots[:-1], knots[1:]))


def solve_segments(lp, road, t_out, method, rtol, atol, use_jac=True, dense=False):
    """solve_ivp restarted at the road's kinks; the state on ``t_out`` (or dense pieces)."""
    f, jac = loop_rhs(lp, road)
    z = np.zeros(lp.nz)
    Z = np.empty((t_out.size, lp.nz))
    pieces = []
    kw = {"jac": jac} if use_jac and method in ("Radau", "LSODA", "BDF") else {}
    for a, b in segments(road, t_out[-1]):
        sel = (t_out >= a - 1e-12) & (t_out <= b + 1e-12)
        sol = solve_ivp(f, (a, b), z, method=method, rtol=rtol, atol=atol, t_eval=None if dense else t_out[sel],
                        dense_output=dense, **kw)
        if not sol.success:
            raise RuntimeError(f"{method} failed on [{a}, {b}]: {sol.message}")
        if dense:
            pieces.append((a, b, sol.sol))
            Z[sel] = sol.sol(t_out[sel]).T
        else:
            Z[sel] = sol.y.T
        z = sol.y[:, -1]
    return (Z, pieces) if dense else Z


class Reference:
    """Tight solution (DOP853, rtol 1e-13) with dense output: the criteria at any times."""

    def __init__(self, lp, road, t_end):
        t = np.linspace(0.0, t_end, round(t_end / 1e-3) + 1)
        _, self.pieces = solve_segments(lp, road, t, "DOP853", 1e-13, 1e-16, dense=True)
        self.lp, self.road = lp, road
        self.peak = np.max(np.abs(self.criteria(t)), axis=1)

    def criteria(self, t):
        Z = np.empty((t.size, self.lp.nz))
        for a, b, sol in self.pieces:
            sel = (t >= a - 1e-12) & (t <= b + 1e-12)
            Z[sel] = sol(t[sel]).T
        return outputs(self.lp, self.road, t, Z)

    def error(self, t, Y):
        """Largest of the three criteria's max |error| / peak."""
        return float(np.max(np.max(np.abs(Y - self.criteria(t)), axis=1) / self.peak))


def iosys(lp, road):
    """The loop as a python-control nonlinear system; the road rate is evaluated exactly inside."""
    f, _ = loop_rhs(lp, road)
    return ct.nlsys(lambda t, z, u, params: f(t, z), None, states=lp.nz, inputs=1, outputs=lp.nz,
                    name=f"loop_{lp.label}")


def io_run(sys_io, lp, road, t_out, rtol):
    z = np.zeros(lp.nz)
    Z = np.empty((t_out.size, lp.nz))
    for a, b in segments(road, t_out[-1]):
        sel = (t_out >= a - 1e-12) & (t_out <= b + 1e-12)
        T = t_out[sel]  # the kinks are grid points: each segment starts and ends on one
        r = ct.input_output_response(sys_io, T, 0.0, X0=z, t_eval=T,
                                     solve_ivp_kwargs={"rtol": rtol, "atol": rtol * 1e-4})
        Z[sel] = r.states.T
        z = r.states[:, -1]
    return Z


def forced_run(lp, road, dt):
    t = np.linspace(0.0, T_END, round(T_END / dt) + 1)
    sysl = ct.ss(lp.M, lp.N[:, None], lp.Yz[:3], lp.Yr[:3, None])
    r = ct.forced_response(sysl, t, road.rate(t))
    return t, np.asarray(r.outputs)


# ---------------------------------------------------------------- work-precision
def work_precision(design, road, quick=False):
    """Per loop, per method: a sweep of its accuracy knob, time and max relative error."""
    out, refs = {}, {}
    loops = {"PISMC+observer": loop_for(design, "pismc"), "lqr": loop_for(design, "lqr", False),
             "passive": loop_for(design, "passive", False)}
    t_out = np.linspace(0.0, T_END, round(T_END / 1e-3) + 1)
    dts = [0.0125, 0.01, 0.005, 0.0025, 0.00125, 0.001, 0.0005, 0.00025, 0.000125]
    tols = [10.0 ** -k for k in range(3, 11)]
    for name, lp in loops.items():
        ref = refs[name] = Reference(lp, road, T_END)
        res = {}
        pts = []
        for dt in dts:
            simulate(lp, road, t_end=T_END, dt=dt)  # the stepper of this dt into the cache
            t_s, r = median_time(lambda: simulate(lp, road, t_end=T_END, dt=dt), 5)
            Y = np.stack([r.criteria[c] for c in CRITERIA])
            pts.append({"setting": {"dt_s": dt}, "time_s": t_s, "max_relative_error": ref.error(r.t, Y)})
        res["qcar_lib"] = pts
        for method in ("RK45", "DOP853", "LSODA", "Radau"):
            pts = []
            for tol in tols:
                if method == "RK45" and tol < 1e-9:
                    continue  # > 1 min a run: far beyond every other point of the diagram
                t_s, Z = median_time(lambda: solve_segments(lp, road, t_out, method, tol, tol * 1e-4), 1)
                pts.append({"setting": {"rtol": tol, "atol": tol * 1e-4}, "time_s": t_s,
                            "max_relative_error": ref.error(t_out, outputs(lp, road, t_out, Z))})
            res[f"solve_ivp {method}"] = pts
        sys_io = iosys(lp, road)
        pts = []
        for tol in tols[:-2]:
            t_s, Z = median_time(lambda: io_run(sys_io, lp, road, t_out, tol), 1)
            pts.append({"setting": {"rtol": tol, "atol": tol * 1e-4, "method": "RK45"}, "time_s": t_s,
                        "max_relative_error": ref.error(t_out, outputs(lp, road, t_out, Z))})
        res["input_output_response"] = pts
        if not lp.nonlinear:
            pts = []
            for dt in dts:
                t_s, (t, Y) = median_time(lambda: forced_run(lp, road, dt), 3)
                pts.append({"setting": {"dt_s": dt}, "time_s": t_s, "max_relative_error": ref.error(t, Y)})
            res["forced_response"] = pts
        out[name] = res
    return out


def speedups(wp):
    """competitor -> smallest (time_competitor / time_qcar_lib) over every accuracy it reaches.

    For each competitor point, the time qcar_lib needs to be at least as accurate: the
    fastest qcar_lib setting whose error is at or below the competitor's.
    """
    summary, detail = {}, {}
    for loop_name, res in wp.items():
        ours = res["qcar_lib"]
        for comp, pts in res.items():
            if comp == "qcar_lib":
                continue
            rows = []
            for pt in pts:
                ok = [q for q in ours if q["max_relative_error"] <= pt["max_relative_error"]]
                if not ok:
                    rows.append({"competitor_error": pt["max_relative_error"], "competitor_time_s": pt["time_s"],
                                 "qcar_lib_time_s": None, "ratio": None})
                    continue
                q = min(ok, key=lambda q: q["time_s"])
                rows.append({"competitor_error": pt["max_relative_error"], "competitor_time_s": pt["time_s"],
                             "qcar_lib_setting": q["setting"], "qcar_lib_time_s": q["time_s"],
                             "ratio": pt["time_s"] / q["time_s"]})
            key = f"{comp} ({loop_name})"
            ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
            summary[key] = min(ratios) if ratios else None
            detail[key] = rows
    return summary, detail


def plot_work_precision(wp):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(wp), figsize=(4.2 * len(wp), 4.0), sharey=True)
    for ax, (loop_name, res) in zip(np.atleast_1d(axes), wp.items()):
        for method, pts in res.items():
            e = [p["max_relative_error"] for p in pts]
            t = [p["time_s"] for p in pts]
            ax.loglog(e, t, "o-" if method == "qcar_lib" else ".--", lw=2.0 if method == "qcar_lib" else 1.0,
                      label=method)
        ax.set_title(loop_name)
        ax.set_xlabel("max relative error of the three criteria (-)")
        ax.invert_xaxis()
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("time of one 5 s simulation (s)")
    np.atleast_1d(axes)[-1].legend(fontsize=7)
    fig.suptitle("Work-precision on RP1: same loop matrices, restarted at the bump edges")
    fig.tight_layout()
    paths = outputs.save_figure(fig, "bench", 1, "work_precision")
    plt.close(fig)
    return [str(p.relative_to(outputs.output_dir())) for p in paths]


# ---------------------------------------------------------------- single run and batch
def single_and_batch(loop, road, n_batch, hog=False):
    """Median single-run time, per-simulation batch cost and batch throughput, in one setting."""
    proc = subprocess.Popen([sys.executable, "-c", "while 1: pass"]) if hog else None
    try:
        time.sleep(0.5 if hog else 0.0)
        ld = load()
        simulate(loop, road, t_end=T_END)
        t_single, _ = median_time(lambda: simulate(loop, road, t_end=T_END), 41)
        roads = [BumpRoad([Bump(h, 2.25, 2.5)]) for h in np.linspace(0.02, 0.12, n_batch)]
        simulate_batch(loop, roads[:600], t_end=T_END, metrics_only=True)  # threads and kernels warm
        t_b, _ = median_time(lambda: simulate_batch(loop, roads, t_end=T_END, metrics_only=True), 3)
    finally:
        if proc is not None:
            proc.kill()
            proc.wait()
    return {"load_at_start": ld, "load_at_end": load(), "cpu_hog": hog, "single_run_median_s": t_single,
            "batch_size": n_batch, "batch_time_s": t_b, "batch_per_simulation_s": t_b / n_batch,
            "batch_simulations_per_s": n_batch / t_b, "single_over_batch_per_simulation": t_single / (t_b / n_batch)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--readme", default=str(outputs.repo_root() / "README.md"), help="README to update ('' for none)")
    args = ap.parse_args(argv)
    design = make_design()
    road = rp1()
    loop = loop_for(design, "pismc")
    info = machine()
    load_start = load()
    t0 = time.perf_counter()

    # single run: first call (stepper not yet cached) and the cached median
    simulate(loop, road, t_end=T_END, dt=0.002)  # kernels loaded
    from qcar_lib import simulate as sim_mod

    sim_mod._STEPPER_CACHE.clear()
    t_first, _ = median_time(lambda: simulate(loop, road, t_end=T_END), 1)
    t_np, _ = median_time(lambda: simulate(loop, road, t_end=T_END, engine="numpy"), 3)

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

    fl = flops_per_step(loop.nz, loop.nonlinear) * round(T_END / design.interp.dt)
    rate = machine_flop_rate(loop.nz)
    achieved = fl * quiet["batch_simulations_per_s"]

    wp = work_precision(design, road)
    speed, speed_detail = speedups(wp)
    fig_paths = plot_work_precision(wp)

    out = {
        "date": date.today().isoformat(),
        "machine": info,
        "load_average_1_5_15_min": {"start": load_start, "end": load()},
        "loop": "plant + observer + PISMC (default reading), RP1, 5 s, dt = 1 ms",
        "single_run": {"first_call_s": t_first, "median_s": quiet["single_run_median_s"],
                       "median_loaded_s": loaded["single_run_median_s"], "numpy_engine_median_s": t_np},
        "quiet": quiet,
        "loaded_one_core_hog": loaded,
        "batch_sims_per_second": sims_per_s,
        "batch_peak_memory_mb": peak_mb["10000"],
        "batch_peak_memory_mb_by_size": peak_mb,
        "limit": {"flop_per_simulation": fl, "flop_per_step": flops_per_step(loop.nz, loop.nonlinear),
                  "machine_flop_rate_same_shape_kernel": rate, "batch_flop_rate": achieved,
                  "fraction_of_machine_rate": achieved / rate,
                  "simulations_per_s_at_machine_rate": rate / fl},
        "work_precision": wp,
        "speedup_at_equal_accuracy": speed,
        "speedup_at_equal_accuracy_detail": speed_detail,
        "figures": fig_paths,
        "targets": {"single_over_batch_per_simulation": 3.0, "single_run_median_s": 2e-3,
                    "batch_sims_per_second_10000": 10000, "batch_peak_memory_mb": 1024},
        "bench_wall_time_s": time.perf_counter() - t0,
    }
    outputs.write_results("benchmark", out)
    text = speed_section(out)
    print(text)
    if args.readme:
        update_readme(Path(args.readme), text)


# ---------------------------------------------------------------- README
def _ms(s):
    return f"{s * 1e3:.2f} ms"


def speed_section(b):
    """The README's Speed section, from a benchmark result (``results/benchmark.json``)."""
    m, q, ld = b["machine"], b["quiet"], b["loaded_one_core_hog"]
    lim = b["limit"]
    lines = [
        f"Generated by `make bench` from `results/benchmark.json` ({b['date']}; {m['cpu']}, {m['cpu_count']} cores, "
        f"{m['platform']}, Python {m['python']}, numpy {m['numpy']}, numba threads {m['numba_threads']}; "
        f"load average {b['load_average_1_5_15_min']['start'][0]} at the start, "
        f"{b['load_average_1_5_15_min']['end'][0]} at the end: a shared machine). Loop: {b['loop']}. "
        "Medians of repeated runs; each ratio from two numbers of the same run.",
        "",
        "| | as found (load " + f"{q['load_at_start'][0]})" + " | with a one-core CPU hog (load "
        + f"{ld['load_at_start'][0]})" + " | target |",
        "|---|---|---|---|",
        f"| single run, median | {_ms(q['single_run_median_s'])} | {_ms(ld['single_run_median_s'])} | < 2 ms |",
        f"| batch of 10,000 (metrics only), per simulation | {_ms(q['batch_per_simulation_s'])} | "
        f"{_ms(ld['batch_per_simulation_s'])} | |",
        f"| single run / batch per simulation | {q['single_over_batch_per_simulation']:.1f}x | "
        f"{ld['single_over_batch_per_simulation']:.1f}x | <= 3x |",
        f"| batch throughput | {q['batch_simulations_per_s']:,.0f} /s | {ld['batch_simulations_per_s']:,.0f} /s "
        "| >= 10,000 /s |",
        "",
        f"First call of a new loop (matrix exponentials computed, then cached): "
        f"{_ms(b['single_run']['first_call_s'])}; numpy engine: {_ms(b['single_run']['numpy_engine_median_s'])}. "
        f"Batches of 1 / 100 / 10,000: "
        + " / ".join(f"{v:,.0f}" for v in b["batch_sims_per_second"].values())
        + f" simulations/s; peak memory of the 10,000 batch {b['batch_peak_memory_mb']:.0f} MB (target < 1 GB).",
        "",
        f"**The limit.** One simulation is about {lim['flop_per_simulation'] / 1e6:.1f} Mflop "
        f"({lim['flop_per_step']} flop a step). A numba kernel of the same shape (`Phi z` on blocks of 128 "
        f"scenarios, all threads) runs at {lim['machine_flop_rate_same_shape_kernel'] / 1e9:.1f} Gflop/s here, "
        f"i.e. at most {lim['simulations_per_s_at_machine_rate']:,.0f} simulations/s; the batch reached "
        f"{lim['batch_flop_rate'] / 1e9:.1f} Gflop/s, **{100 * lim['fraction_of_machine_rate']:.0f}%** of it. "
        f"The target of 10,000 simulations/s needs {lim['flop_per_simulation'] * 1e4 / 1e9:.1f} Gflop/s, "
        f"{lim['flop_per_simulation'] * 1e4 / lim['machine_flop_rate_same_shape_kernel']:.1f}x what this kernel "
        "shape reaches on this machine in this run"
        + (": out of reach here at this flop count." if lim["simulations_per_s_at_machine_rate"] < 1e4 else "."),
        "",
        "**Work-precision** (`figures/fig_bench_1_work_precision.png`): every method integrates the same "
        "pre-assembled loop matrices, restarted at the bump edges; error = the largest of the three criteria's "
        "max error relative to its peak, against DOP853 at rtol 1e-13. Speed-up of `qcar_lib` at equal "
        "accuracy (the smallest ratio over every accuracy the competitor reaches; - where `qcar_lib`'s finest "
        "step is not as accurate):",
        "",
        "| competitor (loop) | smallest speed-up | accuracies compared |",
        "|---|---|---|",
    ]
    for key, ratio in b["speedup_at_equal_accuracy"].items():
        rows = b["speedup_at_equal_accuracy_detail"][key]
        n_ok = sum(r["ratio"] is not None for r in rows)
        lines.append(f"| {key} | {'-' if ratio is None else f'{ratio:,.0f}x'} | {n_ok} of {len(rows)} |")
    return "\n".join(lines)


def update_readme(path: Path, text: str):
    s = path.read_text(encoding="utf-8")
    pat = re.compile(re.escape(README_START) + r".*?" + re.escape(README_END), re.S)
    if not pat.search(s):
        raise SystemExit(f"{path}: no {README_START} ... {README_END} markers; the Speed section is not updated")
    outputs.atomic_write_text(path, pat.sub(lambda _: f"{README_START}\n{text}\n{README_END}", s))


if __name__ == "__main__":
    main()
