"""A stored run's signals from its loop states, compiled: one pass instead of a dozen array operations.

:func:`stored_signals` turns the states a run stored (and its held noise) into the sliding
variable, the criteria, the force, the estimated criteria and the disturbance estimate, each
summed over the state in the order :mod:`qcar_lib._kernel` sums the outputs, and keeps the
criteria's and the force's peak and sum of squares on the way (:func:`_peak_and_squares`).
Used by :mod:`qcar_lib.results`; the step itself lives in :mod:`qcar_lib._kernel`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._kernel import _FLAGS


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy", boundscheck=False)
def _peak_and_squares(o):  # pragma: no cover
    """``(max |o_j|, sum o_j^2)`` of a signal: eight interleaved partial sums (``j mod 8``, each in
    time order) added pairwise at the end, a fixed order the compiler can vectorise."""
    n = o.shape[0]
    n8 = n - n % 8
    p0 = p1 = p2 = p3 = p4 = p5 = p6 = p7 = 0.0
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
    for j in range(0, n8, 8):
        v = o[j]
        p0 = max(p0, abs(v))
        s0 += v * v
        v = o[j + 1]
        p1 = max(p1, abs(v))
        s1 += v * v
        v = o[j + 2]
        p2 = max(p2, abs(v))
        s2 += v * v
        v = o[j + 3]
        p3 = max(p3, abs(v))
        s3 += v * v
        v = o[j + 4]
        p4 = max(p4, abs(v))
        s4 += v * v
        v = o[j + 5]
        p5 = max(p5, abs(v))
        s5 += v * v
        v = o[j + 6]
        p6 = max(p6, abs(v))
        s6 += v * v
        v = o[j + 7]
        p7 = max(p7, abs(v))
        s7 += v * v
    for j in range(n8, n):  # the last n mod 8 points, into the sums of their own j mod 8
        v = o[j]
        q = j - n8
        if q == 0:
            p0 = max(p0, abs(v))
            s0 += v * v
        elif q == 1:
            p1 = max(p1, abs(v))
            s1 += v * v
        elif q == 2:
            p2 = max(p2, abs(v))
            s2 += v * v
        elif q == 3:
            p3 = max(p3, abs(v))
            s3 += v * v
        elif q == 4:
            p4 = max(p4, abs(v))
            s4 += v * v
        elif q == 5:
            p5 = max(p5, abs(v))
            s5 += v * v
        else:
            p6 = max(p6, abs(v))
            s6 += v * v
    peak = max(max(max(p0, p1), max(p2, p3)), max(max(p4, p5), max(p6, p7)))
    return peak, ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))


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
