"""Compiled inner loop of the simulator (numba), the same scheme as the numpy path of
:func:`qcar_lib.simulate.simulate_batch`, one scenario per parallel iteration.

Why a JIT (measured by ``make bench``, see the README): the numpy path spends its time
in Python overhead per step (about 30 small array operations), so one 5 s run takes
0.2-0.4 s -- about 7x faster than ``control.input_output_response`` -- and cannot reach
the 100x target; compiled, the same arithmetic runs in a few milliseconds.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always", fastmath={"reassoc", "contract", "arcp", "nsz"})
def _sat(s, d):
    return s / (abs(s) + d)


@njit(cache=True, inline="always", fastmath={"reassoc", "contract", "arcp", "nsz"})
def _psi(s, d):
    return s / (abs(s) + d) - s / d


# reassociation and contraction let LLVM vectorise the dot products; no-NaN/no-inf
# assumptions stay off, so the divergence check on non-finite states still works.
_FAST = {"reassoc", "contract", "arcp", "nsz"}


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _accumulate_one(peak, ssq, b, m, Y, Yr, Yp, Yn, zb, a, sig, d, nonlin, nk, p):  # pragma: no cover
    """Running peak |y| and sum of y^2 of the four outputs of scenario ``b``."""
    ph = _sat(sig, d) if nonlin else 0.0
    for o in range(4):
        y = Yr[m, o] * a + Yp[m, o] * ph
        for i in range(zb.size):
            y += Y[m, o, i] * zb[i]
        for q in range(p):
            y += Yn[m, o, q] * nk[q]
        peak[b, o] = max(peak[b, o], abs(y))
        ssq[b, o] += y * y


@njit(cache=True, parallel=True, fastmath=_FAST, error_model="numpy")
def run_chunk(z, Phi, WNa, WNm, WNb, WEa, WEm, WEb, WNn, s_Phi, s_half, coef, sn0, sn1, Sz, delta,
              nonlin, Y, Yr, Yp, Yn, ra, rm, rb, noise, first, store, Z, zoff, peak, ssq, alive,
              div_step, bound_idx, bound):  # pragma: no cover - compiled
    """Advance every scenario ``b`` over the steps of one chunk.

    Matrices carry a leading axis of length 1 (shared by all scenarios) or
    ``nb``; road rates ``ra, rm, rb`` (start, middle, end of each step) of
    length 1 or ``nb``; ``noise`` is (steps, nb, p) or (0, nb, p).
    ``div_step[b]`` receives the step (within the chunk) at which scenario b
    left the bound, or -1.
    """
    nb = z.shape[0]
    nz = z.shape[1]
    nsteps = ra.shape[1]
    p = WNn.shape[2]
    has_noise = noise.shape[0] > 0
    for b in prange(nb):  # noqa: PLR1702
        if not alive[b]:
            continue
        bi = np.int64(b)
        m = np.int64(0) if Phi.shape[0] == 1 else bi  # (uint64 vs int64 would unify to float)
        r_i = np.int64(0) if ra.shape[0] == 1 else bi
        zb = z[b].copy()
        zn = np.empty(nz)
        nk = np.zeros(max(p, 1))
        d = delta[m]
        for j in range(nsteps):
            a0 = ra[r_i, j]
            a1 = rm[r_i, j]
            a2 = rb[r_i, j]
            if has_noise:
                for q in range(p):
                    nk[q] = noise[j, b, q]
            sig = 0.0
            for i in range(nz):
                sig += Sz[m, i] * zb[i]
            if first and j == 0 and not store:
                _accumulate_one(peak, ssq, b, m, Y, Yr, Yp, Yn, zb, a0, sig, d, nonlin, nk, p)
            for i in range(nz):
                acc = WNa[m, i] * a0 + WNm[m, i] * a1 + WNb[m, i] * a2
                for k in range(nz):
                    acc += Phi[m, i, k] * zb[k]
                for q in range(p):
                    acc += WNn[m, i, q] * nk[q]
                zn[i] = acc
            if nonlin:
                nm = 0.0
                nbb = 0.0
                for q in range(p):
                    nm += sn0[m, q] * nk[q]
                    nbb += sn1[m, q] * nk[q]
                sh = 0.0
                sp = 0.0
                for i in range(nz):
                    sh += s_half[m, i] * zb[i]
                    sp += s_Phi[m, i] * zb[i]
                psa = _psi(sig, d)
                sm = sh + coef[m, 0] * a0 + coef[m, 1] * psa + coef[m, 2] * (a1 - a0) + nm
                psm = _psi(sm, d)
                sb = (sp + coef[m, 3] * a0 + coef[m, 4] * a1 + coef[m, 5] * a2 + coef[m, 6] * psa
                      + coef[m, 7] * (psm - psa) + nbb)
                psb = _psi(sb, d)
                for i in range(nz):
                    zn[i] += psa * WEa[m, i] + psm * WEm[m, i] + psb * WEb[m, i]
            bad = False
            for i in range(nz):
                zb[i] = zn[i]
                if not np.isfinite(zn[i]):
                    bad = True
            for i in bound_idx:
                if abs(zb[i]) > bound:
                    bad = True
            if bad:
                alive[b] = False
                div_step[b] = j
                break
            if store:
                for i in range(nz):
                    Z[b, zoff + j + 1, i] = zb[i]
            else:
                sig = 0.0
                for i in range(nz):
                    sig += Sz[m, i] * zb[i]
                _accumulate_one(peak, ssq, b, m, Y, Yr, Yp, Yn, zb, a2, sig, d, nonlin, nk, p)
        for i in range(nz):
            z[b, i] = zb[i]


@njit(cache=True, parallel=True)
def bump_family_rates(a, t1, t2, ts):  # pragma: no cover - compiled
    """Rates of many raised-cosine bump roads, ``out[n, j] = sum_k w'_nk(ts[j])`` (m/s).

    ``a``, ``t1``, ``t2``: (n_roads, n_bumps); the sine is evaluated only inside a bump.
    """
    n, nbump = a.shape
    out = np.zeros((n, ts.size))
    for i in prange(n):
        for k in range(nbump):
            om = 2.0 * np.pi / (t2[i, k] - t1[i, k])
            for j in range(ts.size):
                t = ts[j]
                if t >= t1[i, k] and t <= t2[i, k]:
                    out[i, j] += 0.5 * a[i, k] * om * np.sin(om * (t - t1[i, k]))
    return out


_BS = 128  # scenarios advanced together: every innermost loop runs across them and vectorises


@njit(cache=True, parallel=True, fastmath=_FAST, error_model="numpy")
def run_chunk_shared(z, Phi, WNa, WNm, WNb, WEa, WEm, WEb, WNn, s_Phi, s_half, coef, sn0, sn1, Sz,
                     d, nonlin, Y, Yr, Yp, Yn, raT, rmT, rbT, noise, first, store, Z, zoff, peak, ssq,
                     alive, div_step, bound_idx, bound):  # pragma: no cover - compiled
    """:func:`run_chunk` for one loop shared by every scenario (e.g. many roads).

    Same arithmetic, laid out structure-of-arrays: the state of a block of
    :data:`_BS` scenarios is ``(nz, block)`` and every innermost loop runs over
    the block (SIMD across the batch). Road rates are time-major, ``raT[j, b]``
    (one column when the road is shared); matrices come without the leading axis.
    """
    nb, nz = z.shape
    nsteps = raT.shape[0]
    p = WNn.shape[1]
    has_noise = noise.shape[0] > 0
    one_road = raT.shape[1] == 1
    nblocks = (nb + _BS - 1) // _BS
    for blk in prange(nblocks):
        b0 = blk * _BS
        n = min(_BS, nb - b0)
        zb = np.empty((nz, n))
        zn = np.empty((nz, n))
        nk = np.zeros((max(p, 1), n))
        a0 = np.empty(n)
        a1 = np.empty(n)
        a2 = np.empty(n)
        sig = np.empty(n)
        sh = np.empty(n)
        sp = np.empty(n)
        psa = np.empty(n)
        psm = np.empty(n)
        psb = np.empty(n)
        y = np.empty(n)
        pk_ = np.zeros((4, n))
        sq_ = np.zeros((4, n))
        live = np.empty(n, dtype=np.bool_)
        bad = np.empty(n, dtype=np.bool_)
        for b in range(n):
            live[b] = alive[b0 + b]
            for o in range(4):
                pk_[o, b] = peak[b0 + b, o]
                sq_[o, b] = ssq[b0 + b, o]
        for i in range(nz):
            for b in range(n):
                zb[i, b] = z[b0 + b, i]
        for j in range(nsteps):
            if one_road:
                for b in range(n):
                    a0[b] = raT[j, 0]
                    a1[b] = rmT[j, 0]
                    a2[b] = rbT[j, 0]
            else:
                for b in range(n):
                    a0[b] = raT[j, b0 + b]
                    a1[b] = rmT[j, b0 + b]
                    a2[b] = rbT[j, b0 + b]
            if has_noise:
                for q in range(p):
                    for b in range(n):
                        nk[q, b] = noise[j, b0 + b, q]
            for b in range(n):
                sig[b] = 0.0
            for i in range(nz):
                si = Sz[i]
                for b in range(n):
                    sig[b] += si * zb[i, b]
            if first and j == 0 and not store:
                _accumulate(pk_, sq_, Y, Yr, Yp, Yn, zb, a0, sig, d, nonlin, nk, p, y, live)
            for i in range(nz):
                wa = WNa[i]
                wm = WNm[i]
                wb = WNb[i]
                for b in range(n):
                    zn[i, b] = wa * a0[b] + wm * a1[b] + wb * a2[b]
                for k in range(nz):
                    c = Phi[i, k]
                    for b in range(n):
                        zn[i, b] += c * zb[k, b]
                for q in range(p):
                    c = WNn[i, q]
                    for b in range(n):
                        zn[i, b] += c * nk[q, b]
            if nonlin:
                for b in range(n):
                    sh[b] = 0.0
                    sp[b] = 0.0
                for i in range(nz):
                    hi = s_half[i]
                    pi = s_Phi[i]
                    for b in range(n):
                        sh[b] += hi * zb[i, b]
                        sp[b] += pi * zb[i, b]
                for q in range(p):
                    c0 = sn0[q]
                    c1 = sn1[q]
                    for b in range(n):
                        sh[b] += c0 * nk[q, b]
                        sp[b] += c1 * nk[q, b]
                for b in range(n):
                    s0 = sig[b]
                    psa[b] = s0 / (abs(s0) + d) - s0 / d
                    sm = sh[b] + coef[0] * a0[b] + coef[1] * psa[b] + coef[2] * (a1[b] - a0[b])
                    psm[b] = sm / (abs(sm) + d) - sm / d
                    sb = (sp[b] + coef[3] * a0[b] + coef[4] * a1[b] + coef[5] * a2[b] + coef[6] * psa[b]
                          + coef[7] * (psm[b] - psa[b]))
                    psb[b] = sb / (abs(sb) + d) - sb / d
                for i in range(nz):
                    ea = WEa[i]
                    em = WEm[i]
                    eb = WEb[i]
                    for b in range(n):
                        zn[i, b] += psa[b] * ea + psm[b] * em + psb[b] * eb
            for b in range(n):
                bad[b] = False
            for i in range(nz):
                for b in range(n):
                    v = zn[i, b]
                    if v != v or abs(v) == np.inf:
                        bad[b] = True
            for i in bound_idx:
                for b in range(n):
                    if abs(zn[i, b]) > bound:
                        bad[b] = True
            for b in range(n):
                if live[b] and bad[b]:
                    live[b] = False
                    div_step[b0 + b] = j
                    for i in range(nz):
                        z[b0 + b, i] = zn[i, b]
            for i in range(nz):
                for b in range(n):
                    zb[i, b] = zn[i, b]
            if store:
                for b in range(n):
                    if live[b]:
                        for i in range(nz):
                            Z[b0 + b, zoff + j + 1, i] = zb[i, b]
            else:
                for b in range(n):
                    sig[b] = 0.0
                for i in range(nz):
                    si = Sz[i]
                    for b in range(n):
                        sig[b] += si * zb[i, b]
                _accumulate(pk_, sq_, Y, Yr, Yp, Yn, zb, a2, sig, d, nonlin, nk, p, y, live)
        for b in range(n):
            if live[b]:
                for i in range(nz):
                    z[b0 + b, i] = zb[i, b]
            alive[b0 + b] = live[b]
            for o in range(4):
                peak[b0 + b, o] = pk_[o, b]
                ssq[b0 + b, o] = sq_[o, b]


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _accumulate(pk_, sq_, Y, Yr, Yp, Yn, zb, a, sig, d, nonlin, nk, p, y, live):  # pragma: no cover
    """Running peak |y| and sum of y^2 of the four outputs, for a block of scenarios."""
    nz, n = zb.shape
    for o in range(4):
        cr = Yr[o]
        cp = Yp[o]
        for b in range(n):
            y[b] = cr * a[b] + (cp * sig[b] / (abs(sig[b]) + d) if nonlin else 0.0)
        for i in range(nz):
            c = Y[o, i]
            for b in range(n):
                y[b] += c * zb[i, b]
        for q in range(p):
            c = Yn[o, q]
            for b in range(n):
                y[b] += c * nk[q, b]
        for b in range(n):
            if live[b]:
                v = abs(y[b])
                if v > pk_[o, b]:
                    pk_[o, b] = v
                sq_[o, b] += y[b] * y[b]
