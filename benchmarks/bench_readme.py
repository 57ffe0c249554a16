"""The Speed section of ``docs/performance.md``, rendered from one benchmark result; nothing in it typed by hand.

``make bench`` writes ``results/benchmark.json`` (generated, not tracked, like every file of
``results/``), and, with it, the same bytes to ``benchmarks/benchmark.json`` (tracked): the
run that the page shows. :func:`speed_section` turns that data into the block between the
page's markers; ``tests/test_bench_readme.py`` checks that the committed block is
exactly what it renders from the committed ``benchmarks/benchmark.json``, so the two cannot
drift apart.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

README_START, README_END = "<!-- speed:start -->", "<!-- speed:end -->"
#: names of qcar_lib's curves in ``work_precision`` (as :mod:`work_precision` writes them)
BATCH_CURVE, FIRST_CALL = "qcar_lib batch (per simulation)", "qcar_lib first call (new loop)"
#: the tracked copy of the run behind the Speed section
README_DATA = Path(__file__).resolve().parent / "benchmark.json"
#: the page that shows the Speed section (moved out of the README, issue 26)
SPEED_PAGE = Path(__file__).resolve().parents[1] / "docs" / "performance.md"
_BLOCK = re.compile(re.escape(README_START) + r"\n(.*?)\n" + re.escape(README_END), re.S)


def _ms(s):
    return f"{s * 1e3:.3g} ms"  # three significant digits: 0.0873 ms, 0.92 ms, 380 ms


def _setting(key, value):
    """A competitor's setting as a reader reads it: ``dt_s 0.01`` -> ``dt 0.01 s``."""
    return f"{key[:-2]} {value:g} s" if key.endswith("_s") else f"{key} {value:g}"


def _met(ok):
    return "yes" if ok else "**no**"


def _x(r):
    return f"{r:,.1f}x" if r < 10 else f"{r:,.0f}x"


def _load(ld):
    return " / ".join(f"{v:g}" for v in ld)


def _speedup_rows(b):
    lines = ["| competitor (loop) | smallest speed-up of `qcar_lib` | at the competitor's setting (error) | "
             "accuracies compared |", "|---|---|---|---|"]
    slower = []
    for key, ratio in b["speedup_at_equal_accuracy"].items():
        rows = b["speedup_at_equal_accuracy_detail"][key]
        ok = [r for r in rows if r["ratio"] is not None]
        if not ok:
            lines.append(f"| {key} | - (never as accurate) | | 0 of {len(rows)} |")
            continue
        worst = min(ok, key=lambda r: r["ratio"])
        setting = ", ".join(_setting(k, v) for k, v in worst["competitor_setting"].items() if not isinstance(v, str))
        verdict = _x(ratio) if ratio >= 1 else f"**{_x(1 / ratio)} slower**"
        if ratio < 1:
            slower.append(key)
        lines.append(f"| {key} | {verdict} | {setting} ({worst['competitor_error']:.1e}) | {len(ok)} of {len(rows)} |")
    return lines, slower


