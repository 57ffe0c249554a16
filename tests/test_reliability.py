"""Reliability (issue 15): bad input is refused by name, runs are reproducible and say what made them,
publishing is all-or-nothing, and nothing starts that cannot finish.

Tests named ``test_break<N>_...`` reproduce break N of the issue; tests/test_make.py drives make itself.
"""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qcar_lib.sim import budget
from qcar_lib.pipeline import notebook_params as params, params_cells
from qcar_lib.publish import provenance
from qcar_lib.model.quarter_car import QuarterCarParams
from qcar_lib.model.options import OPTIONS, Interpretation
from qcar_lib.sim.controllers import Passive
from qcar_lib.model.road import Bump, BumpRoad, rp1
from qcar_lib.sim.loop import build_loop
from qcar_lib.sim.simulate import simulate, simulate_batch, simulate_reference

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
FIELDS = ("mb", "mw", "kb", "kw", "cb")
bad_numbers = st.one_of(st.floats(max_value=0.0, allow_nan=False), st.just(math.nan), st.just(math.inf),
                        st.just(-math.inf))


# ---------------------------------------------------------------- library-level bad input (kept)

@settings(max_examples=40, deadline=None)
@given(field=st.sampled_from(FIELDS), value=bad_numbers)
def test_any_non_positive_or_non_finite_parameter_is_refused_by_name(field, value):
    with pytest.raises(ValueError) as exc:
        QuarterCarParams(**{field: value})
    assert field in str(exc.value)


@settings(max_examples=40, deadline=None)
@given(t1=st.floats(0, 10, allow_nan=False), width=st.floats(-5, 0, allow_nan=False))
def test_a_bump_that_ends_before_it_starts_is_refused(t1, width):
    with pytest.raises(ValueError, match="t2"):
        Bump(0.1, t1, t1 + width)


@settings(max_examples=30, deadline=None)
@given(height=st.floats(min_value=-1e6, max_value=-1e-12, allow_nan=False, allow_infinity=False))
def test_a_negative_bump_height_is_a_pothole(height):
    # negative heights are potholes (issue 13): the road is the bump mirrored, never refused up to
    # qcar_lib.model.road.MAX_ROAD_HEIGHT (1e6 m; beyond it tests/test_confirming.py: refused by name)
    b = Bump(height, 2.25, 2.5)
    assert float(BumpRoad([b]).height(2.375)) == pytest.approx(height, rel=1e-12)


@pytest.mark.parametrize("height", [float("nan"), float("inf"), -float("inf"), "0.1"])
def test_a_bump_height_that_is_not_a_finite_number_is_refused(height):
    with pytest.raises((ValueError, TypeError), match="height"):
        Bump(height, 2.25, 2.5)


@pytest.mark.parametrize("name", [k for k, (c, _, _) in OPTIONS.items() if c is not None])
def test_unknown_option_value_lists_the_valid_names(name):
    with pytest.raises(ValueError) as exc:
        Interpretation(**{name: "no_such_reading"})
    msg = str(exc.value)
    assert name in msg and all(choice in msg for choice in OPTIONS[name][0])


@pytest.mark.parametrize("name", [k for k, (c, _, _) in OPTIONS.items() if c is None])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_numeric_options_must_be_finite_positive(name, value):
    with pytest.raises(ValueError, match=name):
        Interpretation(**{name: value})


def test_a_step_too_coarse_for_the_bump_is_refused():
    # the RP1 bump lasts 0.25 s: 20 steps need dt <= 12.5 ms; 25 ms divides the edges but is too coarse
    loop = build_loop(Passive(), disturbance_estimate="none")
    with pytest.raises(ValueError, match="dt"):
        simulate(loop, rp1(), t_end=5.0, dt=0.025)


# ---------------------------------------------------------------- break 5: bad input accepted

def _defaults_ns(stem, **changes):
    return {**params.defaults(stem), **changes}


@pytest.mark.parametrize("raw, expected", [("false", False), ("False", False), ("TRUE", True), (False, False)])
def test_break5_quick_false_is_false(raw, expected):
    # papermill's `-p quick false` injects the string "false" (truthy): today's main ran quick mode
    assert params.check("A1_tuning", _defaults_ns("A1_tuning", quick=raw)).values["quick"] is expected


