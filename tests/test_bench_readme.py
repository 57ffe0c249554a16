"""The Speed section (docs/performance.md, moved from the README: issue 26) is what the benchmark
renders from the run it shows (issue 14).

``make bench`` writes ``results/benchmark.json`` (generated, untracked) and the same bytes to
the tracked ``benchmarks/benchmark.json``, and renders the page's block from it. Here the
committed block must equal what ``benchmarks/bench_readme.py`` renders from the
committed ``benchmarks/benchmark.json``: a number typed into the page, or data changed
without the page, fails.
"""

from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load_benchmark_module(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench_readme():
    return _load_benchmark_module("bench_readme")


@pytest.fixture(scope="module")
def data(bench_readme):
    return json.loads(bench_readme.README_DATA.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def readme():
    return (ROOT / "docs" / "performance.md").read_text(encoding="utf-8")


def test_readme_speed_block_is_rendered_from_the_committed_benchmark(bench_readme, data, readme):
    assert bench_readme.readme_block(readme) == bench_readme.speed_section(data), (
        "docs/performance.md's Speed block differs from what benchmarks/bench_readme.py renders from "
        "benchmarks/benchmark.json: run `make bench` (it writes both), do not edit the block by hand")


def test_a_number_typed_into_the_readme_is_caught(bench_readme, data, readme):
    block = bench_readme.readme_block(readme)
    ratio = next(v for v in data["speedup_at_equal_accuracy"].values() if v is not None)
    doctored = block.replace(bench_readme._x(ratio), bench_readme._x(ratio * 3), 1)
    assert doctored != block  # the doctoring did change the block
    assert doctored != bench_readme.speed_section(data)


def test_data_changed_without_the_readme_is_caught(bench_readme, data, readme):
    d = copy.deepcopy(data)
    key = next(k for k, v in d["speedup_at_equal_accuracy"].items() if v is not None)
    d["speedup_at_equal_accuracy"][key] *= 3
    assert bench_readme.readme_block(readme) != bench_readme.speed_section(d)
    d = copy.deepcopy(data)
    d["load_average_1_5_15_min"]["start"][0] += 1.0
    assert bench_readme.readme_block(readme) != bench_readme.speed_section(d)


def test_a_readme_without_the_markers_is_a_clear_error(bench_readme):
    with pytest.raises(ValueError, match="speed:start"):
        bench_readme.readme_block("# a README\nno block here\n")


def test_the_data_holds_the_work_precision_of_every_method(data):
    wp = data["work_precision"]
    assert set(wp) == {"pismc", "lqr", "passive"}
    for loop, res in wp.items():
        expected = {"qcar_lib", "solve_ivp RK45", "solve_ivp DOP853", "solve_ivp LSODA", "solve_ivp Radau",
                    "input_output_response"} | ({"forced_response"} if loop != "pismc" else set())
        assert expected <= set(res)
        for pts in res.values():
            assert len(pts) >= 3
            assert all({"setting", "time_s", "max_relative_error"} <= set(p) for p in pts)


@pytest.mark.parametrize("chain, kernel, single, heading", [
    (4.0, 5.0, 9.0, "out of reach with this step"),  # the steps alone over the target
    (2.5, 4.0, 9.0, "out of reach with this kernel"),  # the steps within, the kernel call over
    (2.0, 2.5, 4.0, "missed"),  # both within: the work around the call decides
    (1.0, 1.5, 2.5, "The ratio."),  # the target met
])
def test_the_ratio_paragraph_says_what_the_numbers_say(bench_readme, data, chain, kernel, single, heading):
    # the paragraph's heading and its verdict follow the measured ratios (times as multiples of
    # the batch's per-simulation cost), not a fixed text
    d = copy.deepcopy(data)
    q = d["quiet"]
    per = q["batch_per_simulation_s"]
    q["step_chain_median_s"], q["step_chain_over_batch_per_simulation"] = chain * per, chain
    q["single_run_kernel_median_s"] = kernel * per
    q["single_run_median_s"], q["single_over_batch_per_simulation"] = single * per, single
    text = bench_readme.speed_section(d)
    para = next(line for line in text.splitlines() if "A single run is 5,000 dependent steps" in line)
    assert heading in para.split("A single run is")[0], para[:120]
    others = {"out of reach with this step", "out of reach with this kernel", "missed", "The ratio."} - {heading}
    assert not any(h in para.split("A single run is")[0] for h in others)
    assert ("no trimming" in para) == (kernel > 3.0)


@pytest.mark.parametrize("floor, within", [(1.9, True), (3.5, False)])
def test_the_floor_paragraph_says_what_the_numbers_say(bench_readme, data, floor, within):
    # the longer recurrence against the time a single run has at the target: what is left for
    # everything else, or "out of reach with this step, whatever the code", computed from the measured times
    d = copy.deepcopy(data)
    q = d["quiet"]
    per = q["batch_per_simulation_s"]
    q["psi_chain_median_s"], q["state_chain_median_s"] = 0.5 * floor * per, floor * per
    text = bench_readme.speed_section(d)
    para = next(line for line in text.splitlines() if line.startswith("**The floor of a step.**"))
    assert ("out of reach with this step, whatever the code" in para) == (not within)
    left = (3.0 - floor) * per * 1e3
    assert (f"leaves {left:.3g} ms" in para) == within, para
    row = next(line for line in text.splitlines() if "the longer of a step's two recurrences" in line)
    assert f"{floor:.1f}x" in row


@pytest.mark.parametrize("fraction, caveat", [(0.82, False), (1.001, True)])
def test_a_fraction_near_the_limit_is_read_as_noise_not_as_beating_it(bench_readme, data, fraction, caveat):
    # the limit is measured apart from the batch: near 100% the text says so instead of letting the
    # number read as the batch beating its own limit
    d = copy.deepcopy(data)
    d["limit"]["fraction_of_machine_rate"] = fraction
    para = next(line for line in bench_readme.speed_section(d).splitlines() if line.startswith("**The limit.**"))
    assert f"**{100 * fraction:.0f}%** of it" in para
    assert ("within the noise" in para) == caveat
    assert "The target of 10,000 simulations/s needs" in para


@pytest.mark.parametrize("walls, met", [([27.0, 31.0, 29.5], True), ([29.0, 33.5, 30.5], False)])
def test_make_figures_is_judged_on_the_median_warm_run(bench_readme, data, walls, met):
    # three warm runs; the median one (not the best, not the first) is held to the target
    d = copy.deepcopy(data)
    f = d["make_figures"]
    f["warm_runs_wall_s"], f["wall_s"] = walls, sorted(walls)[1]
    para = next(line for line in bench_readme.speed_section(d).splitlines() if line.startswith("**`make figures`**"))
    assert " / ".join(f"{w:.1f} s" for w in walls) in para
    assert f"**{sorted(walls)[1]:.1f} s** wall" in para
    assert ("<= 30 s: met)" in para) == met and ("**not met**" in para) == (not met)


@pytest.mark.parametrize("part", ["saving", "cells", "kernel"])
def test_the_biggest_part_of_make_figures_is_the_largest_measured_one(bench_readme, data, part):
    # the four parts add up to the runners' wall times; the one called the biggest is the largest
    d = copy.deepcopy(data)
    for v in d["make_figures"]["notebooks"].values():
        v["runner_wall_s"], v["duration_s"], v["cells_s"] = 10.0, 9.9, {"kernel": 5.0}.get(part, 8.0)
        v["saving_figures_s"] = {"saving": 6.0, "cells": 1.0, "kernel": 0.5}[part]
    text = bench_readme.speed_section(d)
    biggest = next(line for line in text.splitlines() if line.endswith("(the biggest part)"))
    assert biggest.startswith({"saving": "- saving the figures", "cells": "- the rest of the cells",
                               "kernel": "- each kernel's start"}[part])
    assert sum(line.endswith("(the biggest part)") for line in text.splitlines()) == 1


@pytest.mark.parametrize("around, outside", [(3.7, True), (1.2, False)])
def test_the_work_around_the_call_is_held_to_the_target_on_its_own(bench_readme, data, around, outside):
    # the Python around the kernel call, as a multiple of the batch's per-simulation cost: above the
    # target, no kernel (however fast) can bring a single run within it, and the text says so
    d = copy.deepcopy(data)
    q = d["quiet"]
    per = q["batch_per_simulation_s"]
    q["single_run_median_s"] = q["single_run_kernel_median_s"] + around * per
    para = next(line for line in bench_readme.speed_section(d).splitlines() if line.startswith("**Where a single run"))
    assert f"{around:.1f}x the batch per simulation on its own" in para
    assert ("a kernel that took no time at all would still leave" in para) == outside


# -- the explorer's latency block of docs/explorer.md (issue 27), from the key `explorer` of the same file --

@pytest.fixture(scope="module")
def bench_explorer():
    return _load_benchmark_module("bench_explorer")


@pytest.fixture(scope="module")
def explorer_page():
    return (ROOT / "docs" / "explorer.md").read_text(encoding="utf-8")


def test_explorer_latency_block_is_rendered_from_the_committed_benchmark(bench_explorer, data, explorer_page):
    assert "explorer" in data, "benchmarks/benchmark.json has no key `explorer`: run `make bench`"
    assert bench_explorer.page_block(explorer_page) == bench_explorer.latency_section(data["explorer"]), (
        "docs/explorer.md's latency block differs from what benchmarks/bench_explorer.py renders from "
        "benchmarks/benchmark.json: run `make bench` (it writes both), do not edit the block by hand")
    e = data["explorer"]
    for part in ("design", "simulations", "verdicts", "drawing", "transfer", "total", "cpu_total"):
        assert set(e["in_process"]["stats"][part]) == {"median_ms", "p95_ms"}
    assert len(e["in_process"]["load_average_start"]) == len(e["in_process"]["load_average_end"]) == 3


def test_explorer_latency_changed_without_the_page_is_caught(bench_explorer, data, explorer_page):
    d = copy.deepcopy(data["explorer"])
    part = d.get("browser") or d["in_process"]
    key = "page" if "browser" in d else "total"
    part["stats"][key]["median_ms"] *= 3
    assert bench_explorer.page_block(explorer_page) != bench_explorer.latency_section(d)
    d = copy.deepcopy(data["explorer"])
    d["in_process"]["load_average_start"][0] += 1.0
    assert bench_explorer.page_block(explorer_page) != bench_explorer.latency_section(d)
    with pytest.raises(ValueError, match="explorer-latency:start"):
        bench_explorer.page_block("# a page\nno block here\n")


def test_explorer_latency_verdict_follows_the_numbers(bench_explorer, data):
    d = copy.deepcopy(data["explorer"])
    st = d["in_process"]["stats"]["total"]
    st["median_ms"], st["p95_ms"] = 100.0, 400.0  # the p95 over its target
    assert "targets **not met** (kernel total)" in bench_explorer.latency_section(d)
    st["median_ms"], st["p95_ms"] = 100.0, 200.0
    assert "targets met (kernel total)" in bench_explorer.latency_section(d)
    st["median_ms"], st["p95_ms"] = 160.0, 200.0  # the median over its target
    assert "targets **not met** (kernel total)" in bench_explorer.latency_section(d)
