"""The road rates the compiled kernels read: threads and reused buffers change no value.

The rate buffers of a batch are time-major ``(steps, roads)`` and reused from chunk to chunk
(:func:`qcar_lib.sim.simulate._rate_evaluator`). Two shortcuts are held here to the plain
evaluation, bit for bit: the threaded fill for many roads (rows interleaved between threads)
and the skip of a buffer that was left all zero while the times stay clear of every bump.
Each is shown to reject a version built to break it.
"""

from fractions import Fraction

import numpy as np
import pytest

from qcar_lib.sim import _road_rates as rr
from qcar_lib.sim import simulate as S
from qcar_lib.model.road import Bump, BumpRoad


def _family(n=37, seed=0):
    rng = np.random.default_rng(seed)
    t1 = np.sort(rng.uniform(0.1, 2.0, (n, 2)), axis=1) + np.array([0.0, 0.5])
    t2 = t1 + rng.uniform(0.05, 0.4, (n, 2))
    a = rng.uniform(-0.1, 0.1, (n, 2))
    return a, t1, t2


@pytest.mark.parametrize("threads", [1, 2, 3, 5])
@pytest.mark.parametrize("height", [False, True])
def test_threaded_rates_equal_the_serial_ones_bit_for_bit(threads, height):
    a, t1, t2 = _family()
    ts = np.arange(0.0, 3.0, 1e-3) + 3e-4
    ref = rr.bump_family_rates(np.full((ts.size, a.shape[0]), np.nan), a, t1, t2, ts, height)
    got = rr.bump_family_rates_threads(np.full((ts.size, a.shape[0]), np.nan), a, t1, t2, ts, height, threads)
    assert np.array_equal(got, ref)
    assert np.count_nonzero(ref) > 1000  # the bumps are inside the times (not a comparison of zeros)
    # the serial fill against the road's own definition, eq. (2.25)
    rd = BumpRoad([Bump(a[4, k], t1[4, k], t2[4, k]) for k in range(2)])
    own = rd.height(ts) if height else rd.rate(ts)
    assert np.allclose(ref[:, 4], own, rtol=1e-12, atol=1e-15)


def test_a_thread_share_that_skips_rows_is_caught():
    # the counter-case: stripes that miss a row (a wrong start of each stripe) leave NaN behind
    a, t1, t2 = _family()
    ts = np.arange(0.0, 3.0, 1e-3)
    broken = np.full((ts.size, a.shape[0]), np.nan)
    for s in range(1, 3):  # stripe 0 of 3 forgotten
        rr._bump_rates_stripe(broken, a, t1, t2, ts, False, s, 3)
    ref = rr.bump_family_rates(np.empty_like(broken), a, t1, t2, ts, False)
    assert not np.array_equal(broken, ref)


def _evaluator(heights=(0.05, 0.08), t1=1.0, t2=1.25):
    return S._rate_evaluator([BumpRoad([Bump(h, t1, t2)]) for h in heights])


def test_a_zeroed_buffer_is_reused_only_while_the_times_stay_between_bumps():
    rate_of = _evaluator()
    before = np.arange(0.0, 0.5, 1e-3)
    inside = np.arange(0.9, 1.4, 1e-3)
    after = np.arange(1.5, 2.0, 1e-3)
    buf = rate_of(before, time_major=True)  # between the bumps: all zero, remembered
    assert not buf.any()
    buf = rate_of(inside, time_major=True, out=buf)  # the bump: filled
    assert np.abs(buf).max() > 0.1
    buf = rate_of(after, time_major=True, out=buf)  # after it: zeroed again, not left stale
    assert not buf.any()
    assert rate_of(after, time_major=True, out=buf) is buf and not buf.any()


def test_a_foreign_buffer_is_always_written():
    # the counter-case of the skip: a buffer the evaluator did not zero itself (same shape, NaN)
    rate_of = _evaluator()
    rate_of(np.arange(0.0, 0.5, 1e-3), time_major=True)  # some other buffer left zero
    foreign = np.full((500, 2), np.nan)
    got = rate_of(np.arange(0.0, 0.5, 1e-3), time_major=True, out=foreign)
    assert got is foreign and not np.isnan(got).any() and not got.any()


def test_batch_results_do_not_depend_on_the_threaded_rates(monkeypatch):
    from qcar_lib.sim.design import loop_for, make_design

    loop = loop_for(make_design(), "pismc")
    roads = [BumpRoad([Bump(h, 0.5, 0.75)]) for h in np.linspace(0.02, 0.12, 600)]
    threaded = S.simulate_batch(loop, roads, t_end=1.5, metrics_only=True)
    monkeypatch.setattr(S, "_PARALLEL_MIN_ROADS", 10 ** 9)  # the serial fill
    serial = S.simulate_batch(loop, roads, t_end=1.5, metrics_only=True)
    for name, m in threaded.metrics.items():
        for key in m:
            assert np.array_equal(np.asarray(m[key]), np.asarray(serial.metrics[name][key])), (name, key)


