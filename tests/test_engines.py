"""The compiled build of the kernel (numba) against its interpreted build: one source, two builds.

Both builds run the one definition of the step in :mod:`qcar_lib.sim._kernel`; the engine
itself is checked against solve_ivp and python-control in test_simulate.py. Here the
compiled walkers (threaded blocks, serial blocks, a batch of loops, one scenario) must
agree with the interpreted build to rounding (Python does not contract to FMA) on every
feature: observer, PISMC nonlinearity, noise, batches, metrics, divergence; and with
each other to the bit.
"""

import warnings

import numpy as np
import pytest

from qcar_lib.model.quarter_car import QuarterCarParams
from qcar_lib.sim.controllers import LQR
from qcar_lib.model.road import Bump, BumpRoad, rp1, rp2
from qcar_lib.sim.simulate import SimulationDiverged, simulate, simulate_batch
from qcar_lib.sim.loop import build_loop
from qcar_lib.sim.design import loop_for, make_design

T_END = 3.0


@pytest.fixture(scope="module")
def design():
    return make_design()


def _close(a, b, rel=1e-9):
    scale = max(np.max(np.abs(b)), 1e-300)
    return np.max(np.abs(a - b)) <= rel * scale


@pytest.mark.parametrize("controller", ["passive", "lqr", "pismc"])
@pytest.mark.parametrize("observed", [False, True])
def test_single_runs_agree(design, controller, observed):
    lp = loop_for(design, controller, observed)
    a = simulate(lp, rp1(), t_end=T_END, engine="numba")
    b = simulate(lp, rp1(), t_end=T_END, engine="interpreted")
    for k in a.criteria:
        assert _close(a.criteria[k], b.criteria[k]), k
    assert _close(a.u, b.u) or np.max(np.abs(b.u)) == 0


def test_noise_uses_the_same_draws(design):
    lp = loop_for(design, "pismc")
    std = [0.05, 5e-4, 5e-4]  # m/s^2, m, m: the default sensor set
    a = simulate(lp, rp1(), t_end=T_END, noise_std=std, rng=np.random.default_rng(7), engine="numba")
    b = simulate(lp, rp1(), t_end=T_END, noise_std=std, rng=np.random.default_rng(7), engine="interpreted")
    assert _close(a.x_hat, b.x_hat) and _close(a.u, b.u)
    c = simulate(lp, rp1(), t_end=T_END, noise_std=std, rng=np.random.default_rng(8), engine="numba")
    assert not _close(a.u, c.u, rel=1e-6)  # another seed, other noise: the check can fail


def test_batches_of_roads_and_of_loops_agree(design):
    lp = loop_for(design, "pismc")
    roads = [BumpRoad([Bump(h, 2.25, 2.5)]) for h in np.linspace(0.03, 0.12, 20)]  # > 8: compiled road rates
    a = simulate_batch(lp, roads, t_end=T_END, metrics_only=True, engine="numba")
    b = simulate_batch(lp, roads, t_end=T_END, metrics_only=True, engine="interpreted")
    for k in a.metrics:
        for s in ("peak", "rms"):
            assert _close(a.metrics[k][s], b.metrics[k][s]), (k, s)
    loops = [loop_for(make_design(QuarterCarParams(mb=m)), "lqr") for m in (250.0, 290.0, 330.0)]
    a = simulate_batch(loops, [rp1(), rp2(), rp1(0.05)], t_end=T_END, engine="numba")
    b = simulate_batch(loops, [rp1(), rp2(), rp1(0.05)], t_end=T_END, engine="interpreted")
    assert _close(a.z, b.z)


def test_divergence_is_caught_by_both(design):
    # K = [0, 0, -1e5, 0, 0] puts a real pole near +14 1/s: the loop really diverges
    loop = build_loop(LQR(np.array([[0.0, 0.0, -1e5, 0.0, 0.0]])), design.params, disturbance_estimate="none")
    times = []
    for engine in ("numba", "interpreted"):
        with pytest.raises(SimulationDiverged) as exc:
            simulate(loop, rp1(), t_end=T_END, engine=engine)
        times.append(exc.value.time)
        r = simulate(loop, rp1(), t_end=T_END, engine=engine, on_divergence="truncate")
        assert r.truncated and r.t_diverged is not None
    # numba checks every step, numpy every 25: the reported times agree within 25 steps
    assert abs(times[0] - times[1]) <= 25 * 1e-3 + 1e-12


