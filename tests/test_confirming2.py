"""Issue 29, the second confirming adversarial pass: the breaks it found, each with the case that broke it.

Every test here failed on the code before its fix (docs/reliability.md, "Adversarial pass of
issue 29, second confirming"). In-process only, except the ones marked integration.
"""

from __future__ import annotations

import pytest

from qcar_lib.studies import explorer


# ---------------------------------------------------------------- the explorer's compute() API

@pytest.mark.parametrize("height", [0.0, -0.1])
def test_confirm2_explorer_refuses_a_bump_that_is_not_a_bump(height):
    # before: a 0 m bump judged C1-C10 on a flat road (C1-C3 "not reproduced", C6 "reproduced"), and a
    # -0.1 m one made C6's limit (a share of the height) negative, so C6 was "not reproduced" whatever the observer
    with pytest.raises(ValueError, match=r"bump_height must be a finite positive number in m; got " + str(height)):
        explorer.compute({"bump_height": height})


@pytest.mark.parametrize("depth, expected", [(float("nan"), "pothole_depth must be finite"),
                                             (-0.05, "pothole_depth must be a finite positive number"),
                                             (1e7, r"pothole_depth must be at most 1e\+06 m")])
def test_confirm2_explorer_names_pothole_depth(depth, expected):
    # before: "depth must be finite (m)", and for 1e7 "height must be at most 1e+06 m ...; got -10000000.0"
    with pytest.raises(ValueError, match=expected):
        explorer.compute({"road": "bump_then_pothole", "pothole_depth": depth})


def test_confirm2_explorer_names_iso_class():
    # before: "road_class must be one of the ISO 8608 classes" (not a name of the explorer)
    with pytest.raises(ValueError, match=r"iso_class must be one of the ISO 8608 classes .*got 'Z'"):
        explorer.compute({"road": "iso8608", "iso_class": "Z"})


@pytest.mark.parametrize("setting, delay", [({"bump_length": 1.5, "road": "bump_then_pothole",
                                              "rp2_second_bump_delay": 2.0}, "POTHOLE_DELAY"),
                                             ({"bump_length": 1.5, "road": "bump_then_pothole"},
                                              "rp2_second_bump_delay"),
                                             ({"bump_length": 1e300}, "rp2_second_bump_delay")])
def test_confirm2_explorer_long_bump_names_bump_length(setting, delay):
    # before: "bumps must not overlap; got Bump(...) and Bump(...)" or "second_bump_delay must be >= the bump
    # duration", naming neither the explorer's bump_length nor what it collides with
    with pytest.raises(ValueError, match=rf"bump_length = .* s is longer than {delay}"):
        explorer.compute(setting)


def test_confirm2_explorer_refusals_leave_the_thesis_setting_buildable():
    # the counter-case: the literal reading and the app's slider ends still pass the new checks
    explorer._check_setting({})
    explorer._check_setting({"bump_height": 0.3, "pothole_depth": 0.005, "iso_class": "c",
                             "bump_length": 0.25, "rp2_second_bump_delay": 0.25})


# ---------------------------------------------------------------- notebook parameters of E1 and A3, before the kernel

def _refusal(stem, **values):
    from qcar_lib.pipeline import notebook_params as params

    with pytest.raises(params.ParameterError) as info:
        params.coerce_all(stem, {k: str(v) for k, v in values.items()}, complete=True)
    return str(info.value)


@pytest.mark.parametrize("values, expected", [
    (dict(bump_length=1e300), "expected a duration <= rp2_second_bump_delay = 1.0 s"),
    (dict(bump_length=0.5, rp2_second_bump_delay=0.25), "expected a duration <= rp2_second_bump_delay = 0.25 s"),
    (dict(bump_length=1.5, road="bump_then_pothole", rp2_second_bump_delay=2.0),
     "expected a duration <= 1.0 s on the road 'bump_then_pothole'"),
    (dict(bump_length=1e-300), "expected a finite duration > 0 s"),
    (dict(bump_length=1.0, t_end=3.0), "ends, at 2.25 s + bump_length, before t_end = 3.0 s"),
    (dict(bump_length=0.01), "expected a bump that dt = 0.001 s resolves"),
])
def test_confirm2_e1_bump_length_is_checked_with_what_it_meets(values, expected):
    # before: accepted (the rules of dt, t_end and RP2 saw RP1's 0.25 s), then a cell failed
    msg = _refusal("E1_explorer", **values)
    assert msg.startswith("1 invalid parameter(s)") and "bump_length = " in msg and expected in msg, msg


