"""Benchmark of the simulation core against python-control and a tight solve_ivp reference.

Run by ``make bench``; writes ``results/benchmark.json`` and prints a table. Everything is
measured in this one run, on this machine, side by side (medians of repeated runs).

Loop: plant + observer + PISMC (the Chapter 5 loop under the default interpretation), RP1, 5 s.
"""

from __future__ import annotations

import platform
import statistics
import sys
import time
import tracemalloc
from datetime import date

import control as ct
import numpy as np

from qcar_lib import io
from qcar_lib.model import CRITERIA
from qcar_lib.road import Bump, BumpRoad, rp1
from qcar_lib.simulate import simulate, simulate_batch, simulate_reference
from qcar_lib.study import loop_for, make_design


def median_time(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def iosys_loop(design):
    """The same closed loop as a python-control nonlinear I/O system (input: road rate)."""
    ctrl, obs, A, B, D = design.pismc, design.observer, design.A, design.B, design.D
    est = design.interp.disturbance_estimate

    def upd(t, z, u, params):
        x, xh, s = z[:5], z[5:10], z[10:]
        innov = obs.Cy @ (x - xh)
        f_hat = obs.gamma * float(obs.K_obs[0] @ innov) if est == "observer" else float(obs.L_eff[4] @ innov)
        force = float(ctrl.force(t, xh, f_hat, s))
        dx = A @ x + B[:, 0] * force + D[:, 0] * u[0]
        dxh = obs.rate(t, xh, force, obs.Cy @ x + obs.Dy[:, 0] * force)
        return np.concatenate([dx, dxh, np.atleast_1d(ctrl.internal_rate(t, xh, f_hat, s))])

    def out(t, z, u, params):
        x = z[:5]
        return np.array([x[2] - x[3], x[3] - x[4]])

    return ct.nlsys(upd, out, states=11, inputs=1, outputs=2, name="pismc_observer_loop")


def main():
    design = make_design()
    road = rp1()
    t_end, dt = 5.0, design.interp.dt
    loop = loop_for(design, "PISMC")
    ref = simulate_reference(design.pismc, road, design.params, design.observer,
                             design.interp.disturbance_estimate, t_end=t_end, dt=dt, rtol=1e-10, atol=1e-12)
    t_ref, _ = median_time(lambda: simulate_reference(design.pismc, road, design.params, design.observer,
                                                      design.interp.disturbance_estimate, t_end=t_end, dt=dt,
                                                      rtol=1e-10, atol=1e-12), 1)
    simulate(loop, road, t_end=t_end, dt=dt)  # warm-up (loads or compiles the kernel)
    t_core, res = median_time(lambda: simulate(loop, road, t_end=t_end, dt=dt), 9)
    err_core = {c: float(np.max(np.abs(res.criteria[c] - ref["criteria"][c])) / np.max(np.abs(ref["criteria"][c])))
                for c in CRITERIA}
    t_np, res_np = median_time(lambda: simulate(loop, road, t_end=t_end, dt=dt, engine="numpy"), 3)
    err_np = max(float(np.max(np.abs(res_np.criteria[c] - ref["criteria"][c])) / np.max(np.abs(ref["criteria"][c])))
                 for c in CRITERIA)

    sys_io = iosys_loop(design)
    T = res.t
    U = road.rate(T)[None, :]

    def io_run():
        return ct.input_output_response(sys_io, T, U, X0=np.zeros(11), solve_ivp_kwargs={"max_step": 1e-3})

    t_io, r_io = median_time(io_run, 3)
    # iosys outputs: suspension travel and wheel deflection (body acceleration needs the force)
    err_io = {"suspension_travel": float(np.max(np.abs(r_io.outputs[0] - ref["criteria"]["suspension_travel"]))
                                         / np.max(np.abs(ref["criteria"]["suspension_travel"]))),
              "wheel_deflection": float(np.max(np.abs(r_io.outputs[1] - ref["criteria"]["wheel_deflection"]))
                                        / np.max(np.abs(ref["criteria"]["wheel_deflection"])))}

    # Batch throughput: metrics only, roads of different bump heights (one shared loop).
    # Time and memory are measured in separate runs: tracemalloc slows Python down.
    sims_per_s, peak_mb = {}, {}
    for n in (1, 100, 10000):
        roads = [BumpRoad([Bump(h, 2.25, 2.5)]) for h in np.linspace(0.02, 0.12, n)]

        def batch():
            return simulate_batch(loop, roads, t_end=t_end, dt=dt, metrics_only=True)

        t_b, _ = median_time(batch, 5 if n < 10000 else 3)
        tracemalloc.start()
        batch()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        sims_per_s[str(n)] = n / t_b
        peak_mb[str(n)] = peak / 2 ** 20
    roads = [BumpRoad([Bump(h, 2.25, 2.5)]) for h in np.linspace(0.02, 0.12, 1000)]
    t_bnp, _ = median_time(lambda: simulate_batch(loop, roads, t_end=t_end, dt=dt, metrics_only=True,
                                                  engine="numpy"), 1)

    out = {
        "date": date.today().isoformat(),
        "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, Python {sys.version.split()[0]}, "
                   f"numpy {np.__version__}",
        "loop": "plant + observer + PISMC (default interpretation), RP1, 5 s",
        "time_s": {"qcar_lib": t_core, "qcar_lib_numpy_engine": t_np,
                   "input_output_response_max_step_1ms": t_io, "solve_ivp_DOP853_rtol1e-10": t_ref},
        "numpy_engine": {"speedup_vs_input_output_response": t_io / t_np, "max_relative_error": err_np,
                         "batch_sims_per_second_1000": 1000 / t_bnp},
        "speedup_vs_input_output_response": t_io / t_core,
        "max_relative_error": max(err_core.values()),
        "relative_error_by_criterion": {"qcar_lib": err_core, "input_output_response": err_io},
        "batch_sims_per_second": sims_per_s,
        "batch_peak_memory_mb": peak_mb["10000"],
        "batch_peak_memory_mb_by_size": peak_mb,
        "targets": {"speedup_vs_input_output_response": 100, "max_relative_error": 1e-6,
                    "batch_sims_per_second_10000": 2000, "batch_peak_memory_mb": 1024},
    }
    io.write_results("benchmark", out)
    print(f"benchmark ({out['date']}, {out['machine']})")
    print(f"  {'method':38s} {'median time':>12s} {'max rel. error':>15s}")
    print(f"  {'qcar_lib (exponential RK3, dt=1 ms)':38s} {t_core:10.4f} s {max(err_core.values()):15.2e}")
    print(f"  {'  same scheme, numpy engine (no JIT)':38s} {t_np:10.4f} s {err_np:15.2e}")
    print(f"  {'input_output_response, max_step 1 ms':38s} {t_io:10.4f} s {max(err_io.values()):15.2e}")
    print(f"  {'solve_ivp DOP853 rtol 1e-10 (reference)':38s} {t_ref:10.4f} s {'-':>15s}")
    print(f"  speedup vs input_output_response: {out['speedup_vs_input_output_response']:.1f}x")
    for n, v in sims_per_s.items():
        print(f"  batch {n:>6s}: {v:10.1f} simulations/s, peak memory {peak_mb[n]:8.1f} MB")
    print(f"  numpy engine, batch 1000: {1000 / t_bnp:.1f} simulations/s")


if __name__ == "__main__":
    main()
