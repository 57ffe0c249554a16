"""Breaks found by the adversarial pass of issue 29 ("Done when"), each with the case that broke it.

Every test here failed on the code before its fix (see the commit that adds it).
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from qcar_lib.model import road

ROOT = Path(__file__).resolve().parents[1]


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    env.update(extra)
    return env


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_adv_make_clean_keeps_a_foreign_folders_results(tmp_path):
    # before: QCAR_OUTPUT_DIR left set to a folder of another project, `make clean` deleted its
    # results/ and figures/ (exit 0)
    foreign = tmp_path / "other"
    (foreign / "results").mkdir(parents=True)
    (foreign / "figures").mkdir()
    (foreign / "results" / "data.csv").write_text("precious\n")
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "clean"], env=_env(QCAR_OUTPUT_DIR=str(foreign)),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0, r.stdout + r.stderr
    assert (foreign / "results" / "data.csv").read_text() == "precious\n"
    assert "no run of this project wrote it" in r.stderr and str(foreign) in r.stderr
    # a folder a run did write (its manifests) is still cleaned
    (foreign / "build" / "manifest").mkdir(parents=True)
    r = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "clean"], env=_env(QCAR_OUTPUT_DIR=str(foreign)),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert not (foreign / "results").exists() and not (foreign / "build").exists()


def _run_notebooks(*args, out):
    return subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", *args], cwd=ROOT,
                          env=_env(QCAR_OUTPUT_DIR=str(out)), capture_output=True, text=True, timeout=60)


def test_adv_lock_documented_form_runs_the_command(tmp_path):
    # before: `--lock FILE -- CMD...` (the module's documented form) raised a raw IndexError
    r = _run_notebooks("--lock", str(tmp_path / "l"), "--", sys.executable, "-c", "print('ran under the lock')",
                       out=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "ran under the lock" in r.stdout


def test_adv_lock_without_a_command_is_one_line(tmp_path):
    for args in (["--lock", str(tmp_path / "l")], ["--lock", str(tmp_path / "l"), "--"],
                 ["--lock", str(tmp_path / "l"), str(tmp_path / "no-such-command")]):
        r = _run_notebooks(*args, out=tmp_path)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and "--lock" in r.stderr, r.stderr


@pytest.mark.parametrize("t_end, n", [(float("nan"), 20001), (-1.0, 20001), (0.0, 20001), (5.0, 0), (5.0, 1)])
def test_adv_max_rate_refuses_a_span_it_cannot_sample(t_end, n):
    # before: max_rate(nan) and max_rate(-1) returned beta = 0.0 m/s silently (n=0: numpy's
    # "zero-size array" error)
    with pytest.raises((ValueError, TypeError), match="t_end|n must"):
        road.rp1().max_rate(t_end, n)


def test_adv_max_rate_still_the_bound_of_rp1():
    import math

    assert road.rp1().max_rate(5.0) == pytest.approx(0.4 * math.pi, rel=1e-4)


def _site_build(tmp_path):
    """An output folder with one executed notebook that a manifest names, as a run publishes it."""
    import json

    import nbformat

    from qcar_lib.publish.provenance import file_hash

    out, nbdir = tmp_path / "out", tmp_path / "out" / "build" / "notebooks"
    nbdir.mkdir(parents=True)
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# Made by a run")]
    nbformat.write(nb, nbdir / "01_model.ipynb")
    m = out / "build" / "manifest" / "01_model.json"
    m.parent.mkdir(parents=True)
    m.write_text(json.dumps({"notebook": "01_model", "status": "ok", "outputs": {},
                             "executed_sha256": file_hash(nbdir / "01_model.ipynb")}))
    return out, nbdir


def test_adv_site_leaves_out_a_notebook_no_run_made(tmp_path, capsys):
    # before: a notebook copied into build/notebooks/ became a page of the site, linked from its
    # index (the figures were filtered by manifest, issue 29 item 5; the pages were not)
    from qcar_lib.pipeline.website import build_site

    out, nbdir = _site_build(tmp_path)
    (nbdir / "5_forged.ipynb").write_bytes(Path(ROOT / "tests" / "fixtures" / "0_fixture.ipynb").read_bytes())
    (nbdir / "6_corrupt.ipynb").write_text("{\n")  # before: a raw NotJSONError
    index = build_site(nbdir, tmp_path / "site", outputs=out).read_text()
    assert (tmp_path / "site" / "01_model.html").exists()
    assert not (tmp_path / "site" / "5_forged.html").exists() and "5_forged" not in index
    err = capsys.readouterr().err
    assert "5_forged.ipynb" in err and "6_corrupt.ipynb" in err and "not shown" in err


def test_adv_site_into_a_file_is_one_line(tmp_path):
    # before: a raw FileExistsError traceback
    out, nbdir = _site_build(tmp_path)
    target = tmp_path / "a file"
    target.write_text("keep\n")
    r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.website", str(nbdir), str(target)], cwd=ROOT,
                       env=_env(QCAR_OUTPUT_DIR=str(out)), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "FAILED " in r.stderr and str(target) in r.stderr
    assert target.read_text() == "keep\n"


@pytest.mark.parametrize("value", ["nan", "abc", "-1", "0"])
def test_adv_memory_budget_garbage_names_the_variable(monkeypatch, value):
    # before: nan turned the memory budget off silently (1.7e10 bytes passed), abc raised "could
    # not convert string to float" without the variable's name
    from qcar_lib.sim import budget

    monkeypatch.setenv("QCAR_MEMORY_BUDGET_GIB", value)
    with pytest.raises(ValueError, match="QCAR_MEMORY_BUDGET_GIB = '"):
        budget.check(1e8, 4, 1)  # 1e8 steps: under the step budget, about 16 GiB stored


def test_adv_memory_budget_default_and_inf(monkeypatch):
    from qcar_lib.sim import budget

    monkeypatch.delenv("QCAR_MEMORY_BUDGET_GIB", raising=False)
    with pytest.raises(budget.BudgetExceeded, match="memory budget of 2 GiB"):
        budget.check(1e8, 4, 1)
    # inf would switch the budget off as silently as nan: refused by name, like every budget variable
    # (budget._env_number); a larger finite number allows more
    monkeypatch.setenv("QCAR_MEMORY_BUDGET_GIB", "inf")
    with pytest.raises(ValueError, match="QCAR_MEMORY_BUDGET_GIB = 'inf'"):
        budget.check(1e8, 4, 1)
    monkeypatch.setenv("QCAR_MEMORY_BUDGET_GIB", "64")
    budget.check(1e8, 4, 1)


@pytest.mark.parametrize("value", ["true", "yes", "2"])
def test_adv_qcar_quick_garbage_is_refused_not_a_full_run(monkeypatch, value):
    # before: QCAR_QUICK=true gave quick_mode() False: a full run of minutes, silently
    from qcar_lib.publish import outputs

    monkeypatch.setenv("QCAR_QUICK", value)
    with pytest.raises(ValueError, match="QCAR_QUICK"):
        outputs.quick_mode()
    for ok, want in (("1", True), ("0", False), ("", False)):
        monkeypatch.setenv("QCAR_QUICK", ok)
        assert outputs.quick_mode() is want


def _make(*args, env=None):
    return subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), *args], env=env or _env(),
                          capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_adv_make_figures_with_no_notebooks_names_nbdir(tmp_path):
    # before: "run_notebooks.py: error: argument --verify: expected at least one argument"
    for nbdir in (tmp_path / "empty", tmp_path / "missing"):
        (tmp_path / "empty").mkdir(exist_ok=True)
        r = _make("figures", f"NBDIR={nbdir}", f"OUT={tmp_path / 'out'}")
        assert r.returncode != 0
        assert f"NBDIR = '{nbdir}' holds no notebook" in r.stderr and "--verify" not in r.stderr, r.stderr


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
@pytest.mark.parametrize("jobs", ["abc", "0", "-1"])
def test_adv_make_figures_bad_jobs_names_jobs(tmp_path, jobs):
    # before: make's "-j option requires a positive integer argument" and its whole usage text
    # (JOBS=abc), or a run that started (JOBS=0: -j0)
    nbdir = tmp_path / "nbs"
    nbdir.mkdir()
    shutil.copy(ROOT / "tests" / "fixtures" / "0_fixture.ipynb", nbdir)
    r = _make("figures", f"NBDIR={nbdir}", f"OUT={tmp_path / 'out'}", f"JOBS={jobs}")
    assert r.returncode != 0
    assert f"JOBS = '{jobs}'" in r.stderr and "Usage" not in r.stdout + r.stderr, r.stderr
    assert not (tmp_path / "out" / "results").exists()


@pytest.mark.parametrize("value", ["no", "False", 0, None])
def test_adv_run_observed_must_be_a_bool(value):
    # before: observed="no" (truthy) ran through the observer, silently the opposite of what was asked
    from qcar_lib.sim import design as D

    with pytest.raises(TypeError, match="observed must be True"):
        D.run(D.make_design(), "lqr", road.rp1(), observed=value, t_end=3.0)


def test_adv_run_observed_bools_still_run():
    import numpy as np

    from qcar_lib.sim import design as D

    d = D.make_design()
    assert D.loop_for(d, "lqr", observed=np.bool_(False)).nz == D.loop_for(d, "lqr", observed=False).nz == 5


@pytest.mark.parametrize("name", ["rows.csv", "rows.json", "rows.xlsx"])
def test_adv_multiverse_output_of_another_format_is_refused(tmp_path, name):
    # before: --output rows.csv was accepted and written as Parquet bytes ("PAR1") under a .csv name
    from qcar_lib.multiverse import check_output

    with pytest.raises(ValueError, match=r"--output = .*Parquet.*\.parquet"):
        check_output(tmp_path / name)
    assert check_output(tmp_path / "rows.parquet") == tmp_path / "rows.parquet"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", [" ", "   ", "\t"])
def test_adv_output_dir_of_blanks_is_refused(tmp_path, value):
    # before: QCAR_OUTPUT_DIR=" " was a folder named " " in the working directory, made by the run
    r = subprocess.run([sys.executable, "-m", "qcar_lib.pipeline.run_notebooks", "--summary", str(ROOT / "tests" / "fixtures" / "0_fixture.ipynb")],
                       cwd=tmp_path, env=_env(QCAR_OUTPUT_DIR=value), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "QCAR_OUTPUT_DIR" in r.stderr and "only blanks" in r.stderr and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- the confirming pass (issue 29)


def test_adv_empty_output_dir_is_refused_not_the_default_build(monkeypatch):
    # before: QCAR_OUTPUT_DIR='' counted as unset, so a "side run" wrote the checkout's default build
    from qcar_lib.publish import outputs

    monkeypatch.setenv("QCAR_OUTPUT_DIR", "")
    with pytest.raises(outputs.OutputDirError, match="QCAR_OUTPUT_DIR = '' is empty or only blanks"):
        outputs.output_dir()
    monkeypatch.delenv("QCAR_OUTPUT_DIR")
    assert outputs.output_dir() == outputs.repo_root()  # unset: the checkout, as before


def test_adv_article_without_results_is_one_failed_line(tmp_path, monkeypatch, capsys):
    # before: a raw FileNotFoundError traceback before any build, and unknown arguments ignored
    from qcar_lib.pipeline import article

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    assert article.main([str(tmp_path / "article")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("FAILED make article: ") and "Traceback" not in err and len(err) < 700
    with pytest.raises(SystemExit):
        article.main(["--bogus"])


def test_adv_run_plant_must_be_quarter_car_params():
    # before: plant="heavy" gave AttributeError "'str' object has no attribute 'mb'", naming nothing
    from qcar_lib.model.quarter_car import QuarterCarParams
    from qcar_lib.model.road import rp1
    from qcar_lib.sim.design import make_design, run

    with pytest.raises(TypeError, match="plant must be a qcar_lib.model.quarter_car.QuarterCarParams.*'heavy'"):
        run(make_design(), "lqr", rp1(), plant="heavy", t_end=3.0)
    assert run(make_design(), "lqr", rp1(), plant=QuarterCarParams(mb=300.0), t_end=3.0).metrics  # the control


def test_adv_diverged_share_message_says_its_own_range():
    # before: max_diverged_share=2 was told it "must be a relative half-width in [0, 1)", though 1.0 is allowed
    from qcar_lib.studies.robustness.study import _require_range

    with pytest.raises(ValueError, match=r"max_diverged_share must be a share of the runs in \[0, 1\]; got 2"):
        _require_range("max_diverged_share", 2, closed=True)
    assert _require_range("max_diverged_share", 1.0, closed=True) == 1.0
    with pytest.raises(ValueError, match=r"mb_range must be a relative half-width .* in \[0, 1\)"):
        _require_range("mb_range", 1.0)


@pytest.mark.parametrize("setting, match", [
    (["rho"], "setting must be a dict"), (None, "setting must be a dict"),
    ({"rho": None}, "rho must be a number"), ({"rho": [1, 2]}, "rho must be a number"),
    ({"k_sign": 3}, "k_sign must be a string")])
def test_adv_explorer_compute_names_the_bad_setting(setting, match):
    # before: "'list' object is not a mapping" or a bare float() error, naming no setting
    from qcar_lib.studies import explorer

    with pytest.raises(TypeError, match=match):
        explorer.compute(setting)
