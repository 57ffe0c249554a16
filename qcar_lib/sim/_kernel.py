"""The simulator's inner loop, written once: the step, a block's run, and the ways to walk a batch.

One definition of the step (:func:`_step`, the exponential RK3 update stated in
:mod:`qcar_lib.sim.simulate`) and of the output sums (:func:`_accumulate`), inlined into
one definition of a block's run over the steps of a chunk (:func:`_block`). The state
of a block of scenarios is laid out structure-of-arrays, ``(nz, width)``, so every
innermost loop runs across the block (SIMD across the batch); ``width`` is a
compile-time constant of each entry point, which lets LLVM drop the loop machinery
entirely for a single scenario (``width = 1``) and vectorise a full block
(``width = _BS``) without remainder loops. The entry points differ only in how they
walk the batch:

* :func:`run_blocks` -- one loop shared by many scenarios (e.g. many roads), blocks of
  :data:`_BS` in parallel threads (numba ``prange``);
* :func:`run_blocks_serial` -- the same on the calling thread (small batches: threads
  cost more than they give below a few blocks, and fight other work on a busy machine);
* :func:`run_loops` -- scenarios with their own matrices (a batch of loops), one per
  parallel iteration;
* :func:`run_one` -- one scenario on the calling thread (single runs, small batches of loops).

Two builds of this one source (``engine`` of :func:`qcar_lib.sim.simulate.simulate_batch`):

* **compiled** (this module, numba): the default;
* **interpreted** (:func:`interpreted`): the same source run by Python (a second module object
  whose decorators are the identity): the same arithmetic in the same order (agreeing to
  rounding: Python does not contract to FMA), a thousand times slower, for the tests.

The sums over the state run in the order written (no reassociation, :data:`_FLAGS`), as
they do lane by lane in a block, so a single run and a lane of a block give the same
results to the bit (tests/test_engines.py; a zero's sign aside, which no later step sees). A single run
without noise steps on a padded layout (:func:`_step_padded`, :func:`_accumulate_padded`): the same sums,
side by side across the state. Why a JIT: interpreted, a 5 s simulation takes about half a second;
compiled, under a millisecond (``make bench``).
"""

from __future__ import annotations

import importlib.util

import numpy as np

#: True in the module object built by :func:`interpreted` (set before its source runs)
_INTERPRETED = __name__.endswith("._kernel_interpreted")

if _INTERPRETED:
    def njit(*args, **kwargs):
        """The identity decorator: the interpreted build runs the source as written."""
        return lambda f: f

    prange = range

    def _borrow(a):
        """The array itself (Python counts its references anyway)."""
        return a
else:
    from numba import njit, prange
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def _borrow(typingctx, arr):
        """``arr`` as a borrowed view: the same data, shape and strides, without its reference count.

        Compiled code counts references atomically each time an array is bound to a name, and
        the inlined helpers below bind their array arguments on every step: measured, a third
        of a single run's time went to those atomic increments and decrements. A borrowed view
        (NULL meminfo) makes them no-ops. Only for arrays that outlive every use of the view:
        the kernels' arguments, and the scratch :func:`_block` keeps alive to its end.
        """
        def codegen(context, builder, sig, args):
            ary = context.make_array(arr)(context, builder, value=args[0])
            ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
            ary.parent = cgutils.get_null_value(ary.parent.type)
            return ary._getvalue()
        return arr(arr), codegen

# contraction (FMA) and reciprocal approximations let LLVM vectorise across a block; no
# reassociation, so that the sums over the state run in the order written (a single run
# and a block's lane agree to the bit); no-NaN/no-inf assumptions stay off, so the
# divergence check on non-finite states works. Fast-math flags are per instruction:
# they survive inlining.
_FLAGS = {"contract", "arcp", "nsz"}

#: the loop's arrays, in the order of the tuple ``M`` every kernel takes (built by
#: :func:`qcar_lib.sim.simulate._kernel_arrays` from :class:`qcar_lib.sim.integrator.Stepper` and the loop)
ARRAYS = ("PhiT", "road0", "road_mid", "road1", "psi0", "psi_mid", "psi1", "noiseT", "sigma_end", "sigma_mid",
          "stages", "sigma_noise_mid", "sigma_noise_end", "Sz", "delta", "nonlin", "Y", "Yr", "Yp", "Yn",
          "PhiT_pad", "forcing_pad", "Y_pad")