def _work_precision_lines(b):
    wp = b["work_precision"]
    speed = b["speedup_at_equal_accuracy"]
    ratios = [r for r in speed.values() if r is not None]
    rows, slower = _speedup_rows(b)
    unreached = {k: sum(r["ratio"] is None for r in pts) for k, pts in b["speedup_at_equal_accuracy_detail"].items()}
    unreached = {k: n for k, n in unreached.items() if n}
    lines = [
        f"**Work-precision** (`{b['figures'][0]}`, written by the same run): every method integrates the same "
        "pre-assembled loop matrices, `z' = M z + N r(t) + E phi(Sz z)`, restarted at the bump edges "
        "(`road.edges`); each sweeps its accuracy knob (`dt` for `qcar_lib` and `forced_response`, `rtol` with "
        "`atol = 1e-4 rtol` for the adaptive solvers). Error: the largest relative error of the six criteria "
        "values (peak and RMS of body acceleration, suspension travel, wheel deflection) against a DOP853 reference "
        f"(rtol {b['work_precision_reference']['rtol']:g}, atol {b['work_precision_reference']['atol']:g}, "
        "restarted at the edges, read on each method's own grid); that reference and `simulate_reference` "
        "(built from the controller and observer objects) agree to "
        + ", ".join(f"{v:.0e} ({k})" for k, v in b["work_precision_reference"]["check_vs_simulate_reference"].items())
        + " of the peak. Loops: `pismc` is the Chapter 5 loop (PISMC with the observer), `lqr` the LQR with full "
        "state feedback (no observer), `passive` the passive car. Medians of repeated runs, the repeats interleaved "
        "across the methods, short runs warmed by an untimed call first, the same rule for every method (load "
        f"average {b['work_precision_load_at_start'][0]:g} as the sweeps began); these single-run times come from "
        "that interleaved sweep, the table above from back-to-back repeats, so the two can differ by a little. "
        "`qcar_lib`'s own curves (PISMC + observer):",
        "",
        "| dt | error | single run | first call of a new loop | per simulation in a batch of "
        f"{_batch_size(wp)} (metrics only) |",
        "|---|---|---|---|---|",
    ]
    curves = wp["pismc"]
    for p, f, q in zip(curves["qcar_lib"], curves[FIRST_CALL], curves[BATCH_CURVE]):
        lines.append(f"| {p['setting']['dt_s'] * 1e3:g} ms | {p['max_relative_error']:.1e} | {_ms(p['time_s'])} | "
                     f"{_ms(f['time_s'])} | {_ms(q['time_s'])} |")
    lines += [
        "",
        "The speed-up at equal accuracy is the competitor's time over the time of `qcar_lib`'s fastest single run "
        "that is at least as accurate: interpolated log-log between the points of `qcar_lib`'s work-precision front, "
        "and, for a competitor coarser than `qcar_lib`'s coarsest point, that point's time (never extrapolated to a "
        "faster, less accurate run, so the ratio errs on the competitor's side). The table gives its smallest value "
        "over every accuracy the competitor reaches:",
        "",
        *rows,
        "",
    ]
    if ratios:
        worst = min((k for k in speed if speed[k] is not None), key=speed.get)
        claim = (f"At every accuracy that a competitor reaches and `qcar_lib`'s finest step reaches too, one "
                 f"`qcar_lib` simulation is at least **{_x(min(ratios))}** faster (against {worst})")
        if slower:
            claim = "`qcar_lib` is **not** faster everywhere: it is slower against " + ", ".join(slower)
        for key, what in (("speedup_at_equal_accuracy_first_call", "as the first call of a new loop (its matrix "
                           "exponentials computed)"),
                          ("speedup_at_equal_accuracy_batch", f"per simulation in a batch of {_batch_size(wp)}")):
            vals = {k: r for k, r in b[key].items() if r is not None}
            if not vals:
                continue
            k_min = min(vals, key=vals.get)
            if vals[k_min] >= 1:
                claim += f"; {what}, at least {_x(vals[k_min])} (against {k_min})"
            else:
                n_slow = sum(r < 1 for r in vals.values())
                claim += (f"; {what}, **not** faster everywhere: {_x(1 / vals[k_min])} slower than {k_min}, "
                          f"slower than {n_slow} of {len(vals)} competitors at some accuracy")
        lines.append(claim + ".")
    if unreached:
        finest = min(p["setting"]["dt_s"] for p in curves["qcar_lib"])
        lines.append(f"Where a competitor is more accurate than `qcar_lib`'s finest step (dt {finest:g} s), there is "
                     "no ratio: " + ", ".join(f"{k} ({n} point{'s' * (n > 1)})" for k, n in unreached.items()) + ".")
    return lines


def _range(nbs, key):
    vals = sorted(v[key] for v in nbs.values())
    return f"{vals[0]:.2f} to {vals[-1]:.2f} s a notebook ({sum(vals):.1f} s in all)"


