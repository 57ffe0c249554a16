"""The README's Speed section is what the benchmark renders from the run it shows (issue 14).

``make bench`` writes ``results/benchmark.json`` (generated, untracked) and the same bytes to
the tracked ``benchmarks/benchmark.json``, and renders the README block from it. Here the
committed README block must equal what ``benchmarks/bench_readme.py`` renders from the
committed ``benchmarks/benchmark.json``: a number typed into the README, or data changed
without the README, fails.
"""

from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench_readme():
    spec = importlib.util.spec_from_file_location("bench_readme", ROOT / "benchmarks" / "bench_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def data(bench_readme):
    return json.loads(bench_readme.README_DATA.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def readme():
    return (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_speed_block_is_rendered_from_the_committed_benchmark(bench_readme, data, readme):
    assert bench_readme.readme_block(readme) == bench_readme.speed_section(data), (
        "README.md's Speed block differs from what benchmarks/bench_readme.py renders from "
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