def test_threaded_and_serial_kernels_agree(design, monkeypatch):
    # the same batch through the threaded block kernel and on the calling thread
    import qcar_lib.sim.simulate as sim

    lp = loop_for(design, "pismc")
    roads = [BumpRoad([Bump(h, 2.25, 2.5)]) for h in np.linspace(0.03, 0.12, 300)]
    monkeypatch.setattr(sim, "_PARALLEL_MIN_BLOCKS", 1)
    a = simulate_batch(lp, roads, t_end=1.0, metrics_only=True)
    monkeypatch.setattr(sim, "_PARALLEL_MIN_BLOCKS", 10 ** 9)
    b = simulate_batch(lp, roads, t_end=1.0, metrics_only=True)
    for k in a.metrics:
        assert np.array_equal(a.metrics[k]["peak"], b.metrics[k]["peak"]), k
    # a batch of loops: one thread iteration per loop, or one call per loop
    loops = [loop_for(make_design(QuarterCarParams(mb=m)), "pismc") for m in np.linspace(250.0, 330.0, 5)]
    monkeypatch.setattr(sim, "_PARALLEL_MIN_LOOPS", 1)
    a = simulate_batch(loops, rp1(), t_end=1.0)
    monkeypatch.setattr(sim, "_PARALLEL_MIN_LOOPS", 10 ** 9)
    b = simulate_batch(loops, rp1(), t_end=1.0)
    assert np.array_equal(a.z, b.z)
    c = simulate_batch(loops, rp1(), t_end=1.0, engine="interpreted")
    assert _close(a.z, c.z)


def test_stepper_cache_is_keyed_on_the_matrices(design):
    import qcar_lib.sim.integrator as sim

    lp = loop_for(design, "pismc")
    P = {k: getattr(lp, k) for k in sim.LOOP_KEYS}
    a = sim.stepper_cached(P, lp.delta, 1e-3)
    assert sim.stepper_cached(dict(P), lp.delta, 1e-3) is a  # same bytes: the cached entry
    assert sim.stepper_cached(P, lp.delta, 5e-4) is not a  # another step: another entry
    M2 = P["M"].copy()
    M2[0, 0] *= 1 + 1e-12  # one element changed in its last digits: must miss the cache
    b = sim.stepper_cached(dict(P, M=M2), lp.delta, 1e-3)
    assert b is not a and not np.array_equal(a.Phi, b.Phi)
    with pytest.raises(ValueError):
        a.Phi[0, 0] = 0.0  # cached arrays are read-only
    # a cached run equals a run with a cold cache
    r1 = simulate(lp, rp1(), t_end=1.0)
    sim._STEPPER_CACHE.clear()
    r2 = simulate(lp, rp1(), t_end=1.0)
    assert np.array_equal(r1.z, r2.z)


