"""The benchmark's single-run floor times a single run's own arithmetic (issue 14).

``benchmarks/bench_simulate.py: step_chain_floor`` times the kernel's step alone and reports it
against the batch: a claim about why the single-run ratio target is out of reach. It is only
worth something if the chain it times is the single run's arithmetic; the function checks that
its end state equals :func:`qcar_lib.sim.simulate.simulate`'s to the bit, and refuses otherwise.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from qcar_lib.sim.design import loop_for, make_design
from qcar_lib.model.road import rp1

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # bench_simulate imports its sibling modules
    try:
        spec = importlib.util.spec_from_file_location("bench_simulate", ROOT / "benchmarks" / "bench_simulate.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["bench_simulate"] = mod  # numba resolves a compiled function's module by name
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    yield mod
    sys.modules.pop("bench_simulate", None)


@pytest.fixture(scope="module")
def loop():
    return loop_for(make_design(), "pismc")


def test_the_floor_times_the_single_runs_arithmetic(bench, loop):
    t = bench.step_chain_floor(loop, rp1(), repeat=3)
    assert 0 < t < 1.0  # s: a number, not a claim about this machine's speed


def test_a_chain_that_is_not_the_single_run_is_refused(bench, loop, monkeypatch):
    real = bench._step_chain

    def off_by_a_rounding(M, ra, rm, rb):  # one ulp off at the end: no longer the same arithmetic
        z = real(M, ra, rm, rb)
        return np.nextafter(z, np.inf)

    monkeypatch.setattr(bench, "_step_chain", off_by_a_rounding)
    with pytest.raises(RuntimeError, match="differs from simulate's"):
        bench.step_chain_floor(loop, rp1(), repeat=1)


def test_a_refined_step_is_timed_as_simulate_takes_it(bench):
    # delta = 1e-3 needs a finer step than 1 ms: the chain runs on the step simulate took, and matches it
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # simulate says it refined the step (StepRefined)
        t = bench.step_chain_floor(loop_for(make_design(delta=1e-3), "pismc"), rp1(), repeat=1)
    assert t > 0


def test_a_road_that_leaves_the_loop_at_rest_is_refused(bench, loop):
    # zeros at the end, both ways: equal whatever the chain computes, so the check would prove nothing
    from qcar_lib.model.road import Bump, BumpRoad

    with pytest.raises(ValueError, match="leaves the loop at rest"):
        bench.step_chain_floor(loop, BumpRoad([Bump(0.1, 6.0, 6.25)]), repeat=1)


def test_the_kernel_call_is_timed_on_simulates_own_arguments(bench, loop):
    # single_run_kernel captures the arguments simulate gives the single-run kernel and times
    # that call alone; its first call must end where simulate ends
    t = bench.single_run_kernel(loop, rp1(), repeat=3)
    assert 0 < t < 1.0


def test_a_kernel_call_that_is_not_the_single_run_is_refused(bench, loop, monkeypatch):
    # a captured call that starts from another state (here: the road scaled, so another run)
    # ends elsewhere than simulate: refused
    from qcar_lib.sim import _kernel

    real = _kernel.run_one
    calls = []

    def replay_differs(b, m, z, M, R, *rest):
        calls.append(1)
        if len(calls) > 1:  # the timed replays, not simulate's own call
            R = tuple(r * 0.5 for r in R)
        return real(b, m, z, M, R, *rest)

    monkeypatch.setattr(_kernel, "run_one", replay_differs)
    with pytest.raises(RuntimeError, match="does not end where simulate does"):
        bench.single_run_kernel(loop, rp1(), repeat=1)


def test_a_kernel_call_on_a_road_at_rest_is_refused(bench, loop):
    # a trajectory of zeros matches any replay: refused, as the step chain refuses it
    from qcar_lib.model.road import Bump, BumpRoad

    with pytest.raises(ValueError, match="leaves the loop at rest"):
        bench.single_run_kernel(loop, BumpRoad([Bump(0.1, 6.0, 6.25)]), repeat=1)


def test_the_recurrences_are_timed_on_the_single_runs_numbers(bench, loop):
    # the psi stages fed the run's sigma rows, the state update fed their psi values: the run's end
    # state to the bit, or refused
    t_psi, t_state = bench.recurrence_floors(loop, rp1(), repeat=3)
    assert 0 < t_psi < 1.0 and 0 < t_state < 1.0


def test_recurrences_that_are_not_the_single_runs_are_refused(bench, loop, monkeypatch):
    real = bench._psi_chain

    def one_ulp_off(*args):  # every psi one ulp off: another run's arithmetic
        return np.nextafter(real(*args), np.inf)

    monkeypatch.setattr(bench, "_psi_chain", one_ulp_off)
    with pytest.raises(RuntimeError, match="recurrences' end state differs"):
        bench.recurrence_floors(loop, rp1(), repeat=1)


def test_the_recurrences_refuse_a_linear_loop_and_a_road_at_rest(bench, loop):
    from qcar_lib.model.road import Bump, BumpRoad

    with pytest.raises(ValueError, match="need a nonlinear loop"):
        bench.recurrence_floors(loop_for(make_design(), "lqr"), rp1(), repeat=1)
    with pytest.raises(ValueError, match="leaves the loop at rest"):
        bench.recurrence_floors(loop, BumpRoad([Bump(0.1, 6.0, 6.25)]), repeat=1)


def test_the_recurrences_refuse_a_loop_on_the_general_layout(bench, loop, monkeypatch):
    # the state chain runs the padded update: a loop that steps on the general layout (over
    # _kernel._NP states) would time another step, so it is refused before any timing
    from qcar_lib.sim import _kernel

    monkeypatch.setattr(_kernel, "takes_padded_step", lambda M, width, p: False)
    with pytest.raises(ValueError, match="at most 16 states"):
        bench.recurrence_floors(loop, rp1(), repeat=1)