@pytest.mark.parametrize("height", [False, True])
@pytest.mark.parametrize("threads", [1, 2])
def test_a_family_sharing_bump_times_equals_its_roads_one_by_one(height, threads):
    # heights sweep at two places, interleaved (A A B A B B): the held sine serves only the same place
    t1 = np.array([[0.4], [0.4], [0.9], [0.4], [0.9], [0.9]])
    t2 = t1 + np.array([[0.25], [0.25], [0.3], [0.25], [0.3], [0.3]])
    a = np.linspace(0.02, 0.12, 6)[:, None]
    ts = np.arange(0.0, 1.5, 1e-3) + 2e-4
    fam = rr.bump_family_rates_threads(np.full((ts.size, 6), np.nan), a, t1, t2, ts, height, threads)
    for i in range(6):
        one = rr.bump_family_rates(np.full((ts.size, 1), np.nan), a[i:i + 1], t1[i:i + 1], t2[i:i + 1], ts, height)
        assert np.array_equal(fam[:, i], one[:, 0]), i
    # the counter-case: the road at B after two at A, evaluated as if it were at A, differs
    wrong = rr.bump_family_rates(np.empty((ts.size, 1)), a[2:3], t1[:1], t2[:1], ts, height)
    assert not np.array_equal(fam[:, 2], wrong[:, 0])


@pytest.mark.parametrize("height", [False, True])
def test_roads_with_different_bump_counts_give_their_own_values_in_one_batch(height):
    # RP1-like (one bump), RP2-like (two) and three bumps in one family: padded with empty bumps
    # (the last road has the first's places after a shorter road: the held sine of its second bump)
    roads = [BumpRoad([Bump(0.1, 2.25, 2.5)]),
             BumpRoad([Bump(0.1, 0.5, 0.75), Bump(0.08, 1.25, 1.5)]),
             BumpRoad([Bump(0.05, 0.2, 0.4), Bump(-0.03, 1.0, 1.2), Bump(0.02, 2.0, 2.6)]),
             BumpRoad([Bump(0.04, 0.5, 0.75)]),
             BumpRoad([Bump(0.02, 0.5, 0.75), Bump(0.06, 1.25, 1.5)])]
    ts = np.arange(0.0, 3.0, 1e-3) + 2e-4
    mixed = S._rate_evaluator(roads)(ts, height=height)
    for i, rd in enumerate(roads):
        alone = S._rate_evaluator([rd])(ts, height=height)
        assert np.array_equal(mixed[i], alone[0]), i
        own = rd.height(ts) if height else rd.rate(ts)  # eq. (2.25), the road's own definition
        assert np.allclose(mixed[i], own, rtol=1e-12, atol=1e-15) and np.count_nonzero(own) > 100
    # the counter-case: a padding bump that some time reaches adds to the road that has it
    a = np.array([[0.1, 0.02]])
    t1 = np.array([[2.25, 1.0]])
    t2 = np.array([[2.5, 1.2]])
    reached = rr.bump_family_rates(np.empty((ts.size, 1)), a, t1, t2, ts, height)
    assert not np.array_equal(reached[:, 0], mixed[0])


def test_a_padded_family_still_skips_its_zeroed_buffers(monkeypatch):
    # the skip between bumps reads the real bumps' times only: padding at t = inf must not
    # push the family's last bump to infinity (the skip would then never fire)
    from qcar_lib.sim import _road_rates

    fills = []
    real_fill = _road_rates.bump_family_rates

    def counting(*args):
        fills.append(1)
        return real_fill(*args)

    monkeypatch.setattr(_road_rates, "bump_family_rates", counting)
    rate_of = S._rate_evaluator([BumpRoad([Bump(0.05, 1.0, 1.25)]),
                                 BumpRoad([Bump(0.05, 1.0, 1.25), Bump(0.02, 1.5, 1.75)])])
    after = np.arange(2.0, 2.5, 1e-3)
    buf = rate_of(after, time_major=True)
    assert rate_of(after, time_major=True, out=buf) is buf and not buf.any()
    assert len(fills) == 1


@pytest.mark.parametrize("kind", [np.float32, Fraction])
def test_a_bump_given_in_another_number_type_is_evaluated_in_float64(kind):
    # a float32 (or Fraction) height and times are stored as the floats that were checked: the
    # road's own rate and the compiled family agree as for plain floats (they differed by 2e-7)
    h, t1, t2 = (kind(0.1), kind(2.25), kind(2.5)) if kind is np.float32 else (kind(1, 10), kind(9, 4), kind(5, 2))
    rd = BumpRoad([Bump(h, t1, t2)])
    assert all(type(v) is float for v in (rd.bumps[0].height, rd.bumps[0].t1, rd.bumps[0].t2))
    ts = np.arange(2.2, 2.6, 1e-3) + 2e-4
    fam = S._rate_evaluator([rd])(ts)[0]
    assert np.allclose(fam, rd.rate(ts), rtol=1e-12, atol=1e-15) and np.abs(fam).max() > 1.0
