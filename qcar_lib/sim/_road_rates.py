"""Compiled road rates of a family of bump roads, eq. (2.25): what the batch kernels read each chunk.

The kernels of :mod:`qcar_lib.sim._kernel` read the road rate at the start, middle and end of
every step, time-major ``(steps, roads)``; :func:`qcar_lib.sim.simulate._rate_evaluator` fills
those buffers with :func:`bump_family_rates` (few roads, the calling thread) or
:func:`bump_family_rates_threads` (many roads). Both run one definition,
:func:`_bump_rates_stripe`, and give the same values, bit for bit (tests/test_rates.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["bump_family_rates", "bump_family_rates_threads"]


@njit(cache=True, inline="always")
def _bump_rates_stripe(out, a, t1, t2, ts, height, s, T):  # pragma: no cover - compiled
    """Rows ``s, s + T, s + 2T, ...`` of :func:`bump_family_rates` (one thread's share: interleaved
    rows, so that a bump's rows are shared out evenly)."""
    n, nbump = a.shape
    nt = ts.shape[0]
    for j in range(s, nt, T):
        out[j, :] = 0.0
    # the sine (cosine) of a bump, kept while the next road has a bump at the same place: a family
    # of heights (a sweep) evaluates it once per time, not once per road; the same values, bit for bit
    wave = np.empty((nbump, nt))
    held1 = np.full(nbump, np.nan)
    held2 = np.full(nbump, np.nan)
    for i in range(n):
        for k in range(nbump):
            if t1[i, k] == np.inf:  # the padding of a road with fewer bumps (always last): nothing to visit
                break
            om = 2.0 * np.pi / (t2[i, k] - t1[i, k])
            j0 = np.searchsorted(ts, t1[i, k], side="left")
            j1 = np.searchsorted(ts, t2[i, k], side="right")
            fresh = not (t1[i, k] == held1[k] and t2[i, k] == held2[k])
            held1[k] = t1[i, k]
            held2[k] = t2[i, k]
            for j in range(j0 + (s - j0) % T, j1, T):
                if fresh:
                    wave[k, j] = np.cos(om * (ts[j] - t1[i, k])) if height else np.sin(om * (ts[j] - t1[i, k]))
                if height:
                    out[j, i] += 0.5 * a[i, k] * (1 - wave[k, j])
                else:
                    out[j, i] += 0.5 * a[i, k] * om * wave[k, j]


@njit(cache=True)
def bump_family_rates(out, a, t1, t2, ts, height=False):  # pragma: no cover - compiled
    """Rates (or heights) of many raised-cosine bump roads into ``out`` (time-major), eq. (2.25).

    ``out[j, n] = sum_k w'_nk(ts[j])`` (m/s), or ``w_nk(ts[j])`` (m) with ``height``;
    ``a``, ``t1``, ``t2``: (n_roads, n_bumps), a road with fewer bumps padded at its end with
    ``t1 = inf`` (its remaining columns are skipped); ``ts`` ascending; ``out`` (len(ts), n_roads)
    is overwritten (a buffer reused across chunks). The sine is evaluated only inside
    a bump, and only the times inside it are visited. Same expressions as
    :class:`qcar_lib.model.road.BumpRoad`'s ``rate``/``height``.
    """
    _bump_rates_stripe(out, a, t1, t2, ts, height, 0, 1)
    return out


@njit(cache=True, parallel=True)
def bump_family_rates_threads(out, a, t1, t2, ts, height, T):  # pragma: no cover - compiled
    """:func:`bump_family_rates` in ``T`` threads (many roads: the same values, bit for bit)."""
    for s in prange(T):
        _bump_rates_stripe(out, a, t1, t2, ts, height, s, T)
    return out
