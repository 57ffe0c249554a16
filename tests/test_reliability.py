"""Reliability: bad input is refused by name (property-based where it fits), runs are reproducible,
and a failing notebook run leaves the last good outputs alone."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qcar_lib.model import QuarterCarParams
from qcar_lib.options import OPTIONS, Interpretation
from qcar_lib.road import Bump, rp1
from qcar_lib.simulate import build_loop, simulate
from qcar_lib.pismc import Passive

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("mb", "mw", "kb", "kw", "cb")
bad_numbers = st.one_of(st.floats(max_value=0.0, allow_nan=False), st.just(math.nan), st.just(math.inf),
                        st.just(-math.inf))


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
@given(height=st.floats(max_value=-1e-12, allow_nan=False, allow_infinity=False))
def test_a_negative_bump_height_is_refused(height):
    with pytest.raises(ValueError, match="height"):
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


def _run(nb, out, *params):
    env = {**os.environ, "QCAR_OUTPUT_DIR": str(out)}
    env.pop("QCAR_QUICK", None)
    args = [sys.executable, "-m", "qcar_lib.run_notebooks", str(ROOT / "notebooks" / nb), str(out / "nb.ipynb")]
    for name, value in params:
        args += ["-p", name, value]
    return subprocess.run(args, env=env, capture_output=True, text=True)


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    r = _run("01_model.ipynb", out)
    assert r.returncode == 0, r.stderr
    return out


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.suffix in (".png", ".svg", ".json")}


def test_bad_parameter_fails_loudly_and_keeps_the_last_good_outputs(good_run):
    before = _snapshot(good_run)
    assert any(str(k).startswith("figures") for k in before) and any(str(k).startswith("results") for k in before)
    r = _run("01_model.ipynb", good_run, ("mb", "-290"))
    assert r.returncode != 0
    assert "mb must be a finite positive number" in r.stderr and "01_model" in r.stderr
    assert _snapshot(good_run) == before  # nothing replaced, nothing half-written
    assert not [p for p in good_run.iterdir() if p.name.startswith(".staging")]


def test_two_runs_give_byte_identical_figures_and_results(good_run, tmp_path):
    r = _run("01_model.ipynb", tmp_path)
    assert r.returncode == 0, r.stderr
    a, b = _snapshot(good_run), _snapshot(tmp_path)
    assert a.keys() == b.keys()
    different = [str(k) for k in a if a[k] != b[k]]
    assert not different, different


def test_published_files_are_world_readable(good_run):
    mode = (good_run / "results" / "01_model.json").stat().st_mode & 0o777
    assert mode & 0o044 == 0o044 or os.umask(os.umask(0)) & 0o044