def _figures_lines(b):
    f = b["make_figures"]
    nbs = f["notebooks"]
    target = b["targets"]["make_figures_wall_s"]
    total = sum(v["duration_s"] for v in nbs.values())
    cells = sum(v["cells_s"] for v in nbs.values())
    saving = sum(v["saving_figures_s"] for v in nbs.values())
    files = sum(v["figure_files_saved"] for v in nbs.values())
    runners = sum(v["runner_wall_s"] for v in nbs.values())
    warm = f["warm_runs_wall_s"]
    # where the notebooks' time goes: four parts that add up to the runners' wall times
    parts = {"saving the figures (in cells)": saving,
             "the rest of the cells (imports, simulations, designs, tables)": cells - saving,
             "each kernel's start and exit, and papermill's own work between the cells": total - cells,
             "papermill reading and writing the notebook, the runner checking and hashing its outputs": runners - total}
    biggest = max(parts, key=parts.get)
    lines = [
        f"**`make figures`**, run by the same benchmark on this venv into an empty folder (`OUT`): once first "
        f"({f['first_run_wall_s']:.1f} s; it may compile kernels whose source changed), then {len(warm)} times warm: "
        + " / ".join(f"{w:.1f} s" for w in warm) + " (load "
        + " / ".join(f"{x:g}" for x in f["warm_runs_load_at_start"]) + " at their starts). The median warm run, "
        f"**{f['wall_s']:.1f} s** wall, is the one the target is about (<= {target:g} s: "
        f"{'met' if f['wall_s'] <= target else '**not met**'}) and the one described here: "
        f"{f['cpu_user_s'] + f['cpu_system_s']:.0f} s of CPU ({f['cpu_user_s']:.0f} s user, "
        f"{f['cpu_system_s']:.0f} s system), {f['jobs']} notebooks at a time. Its notebooks' runners took "
        f"{runners:.1f} s in all (from papermill's call to the outputs checked, before publishing), which went to:",
        "",
        *[f"- {name}: {v:.1f} s ({100 * v / runners:.0f}%)" + (" (the biggest part)" if name == biggest else "")
          for name, v in parts.items()],
        "",
        f"At {f['jobs']} at a time that is {runners / f['jobs']:.1f} s a lane against the run's {f['wall_s']:.1f} s; "
        "the rest is each runner's process start and its publishing, make's own checks before and after, and "
        "a lane left idle while the other finishes its last notebook. "
        f"Of the rest of the cells, about {len(nbs) * f['notebook_start']['notebook_start_s']:.1f} s is what every kernel "
        f"does first, {len(nbs)} times: a fresh process importing what a notebook imports (python-control among it), "
        f"building the default design and running one simulation (numba's first load) takes "
        f"{f['notebook_start']['notebook_start_s']:.2f} s (median of {f['notebook_start']['repeat']}; a bare "
        f"`python -c pass`, {f['notebook_start']['bare_python_s']:.2f} s). "
        f"A kernel's start (from papermill's start to the first cell) took {_range(nbs, 'kernel_start_s')}, its exit "
        f"(from the last cell to papermill's end: the shutdown request answered and the process gone, the heap frozen "
        f"at exit, `run_engine.KERNEL_FAST_EXIT`) {_range(nbs, 'kernel_exit_s')}. "
        f"Saving the figures is {files} files, PNG and SVG (`outputs.save_figure`: each file drawn once, encoded and "
        "written; the runner sums the times the kernel logs). Per notebook (papermill's durations and cell times; the "
        "runner's wall time from its manifest):",
        "",
        "| notebook | runner | papermill duration | in its cells | of which saving figures | longest cell |",
        "|---|---|---|---|---|---|",
    ]
    for stem, v in sorted(nbs.items(), key=lambda kv: -kv[1]["runner_wall_s"]):
        lines.append(f"| {stem} | {v['runner_wall_s']:.1f} s | {v['duration_s']:.1f} s | {v['cells_s']:.1f} s | "
                     f"{v['saving_figures_s']:.1f} s ({v['figure_files_saved']} files) | {v['longest_cell_s']:.1f} s |")
    return lines + [""]


def _batch_size(wp):
    return next(iter(wp.values()))[BATCH_CURVE][0]["setting"]["batch"]