@pytest.mark.parametrize("raw", ["no", "0", 0, 1, "yes please", None])
def test_break5_quick_that_is_not_a_boolean_is_refused(raw):
    with pytest.raises(params.ParameterError, match="quick"):
        params.check("A1_tuning", _defaults_ns("A1_tuning", quick=raw))


def test_break5_numbers_as_strings_are_numbers():
    # YAML 1.1 (papermill -y, and today's run_notebooks) reads 1e-3 as the string '1e-3'
    v = params.coerce_all("01_model", {"dt": "1e-3", "mb": "300", "t_end": "5"}, complete=True)
    assert v == {"dt": 1e-3, "mb": 300.0, "t_end": 5.0} and isinstance(v["dt"], float)


@pytest.mark.parametrize("stem, name", [("04_simulations", "k_sgn"), ("01_model", "mbb"), ("A2_robustness", "sample")])
def test_break5_a_misspelt_parameter_is_an_error_not_a_warning(stem, name):
    with pytest.raises(params.ParameterError, match=f"unknown parameter '{name}'"):
        params.check(stem, _defaults_ns(stem, **{name: "300"}))
    with pytest.raises(params.ParameterError, match=name):  # before a kernel starts
        from qcar_lib.pipeline.run_notebooks import check_cli_parameters
        check_cli_parameters(ROOT / "notebooks" / f"{stem}.ipynb", [(name, "300")])


BAD = [  # (notebook, parameter, value): each from the list
    ("A1_tuning", "travel_limit", 0.0), ("A1_tuning", "penalty", math.nan), ("A1_tuning", "w_acc", -1.0),
    ("A1_tuning", "force_limit", math.inf), ("A1_tuning", "seed", 1.5), ("A1_tuning", "seed", -3),
    ("A1_tuning", "seed", "abc"), ("A1_tuning", "starts", 1.5), ("A1_tuning", "starts", 0),
    ("A2_robustness", "mc_samples", 2.5), ("A2_robustness", "classes", "rp1"), ("A2_robustness", "classes", []),
    ("A2_robustness", "classes", ["Z"]), ("A2_robustness", "psd_seeds", []), ("A2_robustness", "force_limits", [-1.0]),
    ("A2_robustness", "f_max_hz", 0.05), ("A2_robustness", "transient", 25.0), ("A2_robustness", "mb_range", 1.5),
    ("02_pismc", "sweep_deltas", []), ("02_pismc", "sweep_deltas", [1.0, -5.0]), ("02_pismc", "C", [1.0, 2.0]),
    ("02_pismc", "rho", 0.0), ("02_pismc", "delta", -1.0), ("02_pismc", "t_end", 1.0), ("01_model", "dt", 1.0),
    ("01_model", "f_max_hz", 0.01), ("01_model", "bump_t2", 2.0), ("03_observer", "noise_seed", -1),
    ("03_observer", "noise_acceleration_std", -0.1), ("04_simulations", "k_sign", "plus"),
    ("04_simulations", "dt", 0.0), ("04_simulations", "run_sweep", "maybe"), ("04_simulations", "mb", "heavy"),
]


@pytest.mark.parametrize("stem, name, value", BAD, ids=[f"{s}-{n}-{v!r}" for s, n, v in BAD])
def test_break5_every_bad_value_is_refused_with_name_value_and_expectation(stem, name, value):
    with pytest.raises(params.ParameterError) as exc:
        params.check(stem, _defaults_ns(stem, **{name: value}))
    msg = str(exc.value)
    assert f"{name} = {value!r}" in msg and "expected" in msg


def test_break5_every_problem_is_reported_at_once():
    with pytest.raises(params.ParameterError) as exc:
        params.check("A1_tuning", _defaults_ns("A1_tuning", travel_limit=0.0, penalty=math.nan, k_sgn="x"))
    assert str(exc.value).startswith("3 invalid parameter(s) of A1_tuning")


