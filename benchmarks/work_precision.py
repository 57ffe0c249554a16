"""Work-precision of the simulation core against general-purpose integrators (issue 14).

Every method integrates the same pre-assembled closed loop of :class:`qcar_lib.sim.loop.Loop`,

    z' = M z + N r(t) + Nn n(t) + E phi(Sz z),   phi(s) = s / (|s| + delta)   (3.17),

with ``n = 0`` (no sensor noise) and ``r = w'`` the road rate of eq. (2.25), from rest, over
5 s of RP1 (eq. 2.26). The general-purpose solvers are given their best honest settings: the
right-hand side is two small matrix-vector products and the rate as scalar math (``math.sin``
inside the bump, zero outside), the integration restarts at the road's kinks (the bump edges,
``road.edges``), the implicit methods get the exact Jacobian, and the criteria are read on a
1 ms grid (``t_eval``, or dense output).

Each method sweeps its accuracy knob (``dt`` for ``qcar_lib`` and ``forced_response``, ``rtol``
with ``atol = 1e-4 rtol`` for the adaptive solvers). The error of a run is the
``max_relative_error`` of its six criteria values, the peak and the RMS (trapezoidal, as
:func:`qcar_lib.sim.metrics.rms`) of body acceleration, suspension travel and wheel deflection,
each relative to the reference's value on the same time grid (so that reading the criteria
on a grid costs no error: only the integration does). ``max_pointwise_error`` adds the
stricter measure: the largest ``max_t |y - y_ref|`` of the three, relative to the peak.

Reference: ``solve_ivp`` DOP853 at rtol 1e-13, atol 1e-16, restarted at the kinks, dense
output (so it can be read on every method's grid), checked against
:func:`qcar_lib.sim.simulate.simulate_reference` (DOP853 on a right-hand side built from the
controller, observer and plant objects, not from the loop matrices) at the same tolerances.

Times are medians of repeated runs (9 for a run under 20 ms, 5 under 0.2 s, 3 under 1.5 s,
else 1), the repeats interleaved across all methods of a loop so that a change of the
machine's load falls on all of them alike; a run under 20 ms gets an untimed call right before
each of its timed ones after the first, and the first (cold) run is left out of the median of a
job timed three times or more, the same rule for every method (:func:`time_jobs`). ``qcar_lib`` is timed with its steppers cached
(a loop's matrix exponentials are computed once per loop and step, then reused); the
competitors' one-off costs (building the ``NonlinearIOSystem`` or ``StateSpace``) are not timed.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from bench_readme import BATCH_CURVE, FIRST_CALL
from qcar_lib.sim import integrator
from qcar_lib.sim.controllers import saturation
from qcar_lib.sim.design import loop_for
from qcar_lib.sim.metrics import rms
from qcar_lib.model.quarter_car import CRITERIA
from qcar_lib.model.road import BumpRoad
from qcar_lib.sim.simulate import simulate, simulate_batch, simulate_reference

T_END = 5.0
DT_OUT = 1e-3  # grid on which the adaptive solvers' criteria are read, s
REF_RTOL, REF_ATOL = 1e-13, 1e-16  # at rtol 1e-12 the reference itself is off by 7e-11
#: qcar_lib's steps (s): each divides the bump edges 2.25 s and 2.5 s of RP1
DTS = (1e-2, 5e-3, 2.5e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)
RTOLS = tuple(10.0 ** -k for k in range(3, 11))
#: tolerance sweeps cut where one run takes tens of seconds (far right of the diagram)
RTOL_FLOOR = {"RK45": 1e-9, "input_output_response": 1e-8}
BATCH = 512  # scenarios of the metrics-only batch whose cost per simulation is measured
LOOPS = ("pismc", "lqr", "passive")



# ---------------------------------------------------------------- the loop, as every competitor sees it
def segments(road, t_end=T_END):
    """``[(a, b), ...]``: the span cut at the road's kinks (``road.edges``), s."""
    edges = [e for e in getattr(road, "edges", ()) if 0 < e < t_end]
    knots = [0.0] + edges + [t_end]
    return list(zip(knots[:-1], knots[1:]))