def speed_section(b: dict) -> str:
    """The Speed section of docs/performance.md (markdown, no markers) from a benchmark result.

    Parameters
    ----------
    b : dict
        The content of ``results/benchmark.json`` (as :func:`json.loads` gives it).

    Returns
    -------
    str
        The block that goes between :data:`README_START` and :data:`README_END`.
    """
    m, q, ld = b["machine"], b["quiet"], b["loaded_one_core_hog"]
    lim = b["limit"]
    la = b["load_average_1_5_15_min"]
    tg = b["targets"]
    code = b.get("code_version", {}).get("git") or "unknown"
    ratio_q, ratio_l = q["single_over_batch_per_simulation"], ld["single_over_batch_per_simulation"]
    chain_q, chain_l = q["step_chain_over_batch_per_simulation"], ld["step_chain_over_batch_per_simulation"]
    kern_q, kern_l = q["single_run_kernel_median_s"], ld["single_run_kernel_median_s"]
    per_q, per_l = q["batch_per_simulation_s"], ld["batch_per_simulation_s"]
    around_q = q["single_run_median_s"] - kern_q  # the work around the kernel call, as found
    single_ok = max(q["single_run_median_s"], ld["single_run_median_s"]) < tg["single_run_median_s"]
    floor_q = max(q["psi_chain_median_s"], q["state_chain_median_s"])
    floor_l = max(ld["psi_chain_median_s"], ld["state_chain_median_s"])
    budget_q = tg["single_over_batch_per_simulation"] * per_q  # a single run at the target, as found
    lines = [
        f"Generated by `make bench` from `results/benchmark.json` ({b['date']}, code `{code}`; {m['cpu']}, "
        f"{m['cpu_count']} cores, {m['platform']}, Python {m['python']}, numpy {m['numpy']}, numba threads "
        f"{m['numba_threads']}; load average (1 / 5 / 15 min) {_load(la['start'])} at the start, {_load(la['end'])} "
        f"at the end: a shared machine; the whole benchmark took {b['bench_wall_time_s']:.0f} s). Loop: {b['loop']}; "
        "the batch runs 10,000 such bumps of 2 to 12 cm. Medians of repeated runs; each ratio from two numbers of "
        "the same run. The targets are the project's own (its speed issue); the 1-minute load average lags, so each "
        "column gives it at the start and the end of its measurements.",
        "",
        f"| | as found (load {q['load_at_start'][0]:g} -> {q['load_at_end'][0]:g}) | with a one-core CPU hog (load "
        f"{ld['load_at_start'][0]:g} -> {ld['load_at_end'][0]:g}) | target | met? (as found / with the hog) |",
        "|---|---|---|---|---|",
        f"| single run, median | {_ms(q['single_run_median_s'])} | {_ms(ld['single_run_median_s'])} | "
        f"< {tg['single_run_median_s'] * 1e3:g} ms, loaded or not | {_met(single_ok)} |",
        f"| the same run, metrics only (as the batch) | {_ms(q['single_run_metrics_only_median_s'])} | "
        f"{_ms(ld['single_run_metrics_only_median_s'])} | | |",
        f"| batch of 10,000 (metrics only), per simulation | {_ms(q['batch_per_simulation_s'])} | "
        f"{_ms(ld['batch_per_simulation_s'])} | | |",
        f"| single run / batch per simulation | {ratio_q:.1f}x | {ratio_l:.1f}x | "
        f"<= {tg['single_over_batch_per_simulation']:g}x | {_met(ratio_q <= tg['single_over_batch_per_simulation'])}"
        f" / {_met(ratio_l <= tg['single_over_batch_per_simulation'])} |",
        f"| batch throughput | {q['batch_simulations_per_s']:,.0f} /s | {ld['batch_simulations_per_s']:,.0f} /s "
        f"| >= {tg['batch_sims_per_second_10000']:,} /s | {_met(q['batch_simulations_per_s'] >= tg['batch_sims_per_second_10000'])}"
        f" / {_met(ld['batch_simulations_per_s'] >= tg['batch_sims_per_second_10000'])} |",
        f"| the single run's kernel call alone / batch per simulation | {kern_q / per_q:.1f}x "
        f"({_ms(q['single_run_kernel_median_s'])}) | {kern_l / per_l:.1f}x ({_ms(ld['single_run_kernel_median_s'])}) "
        "| | |",
        f"| the single run's steps alone / batch per simulation | {chain_q:.1f}x ({_ms(q['step_chain_median_s'])}) | "
        f"{chain_l:.1f}x ({_ms(ld['step_chain_median_s'])}) | | |",
        f"| the longer of a step's two recurrences alone / batch per simulation | {floor_q / per_q:.1f}x "
        f"({_ms(floor_q)}) | {floor_l / per_l:.1f}x ({_ms(floor_l)}) | | |",
        "",
        "The single run is one thread and stores its whole trajectory; the batch uses every core (numba threads "
        "above) and keeps only peaks and RMS values; the second row shows what storing costs a single run.",
        "",
        f"**Where a single run's {_ms(q['single_run_median_s'])} go** (as found): the steps themselves "
        f"{_ms(q['step_chain_median_s'])}; the rest of the kernel call (the divergence check, the state's copies, "
        f"storing the trajectory; `single_run_kernel` in `benchmarks/bench_simulate.py`, the kernel called on the "
        f"arguments `simulate` gives it) {_ms(kern_q - q['step_chain_median_s'])}; and the work around the call "
        f"(validation, grid, road rates, the outputs computed from the stored states, assembling the result) "
        f"{_ms(around_q)}, {around_q / per_q:.1f}x the batch per simulation on its own"
        + (f": a kernel that took no time at all would still leave a single run outside "
           f"{tg['single_over_batch_per_simulation']:g}x."
           if around_q / per_q > tg["single_over_batch_per_simulation"] else "."),
        "",
        ("**Why the ratio target is out of reach with this step.** " if chain_q > tg["single_over_batch_per_simulation"]
         else "**Why the ratio target is out of reach with this kernel.** "
         if kern_q / per_q > tg["single_over_batch_per_simulation"]
         else "**Why the ratio target is missed.** " if ratio_q > tg["single_over_batch_per_simulation"]
         else "**The ratio.** ")
        + "A single run is 5,000 dependent steps, each "
        "needing the one before; inside each, the sliding variable's three stages (three divisions) come one "
        "after the other. The last row times those steps and nothing else (the kernel's own step, inlined as in a "
        "single run, its end state checked equal to the single run's, to the bit: `benchmarks/bench_simulate.py`, "
        f"`_step_chain`): {_ms(q['step_chain_median_s'])}, {chain_q:.1f}x the batch's "
        f"{_ms(q['batch_per_simulation_s'])} per simulation, which runs 128 scenarios per SIMD block on every core. "
        + (f"So as found, no trimming around the step (Python, storing the trajectory, assembling the result) can "
           f"bring a single run within {tg['single_over_batch_per_simulation']:g}x. "
           if chain_q > tg["single_over_batch_per_simulation"] else
           f"As found, the steps alone are within the target, but the kernel call alone (the steps with the divergence "
           f"check and the stored trajectory) is {kern_q / per_q:.1f}x: no trimming of the work around the call can "
           f"bring a single run within {tg['single_over_batch_per_simulation']:g}x. "
           if kern_q / per_q > tg["single_over_batch_per_simulation"] else
           "As found, the steps alone are within the target: what a single run spends around them decides it. ")
        + f"With the hog the batch loses one of its cores, and the steps alone are {chain_l:.1f}x"
        + (": there the target fails on the work around the step, not on the step itself."
           if chain_l <= tg["single_over_batch_per_simulation"] else "."),
        "",
        "**The floor of a step.** Each step continues two chains: Kutta's three psi stages (three divisions, one "
        "after the other) and the state's update `Phi z` (for every entry, a sum over the state). Timed alone on the "
        "run's own numbers (`recurrence_floors` in `benchmarks/bench_simulate.py`: the run's sigma rows into the "
        "psi stages, their psi values into the state update, whose end state is checked equal to the run's, to the "
        f"bit), the psi stages take {_ms(q['psi_chain_median_s'])} ({q['psi_chain_median_s'] / per_q:.1f}x the "
        "batch): a bound on any step of this scheme, whatever the order of its sums. The state update takes "
        f"{_ms(q['state_chain_median_s'])}, with its sums in the written order, the order that keeps a single run "
        "and a batch lane equal to the bit (another order could shorten it, and would change the last bits of "
        f"every number). So the step as written cannot take less than {_ms(floor_q)} "
        f"({floor_q / per_q:.1f}x); it takes {_ms(q['step_chain_median_s'])}, because the next sigma's sums wait "
        f"on the new state and the two chains only partly overlap. A single run at "
        f"{tg['single_over_batch_per_simulation']:g}x the batch has {_ms(budget_q)} in all; "
        + (f"the longer chain alone leaves {_ms(budget_q - floor_q)} of it for everything else (the sigma sums, "
           f"the divergence check, storing, and the work around the call), which takes "
           f"{_ms(q['single_run_median_s'] - floor_q)} now."
           if floor_q < budget_q else
           "the longer chain alone takes more than that: out of reach with this step, whatever the code around it."),
        "",
        f"First call of a new loop (matrix exponentials computed, then cached; median of 9, the cache cleared "
        "before each): "
        f"{_ms(b['single_run']['first_call_s'])}; interpreted engine (the same step, no JIT): "
        f"{_ms(b['single_run']['interpreted_engine_median_s'])}. "
        f"Batches of 1 / 100 / 10,000: "
        + " / ".join(f"{v:,.0f}" for v in b["batch_sims_per_second"].values())
        + f" simulations/s; peak memory of the 10,000 batch {b['batch_peak_memory_mb']:.0f} MB (target < 1 GB).",
        "",
        f"**The limit.** One simulation is about {lim['flop_per_simulation'] / 1e6:.1f} Mflop "
        f"({lim['flop_per_step']} flop a step, counted from the kernel's loops as they run, the zero coefficients "
        "they skip left out: `bench_simulate.flops_per_step`). A numba kernel of the same shape (`Phi z` on blocks of 128 "
        f"scenarios, all threads) runs at {lim['machine_flop_rate_same_shape_kernel'] / 1e9:.1f} Gflop/s here, "
        f"i.e. about {lim['simulations_per_s_at_machine_rate']:,.0f} simulations/s at that rate; the batch reached "
        f"{lim['batch_flop_rate'] / 1e9:.1f} Gflop/s, **{100 * lim['fraction_of_machine_rate']:.0f}%** of it"
        + (" (the limit is itself a measurement, taken at another moment than the batch on a shared machine: a fraction this "
           "near 100% says the batch runs at this kernel shape's rate, within the noise, not that it beats it). "
           if lim["fraction_of_machine_rate"] >= 0.95 else ". ")
        + f"The target of 10,000 simulations/s needs {lim['flop_per_simulation'] * 1e4 / 1e9:.1f} Gflop/s, "
        f"{lim['flop_per_simulation'] * 1e4 / lim['machine_flop_rate_same_shape_kernel']:.1f}x what this kernel "
        "shape reaches on this machine in this run"
        + (": out of reach here at this flop count." if lim["simulations_per_s_at_machine_rate"] < 1e4 else "."),
        "",
        *_figures_lines(b),
        *_work_precision_lines(b),
    ]
    return "\n".join(lines)