def test_break5_a1_cost_settings_are_validated_in_the_library_too():
    from qcar_lib.studies.tuning import CostSpec

    for bad in ({"travel_limit": 0.0}, {"penalty": math.nan}, {"w_acc": -1.0}, {"w_acc": 0.0, "w_wheel": 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            CostSpec(**bad)


@settings(max_examples=60, deadline=None)
@given(dt=st.floats(1e-4, 2.0, allow_nan=False))
def test_break5_a_suggested_step_is_one_the_same_rule_accepts(dt):
    # today's main refused dt = 1.0 with a suggestion (0.25 s) that the bump-resolution rule refuses
    msg = budget.road_step_problem(dt, 5.0, edges=(2.25, 2.5), resolution=0.25)
    s = budget.suggest_step(dt, 5.0, edges=(2.25, 2.5), resolution=0.25)
    if msg is None:
        assert s == dt
    else:
        assert s is not None and f"dt = {s!r}" in msg
        assert budget.road_step_problem(s, 5.0, edges=(2.25, 2.5), resolution=0.25) is None
        loop = build_loop(Passive(), disturbance_estimate="none")
        if 5.0 / s < 1e5:
            simulate(loop, rp1(), t_end=5.0, dt=s)  # the simulator accepts it too
        with pytest.raises(ValueError, match="dt"):
            simulate(loop, rp1(), t_end=5.0, dt=dt)


def test_break5_simulator_bad_inputs_are_refused_by_name():
    loop = build_loop(Passive(), disturbance_estimate="none")
    with pytest.raises(TypeError, match="road must be a RoadProfile"):
        simulate(loop, "rp1")
    with pytest.raises(ValueError, match=r"z0 must have shape \(5,\)"):
        simulate(loop, rp1(), z0=[0.0, 0.0])
    for bound in (-1.0, math.nan, 0.0):
        with pytest.raises(ValueError, match="divergence_bound"):
            simulate_batch(loop, rp1(), divergence_bound=bound)
    # an empty batch, a flag given as text, a controller's name for a loop: each named, with its value
    for empty in ([], ()):
        with pytest.raises(ValueError, match=r"roads must be a RoadProfile or a non-empty list or tuple of them; got"):
            simulate_batch(loop, empty, t_end=1.0)
    with pytest.raises(TypeError, match="metrics_only must be True or False; got 'no'"):
        simulate_batch(loop, rp1(), t_end=1.0, metrics_only="no")
    with pytest.raises(TypeError, match="loops must be a Loop .*; got 'pismc'"):
        simulate_batch("pismc", rp1(), t_end=1.0)
    assert simulate_batch(loop, rp1(), t_end=1.0, metrics_only=np.True_).z is None  # numpy's bool is a bool


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_break5_papermill_lists_every_parameter_of_the_cell_and_the_registry(path):
    # A2's force_limits had '=' in its unit comment: papermill could not see it
    import ast

    import papermill as pm

    nb = json.loads(path.read_text())
    cell = next(c for c in nb["cells"] if "parameters" in c.get("metadata", {}).get("tags", []))
    tree = ast.parse("".join(cell["source"]))
    in_cell = {n.targets[0].id: ast.literal_eval(n.value) for n in tree.body}
    seen = set(pm.inspect_notebook(str(path)))
    registry = params.defaults(path.stem)
    assert list(in_cell) == list(registry) and seen == set(in_cell)
    # the literals are the registry's defaults; options' defaults come from qcar_lib.model.options.OPTIONS,
    # so a change of an option default fails here until the cell is regenerated (python -m qcar_lib.pipeline.params_cells)
    assert in_cell == registry
    for k in set(in_cell) & set(OPTIONS):
        assert in_cell[k] == OPTIONS[k][1], k


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_notebook_checks_its_parameters_right_after_the_cell_and_documents_each(path):
    nb = json.loads(path.read_text())
    i = next(k for k, c in enumerate(nb["cells"]) if "parameters" in c.get("metadata", {}).get("tags", []))
    assert "".join(nb["cells"][i + 1]["source"]) == params_cells.validation_source(path.stem)
    assert "".join(nb["cells"][i - 1]["source"]) == params_cells.markdown(path.stem)
    for p in params.REGISTRY[path.stem]:
        assert f"| `{p.name}` |" in params_cells.markdown(path.stem)


def test_break5_a_parameters_cell_with_an_equals_in_a_comment_is_caught():
    # the rule above must reject what broke A2: papermill drops the line
    import papermill as pm
    from papermill.translators import PythonTranslator

    cell = {"source": 'force_limits = [0.0, 400.0]  # N, (0 = unlimited)\nquick = False  # bool'}
    assert [p.name for p in PythonTranslator.inspect(cell)] == ["quick"]
    assert pm  # imported for the translator registry


def test_break5_vehicle_parameters_and_options_reach_the_design():
    other = [c for c in OPTIONS["k_sign"][0] if c != OPTIONS["k_sign"][1]][0]  # whichever is not the default
    ns = _defaults_ns("A1_tuning", mb="350", k_sign=other)
    c = params.check("A1_tuning", ns)
    assert c.vehicle == QuarterCarParams(mb=350.0) and c.interp.k_sign == other
    assert c.provenance["non_default"] == {"mb": 350.0, "k_sign": other}
    assert not c.provenance["default_reading"]


def test_registry_covers_every_notebook_and_every_option_is_exposed_where_the_design_is_built():
    assert set(params.REGISTRY) == {p.stem for p in NOTEBOOKS}
    for stem in ("02_pismc", "03_observer", "04_simulations", "A1_tuning", "A2_robustness"):
        names = set(params.defaults(stem))
        assert set(FIELDS) <= names and {"k_sign", "b_matrix", "sensors", "disturbance_estimate"} <= names, stem
    assert set(OPTIONS) <= set(params.defaults("04_simulations"))


# ---------------------------------------------------------------- break 6: runaway runs


@pytest.mark.parametrize("kw", [{"rho": -1e9}, {"delta": 1e-9}], ids=["rho=-1e9", "delta=1e-9"])
def test_break6_thin_boundary_layers_are_refused_before_they_start(kw):
    from qcar_lib.sim.design import make_design, run

    design = make_design(**kw)
    t0 = time.perf_counter()
    with pytest.raises(budget.BudgetExceeded, match="budget") as exc:
        run(design, "pismc", rp1())
    assert time.perf_counter() - t0 < 10
    assert "scenario-steps" in str(exc.value) or "GiB" in str(exc.value)


@pytest.mark.parametrize("kw", [{"t_end": 1e5}, {"dt": 1e-9}], ids=["t_end=1e5", "dt=1e-9"])
def test_break6_long_or_fine_runs_are_refused_with_size_and_limit(kw):
    loop = build_loop(Passive(), disturbance_estimate="none")
    with pytest.raises(budget.BudgetExceeded) as exc:
        simulate(loop, rp1(), **kw)
    msg = str(exc.value)
    assert "exceeds" in msg or "over the memory budget" in msg
    assert any(ch.isdigit() for ch in msg) and ("2e+08" in msg or "2 GiB" in msg)


def test_break6_reference_solver_is_bounded_too():
    from qcar_lib.sim.design import make_design

    design = make_design(rho=-1e9)
    with pytest.raises(budget.BudgetExceeded, match="simulate_reference"):
        simulate_reference(design.pismc, rp1(), observer=None, disturbance_estimate="exact")


def test_break6_the_budget_accepts_the_figures_runs_and_rejects_just_above():
    budget.check(5001, 12, 500, stored=True)  # the Monte Carlo of A2
    with pytest.raises(budget.BudgetExceeded):
        budget.check(budget.step_budget() + 1, 1, 1, stored=False)


# ---------------------------------------------------------------- break 3 and provenance


def _prov(**changes):
    reading = {k: d for k, (_, d, _) in OPTIONS.items()}
    p = {"notebook": "x", "reading": reading, "default_reading": True, "non_default": {}, "quick": False}
    for k, v in changes.items():
        if k in OPTIONS:
            p["reading"] = {**reading, k: v}
            p["default_reading"] = False
            p["non_default"] = {k: v}
        else:
            p[k] = v
    return p


def test_break3_mixed_readings_are_refused():
    other = [c for c in OPTIONS["k_sign"][0] if c != OPTIONS["k_sign"][1]][0]
    with pytest.raises(provenance.MixedReadings, match="k_sign"):
        provenance.same_reading({"02.json": _prov(), "04.json": _prov(k_sign=other)})
    with pytest.raises(provenance.MixedReadings, match="quick"):
        provenance.same_reading({"02.json": _prov(), "04.json": _prov(quick=True)})
    assert provenance.same_reading({"a": _prov(), "b": _prov()})["default_reading"]
    assert provenance.banner({"a": _prov(), "b": _prov()}) == ""
    assert "NOT THE DEFAULT" in provenance.banner({"a": _prov(k_sign=other)})


def _site_outputs(tmp_path, provs):
    (tmp_path / "results").mkdir(parents=True)
    (tmp_path / "figures").mkdir()
    for stem, p in provs.items():
        (tmp_path / "results" / f"{stem}.json").write_text(json.dumps({"provenance": p}))
        # published by a run (the site shows only what a manifest lists: issue 29 item 5)
        m = tmp_path / "build" / "manifest" / f"{stem}.json"
        m.parent.mkdir(parents=True, exist_ok=True)
        m.write_text(json.dumps({"notebook": stem, "outputs": {
            f"results/{stem}.json": provenance.file_hash(tmp_path / "results" / f"{stem}.json")}}))
    (tmp_path / "nbs").mkdir()
    return tmp_path


def test_break3_the_site_refuses_to_mix_readings_and_says_loudly_when_not_default(tmp_path):
    from qcar_lib.pipeline.website import build_site

    other = [c for c in OPTIONS["k_sign"][0] if c != OPTIONS["k_sign"][1]][0]
    out = _site_outputs(tmp_path / "mixed", {"02_pismc": _prov(), "04_simulations": _prov(k_sign=other)})
    with pytest.raises(provenance.MixedReadings):
        build_site(out / "nbs", out / "site", outputs=out)
    out = _site_outputs(tmp_path / "same", {"02_pismc": _prov(k_sign=other), "04_simulations": _prov(k_sign=other)})
    index = build_site(out / "nbs", out / "site", outputs=out).read_text()
    assert "NOT THE DEFAULT READING" in index and "k_sign" in index
    out = _site_outputs(tmp_path / "default", {"02_pismc": _prov(), "04_simulations": _prov()})
    assert "NOT THE DEFAULT" not in build_site(out / "nbs", out / "site", outputs=out).read_text()


def test_break3_the_report_heading_says_non_default():
    other = [c for c in OPTIONS["k_sign"][0] if c != OPTIONS["k_sign"][1]][0]
    params.check("04_simulations", _defaults_ns("04_simulations", k_sign=other))
    head = "\n".join(provenance.report_heading("04_simulations"))
    assert "(default interpretation)" not in head and "NON-DEFAULT" in head and "k_sign" in head
    params.check("04_simulations", _defaults_ns("04_simulations"))
    if not os.environ.get("QCAR_QUICK"):
        assert provenance.report_heading("04_simulations") == ["## Verdicts (default interpretation)"]


def test_break3_the_readme_runs_other_parameters_through_the_staged_runner():
    # the README's re-run section (up to its next section) and the page it moved to (issue 26)
    for path in (ROOT / "README.md", ROOT / "docs" / "options.md"):
        text = path.read_text()
        start = text.index("## Re-running under other parameters")
        end = text.find("\n## ", start + 3)
        section = text[start:] if end < 0 else text[start:end]
        assert "python -m qcar_lib.pipeline.run_notebooks" in section, path.name
        assert "papermill -k" not in section, path.name  # the unstaged direct path is not offered


def test_break3_publishing_is_all_or_nothing_across_figures_and_results(tmp_path, monkeypatch):
    from qcar_lib.pipeline import run_notebooks as rn

    out = tmp_path / "out"
    for d in ("figures", "results"):
        (out / d).mkdir(parents=True)
    old = {out / "figures" / f"f{i}.png": f"old{i}".encode() for i in range(3)}
    old[out / "results" / "r.json"] = b"{}"
    for f, b in old.items():
        f.write_bytes(b)
    stage = tmp_path / "stage"
    moves = []
    for f in old:
        s = stage / f.relative_to(out)
        s.parent.mkdir(parents=True, exist_ok=True)
        s.write_bytes(b"new")
        moves.append((s, f))
    moves.append((stage / "figures" / "extra.png", out / "figures" / "extra.png"))
    (stage / "figures" / "extra.png").write_bytes(b"new")
    real = os.replace

    def failing(src, dst):  # results/ cannot be written (read-only for an ordinary user)
        if Path(dst).parent == out / "results" and Path(src).parent != tmp_path / "backup":
            raise PermissionError(13, "Permission denied", str(dst))
        return real(src, dst)

    monkeypatch.setattr(rn.os, "replace", failing)
    with pytest.raises(PermissionError):
        rn.publish(moves, tmp_path / "backup")
    assert {f: f.read_bytes() for f in old} == old  # every figure put back
    assert not (out / "figures" / "extra.png").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break3_read_only_results_publish_nothing(tmp_path):
    out = tmp_path / "out"
    (out / "results").mkdir(parents=True)
    (out / "results").chmod(0o555)
    try:
        r = _run("01_model.ipynb", out)
        assert r.returncode == 1 and "publishing failed" in r.stderr
        assert not list((out / "figures").glob("*")) if (out / "figures").exists() else True
    finally:
        (out / "results").chmod(0o755)


def test_break7_timings_are_not_results(tmp_path, monkeypatch):
    from qcar_lib.publish import outputs

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    outputs.write_results("A2_robustness", {"x": 1.0, "timings_s": {"a": 0.1}})
    r = json.loads((tmp_path / "results" / "A2_robustness.json").read_text())
    assert "timings_s" not in r and r["x"] == 1.0 and "provenance" in r
    assert json.loads((tmp_path / "build" / "timings" / "A2_robustness.json").read_text()) == {"a": 0.1}


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break7_make_gives_every_notebook_the_same_thread_count_whatever_jobs():
    env = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    # the default OUT (`.`, relative to -C): make refuses an OUT whose path has a space, and the
    # checkout's own path may have one
    outs = [subprocess.run(["make", "-n", "-C", str(ROOT), f"JOBS={j}", "./build/manifest/01_model.json",
                            # -W names the prerequisite as the Makefile does (relative to -C), so that the
                            # recipe is printed even when make figures has already built that notebook
                            "-W", "notebooks/01_model.ipynb"],
                           capture_output=True, text=True, env=env, timeout=60).stdout for j in (1, 2)]
    assert outs[0] == outs[1] and "NUMBA_NUM_THREADS=1" in outs[0] and "OPENBLAS_NUM_THREADS=1" in outs[0]


# ---------------------------------------------------------------- real notebook runs


def _run(nb, out, *params_, runner=True):
    env = {**os.environ, "QCAR_OUTPUT_DIR": str(out)}
    env.pop("QCAR_QUICK", None)
    if runner:
        args = [sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", str(ROOT / "notebooks" / nb), str(out / "nb.ipynb")]
    else:
        args = [sys.executable, "-m", "papermill", "-k", "python3", "--cwd", str(ROOT / "notebooks"),
                str(ROOT / "notebooks" / nb), str(out / "nb.ipynb")]
    for name, value in params_:
        args += ["-p", name, value]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    r = _run("01_model.ipynb", out)
    assert r.returncode == 0, r.stderr
    return out


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.suffix in (".png", ".svg", ".json") and "build" not in p.parts}


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_bad_parameter_is_refused_before_running_and_keeps_the_last_good_outputs(good_run):
    before = _snapshot(good_run)
    assert any(str(k).startswith("figures") for k in before) and any(str(k).startswith("results") for k in before)
    r = _run("01_model.ipynb", good_run, ("mb", "-290"))
    assert r.returncode == 2
    assert "mb = '-290' kg: expected a finite number > 0" in r.stderr and "FAILED 01_model" in r.stderr
    assert _snapshot(good_run) == before
    assert not [p for p in good_run.iterdir() if p.name.startswith(".staging")]


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break5_direct_papermill_with_a_misspelt_name_fails_in_the_validation_cell(tmp_path):
    r = _run("01_model.ipynb", tmp_path, ("mbb", "300"), runner=False)
    assert r.returncode != 0 and "ParameterError" in r.stderr and "unknown parameter 'mbb'" in r.stderr
    assert not (tmp_path / "results").exists()


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break7_two_runs_give_byte_identical_figures_and_results(good_run, tmp_path):
    r = _run("01_model.ipynb", tmp_path)
    assert r.returncode == 0, r.stderr
    a, b = _snapshot(good_run), _snapshot(tmp_path)
    assert a.keys() == b.keys()
    different = [str(k) for k in a if a[k] != b[k]]
    assert not different, different


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break2_every_published_file_is_in_the_manifest_with_its_hash_and_provenance(good_run):
    m = json.loads((good_run / "build" / "manifest" / "01_model.json").read_text())
    files = {str(k) for k in _snapshot(good_run)}
    assert set(m["outputs"]) == files
    for rel, sha in m["outputs"].items():
        assert provenance.file_hash(good_run / rel) == sha
    prov = json.loads((good_run / "results" / "01_model.json").read_text())["provenance"]
    assert prov == m["provenance"] and prov["quick"] is False and provenance.is_default(prov)
    assert prov["code_version"]["qcar_lib_sha256"] == provenance.library_hash()


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break2_figures_carry_their_provenance_in_their_metadata(good_run):
    png = next((good_run / "figures").glob("*.png")).read_bytes()
    svg = next((good_run / "figures").glob("*.svg")).read_text()
    assert b"qcar_lib notebook 01_model; reading default" in png
    assert "qcar_lib notebook 01_model; reading default" in svg


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break2_foreign_outputs_are_not_built(good_run, tmp_path):
    from qcar_lib.pipeline.run_notebooks import problems

    nb = ROOT / "notebooks" / "01_model.ipynb"
    mp = good_run / "build" / "manifest" / "01_model.json"
    assert problems(nb, good_run) == []
    m = json.loads(mp.read_text())
    saved = mp.read_text()
    try:
        m["provenance"]["quick"] = True
        mp.write_text(json.dumps(m))
        assert any("quick" in w for w in problems(nb, good_run))
        m["provenance"]["quick"] = False
        m["provenance"]["non_default"] = {"mb": 300.0}
        mp.write_text(json.dumps(m))
        assert any("non-default" in w for w in problems(nb, good_run))
    finally:
        mp.write_text(saved)


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_published_files_are_world_readable(good_run):
    mode = (good_run / "results" / "01_model.json").stat().st_mode & 0o777
    assert mode & 0o044 == 0o044 or os.umask(os.umask(0)) & 0o044


_ISO_SUM = """
import hashlib, numpy as np
from qcar_lib.model import iso8608 as iso
rng = np.random.default_rng(1)
amp, om, ph = rng.random(400), rng.random(400) * 100, rng.random(400) * 6
print(hashlib.sha256(iso._eval_uniform(0.0, 1e-3, 20000, amp, om, ph, 0).tobytes()).hexdigest())
"""


@pytest.mark.integration  # a subprocess, a notebook run or a cluster (tests/conftest.py)
def test_break7_iso_roads_do_not_depend_on_the_blas_thread_count():
    # A2's PSD check changed in the last digits between JOBS=1 and JOBS=2: a threaded BLAS product
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = {subprocess.run([sys.executable, "-c", _ISO_SUM], env={**env, "OPENBLAS_NUM_THREADS": str(n),
                                                                    "OMP_NUM_THREADS": str(n)},
                          capture_output=True, text=True, timeout=120, check=True).stdout for n in (1, 2)}
    assert len(out) == 1, out


def test_break3_a_failed_publish_puts_the_old_manifest_back(tmp_path, monkeypatch):
    from qcar_lib.pipeline import run_notebooks as rn

    man, fig = tmp_path / "build" / "manifest" / "x.json", tmp_path / "figures" / "a.png"
    for f, b in ((man, b"old manifest"), (fig, b"old figure")):
        f.parent.mkdir(parents=True)
        f.write_bytes(b)
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "a.png").write_bytes(b"new")
    (tmp_path / "s" / "m.json").write_bytes(b"new manifest")
    real = os.replace

    def failing(src, dst):
        if Path(dst) == man and Path(src).name == "m.json":
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(rn.os, "replace", failing)
    with pytest.raises(OSError):
        rn.publish([(tmp_path / "s" / "a.png", fig), (tmp_path / "s" / "m.json", man)], tmp_path / "bk", remove=[man])
    assert man.read_bytes() == b"old manifest" and fig.read_bytes() == b"old figure"


def test_break3_the_site_compares_the_notebooks_results_only(tmp_path):
    # make bench writes results/benchmark.json (provenance 'not recorded': no reading). The site
    # builds beside it, without a warning; a notebook's result that lacks its reading still warns
    from qcar_lib.pipeline.website import build_site

    bench = {"notebook": "benchmark", "recorded": False, "note": "written outside a notebook run"}
    out = _site_outputs(tmp_path / "bench", {"02_pismc": _prov(), "04_simulations": _prov(), "benchmark": bench})
    assert "NOT THE DEFAULT" not in build_site(out / "nbs", out / "site", outputs=out).read_text()
    out = _site_outputs(tmp_path / "unrecorded", {"02_pismc": _prov(), "04_simulations": dict(bench, notebook="04")})
    with pytest.raises(provenance.MixedReadings, match="k_sign"):  # a reading against none: named, key by key
        build_site(out / "nbs", out / "site", outputs=out)