def segment_rate(road, a, b):
    """The road rate on ``[a, b]`` as a scalar function of ``t`` (m/s): ``math.sin`` inside a bump."""
    if isinstance(road, BumpRoad):
        mid = 0.5 * (a + b)
        for bump in road.bumps:
            if bump.t1 <= mid <= bump.t2:
                amp, om, t1 = 0.5 * bump.height * bump.omega, bump.omega, bump.t1
                return lambda t: amp * math.sin(om * (t - t1))  # eq. (2.25) differentiated
        return lambda t: 0.0
    return lambda t: float(road.rate(t))


def loop_rhs(lp, rate):
    """``f(t, z) = M z + N r(t) + E phi(Sz z)`` and its Jacobian, from the loop's own matrices."""
    M, N, E, Sz, d = lp.M, lp.N, lp.E, lp.Sz, lp.delta
    if not lp.nonlinear:
        return (lambda t, z: M @ z + N * rate(t)), (lambda t, z: M)
    ES = np.outer(E, Sz)

    def f(t, z):
        s = Sz @ z
        return M @ z + N * rate(t) + E * (s / (abs(s) + d))

    def jac(t, z):
        s = Sz @ z
        return M + ES * (d / (abs(s) + d) ** 2)

    return f, jac


def criteria_signals(lp, road, t, Z):
    """The three criteria (3, len(t)) from the loop state ``Z`` (len(t), nz) on ``t``."""
    r = road.rate(t)
    phi = saturation(Z @ lp.Sz, lp.delta) if lp.nonlinear else np.zeros(t.size)
    return (Z @ lp.Yz[:3].T + r[:, None] * lp.Yr[:3] + phi[:, None] * lp.Yphi[:3]).T


def output_grid(dt=DT_OUT):
    return np.linspace(0.0, T_END, round(T_END / dt) + 1)


def solve_segments(lp, road, t_out, method, rtol, atol, dense=False):
    """``solve_ivp`` restarted at the kinks: the state on ``t_out`` (or the dense pieces)."""
    z = np.zeros(lp.nz)
    Z = np.empty((t_out.size, lp.nz))
    pieces = []
    for a, b in segments(road, t_out[-1]):
        f, jac = loop_rhs(lp, segment_rate(road, a, b))
        kw = {"jac": jac} if method in ("Radau", "LSODA", "BDF") else {}
        sel = (t_out >= a - 1e-12) & (t_out <= b + 1e-12)
        sol = solve_ivp(f, (a, b), z, method=method, rtol=rtol, atol=atol, dense_output=dense,
                        t_eval=None if dense else t_out[sel], **kw)
        if not sol.success:
            raise RuntimeError(f"{method} failed on [{a}, {b}] s at rtol {rtol}: {sol.message}")
        Z[sel] = sol.sol(t_out[sel]).T if dense else sol.y.T
        pieces.append((a, b, sol.sol))
        z = sol.y[:, -1]
    return pieces if dense else Z


def io_systems(lp, road):
    """Per segment, the loop as a python-control ``NonlinearIOSystem`` (the same matrices)."""
    out = []
    for k, (a, b) in enumerate(segments(road)):
        f, _ = loop_rhs(lp, segment_rate(road, a, b))
        out.append((a, b, ct.nlsys(lambda t, z, u, params, f=f: f(t, z), None, states=lp.nz, inputs=1,
                                   outputs=lp.nz, name=f"loop_{lp.label}_{k}")))
    return out