def marked_block(text: str, start: str, end: str) -> str:
    """The text between the markers ``start`` and ``end`` of a page; a clear error when they are missing."""
    m = re.search(re.escape(start) + r"\n(.*?)\n?" + re.escape(end), text, re.S)
    if m is None:
        raise ValueError(f"the page has no {start} ... {end} block")
    return m.group(1)


def readme_block(readme_text: str) -> str:
    """The text between the page's speed markers; a clear error when they are missing."""
    return marked_block(readme_text, README_START, README_END)


def update_readme(path: Path, text: str) -> None:
    """Replace the block between the speed markers of the page at ``path`` by ``text``."""
    from qcar_lib.publish.outputs import atomic_write_text

    s = path.read_text(encoding="utf-8")
    readme_block(s)  # the markers are there, or a clear error
    atomic_write_text(path, _BLOCK.sub(lambda _: f"{README_START}\n{text}\n{README_END}", s))


def render_file(path: Path = README_DATA) -> str:
    """:func:`speed_section` of the benchmark result stored at ``path``."""
    return speed_section(json.loads(Path(path).read_text(encoding="utf-8")))


if __name__ == "__main__":  # re-render the Speed block from benchmarks/benchmark.json (no new measurement)
    update_readme(SPEED_PAGE, render_file())
