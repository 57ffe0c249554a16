"""What a simulation returns: :class:`SimResult`, built from the loop states on the grid.

Stored runs: every signal (sliding variable, true and estimated criteria,
force, disturbance estimate) is a row of one matrix applied to the stored loop
states. Metrics-only runs: the kernels' running peaks and sums of squares,
turned into peak and trapezoidal RMS (:func:`qcar_lib.sim.metrics.rms_from_sums`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._memo import LRU
from .controllers import saturation
from .integrator import kernel_array as _c
from ..model.quarter_car import CRITERIA

__all__ = ["SimResult", "split", "OUTPUTS"]


#: signals the simulator reports besides the states.
OUTPUTS = CRITERIA + ("control_force",)


@dataclass
class SimResult:
    """Output of :func:`~qcar_lib.sim.simulate.simulate` / :func:`~qcar_lib.sim.simulate.simulate_batch`.

    Arrays carry a leading batch axis ``(n_batch, ...)`` from ``simulate_batch``
    and none from ``simulate``. Time axis: ``t`` (n_t,), s. A ``metrics_only`` run
    has only ``t``, ``metrics`` and the flags (the signals are None).

    Attributes
    ----------
    t : ndarray (n_t,)
        Time grid, s.
    z : ndarray (..., n_t, nz)
        The loop state ``[x, x_hat, s]`` (:mod:`qcar_lib.sim.loop`); ``x`` (..., n_t, 5) is
        the plant state in the order of :mod:`qcar_lib.model.quarter_car`, ``x_hat`` the estimate
        (None without an observer), ``s`` the controller's states.
    w : ndarray (..., n_t)
        Road height ``road.height(t)``, m, absolute. The state's road entry
        ``x[..., 4]`` starts at 0 (the static equilibrium on the road's starting
        level), so ``x[..., 4] = w - w(0)``: the two differ on a road that does not
        start at 0 (an ISO 8608 road, a measured profile).
    w_dot : ndarray (..., n_t)
        Road rate, m/s.
    u : ndarray (..., n_t)
        Actuator force, N (sign: :mod:`qcar_lib.model.quarter_car`).
    sigma : ndarray (..., n_t)
        Sliding variable (3.4) (PISMC; zeros for the other controllers).
    f_hat : ndarray (..., n_t)
        What the controller takes for the disturbance of (3.17)
        (:func:`qcar_lib.sim.loop.disturbance_terms`): m/s for the rate readings, m
        for ``road_height``.
    criteria, criteria_hat : dict
        Criterion name -> (..., n_t), SI: from the plant, and estimated from ``x_hat``.
    metrics : dict
        Output name (:data:`OUTPUTS`) -> ``{'peak': ..., 'rms': ...}`` over the run
        (RMS trapezoidal in time, :func:`qcar_lib.sim.metrics.rms`).
    truncated : bool
        True when ``on_divergence='truncate'`` cut a diverged run (NaN afterwards).
    t_diverged : float or None
        Time of the first divergence, s.
    dt, dt_requested : float
        The step used and the step asked for, s; they differ when the requested
        step did not resolve the boundary layer (:class:`~qcar_lib.sim.simulate.StepRefined`).
    """

    t: np.ndarray
    z: np.ndarray | None
    x: np.ndarray | None
    x_hat: np.ndarray | None
    s: np.ndarray | None
    w: np.ndarray | None
    w_dot: np.ndarray | None
    u: np.ndarray | None
    sigma: np.ndarray | None
    f_hat: np.ndarray | None
    criteria: dict | None
    criteria_hat: dict | None
    metrics: dict
    truncated: bool = False
    t_diverged: float | None = None
    dt: float | None = None
    dt_requested: float | None = None


def metrics_result(t, peak, ssq, truncated, t_div, y_first, y_last) -> SimResult:
    from .metrics import rms_from_sums

    n_t = t.size
    metrics = {name: {"peak": peak[:, i], "rms": rms_from_sums(ssq[:, i], y_first[:, i], y_last[:, i], n_t)}
               for i, name in enumerate(OUTPUTS)}
    return SimResult(t=t, z=None, x=None, x_hat=None, s=None, w=None, w_dot=None, u=None, sigma=None,
                     f_hat=None, criteria=None, criteria_hat=None, metrics=metrics, truncated=truncated,
                     t_diverged=t_div)


def stored_result(loops, shared, roads, rate_of, t, Z, Ns, truncated, t_div) -> SimResult:
    nb, n_t = Z.shape[:2]
    w = np.broadcast_to(rate_of(t, height=True), (nb, n_t))
    r = np.broadcast_to(rate_of(t), (nb, n_t))  # the rate at the grid points themselves
    return _assemble(loops, shared, t, Z, r, w, Ns, truncated, t_div)


#: the signal rows of the loops simulated last (:func:`_signal_rows`), keyed on their bytes
_SIGNAL_ROWS = LRU(32)
#: the Loop fields a stored run's signals are built from (:func:`_signal_rows`)
_SIGNAL_FIELDS = ("Sz", "Yz", "Yhat_z", "Fz", "Yn", "Yhat_n", "Fn", "Yr", "Yhat_r", "Fr", "Yphi", "Yhat_phi", "Fphi",
                  "delta")


def _signal_rows(loops):
    """``(W, Wn, cr, cp, delta)`` of a stored run's signals for ``loops`` (one, or a batch of one structure).

    Signals: sigma, the 4 outputs, the 3 estimated criteria (observed loops), f_hat.
    ``W`` (nl, ns, nz) and ``Wn`` (nl, ns, p) their rows on the loop state and the noise,
    ``cr``/``cp`` (nl, ns) their road-rate and switching columns, ``delta`` (nl,). Built once
    per set of loops, from an LRU cache keyed on the bytes of every field it reads (a loop whose
    arrays were changed in place misses it); the cached arrays are read-only.
    """
    lp0 = loops[0]
    no = lp0.n_obs
    nz = lp0.nz
    p = lp0.Nn.shape[1]
    key = (nz, p, no) + tuple(np.asarray(getattr(lp, k), dtype=float).tobytes() for lp in loops for k in _SIGNAL_FIELDS)
    hit = _SIGNAL_ROWS.get(key)
    if hit is not None:
        return hit
    z_rows = ("Sz", "Yz") + (("Yhat_z",) if no else ()) + ("Fz",)
    n_rows = (("Yn", 4),) + ((("Yhat_n", 3),) if no else ()) + (("Fn", 1),)

    def mats(lp):
        W = np.vstack([np.reshape(getattr(lp, k), (-1, nz)) for k in z_rows])
        Wn = np.vstack([np.zeros((1, p))] + [np.reshape(getattr(lp, k), (n, p)) for k, n in n_rows])
        zero = np.zeros(3) if no else np.zeros(0)
        cr = np.concatenate([[0.0], lp.Yr, lp.Yhat_r if no else zero, [lp.Fr]])
        cp = np.concatenate([[0.0], lp.Yphi, lp.Yhat_phi if no else zero, [lp.Fphi]])  # f_hat's phi share (Loop.Fphi)
        return W, Wn, cr, cp

    per = [mats(lp) for lp in loops]
    rows = tuple(_c(np.stack([q[i] for q in per])) for i in range(4)) + (_c(np.array([lp.delta for lp in loops])),)
    for a in rows:
        a.setflags(write=False)
    return _SIGNAL_ROWS.put(key, rows)


def _assemble(loops, shared, t, Z, r, w, Ns, truncated, t_div):
    """Signals of a stored run from the loop state, road rate and noise on the grid.

    Every linear signal (sliding variable, true and estimated outputs, disturbance
    estimate) is one row of a single matrix applied to the stored states in one
    product, then the road-rate and switching terms are added.
    """
    from ._signals import stored_signals

    lp0 = loops[0]
    no = lp0.n_obs
    W, Wn, cr, cp, delta = _signal_rows(loops[:1] if shared else loops)
    nb, n_t = Z.shape[:2]
    r = np.broadcast_to(np.asarray(r, dtype=float), (nb, n_t))
    stats = np.empty((nb, 2, 4))  # the criteria's and the force's peak |y| and sum of y^2
    G = stored_signals(_c(Z), _c(Ns), W, Wn, _c(r[:1] if r.strides[0] == 0 else r),
                       cr, cp, delta, bool(lp0.nonlinear), np.empty((nb, W.shape[1], n_t)), stats)
    o = np.cumsum([0, 1, 4, 3 if no else 0, 1])
    sigma = G[:, 0]
    Y = G[:, o[1]:o[2]]  # (nb, 4, n_t)
    Yh = G[:, o[2]:o[3]]
    f_hat = G[:, o[3]]
    crit = {name: Y[:, i] for i, name in enumerate(CRITERIA)}
    crit_hat = {name: Yh[:, i] for i, name in enumerate(CRITERIA)} if no else None
    u = Y[:, 3]
    from .metrics import rms as _rms, rms_from_sums  # trapezoidal time average over the run

    if truncated:  # NaN after the divergence: the finite leading part of each run
        peak = np.nanmax(np.abs(Y), axis=-1)
        rms = _rms(Y)
    else:  # every sample finite: the sums the kernel kept while writing the signals
        peak = stats[:, 0]
        rms = rms_from_sums(stats[:, 1], Y[..., 0], Y[..., -1], n_t)
    metrics = {name: {"peak": peak[:, i], "rms": rms[:, i]} for i, name in enumerate(OUTPUTS)}
    return SimResult(t=t, z=Z, x=Z[..., :5], x_hat=Z[..., 5:10] if no else None,
                     s=Z[..., 5 + no:], w=np.asarray(w), w_dot=np.asarray(r), u=u,
                     sigma=sigma if lp0.nonlinear else np.zeros_like(sigma), f_hat=f_hat,
                     criteria=crit, criteria_hat=crit_hat, metrics=metrics,
                     truncated=truncated, t_diverged=t_div)


def split(res: SimResult) -> list[SimResult]:
    """The items of a stored batch result as single-run results (no batch axis).

    Parameters
    ----------
    res : SimResult
        A batch result of :func:`qcar_lib.sim.simulate.simulate_batch` with trajectories (not ``metrics_only``).

    Returns
    -------
    list of SimResult
        One result per batch item, without the batch axis.

    Raises
    ------
    ValueError
        For a ``metrics_only`` result.
    """
    if res.z is None:
        raise ValueError("split needs stored trajectories; got a metrics_only result")
    return [squeeze(res, i) for i in range(res.z.shape[0])]


def squeeze(res: SimResult, i: int = 0) -> SimResult:
    def sq(a):
        if a is None:
            return None
        if isinstance(a, dict):
            return {k: sq(v) for k, v in a.items()}
        return a[i]

    return SimResult(t=res.t, z=sq(res.z), x=sq(res.x), x_hat=sq(res.x_hat), s=sq(res.s),
                     w=sq(res.w), w_dot=sq(res.w_dot), u=sq(res.u), sigma=sq(res.sigma),
                     f_hat=sq(res.f_hat), criteria=sq(res.criteria),
                     criteria_hat=sq(res.criteria_hat),
                     metrics={k: {m: float(v[i]) for m, v in d.items()} for k, d in res.metrics.items()},
                     truncated=res.truncated, t_diverged=res.t_diverged, dt=res.dt, dt_requested=res.dt_requested)


def outputs_at(P, z, r, nk, dl, nonlinear):
    """Outputs ``[xb'', xb - xw, xw - w, u]`` (nb, 4) of loop states ``z`` (nb, nz) at road rate ``r`` (nb,)."""
    def mv(W, zk):
        return zk @ W.T if W.ndim == 2 else np.einsum("bij,bj->bi", W, zk)

    sig = z @ P["Sz"] if P["Sz"].ndim == 1 else np.einsum("bi,bi->b", z, P["Sz"])
    phi = saturation(sig, dl) if nonlinear else np.zeros_like(sig)
    y = mv(P["Yz"], z) + r[:, None] * P["Yr"] + phi[:, None] * P["Yphi"]
    return y + mv(P["Yn"], nk) if nk.shape[-1] else y