#: the index of each array in ``M``, by name (:data:`ARRAYS`; tests/test_engines.py checks the two agree):
#: compile-time constants of the kernels, so ``M[I_NONLIN]`` is the same static tuple access as ``M[15]``
(I_PHIT, I_ROAD0, I_ROAD_MID, I_ROAD1, I_PSI0, I_PSI_MID, I_PSI1, I_NOISET, I_SIGMA_END, I_SIGMA_MID, I_STAGES,
 I_SIGMA_NOISE_MID, I_SIGMA_NOISE_END, I_SZ, I_DELTA, I_NONLIN, I_Y, I_YR, I_YP, I_YN, I_PHIT_PAD, I_FORCING_PAD,
 I_Y_PAD) = range(23)
#: columns of ``stages`` (:class:`qcar_lib.sim.integrator.SigmaStages`, in its order)
MID_ROAD0, MID_PSI0, MID_ROAD_SLOPE, END_ROAD0, END_ROAD_MID, END_ROAD1, END_PSI0, END_PSI_SLOPE = range(8)

_BS = 128  # scenarios of one block (one loop shared): every innermost loop runs across them
_NP = 16  # states of the single-run step's padded layout (:func:`_step_padded`); the padding is zero


@njit(cache=True, inline="always")
def takes_padded_step(M, width, p):  # pragma: no cover
    """True where a block steps on the padded layout: one scenario, no noise, padded arrays built (at most _NP states)."""
    return width == 1 and p == 0 and M[I_PHIT_PAD].shape[1] == _NP


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _dot_lanes(out, c, m, X, n, width):  # pragma: no cover
    """``out[b] += sum_{i < n} c[m, i] X[i, b]`` for every lane ``b``, summed over ``i`` in order, zero ``c`` skipped.

    The one place where the layout picks the loop order: across the lanes innermost for a
    block (SIMD across scenarios), a register accumulator for one scenario (``width == 1``,
    a compile-time constant); the same sum in the same order either way.
    """
    if width == 1:
        acc = out[0]
        for i in range(n):
            ci = c[m, i]
            if ci != 0.0:
                acc += ci * X[i, 0]
        out[0] = acc
    else:
        for i in range(n):
            ci = c[m, i]
            if ci != 0.0:  # structural zeros (an output that reads two states): their lanes skipped
                for b in range(width):
                    out[b] += ci * X[i, b]


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _matvec_lanes(Y, AT, m, X, n, width):  # pragma: no cover
    """``Y[i, b] += sum_{k < n} AT[m, k, i] X[k, b]`` (``AT`` a matrix transposed), over ``k`` in order.

    Column by column: the loop over ``i`` runs along contiguous memory. One scenario keeps
    ``X[k]`` in a register (``width == 1``); a block runs across its lanes innermost.
    """
    nz = Y.shape[0]
    if width == 1:
        for k in range(n):
            xk = X[k, 0]
            for i in range(nz):
                Y[i, 0] += AT[m, k, i] * xk
    else:
        for k in range(n):
            for i in range(nz):
                c = AT[m, k, i]
                for b in range(width):
                    Y[i, b] += c * X[k, b]


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _weighted3_lanes(out, add, w0, w1, w2, m, s0, s1, s2, width):  # pragma: no cover
    """``out[i, b] (+)= w0[m, i] s0[b] + w1[m, i] s1[b] + w2[m, i] s2[b]``: three lane scalars weighted per state.

    ``add`` False sets, True adds. One scenario reads its three scalars once (``width == 1``).
    """
    nz = out.shape[0]
    if width == 1:
        x0, x1, x2 = s0[0], s1[0], s2[0]
        for i in range(nz):
            v = w0[m, i] * x0 + w1[m, i] * x1 + w2[m, i] * x2
            out[i, 0] = out[i, 0] + v if add else v
    else:
        for i in range(nz):
            c0 = w0[m, i]
            c1 = w1[m, i]
            c2 = w2[m, i]
            for b in range(width):
                v = c0 * s0[b] + c1 * s1[b] + c2 * s2[b]
                out[i, b] = out[i, b] + v if add else v


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _psi_stages(s0, sh, sp, r0, r1, r2, c, d):  # pragma: no cover
    """``psi = phi - sigma/delta`` at a step's start, middle (Kutta's stage) and end: one scenario's three values.

    ``s0`` sigma at the start; ``sh``, ``sp`` the start state's share of sigma at the middle and
    the end (``sigma_Phi_half z``, ``sigma_Phi z``, noise included); ``r0, r1, r2`` the road rate at
    the start, middle and end; ``c`` the stage coefficients (:data:`ARRAYS` ``stages``).
    """
    psa = s0 / (abs(s0) + d) - s0 / d
    sm = sh + c[MID_ROAD0] * r0 + c[MID_PSI0] * psa + c[MID_ROAD_SLOPE] * (r1 - r0)
    psm = sm / (abs(sm) + d) - sm / d
    sb = (sp + c[END_ROAD0] * r0 + c[END_ROAD_MID] * r1 + c[END_ROAD1] * r2
          + c[END_PSI0] * psa + c[END_PSI_SLOPE] * (psm - psa))
    return psa, psm, sb / (abs(sb) + d) - sb / d


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _step(zb, zn, sig, a0, a1, a2, nk, width, m, p, d, M, work):  # pragma: no cover
    """One step of (3.17)'s loop for a block: ``zn = Phi zb + int(forcing)`` (module docstring).

    ``zb`` (nz, width) the state at the step's start, ``sig`` its sliding variable
    ``Sz zb``, ``a0, a1, a2`` the road rate at the step's start, middle and end,
    ``nk`` (p, width) the held measurement noise. ``PhiT`` (·, nz, nz) and ``noiseT`` (·, p, nz)
    are ``Phi`` and ``WNn`` transposed. ``M``: the loop's arrays (:func:`_block`); ``work``:
    scratch rows. Writes ``zn``.
    """
    PhiT, noiseT, nonlin = M[I_PHIT], M[I_NOISET], M[I_NONLIN]
    road0, road_mid, road1 = M[I_ROAD0], M[I_ROAD_MID], M[I_ROAD1]
    psi0, psi_mid, psi1 = M[I_PSI0], M[I_PSI_MID], M[I_PSI1]
    sigma_end, sigma_mid, stages = M[I_SIGMA_END], M[I_SIGMA_MID], M[I_STAGES]
    sn_mid, sn_end = M[I_SIGMA_NOISE_MID], M[I_SIGMA_NOISE_END]
    sh, sp, psa, psm, psb = work
    nz = zb.shape[0]
    _weighted3_lanes(zn, False, road0, road_mid, road1, m, a0, a1, a2, width)  # the road rate's quadrature
    _matvec_lanes(zn, PhiT, m, zb, nz, width)  # + Phi zb
    _matvec_lanes(zn, noiseT, m, nk, p, width)  # + the held noise's weights
    if nonlin:
        for b in range(width):
            sh[b] = 0.0
            sp[b] = 0.0
        _dot_lanes(sh, sigma_mid, m, zb, nz, width)  # sigma at the middle, from the start state
        _dot_lanes(sp, sigma_end, m, zb, nz, width)  # sigma at the end
        _dot_lanes(sh, sn_mid, m, nk, p, width)
        _dot_lanes(sp, sn_end, m, nk, p, width)
        c = stages[m]
        for b in range(width):
            psa[b], psm[b], psb[b] = _psi_stages(sig[b], sh[b], sp[b], a0[b], a1[b], a2[b], c, d)
        _weighted3_lanes(zn, True, psi0, psi_mid, psi1, m, psa, psm, psb, width)  # psi's quadrature


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _step_padded(zb, zn, sig, a0, a1, a2, m, d, M):  # pragma: no cover
    """:func:`_step` for one scenario without noise, vectorised across the state instead of the scenarios.

    ``zb``, ``zn`` flat (:data:`_NP`,) in two allocations, the loop's states then zeros;
    ``PhiT_pad`` (·, _NP, _NP) and ``forcing_pad`` (·, 6, _NP: the road's and psi's weights)
    padded with zeros. Constant trip counts let the compiler keep each row's sum in a register
    and compute the rows side by side; each row is :func:`_step`'s sum in its order, and the
    padding adds exact zeros: the same numbers (tests/test_engines.py).
    """
    sigma_end, sigma_mid, stages = M[I_SIGMA_END], M[I_SIGMA_MID], M[I_STAGES]
    PhiT, F = M[I_PHIT_PAD], M[I_FORCING_PAD]
    r0, r1, r2 = a0[0], a1[0], a2[0]
    psa = psm = psb = 0.0  # a linear loop: psi is zero, and so are its weights
    if M[I_NONLIN]:  # nonlinear
        sh = sp = 0.0
        for i in range(sigma_mid.shape[1]):  # as _dot_lanes: each sum in order, zero coefficients skipped
            if sigma_mid[m, i] != 0.0:
                sh += sigma_mid[m, i] * zb[i]  # sigma at the middle, from the start state
            if sigma_end[m, i] != 0.0:
                sp += sigma_end[m, i] * zb[i]  # sigma at the end
        psa, psm, psb = _psi_stages(sig[0], sh, sp, r0, r1, r2, stages[m], d)
    _update_padded(zb, zn, r0, r1, r2, psa, psm, psb, PhiT, F, m)


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _update_padded(zb, zn, r0, r1, r2, psa, psm, psb, PhiT, F, m):  # pragma: no cover
    """:func:`_step_padded`'s state update, its psi values given: ``zn = Phi zb`` + the road's and psi's quadrature."""
    for i in range(_NP):
        v = F[m, 0, i] * r0 + F[m, 1, i] * r1 + F[m, 2, i] * r2  # the road rate's quadrature
        for k in range(_NP):
            v += PhiT[m, k, i] * zb[k]  # + Phi zb
        zn[i] = v + (F[m, 3, i] * psa + F[m, 4, i] * psm + F[m, 5, i] * psb)  # + psi's quadrature


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _accumulate(pk_, sq_, m, M, zb, a, sig, d, nk, p, width, y, ph, live):  # pragma: no cover
    """Running peak |y| and sum of y^2 of the four outputs ``Y z + Yr r + Yp phi + Yn n``.

    ``phi = sigma / (|sigma| + delta)`` once per lane (``ph``), then ``Yp phi``: the same
    terms as :func:`qcar_lib.sim._signals.stored_signals` builds a stored run's outputs from.
    """
    nonlin = M[I_NONLIN]
    Y, Yr, Yp, Yn = M[I_Y], M[I_YR], M[I_YP], M[I_YN]
    nz = zb.shape[0]
    for b in range(width):
        ph[b] = sig[b] / (abs(sig[b]) + d) if nonlin else 0.0
    for o in range(4):
        cr = Yr[m, o]
        cp = Yp[m, o]
        for b in range(width):
            y[b] = cr * a[b] + cp * ph[b]
        _dot_lanes(y, Y[:, o], m, zb, nz, width)
        _dot_lanes(y, Yn[:, o], m, nk, p, width)
        for b in range(width):
            if live[b]:
                v = abs(y[b])
                if v > pk_[o, b]:
                    pk_[o, b] = v
                sq_[o, b] += y[b] * y[b]


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _accumulate_padded(pk_, sq_, m, M, zb, a, sig, d, y4, live):  # pragma: no cover
    """:func:`_accumulate` on :func:`_step_padded`'s layout (``Y_pad``: ``Y`` transposed, padded): the same numbers."""
    nonlin = M[I_NONLIN]
    Yr, Yp, Yq = M[I_YR], M[I_YP], M[I_Y_PAD]
    r = a[0]
    s0 = sig[0]
    ph = s0 / (abs(s0) + d) if nonlin else 0.0
    for o in range(4):
        v = Yr[m, o] * r + Yp[m, o] * ph
        for k in range(_NP):
            v += Yq[m, k, o] * zb[k]
        y4[o] = v
    if live[0]:
        for o in range(4):
            v = abs(y4[o])
            if v > pk_[o, 0]:
                pk_[o, 0] = v
            sq_[o, 0] += y4[o] * y4[o]


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _health_lanes(zn, bound_idx, chk, big, width):  # pragma: no cover
    """Per lane: ``chk`` = sum of ``x * 0`` over the state (NaN only for a non-finite entry) and
    ``big`` = the largest ``|x|`` over the bounded entries ``bound_idx``."""
    nz = zn.shape[0]
    if width == 1:
        c = g = 0.0
        for i in range(nz):
            c += zn[i, 0] * 0.0
        for q in range(bound_idx.shape[0]):  # an index loop: iterating the array itself costs an atomic incref per step
            g = max(g, abs(zn[bound_idx[q], 0]))
        chk[0] = c
        big[0] = g
    else:
        for b in range(width):
            chk[b] = 0.0
            big[b] = 0.0
        for i in range(nz):
            for b in range(width):
                chk[b] += zn[i, b] * 0.0
        for q in range(bound_idx.shape[0]):
            i = bound_idx[q]
            for b in range(width):
                big[b] = max(big[b], abs(zn[i, b]))


