"""Issue 29, the confirming adversarial pass: the breaks it found, each with the case that broke it.

Every test here failed on the code before its fix (docs/reliability.md, "Adversarial pass of
issue 29, confirming"). In-process only; the ones that start a process are marked integration.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from qcar_lib.model.quarter_car import QuarterCarParams
from qcar_lib.model.road import Bump, BumpRoad, HarmonicRoad, SampledRoad, rp1
from qcar_lib.pipeline import notebook_params as params
from qcar_lib.sim import budget
from qcar_lib.sim.design import loop_for, make_design
from qcar_lib.sim.integrator import max_step


def _refusal(stem, **values):
    with pytest.raises(params.ParameterError) as info:
        params.coerce_all(stem, {k: str(v) for k, v in values.items()}, complete=True)
    return str(info.value)


# ---------------------------------------------------------------- 1. messages that blamed the wrong parameter

def test_confirm_long_t_end_names_t_end_not_the_sweep():
    # before: "Expected len(sweep_deltas) <= 0"
    msg = _refusal("02_pismc", t_end=1e9)
    assert msg.startswith("1 invalid parameter(s)") and "t_end = 1000000000.0 s" in msg
    assert "sweep_deltas" not in msg and "<= 0" not in msg
    assert "step budget" in msg and "Expected t_end <= " in msg
    msg = _refusal("04_simulations", t_end=1e9)
    limit = float(msg.split("Expected t_end <= ")[1].split(" s")[0])
    params.coerce_all("04_simulations", {"t_end": str(limit * 0.99)}, complete=True)  # what it says fits does


def test_confirm_long_road_duration_names_the_span_not_a_count_of_zero():
    # before: "Expected road_components <= 0"
    msg = _refusal("A2_robustness", road_duration=1e12)
    assert "road_duration = 1000000000000.0 s" in msg and "<= 0" not in msg


@pytest.mark.parametrize("stem, name", [("02_pismc", "bump_height"), ("04_simulations", "bump_height"),
                                        ("E1_explorer", "pothole_depth")])
def test_confirm_huge_bump_refused_up_front_naming_it(stem, name):
    # before: passed the check, then "w_rate_max must be finite" in cell 10
    msg = _refusal(stem, **{name: 1e308})
    assert f"{name} = '1e+308' m" in msg or f"{name} = '1e308'" in msg or name in msg
    assert "MAX_ROAD_HEIGHT" in msg and "w_rate_max" not in msg
    params.coerce_all(stem, {name: "10.0"}, complete=True)  # a 10 m bump is a (huge) bump: issue 29 item 19


@pytest.mark.parametrize("build, name", [(lambda: rp1(1e308), "height"), (lambda: Bump(-1e300, 1.0, 2.0), "height"),
                                         (lambda: SampledRoad([0.0, 1.0], [0.0, 1e300]), "w"),
                                         (lambda: HarmonicRoad([1e300, 1e300], [1.0, 1.0], [0.0, 0.0]), "amplitudes"),
                                         (lambda: rp1(0.1, 0.0, 1e-310), "t1"),
                                         (lambda: SampledRoad([0.0, 1e-320, 1.0], [0.0, 1.0, 0.0]), "t")])
def test_confirm_huge_road_refused_naming_the_road_not_divergence_bound(build, name):
    # before: a 1e308 bump blamed divergence_bound (its 50x the amplitude overflowed)
    with pytest.raises(ValueError, match=rf"^{name}\b") as info:
        build()
    assert "divergence_bound" not in str(info.value)


def test_confirm_divergence_bound_of_an_overflowing_custom_road_names_the_road():
    class Tall(BumpRoad):
        def amplitude(self, t_end=math.inf, n=0):
            return 1e308

    with pytest.raises(ValueError, match=r"^road .*amplitude") as info:
        budget.divergence_bound_for([Tall([Bump(0.1, 1.0, 1.25)])], 5.0)
    assert "divergence_bound must" not in str(info.value)
    assert budget.divergence_bound_for([rp1(10.0)], 5.0) == 500.0  # a finite bound is unchanged


def test_confirm_subnormal_mass_names_mb_not_the_weights():
    # before: "q_weight = 100.0, r_weight = 0.1: the Riccati equation (5.3) ... no accurate solution"
    with pytest.raises(ValueError, match=r"^mb must be a positive normal number") as info:
        make_design(QuarterCarParams(mb=1e-320))
    assert "q_weight" not in str(info.value)


@pytest.mark.parametrize("kw", [{"mb": 1e-300}, {"mb": 1e300}, {"kw": 1e-100}])
def test_confirm_absurd_vehicle_design_failure_names_the_vehicle_parameter(kw):
    (name, value), = kw.items()
    with pytest.raises(ValueError, match=rf"^{name} = {re.escape(repr(value))} \(Table 2.1"):
        make_design(QuarterCarParams(**kw))


def test_confirm_far_from_table_lists_only_the_far_ones():
    assert QuarterCarParams().far_from_table() == []
    assert QuarterCarParams(mb=1.0).far_from_table() == []
    assert QuarterCarParams(mb=1e-4, kw=1e12).far_from_table() == [("mb", 1e-4, 290.0), ("kw", 1e12, 190000.0)]


# ---------------------------------------------------------------- 2. the step a thin boundary layer forces

@pytest.mark.parametrize("stem, values, names", [
    ("02_pismc", {"sweep_deltas": [1e-12]}, ("sweep_rho", "min(sweep_deltas)")),
    ("02_pismc", {"rho": 1e300}, ("rho = 1e+300", "delta = 15.0")),
    ("02_pismc", {"rho": -1e9}, ("rho = -1000000000.0", "delta")),
    ("02_pismc", {"sweep_rho": 1e6}, ("sweep_rho = 1000000.0", "memory budget")),
    ("04_simulations", {"rho": 1e300}, ("rho = 1e+300",)),
    ("04_simulations", {"delta": 1e-12}, ("delta = 1e-12",)),
    ("E1_explorer", {"delta": 1e-9}, ("delta = 1e-09",)),
])
def test_confirm_thin_boundary_layer_refused_before_any_kernel(stem, values, names):
    # before: accepted by the pre-kernel check; the kernel started and the simulator's budget refused it
    msg = _refusal(stem, **values)
    assert "refines the step" in msg and "refused before any simulation" in msg
    for n in names:
        assert n in msg
    assert len(msg) < 1000


def test_confirm_boundary_layer_estimate_is_the_simulators_step():
    # the budget's rule (delta / |rho|) is the integrator's max_step on the notebooks' PISMC loops
    d = make_design(rho=-250.0, delta=0.5)
    for observed in (True, False):
        lp = loop_for(d, "pismc", observed=observed)
        assert max_step(lp) == pytest.approx(0.5 / 250.0, rel=1e-12)
        assert lp.nz <= budget.NOTEBOOK_LOOP_STATES


def test_confirm_layers_that_fit_still_run():
    for stem in ("02_pismc", "04_simulations", "E1_explorer"):
        params.coerce_all(stem, {}, complete=True)
    params.coerce_all("02_pismc", {"rho": "-1e5"}, complete=True)  # Section 5.1.3's case
    assert budget.run_problem(5.0, 1e-3, 1, layer=("rho", 1e5, "delta", 15.0)) is None
    assert budget.run_problem(5.0, 1e-3, 1, layer=("rho", 1e9, "delta", 15.0)) is not None


# ---------------------------------------------------------------- 3. the unclear cases, settled

def test_confirm_website_help_prints_usage_not_a_folder(capsys):
    # before: "notebooks_dir = '--help' does not exist; run `make figures` first", exit 2
    from qcar_lib.pipeline import website

    assert website.main(["--help"]) == 0
    out = capsys.readouterr()
    assert out.out.startswith("usage: python -m qcar_lib.pipeline.website") and "does not exist" not in out.out + out.err
    assert website.main(["-h"]) == 0


@pytest.mark.parametrize("argv, expect", [(["--bogus"], "unknown option '--bogus'"), (["a", "b", "c"], "3 arguments"),
                                          (["--headline", "--x"], "unknown option '--x'")])
def test_confirm_website_unknown_options_refused_with_usage(argv, expect, capsys):
    from qcar_lib.pipeline import website

    assert website.main(argv) == 2
    err = capsys.readouterr().err
    assert expect in err and "usage:" in err


def test_confirm_website_into_a_file_names_site_dir(tmp_path, monkeypatch, capsys):
    # before: "FAILED make report: [Errno 17] File exists: '.../afile'" (no argument named)
    from qcar_lib.pipeline import website

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    afile = tmp_path / "afile"
    afile.write_text("mine\n")
    for site in (afile, afile / "sub"):
        assert website.main([str(nbs), str(site)]) == 2
        err = capsys.readouterr().err
        assert f"site_dir = {str(site)!r}" in err and "is a file" in err
    assert afile.read_text() == "mine\n"
    assert website.main([str(afile), str(tmp_path / "site")]) == 2
    assert f"notebooks_dir = {str(afile)!r} is a file" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--verify", "--summary"])
@pytest.mark.parametrize("arg, expect", [("notebooks" + "/nope.ipynb", "does not exist"), ("notebooks", "is a folder"),
                                         ("README.md", "is not a .ipynb file")])
def test_confirm_verify_of_a_missing_notebook_or_a_folder_is_refused(flag, arg, expect, tmp_path, monkeypatch, capsys):
    # before: --verify exited 0 and printed nothing
    from qcar_lib.pipeline import run_notebooks
    from qcar_lib.publish.outputs import repo_root

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    monkeypatch.chdir(repo_root())
    assert run_notebooks.main([flag, "notebooks/01_model.ipynb", arg]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"FAILED {flag}: refused before checking anything") and expect in err and repr(arg) in err


def test_confirm_verify_of_real_notebooks_still_runs(tmp_path, monkeypatch, capsys):
    from qcar_lib.pipeline import run_notebooks
    from qcar_lib.publish.outputs import repo_root

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    assert run_notebooks.main(["--verify", str(repo_root() / "notebooks" / "01_model.ipynb")]) == 0


def test_confirm_bump_after_t_end_warns_naming_both():
    # before: a zero response, no warning
    from qcar_lib.sim.budget import RoadOutsideSpan
    from qcar_lib.sim.design import run

    d = make_design()
    with pytest.warns(RoadOutsideSpan, match=r"starts at 6.0 s, at or after t_end = 5.0 s") as rec:
        r = run(d, "pismc", rp1(0.1, 6.0, 6.25))
    assert r.metrics["body_acceleration"]["peak"] == 0.0 and len(rec) == 1
    with pytest.warns(RoadOutsideSpan):
        run(d, "lqr", SampledRoad([6.0, 7.0, 8.0], [0.0, 0.1, 0.0]))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RoadOutsideSpan)
        run(d, "lqr", rp1())  # the thesis's road: no warning
        run(d, "lqr", SampledRoad([6.0, 7.0, 8.0], [0.1, 0.1, 0.0]))  # 0.1 m from the start: not flat


@pytest.mark.integration  # runs make
@pytest.mark.skipif(__import__("shutil").which("make") is None, reason="needs make")
@pytest.mark.parametrize("var, value", [("QCAR_OUTPUT_DIR", "{tmp}/a$HOME"), ("QCAR_OUTPUT_DIR", "{tmp}/a$(shell touch {tmp}/ran)"),
                                        ("OUT", "{tmp}/a$$b"), ("NBDIR", "x$y")])
def test_confirm_dollar_in_output_dir_refused_by_make(var, value, tmp_path):
    # before: make expanded it ('/tmp/a$HOME' became '/tmp/aOME'; `$(shell ...)` ran) and cleaned that folder
    import os
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    value = value.format(tmp=tmp_path)
    env = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    victim = tmp_path / "aOME" / "results"
    victim.mkdir(parents=True)
    (victim.parent / "build" / "manifest").mkdir(parents=True)  # it looks like a side run's: clean would delete it
    args = ["make", "--no-print-directory", "-C", str(root), "clean"]
    if var == "QCAR_OUTPUT_DIR":
        env[var] = value
    else:
        args.append(f"{var}={value}")
    r = subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and f"{var} = " in r.stderr and "has a $" in r.stderr, r.stdout + r.stderr
    assert victim.is_dir() and not (tmp_path / "ran").exists()


# ---------------------------------------------------------------- 4. found by the confirming pass itself

@pytest.mark.parametrize("stem, given, blamed", [
    ("A2_robustness", {"road_duration": "0.01"}, "transient = 3.0 (the default) s"),
    ("01_model", {"bump_t1": "3.0"}, "bump_t2 = 2.5 (the default) s"),
    ("01_model", {"bump_t2": "6"}, "t_end = 5.0 (the default) s"),
    ("01_model", {"f_min_hz": "50"}, "f_max_hz = 30.0 (the default) Hz"),
])
def test_adv3_rule_broken_against_a_default_is_refused_before_the_kernel(stem, given, blamed):
    # before: accepted by the pre-kernel check (a rule relating two parameters ran only on the given one);
    # the kernel started and the notebook's own check (or a cell) refused it
    with pytest.raises(params.ParameterError, match=re.escape(blamed)):
        params.coerce_all(stem, given, complete=True)
    params.coerce_all(stem, given, complete=False)  # each alone is a valid value


@pytest.mark.parametrize("value, expect", [("1e-9", "may not overlap"), ("0.1", "may not overlap"),
                                           ("1.0011", "on the grid of dt")])
def test_adv3_rp2_second_bump_delay_checked_before_the_kernel(value, expect):
    # before: accepted; rp2 (or the step check) refused it cells later, naming second_bump_delay or dt
    with pytest.raises(params.ParameterError, match=rf"rp2_second_bump_delay = '{re.escape(value)}' s: expected .*{expect}"):
        params.coerce_all("04_simulations", {"rp2_second_bump_delay": value}, complete=True)
    for ok in ("0.25", "1.0", "1e9"):
        params.coerce_all("04_simulations", {"rp2_second_bump_delay": ok}, complete=True)
    params.coerce_all("04_simulations", {"rp2_second_bump_delay": "1.0001", "dt": "0.0001"}, complete=True)


def test_adv3_sweep_start_far_off_the_road_runs_or_is_refused_by_name():
    # before: sweep_x0 = 20 m "diverged" at the first step on a stable loop (the bound was the road's 10 m);
    # 1e308 passed the check and failed in the sweep's cell with a nan state
    from qcar_lib.studies.chapter3 import delta_sweep

    d = make_design()
    z0 = np.zeros(6)
    z0[2] = 20.0
    rows = delta_sweep(d, [1.0, 5.0], 1e4, rp1(), z0=z0)["rows"]
    assert all(math.isfinite(r["peak_u_N"]) for r in rows)
    z0[2] = 1e308
    with pytest.raises(ValueError, match=r"^z0: an initial displacement of 1e\+308 m"):
        delta_sweep(d, [1.0], 1e4, rp1(), z0=z0)
    with pytest.raises(params.ParameterError, match=r"sweep_x0 = '1e308' m: expected a finite displacement"):
        params.coerce_all("02_pismc", {"sweep_x0": "1e308"}, complete=True)


def test_adv3_observer_pole_scale_that_cannot_be_placed_is_named():
    # before: "pole placement failed: got [...], asked for poles = [...]" (no parameter named)
    from qcar_lib.model.options import Interpretation

    for scale in (1e6, 1e-6):
        with pytest.raises(ValueError, match=rf"(?s)^observer_pole_scale = {scale!r} .*expected a scale nearer the default"):
            make_design(interp=Interpretation(observer_pole_scale=scale))


def test_adv3_iso_speed_beyond_nyquist_refused_by_name():
    # before: speed 1e300 m/s passed the check; the *passive* car "diverged" on the aliased road
    from qcar_lib.studies.robustness import study as a2

    with pytest.raises(ValueError, match=r"^speed = 1e\+300 m/s: .*Nyquist"):
        a2.ride_comfort_by_class(make_design(), ("C",), speed=1e300, duration=5.0, transient=1.0, n_components=10)
    with pytest.raises(params.ParameterError, match=r"speed = '1e300' m/s: expected a speed < 176.678 m/s"):
        params.coerce_all("A2_robustness", {"speed": "1e300"}, complete=True)
    params.coerce_all("A2_robustness", {"speed": "170"}, complete=True)


def test_adv3_metrics_summary_of_not_a_result_names_res():
    # before: AttributeError: 'NoneType' object has no attribute 'metrics'
    from qcar_lib.sim import metrics

    with pytest.raises(TypeError, match=r"^res must be a SimResult"):
        metrics.summary(None)


@pytest.mark.parametrize("n_steps", [math.nan, math.inf, -1.0])
def test_adv3_budget_check_refuses_a_size_that_is_not_finite(n_steps):
    # before: check(nan, 6, 1) passed (nan compared False with the budget)
    with pytest.raises(budget.BudgetExceeded, match="not a finite size"):
        budget.check(n_steps, 6, 1)
    budget.check(1e3, 6, 1)


def test_adv3_website_headline_with_an_option_writes_no_folder(tmp_path, monkeypatch, capsys):
    # before: `website --headline --x` drew the headline figures into a folder named '--x'
    from qcar_lib.pipeline import website

    monkeypatch.chdir(tmp_path)
    assert website.main(["--headline", "--x"]) == 2
    assert not (tmp_path / "--x").exists() and "unknown option '--x'" in capsys.readouterr().err


def test_adv3_a_parameter_given_twice_is_refused():
    # before: `-p mb 300 -p mb 310` ran with 310, silently
    from qcar_lib.pipeline.run_notebooks import check_cli_parameters
    from qcar_lib.publish.outputs import repo_root

    nb = repo_root() / "notebooks" / "01_model.ipynb"
    with pytest.raises(params.ParameterError, match=r"-p \['mb'\] given more than once"):
        check_cli_parameters(nb, [("mb", "300"), ("mb", "310")])
    assert check_cli_parameters(nb, [("mb", "300"), ("mb", "300")]) == {"mb": 300.0}


@pytest.mark.parametrize("pair, expect", [("k_sign=bogus", r"k_sign = one of \['as_printed', 'lqr'\]"),
                                          ("dt=abc", "dt = a finite number > 0"), ("dt=-1", "dt = a finite number > 0")])
def test_adv3_reading_value_checked_even_where_no_notebook_has_it(pair, expect):
    # before: `run_notebooks 01_model.ipynb --reading k_sign=bogus` ran (01 has no k_sign), exit 0
    from qcar_lib.pipeline.run_notebooks import parse_reading

    with pytest.raises(params.ParameterError, match=expect):
        parse_reading([pair])
    with pytest.raises(params.ParameterError, match="twice"):
        parse_reading(["k_sign=lqr", "k_sign=as_printed"])
    assert parse_reading(["k_sign=lqr", "dt=0.0005"]) == {"k_sign": "lqr", "dt": "0.0005"}


@pytest.mark.parametrize("var", ["QCAR_STEP_BUDGET", "QCAR_MEMORY_BUDGET_GIB"])
def test_adv3_bad_budget_variable_is_a_parameter_error_not_a_traceback(var, monkeypatch):
    # before: the runner's pre-kernel check died with a raw ValueError traceback (exit 1)
    monkeypatch.setenv(var, "-1")
    with pytest.raises(params.ParameterError, match=rf"environment variable {var} = '-1'"):
        params.coerce_all("02_pismc", {"t_end": "6"}, complete=True)


def test_adv3_docs_blocks_unknown_argument_rewrites_nothing(monkeypatch, capsys):
    # before: `docs_blocks --no-multivers` (a typo) was ignored and every page rewritten, docs/multiverse.md too
    from qcar_lib.pipeline import docs_blocks

    monkeypatch.setattr(docs_blocks, "regenerate", lambda **k: pytest.fail("rewrote the pages"))
    assert docs_blocks.main(["--no-multivers"]) == 2
    assert "unknown argument '--no-multivers'" in capsys.readouterr().err


def test_adv3_website_into_an_uncreatable_folder_names_site_dir(tmp_path, monkeypatch, capsys):
    # before: "FAILED make report: [Errno 2] No such file or directory: '/proc/site'"
    from qcar_lib.pipeline import website

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    (tmp_path / "nbs").mkdir()
    ro = tmp_path / "ro"
    ro.mkdir()
    monkeypatch.setattr(type(ro), "mkdir", lambda self, *a, **k: (_ for _ in ()).throw(PermissionError(13, "Permission denied")))
    assert website.main([str(tmp_path / "nbs"), str(ro / "site")]) == 2
    assert f"site_dir = {str(ro / 'site')!r} cannot be created (Permission denied)" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["-1e5", "-1E+05", "-.5"])
def test_adv3_negative_value_in_scientific_notation_reaches_the_parameter(value, tmp_path, monkeypatch):
    # before: `-p rho -1e5` (Section 5.1.3's case) stopped with "argument -p: expected 2 arguments"
    from qcar_lib.pipeline import run_notebooks
    from qcar_lib.publish.outputs import repo_root

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    seen = {}
    monkeypatch.setattr(run_notebooks, "run", lambda src, out, kernel, params, manifest: seen.update(params) or 0)
    nb = str(repo_root() / "notebooks" / "02_pismc.ipynb")
    assert run_notebooks.main([nb, "-p", "rho", value, "-p", "delta", "15"]) == 0
    assert seen["rho"] == float(value) and seen["delta"] == 15.0


@pytest.mark.parametrize("disp, acc", [(0.0, 0.05), (0.0005, 0.0), (0.0, 0.0)])
def test_adv3_noise_free_sensor_refused_before_the_kalman_cell(disp, acc):
    # before: accepted ("0: off"); 03's Kalman cell raised scipy's "Matrix r is numerically singular" or, with both
    # 0, the loop "diverged" at the first step (Kalman poles of 1.5e11 rad/s)
    from qcar_lib.sim import observer

    with pytest.raises(params.ParameterError, match=r"noise_displacement_std = .*Kalman comparison can be designed"):
        params.coerce_all("03_observer", {"noise_displacement_std": str(disp), "noise_acceleration_std": str(acc)},
                          complete=True)
    std = np.maximum(observer.noise_levels("acceleration_travel_and_body_displacement", disp, acc), 1e-12)
    with pytest.raises(ValueError, match=r"^noise_std = .*(ill-conditioned|Nyquist)"):
        observer.kalman_observer(QuarterCarParams(), "acceleration_travel_and_body_displacement", std, 0.2, 1e-3)
    params.coerce_all("03_observer", {}, complete=True)  # the thesis's noise levels design a filter


def test_adv3_observer_failure_on_an_unusual_car_names_the_car_not_the_default_scale():
    # mb = 1e-3 kg (inside VEHICLE_FACTOR): "pole placement failed: got [...]" named nothing
    with pytest.raises(ValueError, match=r"(?s)^\{'mb': 0.001\} \(Table 2.1: .*cannot be placed for this vehicle") as info:
        make_design(QuarterCarParams(mb=1e-3))
    assert not str(info.value).startswith("observer_pole_scale")