def io_run(systems, lp, t_out, rtol):
    z = np.zeros(lp.nz)
    Z = np.empty((t_out.size, lp.nz))
    for a, b, sys_io in systems:
        sel = (t_out >= a - 1e-12) & (t_out <= b + 1e-12)
        T = t_out[sel]  # the kinks are grid points: each segment starts and ends on one
        r = ct.input_output_response(sys_io, T, 0.0, X0=z, t_eval=T,
                                     solve_ivp_kwargs={"rtol": rtol, "atol": rtol * 1e-4})
        Z[sel] = r.states.T
        z = r.states[:, -1]
    return Z


def forced_run(sysl, road, dt):
    """``forced_response``: exact for an input linear between grid points (first-order hold)."""
    t = output_grid(dt)
    return t, np.asarray(ct.forced_response(sysl, t, road.rate(t)).outputs)


# ---------------------------------------------------------------- reference and errors
def criteria_values(Y):
    """(3, 2): peak and trapezoidal RMS of each criterion of ``Y`` (3, n_t)."""
    return np.stack([np.max(np.abs(Y), axis=1), rms(Y)], axis=1)


class Reference:
    """The tight solution, dense: the criteria on any grid, and a run's errors against them."""

    def __init__(self, lp, road):
        self.lp, self.road = lp, road
        self.pieces = solve_segments(lp, road, output_grid(), "DOP853", REF_RTOL, REF_ATOL, dense=True)

    def signals(self, t):
        Z = np.empty((t.size, self.lp.nz))
        for a, b, sol in self.pieces:
            sel = (t >= a - 1e-12) & (t <= b + 1e-12)
            Z[sel] = sol(t[sel]).T
        return criteria_signals(self.lp, self.road, t, Z)

    def errors(self, t, Y=None, values=None):
        """``max_relative_error`` (peaks and RMS) and, from signals, ``max_pointwise_error``."""
        Yr = self.signals(t)
        vr = criteria_values(Yr)
        v = criteria_values(Y) if values is None else values
        out = {"max_relative_error": float(np.max(np.abs(v - vr) / np.abs(vr)))}
        if Y is not None:
            out["max_pointwise_error"] = float(np.max(np.max(np.abs(Y - Yr), axis=1) / vr[:, 0]))
        return out


def reference_check(design, name, ref, road):
    """Largest pointwise difference (relative to the peak) between the reference and
    :func:`simulate_reference` at the same tolerances, on the 1 ms grid."""
    observed = name == "pismc"
    est = design.interp.disturbance_estimate if observed else "none"
    sr = simulate_reference(design.controller(name), road, design.params, design.observer if observed else None,
                            est, t_end=T_END, dt=DT_OUT, rtol=REF_RTOL, atol=REF_ATOL, B_plant=design.B)
    Y = np.stack([sr["criteria"][c] for c in CRITERIA])
    Yr = ref.signals(sr["t"])
    return float(np.max(np.max(np.abs(Y - Yr), axis=1) / np.max(np.abs(Yr), axis=1)))