@njit(cache=True, inline="always")
def borrowed_arrays(M):  # pragma: no cover
    """The loop's arrays ``M`` (:data:`ARRAYS`) as borrowed views (:func:`_borrow`); ``nonlin`` as it is."""
    return (_borrow(M[I_PHIT]), _borrow(M[I_ROAD0]), _borrow(M[I_ROAD_MID]), _borrow(M[I_ROAD1]),
            _borrow(M[I_PSI0]), _borrow(M[I_PSI_MID]), _borrow(M[I_PSI1]), _borrow(M[I_NOISET]),
            _borrow(M[I_SIGMA_END]), _borrow(M[I_SIGMA_MID]), _borrow(M[I_STAGES]), _borrow(M[I_SIGMA_NOISE_MID]),
            _borrow(M[I_SIGMA_NOISE_END]), _borrow(M[I_SZ]), _borrow(M[I_DELTA]), M[I_NONLIN], _borrow(M[I_Y]),
            _borrow(M[I_YR]), _borrow(M[I_YP]), _borrow(M[I_YN]), _borrow(M[I_PHIT_PAD]), _borrow(M[I_FORCING_PAD]),
            _borrow(M[I_Y_PAD]))


@njit(cache=True, inline="always", fastmath=_FLAGS, error_model="numpy")
def _block(b0, n, width, m, z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound):  # pragma: no cover
    """Advance scenarios ``b0 .. b0 + n - 1`` (a block of ``width >= n`` columns) over one chunk.

    ``m``: the matrices' index (0 when shared); ``M`` the loop's arrays, each with that
    leading axis, named in :data:`ARRAYS`; ``R = (raT, rmT, rbT)`` the road rates, time-major,
    ``raT[j, b]`` (one column when the road is shared); ``noise`` (steps, nb, p)
    or (0, nb, p); ``acc = (peak, ssq, alive, div_step)`` per scenario, updated. ``div_step[b]`` receives the step (within the chunk) at which
    scenario b left the bound; its state at that step is left in ``z[b]``.
    Columns ``n .. width - 1`` are padding (zero state, never live, never written).
    """
    # the loop binds arrays on every step (the inlined helpers' arguments): borrowed views
    # (:func:`_borrow`) of arrays that outlive the loop keep that free of atomic reference counts
    M = borrowed_arrays(M)
    raT = _borrow(R[0])
    rmT = _borrow(R[1])
    rbT = _borrow(R[2])
    bound_idx = _borrow(bound_idx)
    peak, ssq, alive, div_step = acc
    noiseT, Sz, delta = M[I_NOISET], M[I_SZ], M[I_DELTA]
    nz = z.shape[1]
    nsteps = raT.shape[0]
    has_noise = noise.shape[0] > 0
    p = noiseT.shape[1] if has_noise else 0  # no noise: its terms are zero, their loops skipped
    one_road = raT.shape[1] == 1
    d = delta[m]
    # the block's scratch, kept alive to the end of this function; the loop works on borrowed views
    pn = max(noiseT.shape[1], 1)
    padded = takes_padded_step(M, width, p)
    ns = _NP if padded else nz  # entries of each state: zero padding after the loop's nz
    start = np.zeros(ns * width)  # the state at a step's start and end: two allocations, told apart
    end = np.zeros(ns * width)
    zb_pad = _borrow(start[0:ns])  # flat (one scenario: the padded step's layout)
    zn_pad = _borrow(end[0:ns])
    zb = _borrow(start[0:nz * width].reshape((nz, width)))  # (nz, width): the loop's states
    zn = _borrow(end[0:nz * width].reshape((nz, width)))
    scratch = np.zeros((pn + 21, width))
    outs = np.zeros(4)  # one scenario's four outputs (a separate allocation: computed side by side)
    scratch_live = np.zeros(width, dtype=np.bool_)
    nk = _borrow(scratch[0:pn])  # the held noise, (p, width)
    r = pn
    a0 = _borrow(scratch[r])  # road rate at the step's start, middle and end
    a1 = _borrow(scratch[r + 1])
    a2 = _borrow(scratch[r + 2])
    sig = _borrow(scratch[r + 3])  # sigma = Sz z at the step's start
    sh = _borrow(scratch[r + 4])
    sp = _borrow(scratch[r + 5])
    psa = _borrow(scratch[r + 6])
    psm = _borrow(scratch[r + 7])
    psb = _borrow(scratch[r + 8])
    work = (sh, sp, psa, psm, psb)
    y = _borrow(scratch[r + 9])
    chk = _borrow(scratch[r + 10])
    big = _borrow(scratch[r + 11])
    pk_ = _borrow(scratch[r + 12:r + 16])  # running peak |y| and sum of y^2 of the four outputs
    sq_ = _borrow(scratch[r + 16:r + 20])
    ph = _borrow(scratch[r + 20])  # phi(sigma) per lane
    y4 = _borrow(outs)
    live = _borrow(scratch_live)
    for b in range(n):
        live[b] = alive[b0 + b]
        for o in range(4):
            pk_[o, b] = peak[b0 + b, o]
            sq_[o, b] = ssq[b0 + b, o]
        for i in range(nz):
            zb[i, b] = z[b0 + b, i]
    _dot_lanes(sig, Sz, m, zb, nz, width)
    for j in range(nsteps):
        if one_road:
            for b in range(width):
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
        if first and j == 0 and not store:
            if padded:
                _accumulate_padded(pk_, sq_, m, M, zb_pad, a0, sig, d, y4, live)
            else:
                _accumulate(pk_, sq_, m, M, zb, a0, sig, d, nk, p, width, y, ph, live)
        if padded:
            _step_padded(zb_pad, zn_pad, sig, a0, a1, a2, m, d, M)
        else:
            _step(zb, zn, sig, a0, a1, a2, nk, width, m, p, d, M, work)
        # divergence: a non-finite state (x * 0 is NaN only for inf and NaN) or a displacement
        # (or its estimate) beyond the bound
        _health_lanes(zn, bound_idx, chk, big, width)
        for b in range(n):
            if live[b] and (chk[b] != chk[b] or big[b] > bound):
                live[b] = False
                div_step[b0 + b] = j
                for i in range(nz):
                    z[b0 + b, i] = zn[i, b]
        for i in range(nz):
            for b in range(width):
                zb[i, b] = zn[i, b]
        for b in range(width):
            sig[b] = 0.0
        _dot_lanes(sig, Sz, m, zb, nz, width)
        if store:
            for b in range(n):
                if live[b]:
                    for i in range(nz):
                        Z[b0 + b, zoff + j + 1, i] = zb[i, b]
        elif padded:
            _accumulate_padded(pk_, sq_, m, M, zb_pad, a2, sig, d, y4, live)
        else:
            _accumulate(pk_, sq_, m, M, zb, a2, sig, d, nk, p, width, y, ph, live)
    for b in range(n):
        if live[b]:
            for i in range(nz):
                z[b0 + b, i] = zb[i, b]
        alive[b0 + b] = live[b]
        for o in range(4):
            peak[b0 + b, o] = pk_[o, b]
            ssq[b0 + b, o] = sq_[o, b]
    # the last uses of the scratch: it is freed only after this line, after every borrowed view
    scratch[0, 0] += 0.0
    start[0] += 0.0
    end[0] += 0.0
    outs[0] += 0.0
    scratch_live[0] |= False