def test_confirm2_e1_bump_length_counter_cases_pass():
    from qcar_lib.pipeline import notebook_params as params

    for values in ({}, {"bump_length": "0.5"}, {"bump_length": "1.0", "road": "bump_then_pothole"},
                   {"bump_length": "0.05"}, {"t_end": "2.6"}):
        params.coerce_all("E1_explorer", values, complete=True)


@pytest.mark.parametrize("values, expected", [
    (dict(n_readings="1e12"), "n_readings = '1e12' readings: expected at most 184320"),
    (dict(n_readings=184321), "expected at most 184320"),
    (dict(scheduler="nothing"), "scheduler = 'nothing': expected an empty string (a local run) or the address"),
])
def test_confirm2_a3_refuses_an_endless_run_and_a_bad_scheduler_before_the_kernel(values, expected):
    # before: n_readings 1e12 ran the whole factorial (hours), and a mistyped scheduler failed in a cell
    assert expected in _refusal("A3_multiverse", **values)


def test_confirm2_a3_counter_cases_pass():
    from qcar_lib.pipeline import notebook_params as params

    for values in ({}, {"n_readings": "184320"}, {"scheduler": "tcp://127.0.0.1:8786"}, {"scheduler": ""}):
        params.coerce_all("A3_multiverse", values, complete=True)


# ---------------------------------------------------------------- a checkout moved after `make venv`

@pytest.mark.integration
def test_confirm2_moved_checkout_venv_is_rebuilt_not_used(tmp_path):
    # before: a checkout moved after `make venv` kept a .venv whose kernel runs the old folder's python and
    # whose editable install imports the old folder's qcar_lib: `make figures` stopped in warm_kernels.py with
    # ModuleNotFoundError (old folder gone) or silently ran the old folder's code (old folder copied).
    # Here a real (not linked) .venv of another folder: no qcar_lib, no kernel of its own.
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    co = tmp_path / "moved checkout"
    (co / "environment").mkdir(parents=True)
    for rel in ("Makefile", "pyproject.toml", "environment/requirements.txt", "environment/venv_home.py"):
        shutil.copyfile(root / rel, co / rel)
    venv = co / ".venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").symlink_to(os.path.realpath(sys.executable))
    (venv / "pyvenv.cfg").write_text((root / ".venv" / "pyvenv.cfg").read_text())
    (venv / ".installed").touch()
    # make test's own output folder (under this checkout, whose path may have a space) is not this checkout's
    env = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "QCAR_QUICK", "MAKEFLAGS", "MFLAGS",
                                                            "MAKELEVEL")}
    r = subprocess.run(["make", "--no-print-directory", "help"], cwd=co, capture_output=True, text=True, timeout=60,
                       env=env)
    assert r.returncode == 0, r.stderr
    assert "make: .venv was built for another folder" in r.stdout, r.stdout
    assert "its Jupyter kernel" in r.stdout and str(co / "qcar_lib") in r.stdout
    assert not (venv / ".installed").exists(), "the stamp stayed: make would use the other folder's venv"
    # the counter-case: this checkout's own .venv says nothing and keeps its stamp
    if (root / ".venv" / ".installed").exists() and not (root / ".venv").is_symlink():
        r = subprocess.run(["make", "--no-print-directory", "help"], cwd=root, capture_output=True, text=True,
                           timeout=60, env=env)
        assert r.returncode == 0, r.stderr
        assert "built for another folder" not in r.stdout and (root / ".venv" / ".installed").exists()


# ---------------------------------------------------------------- the site of a quick run whose results JSON is gone