# ---------------------------------------------------------------- the sweeps
def jobs(lp, road, ref):
    """``(method, setting, run)``: ``run()`` returns the point's errors (timed: the call only)."""
    t_out = output_grid()
    out = []
    for dt in DTS:
        out.append(("qcar_lib", {"dt_s": dt}, lambda dt=dt: simulate(lp, road, t_end=T_END, dt=dt),
                    lambda r: ref.errors(r.t, np.stack([r.criteria[c] for c in CRITERIA]))))
    for dt in DTS:
        out.append((FIRST_CALL, {"dt_s": dt}, lambda dt=dt: first_call(lp, road, dt),
                    lambda r: ref.errors(r.t, np.stack([r.criteria[c] for c in CRITERIA]))))
    for dt in DTS:
        roads = [road] * BATCH

        def err(r):
            v = np.array([[r.metrics[c]["peak"][0], r.metrics[c]["rms"][0]] for c in CRITERIA])
            return ref.errors(r.t, values=v)

        out.append((BATCH_CURVE, {"dt_s": dt, "batch": BATCH},
                    lambda dt=dt, roads=roads: simulate_batch(lp, roads, t_end=T_END, dt=dt, metrics_only=True),
                    err))
    for method in ("RK45", "DOP853", "LSODA", "Radau"):
        for tol in RTOLS:
            if tol < RTOL_FLOOR.get(method, 0.0):
                continue
            out.append((f"solve_ivp {method}", {"rtol": tol, "atol": tol * 1e-4},
                        lambda m=method, tol=tol: solve_segments(lp, road, t_out, m, tol, tol * 1e-4),
                        lambda Z: ref.errors(t_out, criteria_signals(lp, road, t_out, Z))))
    systems = io_systems(lp, road)
    for tol in RTOLS:
        if tol < RTOL_FLOOR["input_output_response"]:
            continue
        out.append(("input_output_response", {"rtol": tol, "atol": tol * 1e-4, "solve_ivp_method": "RK45"},
                    lambda tol=tol: io_run(systems, lp, t_out, tol),
                    lambda Z: ref.errors(t_out, criteria_signals(lp, road, t_out, Z))))
    if not lp.nonlinear:  # E == 0: an LTI system from r to the criteria
        sysl = ct.ss(lp.M, lp.N[:, None], lp.Yz[:3], lp.Yr[:3, None])
        for dt in DTS:
            out.append(("forced_response", {"dt_s": dt}, lambda dt=dt: forced_run(sysl, road, dt),
                        lambda tY: ref.errors(tY[0], tY[1])))
    return out


def first_call(lp, road, dt):
    """One simulation of a loop not seen before: its matrix exponentials computed, not cached."""
    integrator._STEPPER_CACHE.clear()
    return simulate(lp, road, t_end=T_END, dt=dt)


def repeats_for(first_s):
    """How many timed runs a job gets, from its first run's time (s)."""
    return 9 if first_s < 0.02 else 5 if first_s < 0.2 else 3 if first_s < 1.5 else 1


#: s: a job shorter than this gets an untimed call right before each of its timed calls after the first
WARM_BELOW_S = 0.02


def time_jobs(job_list):
    """Median times, the repeats interleaved across the jobs; one list of points per method.

    Each job runs right after another method's (interleaved, so that load changes hit every
    method alike), which leaves the caches to the job before: a short job's first run is
    measurably slower for it. The same rule for every method: a job under :data:`WARM_BELOW_S`
    gets one untimed call before each timed one after its first, and the first (cold) run is
    left out of the median of a job timed three times or more.
    """
    times = [[] for _ in job_list]
    results = [None] * len(job_list)
    for rnd in range(9):
        for i, (_, _, run, _) in enumerate(job_list):
            if rnd and rnd >= repeats_for(times[i][0]):
                continue
            if rnd and times[i][0] < WARM_BELOW_S:
                run()
            t0 = time.perf_counter()
            results[i] = run()
            times[i].append(time.perf_counter() - t0)
    out = {}
    for (method, setting, _, err), ts, res in zip(job_list, times, results):
        ts = ts[1:] if len(ts) >= 3 else ts
        t_med = statistics.median(ts)
        if "batch" in setting:
            t_med /= setting["batch"]
        out.setdefault(method, []).append({"setting": setting, "time_s": t_med, "repeats": len(ts), **err(res)})
    return out


def work_precision(design, road):
    """``{loop: {method: [points]}}`` and ``{loop: reference check}`` (see the module docstring)."""
    wp, checks = {}, {}
    for name in LOOPS:
        lp = loop_for(design, name, name == "pismc")
        ref = Reference(lp, road)
        checks[name] = reference_check(design, name, ref, road)
        js = jobs(lp, road, ref)
        for method, setting, run, _ in js:  # steppers of every dt into qcar_lib's cache; kernels compiled
            if method.startswith("qcar_lib") and method != FIRST_CALL:
                run()
        wp[name] = time_jobs(js)
    return wp, checks


