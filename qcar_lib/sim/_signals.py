"""A stored run's signals from its loop states, compiled: one pass instead of a dozen array operations.

:func:`stored_signals` turns the states a run stored (and its held noise) into the sliding
variable, the criteria, the force, the estimated criteria and the disturbance estimate, each
summed over the state in the order :mod:`qcar_lib.sim._kernel` sums the outputs, and keeps the
criteria's and the force's peak and sum of squares on the way (:func:`_peak_and_squares`).
Used by :mod:`qcar_lib.sim.sim_result`; the step itself lives in :mod:`qcar_lib.sim._kernel`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._kernel import _FLAGS


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy", boundscheck=False)
def _peak_and_squares(o):  # pragma: no cover
    """``(max |o_j|, sum o_j^2)`` of a signal: eight interleaved partial sums (sample ``j`` in sum
    ``j mod 8``, each in time order) added pairwise at the end, a fixed order that does not wait
    on one long chain of additions."""
    pk = np.zeros(8)
    sq = np.zeros(8)
    for j in range(o.shape[0]):
        q = j & 7
        v = o[j]
        pk[q] = max(pk[q], abs(v))
        sq[q] += v * v
    peak = max(max(max(pk[0], pk[1]), max(pk[2], pk[3])), max(max(pk[4], pk[5]), max(pk[6], pk[7])))
    return peak, ((sq[0] + sq[1]) + (sq[2] + sq[3])) + ((sq[4] + sq[5]) + (sq[6] + sq[7]))


@njit(cache=True, fastmath=_FLAGS, error_model="numpy", boundscheck=False)
def stored_signals(Z, Ns, W, Wn, r, cr, cp, delta, nonlin, out, stats):  # pragma: no cover
    """Signals of stored runs: ``out[b, s, j] = W[m, s] . Z[b, j] + Wn[m, s] . Ns[b, j] + cr[m, s] r[b, j] + cp[m, s] phi``.

    ``Z`` (nb, n_t, nz) the loop states, ``Ns`` (nb, n_t, p) the held noise (p may be 0),
    ``W`` (·, ns, nz) and ``Wn`` (·, ns, p) the signals' rows (leading axis 1 when the loop is
    shared, else nb), ``r`` (nb or 1, n_t) the road rate, ``cr``/``cp`` (·, ns) the rate and
    switching columns, ``phi = sigma / (|sigma| + delta)`` with ``sigma`` = signal 0
    (``Sz z``). Writes ``out`` (nb, ns, n_t): one pass over the states instead of a dozen
    array operations (the fixed cost of a single stored run). Each signal is summed over
    the state in order, zero coefficients skipped, as :func:`_accumulate` sums the outputs.

    ``stats`` (nb, 2, 4) receives the peak ``|y|`` and the sum of ``y^2`` of signals 1 to 4
    (the criteria and the force; :func:`_peak_and_squares`), so that a finite run's metrics
    need no further pass over the signals.
    """
    nb, n_t, nz = Z.shape
    ns = W.shape[1]
    p = Ns.shape[2]
    zt = np.empty((nz + p, n_t))  # one run's states (and noise) signal-major: the loops below run along time
    ph = np.zeros(n_t)
    for b in range(nb):
        m = 0 if W.shape[0] == 1 else b
        rb = 0 if r.shape[0] == 1 else b
        d = delta[m]
        for j in range(n_t):
            for i in range(nz):
                zt[i, j] = Z[b, j, i]
            for q in range(p):
                zt[nz + q, j] = Ns[b, j, q]
        for s in range(ns):
            o = out[b, s]
            if s == 0:
                o[:] = 0.0
            else:
                c0 = cr[m, s]
                c1 = cp[m, s]
                for j in range(n_t):
                    o[j] = c0 * r[rb, j] + c1 * ph[j]
            for i in range(nz + p):
                c = W[m, s, i] if i < nz else Wn[m, s, i - nz]
                if c != 0.0:
                    for j in range(n_t):
                        o[j] += c * zt[i, j]
            if s == 0 and nonlin:
                for j in range(n_t):
                    ph[j] = o[j] / (abs(o[j]) + d)
            if 1 <= s <= 4:
                stats[b, 0, s - 1], stats[b, 1, s - 1] = _peak_and_squares(o)
    return out