@njit(cache=True, parallel=True, fastmath=_FLAGS, error_model="numpy")
def run_blocks(z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound):  # pragma: no cover
    """One shared loop (matrices' leading axis of length 1), blocks of :data:`_BS` scenarios in threads.

    Arguments as :func:`_block`'s.
    """
    nb = z.shape[0]
    for blk in prange((nb + _BS - 1) // _BS):
        b0 = blk * _BS
        n = min(_BS, nb - b0)
        # compiled: the constant width _BS (no remainder loops); interpreted: no padding lanes to walk
        _block(b0, n, n if _INTERPRETED else _BS, 0, z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound)


@njit(cache=True, fastmath=_FLAGS, error_model="numpy")
def run_blocks_serial(z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound):  # pragma: no cover
    """:func:`run_blocks` on the calling thread (no threads for small work)."""
    nb = z.shape[0]
    for blk in range((nb + _BS - 1) // _BS):
        b0 = blk * _BS
        n = min(_BS, nb - b0)
        # compiled: the constant width _BS (no remainder loops); interpreted: no padding lanes to walk
        _block(b0, n, n if _INTERPRETED else _BS, 0, z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound)


@njit(cache=True, parallel=True, fastmath=_FLAGS, error_model="numpy")
def run_loops(z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound):  # pragma: no cover
    """Scenario ``b`` with its own matrices (index ``b``, or 0 for a shared one), one per thread iteration."""
    nb = z.shape[0]
    shared = M[I_PHIT].shape[0] == 1
    for b in prange(nb):
        m = np.int64(0) if shared else np.int64(b)
        _block(np.int64(b), 1, 1, m, z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound)


@njit(cache=True, fastmath=_FLAGS, error_model="numpy")
def run_one(b, m, z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound):  # pragma: no cover
    """Scenario ``b`` with matrices ``m`` on the calling thread (single runs): a block of width 1.

    The entry points :func:`run_blocks`, :func:`run_blocks_serial` and :func:`run_loops` take the
    same arguments without ``b`` and ``m``.

    Parameters
    ----------
    b, m : int64
        The scenario (row of ``z``) and its matrices' index (leading axis of each array of ``M``).
    z : ndarray (nb, nz)
        Each scenario's loop state at the chunk's start; left at its end (or where it diverged).
    M : tuple
        The loop's arrays in the order of :data:`ARRAYS` (indices ``I_PHIT`` ... ``I_Y_PAD``).
    R : tuple of three ndarray (steps, nb or 1)
        The road rate w' (m/s) at each step's start, middle and end, time-major.
    noise : ndarray (steps, nb, p) or (0, nb, p)
        The held measurement noise per step (SI units of each sensor).
    first, store : bool
        The chunk starts the run (its first sample is accumulated); store the states in ``Z``.
    Z : ndarray (nb, n_t, nz)
        Stored states (written from ``zoff + 1`` when ``store``).
    zoff : int
        The chunk's first step in ``Z``.
    acc : tuple (peak (nb, 4), ssq (nb, 4), alive (nb,), div_step (nb,))
        Running peak |y| and sum of y^2 of the four outputs, liveness, the step of divergence; updated.
    bound_idx : ndarray of int64
        State entries checked against ``bound``.
    bound : float
        Divergence bound on those entries (m).

    Returns
    -------
    None
        Writes ``z``, ``Z`` and ``acc`` in place.
    """
    _block(b, 1, 1, m, z, M, R, noise, first, store, Z, zoff, acc, bound_idx, bound)


_INTERPRETED_MODULE = None


def interpreted():
    """This module's source as a second module object run by Python without the compiler.

    Returns
    -------
    module
        Built once; its entry points take the same arguments as the compiled ones.
    """
    global _INTERPRETED_MODULE
    if _INTERPRETED_MODULE is None:
        spec = importlib.util.spec_from_file_location(__name__ + "_interpreted", __file__)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        _INTERPRETED_MODULE = mod
    return _INTERPRETED_MODULE