# ---------------------------------------------------------------- the claim
def pareto(points):
    """The points no other point beats in both time and error, by error descending (coarse first)."""
    pts = sorted(points, key=lambda p: (p["time_s"], p["max_relative_error"]))
    front, best = [], math.inf
    for p in pts:
        if p["max_relative_error"] < best:
            front.append(p)
            best = p["max_relative_error"]
    return front  # time ascending, error descending


def time_at_error(front, err):
    """qcar_lib's time at error ``err``, interpolated log-log along its front; None if out of reach.

    Above the coarsest point's error the coarsest point's time (no extrapolation to faster runs).
    """
    e = [p["max_relative_error"] for p in front]
    t = [p["time_s"] for p in front]
    if err >= e[0]:
        return t[0]
    if err < e[-1]:
        return None
    for i in range(len(front) - 1):
        if e[i + 1] <= err <= e[i]:
            if e[i] == e[i + 1]:
                return t[i]
            w = (math.log(e[i]) - math.log(err)) / (math.log(e[i]) - math.log(e[i + 1]))
            return math.exp(math.log(t[i]) + w * (math.log(t[i + 1]) - math.log(t[i])))
    return None  # pragma: no cover - the bracketing above covers [e[-1], e[0]]


def speedups(wp, ours="qcar_lib"):
    """``competitor (loop) -> smallest t_competitor / t_qcar_lib`` over every accuracy it reaches.

    Returns the summary and, per competitor, every point compared (None where ``qcar_lib``'s
    finest step is less accurate than the competitor's point).
    """
    summary, detail = {}, {}
    for loop_name, res in wp.items():
        front = pareto(res[ours])
        for comp, pts in res.items():
            if comp.startswith("qcar_lib"):
                continue
            rows = []
            for p in pts:
                tq = time_at_error(front, p["max_relative_error"])
                rows.append({"competitor_setting": p["setting"], "competitor_error": p["max_relative_error"],
                             "competitor_time_s": p["time_s"], "qcar_lib_time_s": tq,
                             "ratio": None if tq is None else p["time_s"] / tq})
            key = f"{comp} ({loop_name})"
            ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
            summary[key] = min(ratios) if ratios else None
            detail[key] = rows
    return summary, detail


# ---------------------------------------------------------------- the diagram
def plot_work_precision(wp, out_dir: Path):
    """The work-precision diagram, one panel per loop, one line per method: PNG and SVG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from qcar_lib.sim.controllers import label

    methods = list(dict.fromkeys(m for res in wp.values() for m in res))  # one colour per method, every panel
    colour = {m: f"C{i % 10}" for i, m in enumerate(methods)}
    fig, axes = plt.subplots(1, len(wp), figsize=(4.4 * len(wp), 4.8), sharey=True)
    for ax, (loop_name, res) in zip(np.atleast_1d(axes), wp.items()):
        for method in methods:
            if method not in res:
                ax.plot([], [], ".--", color=colour[method], label=method)  # in the legend all the same
                continue
            ours = method.startswith("qcar_lib")
            ax.loglog([p["max_relative_error"] for p in res[method]], [p["time_s"] for p in res[method]],
                      "o-" if ours else ".--", lw=2.0 if ours else 1.0, color=colour[method], label=method)
        ax.set_title(label(loop_name) + (" + observer" if loop_name == "pismc" else ""))
        ax.set_xlabel("max relative error of the criteria (peak, RMS) (-)")
        ax.invert_xaxis()
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("time of one 5 s simulation (s)")
    handles, labels = np.atleast_1d(axes)[-1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle("Work-precision on RP1: the same loop matrices, restarted at the bump edges")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext, meta in (("png", {"Software": None}), ("svg", {"Date": None, "Creator": None})):
        p = out_dir / f"fig_bench_1_work_precision.{ext}"
        fig.savefig(p, format=ext, dpi=120, metadata=meta)
        paths.append(p)
    plt.close(fig)
    return paths