def test_single_run_kernel_agrees_with_the_block_kernel(design):
    # one scenario on the width-1 kernel (run_one, the padded step) and the same scenario
    # inside a block of 8: the same numbers to the bit, stored and metrics only
    for controller, observed in (("pismc", True), ("pismc", False), ("lqr", True), ("passive", False)):
        lp = loop_for(design, controller, observed)
        for road in (rp1(), rp2()):
            one = simulate(lp, road)
            block = simulate_batch(lp, [road] * 8)
            assert np.array_equal(one.z, block.z[5]), (controller, observed)
            for k in one.criteria:
                assert np.array_equal(one.criteria[k], block.criteria[k][5]), k
            m1 = simulate_batch(lp, road, metrics_only=True).metrics
            m8 = simulate_batch(lp, [road] * 8, metrics_only=True).metrics
            for k in m1:
                for q in ("peak", "rms"):
                    assert m1[k][q][0] == m8[k][q][5], (controller, observed, k, q)
    # other steps (one refined for the boundary layer) and a nonzero initial state
    lp = loop_for(design, "pismc", True)
    z0 = np.random.default_rng(5).normal(0.0, 1e-3, lp.nz)
    for dt in (5e-4, 2e-3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # StepRefined, said and tested elsewhere
            one = simulate(lp, rp2(), dt=dt, z0=z0)
            block = simulate_batch(lp, [rp2()] * 8, dt=dt, z0=z0)
        assert np.array_equal(one.z, block.z[5]) and np.any(one.z[1] != 0.0), dt
    # the check can fail: another road is another result
    other = simulate_batch(loop_for(design, "pismc"), [rp1(0.05)] * 8)
    assert not _close(simulate(loop_for(design, "pismc"), rp1()).z, other.z[0], rel=1e-6)


def _run_one(K, road, t_end, dt, metrics_only):
    """``_kernel.run_one`` on the kernel arrays ``K`` (the loop's), one scenario from rest: end state, peak, ssq."""
    from qcar_lib.sim import _kernel, integrator, simulate as sim

    t = integrator.grid(t_end, dt, road.edges)
    rates = sim._step_rates(sim._rate_evaluator([road]), t, 0, t.size - 1, dt, time_major=True)
    nz = K["PhiT"].shape[1]
    z = np.zeros((1, nz))
    acc = (np.zeros((1, 4)), np.zeros((1, 4)), np.ones(1, dtype=np.bool_), np.full(1, -1, dtype=np.int64))
    Z = np.zeros((1, t.size, nz)) if not metrics_only else np.zeros((1, 1, nz))
    _kernel.run_one(np.int64(0), np.int64(0), z, tuple(K[k] for k in _kernel.ARRAYS), rates,
                    np.zeros((0, 1, 1)), True, not metrics_only, Z, 0, acc, np.array([2, 3, 4], dtype=np.int64), 10.0)
    return z[0], acc[0][0], acc[1][0], Z


@pytest.mark.parametrize("controller, observed", [("pismc", True), ("lqr", False)])
def test_padded_single_step_is_the_general_step(design, controller, observed):
    # a single run without noise steps on the padded layout (_step_padded); without its
    # padded arrays the same kernel takes the general step (_step): the two agree to the bit
    from qcar_lib.sim import integrator, simulate as sim

    lp = loop_for(design, controller, observed)
    P = sim._shared_matrices(lp)
    st = integrator.stepper_cached(P, lp.delta, 1e-3)
    K = dict(sim._kernel_arrays(st, P, lp.delta, True))
    assert K["PhiT_pad"].shape[1:] == (16, 16)  # this loop takes the padded step
    general = dict(K, **sim._padded_arrays(K, 1, 17))  # the arrays of a loop too big to pad: empty
    assert general["PhiT_pad"].size == 0
    for metrics_only in (False, True):
        a = _run_one(K, rp1(), T_END, 1e-3, metrics_only)
        b = _run_one(general, rp1(), T_END, 1e-3, metrics_only)
        assert np.any(a[0]) and all(np.array_equal(x, y) for x, y in zip(a, b))
    # the check can fail: a padded product that drops one of Phi's entries is another result
    broken = dict(K, PhiT_pad=K["PhiT_pad"].copy())
    broken["PhiT_pad"][0, 2, 0] = 0.0
    assert not np.array_equal(_run_one(broken, rp1(), T_END, 1e-3, True)[0], b[0])


def test_compiled_bump_roads_match_the_road_objects():
    from qcar_lib.sim.simulate import _rate_evaluator

    roads = [rp1(), BumpRoad([Bump(0.05, 0.5, 0.8), Bump(0.02, 1.25, 1.5)])]
    t = np.linspace(0.0, 3.0, 3001)
    for rd in roads:
        ev = _rate_evaluator([rd])
        assert np.allclose(ev(t)[0], rd.rate(t), rtol=0, atol=1e-14 * np.max(np.abs(rd.rate(t))))
        assert np.allclose(ev(t, height=True)[0], rd.height(t), rtol=0, atol=1e-14 * np.max(rd.height(t)))
        assert np.array_equal(ev(t, time_major=True)[:, 0], ev(t)[0])
    # a family of roads with different bump counts is evaluated road by road (and still right)
    ev = _rate_evaluator(roads)
    assert np.allclose(ev(t)[1], roads[1].rate(t), rtol=0, atol=1e-14)
    assert not np.allclose(ev(t)[0], roads[1].rate(t))


def _index_mismatches(names):
    """Array names whose named index in ``_kernel`` (``I_<NAME>``) is not their position in ``names``."""
    from qcar_lib.sim import _kernel

    consts = {k: v for k, v in vars(_kernel).items() if k.startswith("I_")}
    bad = [n for i, n in enumerate(names) if consts.get("I_" + n.upper()) != i]
    return bad + ([] if len(consts) == len(names) else [f"{len(consts)} constants for {len(names)} arrays"])


def test_kernel_reads_its_arrays_by_names_that_match_their_order():
    """The kernels read ``M[I_NONLIN]`` etc.: each name's index is its array's position in ARRAYS (the tuple order)."""
    from qcar_lib.sim import _kernel

    assert _index_mismatches(_kernel.ARRAYS) == []
    swapped = list(_kernel.ARRAYS)  # a tuple order the names do not follow: caught
    swapped[15], swapped[16] = swapped[16], swapped[15]
    assert _index_mismatches(swapped) == ["Y", "nonlin"]
    assert _index_mismatches(_kernel.ARRAYS[:-1]) == ["23 constants for 22 arrays"]


def test_the_session_report_names_a_kernel_compiled_here_and_not_one_loaded_from_the_cache(tmp_path):
    # tests/conftest.py's closing line ("numba: ... compiled in this session"): the counter-case is a
    # kernel compiled in this process; the same kernel loaded again from numba's cache is not named
    import importlib.util

    from conftest import compiled_kernels

    src = tmp_path / "probe_kernel.py"
    src.write_text("from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n\n"
                   "@njit(cache=False)\ndef thrice(x):\n    return 3.0 * x\n")

    def load(name):
        spec = importlib.util.spec_from_file_location(name, src)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        assert mod.twice(1.5) == 3.0 and mod.thrice(1.0) == 3.0
        return mod

    import shutil

    first = load("probe_kernel")
    try:
        assert compiled_kernels([first]) == ["probe_kernel.twice(float64,)"]  # cache=False (thrice) is not counted
        assert compiled_kernels([load("probe_kernel")]) == []  # a second process's view: loaded from the cache
    finally:  # the probe's entries in the shared cache folder (named after tmp_path) go with it
        shutil.rmtree(first.twice._cache._cache_path, ignore_errors=True)