@pytest.mark.parametrize("results", ["deleted", "changed"])
def test_confirm2_site_warns_for_a_quick_run_whose_results_file_is_not_shown(tmp_path, results):
    # before: the red "NOT THE DEFAULT READING" warning came only from results JSONs that match their manifest;
    # with a quick run's results/01_model.json deleted or edited, its executed notebook (still its manifest's)
    # was shown as a page with no warning, as if it were the default full run
    import json
    import re

    import nbformat

    from qcar_lib.model.options import OPTIONS
    from qcar_lib.pipeline.website import build_site
    from qcar_lib.publish.provenance import file_hash

    nbdir, out = tmp_path / "notebooks", tmp_path / "out"
    nbdir.mkdir()
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# 01")]
    nbformat.write(nb, nbdir / "01_model.ipynb")
    (out / "results").mkdir(parents=True)
    prov = {"notebook": "01_model", "reading": {k: o.default for k, o in OPTIONS.items()}, "options_used": ["dt"],
            "default_reading": True, "non_default": {}, "quick": True, "code_version": {}}
    res = out / "results" / "01_model.json"
    res.write_text(json.dumps({"provenance": prov}))
    (out / "build" / "manifest").mkdir(parents=True)
    (out / "build" / "manifest" / "01_model.json").write_text(json.dumps(
        {"notebook": "01_model", "status": "ok", "outputs": {"results/01_model.json": file_hash(res)},
         "executed_sha256": file_hash(nbdir / "01_model.ipynb"), "provenance": prov}))
    warned = build_site(nbdir, tmp_path / "site0", outputs=out).read_text()
    assert "QUICK mode" in warned  # the counter-case: with its results file the warning is there
    if results == "deleted":
        res.unlink()
    else:
        res.write_text(json.dumps({"provenance": prov, "edited": 1}))
    text = build_site(nbdir, tmp_path / "site", outputs=out).read_text()
    assert (tmp_path / "site" / "01_model.html").exists()  # the page is shown ...
    warning = re.search(r"<p class=.qcar-warning.[^>]*>(.*?)</p>", text, re.S)
    assert warning and "01_model.ipynb: QUICK mode" in warning.group(1), "a quick run's page shown with no warning"


# ---------------------------------------------------------------- the multiverse command (routed to the lead)

def test_confirm2_multiverse_ctrl_c_is_one_line_and_keeps_the_finished_chunks(tmp_path, monkeypatch, capsys):
    # before: Ctrl-C during `--limit 400 --local-workers 0` was a raw KeyboardInterrupt traceback (from scipy's
    # place_poles) and death by signal; now one line says what is kept and how to continue, exit 130
    from qcar_lib import multiverse
    from qcar_lib.studies.multiverse import study as mv

    def interrupted(**kw):
        kw["dataset"].mkdir(parents=True)
        (kw["dataset"] / "part-000000.parquet").write_bytes(b"")
        raise KeyboardInterrupt

    monkeypatch.setattr(mv, "run", interrupted)
    monkeypatch.setattr(multiverse, "run", interrupted)
    out = tmp_path / "rows.parquet"
    assert multiverse.main(["--limit", "4", "--local-workers", "0", "--output", str(out), "--quiet"]) == 130
    err = capsys.readouterr().err
    assert "interrupted; 1 finished chunk(s) kept in" in err and "--resume" in err and "Traceback" not in err, err
    assert not out.exists()  # nothing published from a run that did not finish


@pytest.mark.parametrize("name", ["a.pq", "rows", "a.PARQUET.bak"])
def test_confirm2_multiverse_output_must_end_in_parquet(tmp_path, name):
    # before: `--output r7/a.pq` after `--output r7/a.parquet` shared a.summary.json and a.parts/ (the stem),
    # so a.parquet (8 rows) sat beside the summary of a 12-reading run, silently
    from qcar_lib.multiverse import check_output

    with pytest.raises(ValueError, match=r"--output = .*named by the stem.*expected a name ending in \.parquet"):
        check_output(tmp_path / name)
    assert check_output(tmp_path / "a.parquet") == tmp_path / "a.parquet"  # a.PARQUET: tests/test_trust4.py


def test_confirm2_multiverse_a_run_that_stopped_before_its_first_chunk_does_not_block_the_next(tmp_path, monkeypatch):
    # before: `--scheduler tcp://127.0.0.1:1 --timeout 1` exited 2 but left r.parts/_run.json, and the next
    # run was refused: "already holds a run (0 part file(s)); expected --resume ... or --restart"
    from qcar_lib.studies.multiverse import store

    parts = tmp_path / "r.parts"
    store.Dataset(parts, store.run_identity([0, 1], 2005, 2, False, None))  # its record, then it stopped
    assert (parts / store.MANIFEST).exists() and not list(parts.glob("part-*"))
    other = store.run_identity([0, 1, 2], 2005, 3, False, None)
    store.Dataset(parts, other)  # nothing done there: a new run starts, no --resume/--restart asked
    import json

    assert json.loads((parts / store.MANIFEST).read_text())["limit"] == 3
    # built to break it: a run with a finished chunk is still a run that only --resume or --restart may touch
    (parts / "part-000000.parquet").write_bytes(b"")
    with pytest.raises(store.DatasetExists, match="--resume"):
        store.Dataset(parts, store.run_identity([0], 2005, 1, False, None))
