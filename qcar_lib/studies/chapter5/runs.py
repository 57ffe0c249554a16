"""Chapter 5's runs: the scenarios, the measured values the claims need, C9's switching runs, PISMC's force.

The machinery below :mod:`qcar_lib.studies.chapter5.study` (the 04_simulations notebook's study): every run of
Chapter 5 with the observer in the loop (:func:`run_scenarios`), the claim inputs drawn from them
(:func:`claim_inputs`), the fixed-step runs that decide C9 (:func:`simulate_switching`,
:func:`chattering_inputs`) and PISMC's force (3.17) split into its terms (:func:`force_decomposition`).

* C4 and C8 start PISMC off the sliding surface (``sigma(0) = SIGMA0_FACTOR * delta``, through
  an initial body velocity with the integral at ``s(0) = 0`` of (3.4): :func:`off_surface_z0`)
  so that reaching is exercised, not only staying;
* C9 compares the boundary layer with the sign function (``delta -> 0``) on one
  fixed step with the switching function held over each step, at the thesis's rho and at :data:`RHO_C9`.
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.linalg as sla

from .. import claims as claims_mod
from ...sim.metrics import high_frequency_fraction, pct_change, peak, rms, road_estimate_error, total_variation
from ...model.quarter_car import CRITERIA
from ...sim.controllers import PISMC, saturation
from ...sim.sliding_mode import reaching_condition
from ...sim.loop import build_loop
from ...sim.simulate import resolving_step, simulate, simulate_batch, split
from ...sim.design import CONTROLLERS, run_roads

__all__ = ["RHO_CASES", "RHO_C9", "SIGMA0_FACTOR", "C9_DT", "pismc_like", "observed_loop", "off_surface_z0",
           "run_scenarios", "rho_runs", "metrics_table", "ideal_reaching_time", "after_bump", "measured_criteria", "claim_inputs", "simulate_switching",
           "switching_runs", "switching_rates", "chattering_from_runs", "layer_step_bound", "C9_STEPS", "C9_STEPS_QUICK", "c9_step_sweep",
           "chattering_inputs", "force_decomposition", "decomposition_summary"]

RHO_CASES = {"rho_positive": 100000.0, "rho_negative": -100000.0}  # Section 5.1.3, Cases 1 and 2
#: C4/C8 start off the surface at sigma(0) = SIGMA0_FACTOR * delta (a choice: an order of magnitude outside)
SIGMA0_FACTOR = 10.0
#: C9 is decided at the thesis's own Case 1 sliding gain (Section 5.1.3), where switching is 1e4 N strong
RHO_C9 = 100000.0
#: fixed step (s) of the C9 runs (switching function held over each step, as a sampled controller)
C9_DT = 1e-4


def pismc_like(design, rho=None, delta=None):
    """A PISMC of ``design`` with another sliding gain and/or boundary layer.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (A, B, K_pismc, C, D).
    rho : float, optional
        Sliding gain of (3.17); the design's by default.
    delta : float, optional
        Boundary layer of (3.17) (unit of sigma, > 0); the design's by default.

    Returns
    -------
    PISMC
        The controller.
    """
    p = design.pismc
    return PISMC(design.A, design.B, design.K_pismc, C=p.C, rho=p.rho if rho is None else rho,
                 delta=p.delta if delta is None else delta, D=design.D)


def observed_loop(design, ctrl, label):
    """The loop of ``ctrl`` on ``design``'s plant, observer and disturbance reading.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    ctrl : Passive, LQR or PISMC
        The controller.
    label : str
        The loop's name (legends, messages).

    Returns
    -------
    Loop
        From :func:`qcar_lib.sim.loop.build_loop`.
    """
    return build_loop(ctrl, design.params, design.observer, design.interp.disturbance_estimate,
                      B_plant=design.B, label=label)


def off_surface_z0(loop, sigma0: float) -> np.ndarray:
    """Loop state off the sliding surface through the plant's own state: ``sigma(0) = sigma0``, ``s(0) = 0``.

    The car starts on the level road with a body velocity ``xb'(0) = v`` (m/s; the plant's
    first state), the observer starting from the same state (``x_hat(0) = x(0)``: no estimation
    error at t = 0) and the PI integral at ``s(0) = 0`` as (3.4) defines it, so that
    ``sigma(0) = C x_hat(0) = C_1 v``; ``v = sigma0 / (Sz . e)`` with ``e`` the body-velocity
    direction of the plant and the estimate. (An integral offset ``s(0) = -sigma0`` would start
    off the surface too, but contradicts the ``s(0) = 0`` of (3.4).)

    Parameters
    ----------
    loop : Loop
        A PISMC loop (:func:`observed_loop`), observed or not.
    sigma0 : float
        The sliding variable at t = 0 (unit of sigma).

    Returns
    -------
    ndarray (loop.nz,)
        The initial loop state; ``z0[0]`` (and ``z0[5]`` with an observer) is ``v``, m/s.
    """
    e = np.zeros(loop.nz)
    e[0] = 1.0
    if loop.n_obs:
        e[5] = 1.0
    gain = float(loop.Sz @ e)
    if gain == 0.0:
        raise ValueError(f"loop {loop.label!r}: the body velocity does not enter sigma (Sz . e = 0); "
                         "cannot start off the surface through it")
    return e * (float(sigma0) / gain)


def run_scenarios(design, roads: dict, rho_cases=RHO_CASES, include_rho: bool = True, reuse: dict | None = None) -> dict:
    """Every Chapter 5 run, observer in the loop: scenario -> controller -> SimResult.

    Scenarios ``fig5_1``, ``RP1``, ``RP2`` with passive, LQR and PISMC;
    ``fig5_1_off_surface`` (PISMC from ``sigma(0) = SIGMA0_FACTOR * delta``, C4's reaching
    test); with ``include_rho`` PISMC with the sliding gains of Section 5.1.3 on the
    Fig 5.1 road from rest (``rho_positive``/``rho_negative``, figs 5.21-5.26) and from
    off the surface (``*_off_surface``, C8), in one batched run at a step refined to
    resolve their boundary layer (a diverging case is returned truncated).
    ``reuse``: a previous result of this function whose passive and LQR runs are
    valid for ``design`` (same LQR gain, observer and roads); only PISMC is rerun.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    roads : dict
        ``fig5_1``, ``RP1``, ``RP2`` -> RoadProfile (:func:`qcar_lib.sim.design.thesis_roads`).
    rho_cases : dict of str to float
        Case name -> sliding gain (default :data:`RHO_CASES`, Section 5.1.3).
    include_rho : bool
        Run the rho cases.
    reuse : dict, optional
        A previous result whose passive and LQR runs are reused.

    Returns
    -------
    dict
        Scenario -> controller -> SimResult (one run each, SI; see :class:`qcar_lib.sim.sim_result.SimResult`).
    """
    scen = ("fig5_1", "RP1", "RP2")
    sims = {sc: {} for sc in scen}
    for c in CONTROLLERS:  # one batched run per controller over the three roads
        if reuse is not None and c != "pismc":
            for sc in scen:
                sims[sc][c] = reuse[sc][c]
            continue
        for sc, res in zip(scen, run_roads(design, c, [roads[sc] for sc in scen])):
            sims[sc][c] = res
    delta = design.pismc.delta
    lp = observed_loop(design, design.pismc, "pismc")
    sims["fig5_1_off_surface"] = {"pismc": simulate(lp, roads["fig5_1"], t_end=design.interp.t_end,
                                                    dt=resolving_step(lp, design.interp.dt),
                                                    z0=off_surface_z0(lp, SIGMA0_FACTOR * delta),
                                                    on_divergence="truncate")}
    if include_rho:
        sims.update(rho_runs(design, roads["fig5_1"], rho_cases))
    return sims


def rho_runs(design, road, rho_cases=RHO_CASES, starts=("rest", "off_surface")) -> dict:
    """PISMC at each sliding gain of ``rho_cases``, from rest and from off the surface, in one batched run.

    The step is refined to resolve the boundary layer of every case; a diverging case is returned
    truncated (:func:`run_scenarios`' rho cases).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    road : RoadProfile
        The Fig 5.1 road.
    rho_cases : dict of str to float
        Case name -> sliding gain (default :data:`RHO_CASES`, Section 5.1.3).
    starts : sequence of {'rest', 'off_surface'}
        Which starts to run (both by default; C8 reads the runs off the surface alone). Each run's
        trajectory is the same as in the batch of both: the lanes are independent, the step is the same
        (the two starts share their loops) and so is the divergence bound (a start at rest adds no
        displacement); only the batch-wide ``truncated``/``t_diverged`` may differ when a run at rest
        diverges, which C8's check (:func:`_rho_check`) reads only for a member that diverged itself.

    Returns
    -------
    dict
        ``<case>`` and ``<case>_off_surface`` -> ``{'pismc': SimResult}`` (the starts run).
    """
    delta = design.pismc.delta
    names = list(rho_cases)
    loops, z0 = [], []
    for start in starts:
        for name in names:
            lp = observed_loop(design, pismc_like(design, rho=rho_cases[name]), f"PISMC rho={rho_cases[name]:g}")
            loops.append(lp)
            z0.append(np.zeros(lp.nz) if start == "rest" else off_surface_z0(lp, SIGMA0_FACTOR * delta))
    dt = min(resolving_step(lp, design.interp.dt) for lp in loops)
    res = split(simulate_batch(loops, road, t_end=design.interp.t_end, dt=dt, z0=np.array(z0),
                               on_divergence="truncate"))
    return {name if start == "rest" else f"{name}_off_surface": {"pismc": res[i]}
            for i, (start, name) in enumerate(itertools.product(starts, names))}


def metrics_table(sims: dict) -> tuple[dict, list[dict]]:
    """Metrics (scenario -> controller -> criterion -> {peak, rms}) and flat table rows with % changes.

    Parameters
    ----------
    sims : dict
        :func:`run_scenarios`: scenario -> controller -> SimResult.

    Returns
    -------
    metrics : dict
        Scenario -> controller -> output -> ``{'peak', 'rms'}`` (SI: m/s^2, m, m, N).
    rows : list of dict
        One row per scenario and controller: each peak and RMS, and its change against passive and
        against LQR, %.
    """
    metrics = {sc: {c: {k: dict(v) for k, v in r.metrics.items()} for c, r in d.items()}
               for sc, d in sims.items()}
    rows = []
    for sc, d in metrics.items():
        base_p = metrics.get(sc, {}).get("passive") or metrics["fig5_1"]["passive"]
        base_l = metrics.get(sc, {}).get("lqr") or metrics["fig5_1"]["lqr"]
        for c, m in d.items():
            row = {"scenario": sc, "controller": c}
            for k in CRITERIA + ("control_force",):
                for stat in ("peak", "rms"):
                    row[f"{stat} {k}"] = m[k][stat]
                    if k != "control_force":
                        row[f"{stat} {k} vs passive %"] = float(pct_change(m[k][stat], base_p[k][stat]))
                        row[f"{stat} {k} vs LQR %"] = float(pct_change(m[k][stat], base_l[k][stat]))
            rows.append(row)
    return metrics, rows


def measured_criteria(observer) -> list[str]:
    """The criteria the sensors measure directly: rows of ``[C_crit, D_crit]`` in the span of ``[Cy, Dy]``.

    Parameters
    ----------
    observer : Observer
        From :func:`qcar_lib.sim.observer.design_observer` (``Cy``, ``Dy``).

    Returns
    -------
    list of str
        The names (of :data:`qcar_lib.model.quarter_car.CRITERIA`) the sensors measure.
    """
    A = observer.A
    rows = {"body_acceleration": np.r_[A[0], observer.B[0, 0]],
            "suspension_travel": np.r_[0, 0, 1.0, -1.0, 0, 0],
            "wheel_deflection": np.r_[0, 0, 0, 1.0, -1.0, 0]}
    S = np.hstack([observer.Cy, observer.Dy])
    out = []
    for name, r in rows.items():
        coef, *_ = np.linalg.lstsq(S.T, r, rcond=None)
        if np.linalg.norm(S.T @ coef - r) <= 1e-9 * np.linalg.norm(r):
            out.append(name)
    return out


def _last_edge(road) -> float:
    return float(max(getattr(road, "edges", ()) or (0.0,)))


def _rho_check(r, delta) -> dict:
    ok = np.isfinite(r.sigma)
    rc = reaching_condition(r.sigma[ok], np.gradient(r.sigma[ok], r.t[ok]), delta) if ok.sum() > 2 else \
        {"violations": 0, "outside": 0, "max_abs_sigma": float("nan")}
    # a batched run is marked truncated when any member diverges; this member diverged only if its own
    # samples turned non-finite (the simulator sets a diverged member's state to NaN from then on)
    diverged = bool(r.truncated) and not bool(ok.all())
    return {"violations": rc["violations"], "outside": rc["outside"], "diverged": diverged,
            "t_diverged": r.t_diverged if diverged else None, "max_abs_sigma": rc["max_abs_sigma"]}


def ideal_reaching_time(sigma0: float, delta: float, rho: float) -> float | None:
    """Reaching time (s) of the switching term alone: ``sigma' = -rho phi(sigma)``, ``phi = sigma/(|sigma|+delta)``.

    This is Theorem 2's ``sigma sigma' = -rho sigma^2/(|sigma| + delta)`` (the law 3.17 with
    ``f = f_hat``, so that the equivalent control cancels everything else). Separating
    variables, ``dt = -(|sigma| + delta) d|sigma| / (rho |sigma|)``, and integrating from
    ``|sigma0|`` down to ``delta``::

        t_reach = ((|sigma0| - delta) + delta ln(|sigma0| / delta)) / rho

    Parameters
    ----------
    sigma0 : float
        sigma at t = 0 (unit of sigma).
    delta : float
        Boundary-layer thickness (unit of sigma), > 0.
    rho : float
        Sliding gain (per s, in sigma's unit).

    Returns
    -------
    float or None
        The time, s; 0 when the start is inside the layer; None for ``rho <= 0`` (the law never reaches).

    Examples
    --------
    >>> round(ideal_reaching_time(150.0, 15.0, 3.0), 2)      # the thesis's rho from sigma0 = 10 delta
    56.51
    >>> round(ideal_reaching_time(150.0, 15.0, 1e5) * 1e3, 3)  # ms, at Section 5.1.3's rho
    1.695
    """
    s0, d = abs(float(sigma0)), float(delta)
    if rho <= 0:
        return None
    if s0 <= d:
        return 0.0
    return float(((s0 - d) + d * np.log(s0 / d)) / float(rho))


def after_bump(r, delta: float, t_bump_end: float) -> dict:
    """Does sigma return to the boundary layer after the road's last edge and stay there to the end?

    Returns ``{'t_bump_end' (s), 'returns' (bool), 't_return' (s from which |sigma| <= delta
    to the end, or None), 'max_abs_after' (largest |sigma| after the bump)}``.

    Parameters
    ----------
    r : SimResult
        A PISMC run (one run).
    delta : float
        The boundary layer (unit of sigma).
    t_bump_end : float
        End of the road's last bump, s.

    Returns
    -------
    dict
        ``t_bump_end`` (s), ``returns`` (bool), ``t_return`` (s, or None) and ``max_abs_after``.
    """
    ok = np.isfinite(r.sigma)
    after = (r.t >= t_bump_end) & ok
    if not after.any():
        return {"t_bump_end": float(t_bump_end), "returns": False, "t_return": None, "max_abs_after": float("nan")}
    sig, t = np.abs(r.sigma[after]), r.t[after]
    out_idx = np.flatnonzero(sig > delta)
    if bool(r.truncated) or (out_idx.size and out_idx[-1] == sig.size - 1):
        t_ret = None
    else:
        t_ret = float(t[out_idx[-1] + 1]) if out_idx.size else float(t[0])
    return {"t_bump_end": float(t_bump_end), "returns": t_ret is not None, "t_return": t_ret,
            "max_abs_after": float(np.max(sig))}


def claim_inputs(design, sims: dict, bump_height: float, roads: dict | None = None, chattering: dict | None = None,
                 measured: list | None = None) -> dict:
    """The measured values the claims ledger needs, from the runs (:func:`run_scenarios`).

    A run that is absent from ``sims`` leaves its key out (or marks it ``not_run``),
    so that its claims are judged ``not testable``. ``roads`` gives the horizon check
    (the end of each road's last bump against ``t_end``); ``chattering`` the C9 runs
    (:func:`chattering_inputs`).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    sims : dict
        :func:`run_scenarios`.
    bump_height : float
        Height of the RP1 bump, m.
    roads : dict, optional
        Scenario -> RoadProfile, for the horizon check.
    chattering : dict, optional
        :func:`chattering_inputs`, for C9.
    measured : list of str, optional
        :func:`measured_criteria` of ``design.observer``, when the caller has it (the multiverse's
        engine remembers it per design); computed here otherwise.

    Returns
    -------
    dict
        ``metrics`` (:func:`metrics_table`'s), ``horizon``, ``sigma``, ``reaching``, ``estimates`` and the
        other measured values of :func:`qcar_lib.studies.claims.judge_all` (SI; absent runs leave their keys out).
    """
    out = {"bump_height": float(bump_height)}
    metrics = {sc: {c: {k: dict(v) for k, v in r.metrics.items()} for c, r in sims[sc].items()}
               for sc in ("fig5_1", "RP1", "RP2") if sc in sims}
    out["metrics"] = metrics
    if roads is not None:
        out["horizon"] = {"t_end": float(design.interp.t_end),
                          "last_edge": {sc: _last_edge(roads[sc]) for sc in ("fig5_1", "RP1", "RP2")}}
    delta = float(design.pismc.delta)
    if "pismc" in sims.get("fig5_1", {}):
        sig = sims["fig5_1"]["pismc"].sigma
        out["sigma"] = {"max_abs": float(np.max(np.abs(sig))), "delta": delta, "final_abs": float(abs(sig[-1])),
                        "fraction_inside": float(np.mean(np.abs(sig) <= delta))}
    if "fig5_1_off_surface" in sims:
        r = sims["fig5_1_off_surface"]["pismc"]
        inside = np.flatnonzero(np.abs(r.sigma) <= delta)
        k = int(inside[0]) if inside.size else None
        deadline = float(min(roads["fig5_1"].edges)) if roads is not None and roads["fig5_1"].edges else float(r.t[-1])
        out["reaching"] = {"sigma0": float(r.sigma[0]), "delta": delta, "reached": k is not None,
                           "t_reach": float(r.t[k]) if k is not None else None, "deadline": deadline,
                           "t_reach_ideal": ideal_reaching_time(r.sigma[0], delta, design.pismc.rho),
                           "start": "body velocity xb'(0) = x_hat_b'(0) = %.4g m/s, s(0) = 0" % float(r.x[0, 0]),
                           "after_bump": after_bump(r, delta, _last_edge(roads["fig5_1"]) if roads is not None
                                                    else float(r.t[-1]))}
    estimates, road = {}, {}
    for c in ("lqr", "pismc"):
        if c not in sims.get("fig5_1", {}) or sims["fig5_1"][c].x_hat is None:
            continue
        r = sims["fig5_1"][c]
        # relative to the true peak; a criterion that never moved (peak 0: nothing to follow) is left out
        estimates[c] = {k: float(np.max(np.abs(r.criteria_hat[k] - r.criteria[k])) / np.max(np.abs(r.criteria[k])))
                        for k in CRITERIA if np.max(np.abs(r.criteria[k])) > 0}
        road[c] = road_estimate_error(r)["peak"]
    if estimates:
        out["estimates"] = estimates
        out["measured"] = list(measured) if measured is not None else measured_criteria(design.observer)
        out["road"] = road
    if all(f"{n}_off_surface" in sims for n in ("rho_positive", "rho_negative")):
        out["rho"] = {"positive": _rho_check(sims["rho_positive_off_surface"]["pismc"], delta),
                      "negative": _rho_check(sims["rho_negative_off_surface"]["pismc"], delta),
                      "sigma0": SIGMA0_FACTOR * delta}
    if chattering is not None:
        out["chattering"] = chattering
    return out


# --------------------------------------------------------------------------------------------
# C9: the switching function held over each fixed step, boundary layer against sign function
# --------------------------------------------------------------------------------------------

def switching_rates(road, t_end: float, dt: float = C9_DT) -> tuple:
    """The road's rate on the grid of :func:`simulate_switching`: at each step's midpoint and at each sample.

    Step ``k`` of the recursion reads only ``r_mid[k]`` and ``r_at[k]``, and both are the road's rate at
    ``k dt (+ dt/2)``: the arrays of a shorter span are the first entries of a longer one's, bit for bit.

    Parameters
    ----------
    road : RoadProfile
        The road.
    t_end : float
        Span, s.
    dt : float
        The fixed step, s.

    Returns
    -------
    tuple of numpy.ndarray
        ``t`` (n + 1,) in s, ``r_mid`` (n,) and ``r_at`` (n + 1,) in m/s, ``n = round(t_end / dt)``.
    """
    dt = float(dt)
    n = int(round(t_end / dt))
    t = np.arange(n + 1) * dt
    return (t, np.ascontiguousarray(road.rate(t[:-1] + dt / 2), dtype=float),
            np.ascontiguousarray(road.rate(t), dtype=float))


def simulate_switching(loop, road, t_end: float, dt: float = C9_DT, switching: str = "layer", z0=None,
                       rates=None) -> dict:
    """Fixed-step run with the switching function held over each step (a sampled controller).

    ``z_{k+1} = Phi z_k + Gamma (N r(t_k + dt/2) + E psi_k)`` with ``Phi = exp(M dt)``,
    ``Gamma = int_0^dt exp(M s) ds`` (exact for the held inputs) and
    ``psi_k = sigma_k / (|sigma_k| + delta)`` (``'layer'``, eq. 3.17) or
    ``sign(sigma_k)`` (``'sign'``, the limit delta -> 0). The same scheme for both, so
    that only the switching function differs. Returns ``t`` (s), ``u`` (N) and ``sigma``.

    Parameters
    ----------
    loop : Loop
        A PISMC loop (:func:`observed_loop`).
    road : RoadProfile
        The road.
    t_end : float
        Span, s.
    dt : float
        The fixed step, s (default :data:`C9_DT`).
    switching : {'layer', 'sign'}
        The held switching function.
    z0 : array_like, shape (loop.nz,), optional
        Initial loop state; zeros by default.
    rates : tuple, optional
        :func:`switching_rates` of ``road``, ``t_end`` and ``dt``, made once for several runs on one road.

    Returns
    -------
    dict
        ``t`` (n_t,) in s, ``u`` (n_t,) in N and ``sigma`` (n_t,).
    """
    if switching not in ("layer", "sign"):
        raise ValueError(f"switching must be 'layer' or 'sign'; got {switching!r}")
    dt = float(dt)
    n = int(round(t_end / dt))
    t, r_mid, r_at = switching_rates(road, t_end, dt) if rates is None else rates
    if t.shape != (n + 1,) or r_mid.shape != (n,) or r_at.shape != (n + 1,):
        raise ValueError(f"rates must be switching_rates(road, t_end={t_end!r}, dt={dt!r}): shapes ({n + 1},), "
                         f"({n},), ({n + 1},); got {t.shape}, {r_mid.shape}, {r_at.shape}")
    nz = loop.nz
    aug = np.zeros((2 * nz, 2 * nz))
    aug[:nz, :nz] = loop.M * dt
    aug[:nz, nz:] = np.eye(nz) * dt
    ex = sla.expm(aug)
    Phi, Gam = ex[:nz, :nz], ex[:nz, nz:]
    GN, GE = Gam @ loop.N, Gam @ loop.E
    z = np.zeros(nz) if z0 is None else np.asarray(z0, float).copy()
    u, sig = _switching_loop(np.ascontiguousarray(Phi), np.ascontiguousarray(GN), np.ascontiguousarray(GE),
                             np.ascontiguousarray(loop.Sz, dtype=float), np.ascontiguousarray(loop.Yz[3]),
                             float(loop.Yr[3]), float(loop.Yphi[3]), float(loop.delta), switching == "sign",
                             r_mid, r_at, z)
    return {"t": t.copy() if rates is not None else t, "u": u, "sigma": sig}


def _switching_loop_py(Phi, GN, GE, Sz, Yu, yr, yphi, delta, use_sign, r_mid, r_at, z):
    """The fixed-step recursion of :func:`simulate_switching` (compiled by numba when available)."""
    n = r_mid.shape[0]
    nz = z.shape[0]
    u = np.empty(n + 1)
    sig = np.empty(n + 1)
    znew = np.empty(nz)
    for k in range(n + 1):
        s = 0.0
        uk = 0.0
        for i in range(nz):
            s += Sz[i] * z[i]
            uk += Yu[i] * z[i]
        if use_sign:
            psi = 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
        else:
            psi = s / (abs(s) + delta)
        sig[k] = s
        u[k] = uk + yr * r_at[k] + yphi * psi
        if k < n:
            for i in range(nz):
                acc = GN[i] * r_mid[k] + GE[i] * psi
                for j in range(nz):
                    acc += Phi[i, j] * z[j]
                znew[i] = acc
            for i in range(nz):
                z[i] = znew[i]
    return u, sig


try:  # the same recursion compiled (about 100x faster than the Python loop); numba is a pinned dependency
    from numba import njit

    _switching_loop = njit(cache=True)(_switching_loop_py)
except ImportError:  # pragma: no cover
    _switching_loop = _switching_loop_py


def switching_runs(design, road, rhos=(None, RHO_C9), dt: float = C9_DT) -> dict:
    """C9's fixed-step runs: ``{'thesis'|'decided': {'rho', 'layer': run, 'sign': run}}`` (:func:`simulate_switching`).

    ``rhos``: the thesis's rho (``None``) and the deciding rho (one entry: 'thesis' only).
    Observer in the loop, the design's disturbance reading, one fixed step ``dt`` (s) for both
    switching functions; each run is ``{'t' (s), 'u' (N), 'sigma'}``.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    road : RoadProfile
        The Fig 5.1 road.
    rhos : sequence of float or None
        The thesis's rho (None) and the deciding rho (:data:`RHO_C9`).
    dt : float
        The fixed step, s.

    Returns
    -------
    dict
        ``'thesis'`` (and ``'decided'``) -> ``{'rho', 'layer': run, 'sign': run}``.
    """
    out = {}
    rates = switching_rates(road, design.interp.t_end, dt)  # one road, one grid: made once for the four runs
    for key, rho in zip(("thesis", "decided"), rhos):
        lp = observed_loop(design, pismc_like(design, rho=rho), "pismc")
        out[key] = {"rho": float(design.pismc.rho if rho is None else rho),
                    **{sw: simulate_switching(lp, road, design.interp.t_end, dt, sw, rates=rates)
                       for sw in ("layer", "sign")}}
    return out


def chattering_from_runs(design, runs: dict, dt: float) -> dict:
    """C9's values from the runs of :func:`switching_runs`: the force's energy fraction above
    ``CHATTER_F_CUT`` with the layer and with the sign function, its total variation and peak (N),
    and the step (s) against the held layer's stability bound ``2 delta / rho`` (s).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    runs : dict
        :func:`switching_runs`.
    dt : float
        The fixed step of the runs, s.

    Returns
    -------
    dict
        Per case the energy fractions (-), total variation and peak of the force (N), ``dt`` and the
        bound ``2 delta / rho`` (s).
    """
    out = {"switching_bound": float(abs(design.pismc.rho / design.pismc.CB)), "dt": float(dt),
           "f_cut_hz": claims_mod.CHATTER_F_CUT}
    for key, d in runs.items():
        case = {"rho": d["rho"], "dt_layer_bound": layer_step_bound(design.pismc.delta, d["rho"])}
        for sw in ("layer", "sign"):
            u = d[sw]["u"]
            case[f"hf_fraction_{sw}"] = high_frequency_fraction(u, dt, claims_mod.CHATTER_F_CUT)
            case[f"tv_{sw}_N"] = float(total_variation(u))
            case[f"peak_u_{sw}_N"] = float(np.max(np.abs(u)))
        out[key] = case
    return out


def layer_step_bound(delta: float, rho: float) -> float | None:
    """Largest fixed step (s) at which the held boundary layer does not chatter: ``2 delta / rho``.

    Inside the layer the held law gives ``sigma_{k+1} = sigma_k (1 - rho dt / (|sigma_k| + delta))``
    (``sigma' = -rho phi(sigma)``, Theorem 2, with ``phi`` held over the step); near the surface the
    factor is ``1 - rho dt / delta``, whose magnitude is below 1 only for ``dt < 2 delta / rho``.
    Above it sigma overshoots the surface at every step and flips sign: the layer chatters like the
    sign function. None for ``rho <= 0``.

    Parameters
    ----------
    delta : float
        Boundary layer (unit of sigma), > 0.
    rho : float
        Sliding gain (unit of sigma per s).

    Returns
    -------
    float or None
        The bound, s; None for ``rho <= 0``.

    Examples
    --------
    >>> layer_step_bound(15.0, 1e5)   # s, Section 5.1.1's delta at Section 5.1.3's rho
    0.0003
    """
    return float(2.0 * delta / rho) if rho > 0 else None


def chattering_inputs(design, road, rhos=(None, RHO_C9), dt: float = C9_DT) -> dict:
    """C9's values: the force's energy fraction above CHATTER_F_CUT with the layer and with the sign function.

    ``rhos``: the thesis's rho (``None``) and the deciding rho. Observer in the loop, the
    design's disturbance reading, the Fig 5.1 road, one fixed step ``dt`` for both
    (:func:`switching_runs`, :func:`chattering_from_runs`).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    road : RoadProfile
        The Fig 5.1 road.
    rhos : sequence of float or None
        The thesis's rho (None) and the deciding rho.
    dt : float
        The fixed step, s.

    Returns
    -------
    dict
        As :func:`chattering_from_runs`.
    """
    return chattering_from_runs(design, switching_runs(design, road, rhos, dt), dt)


#: C9's step sweep (s): from 4x finer than C9_DT to 2 ms, through the layer's bound 2 delta / rho = 3e-4 s
C9_STEPS = (2.5e-5, 5e-5, 1e-4, 2e-4, 2.5e-4, 3e-4, 4e-4, 5e-4, 1e-3, 2e-3)
#: quick mode: the ends, the default and the two steps around the bound
C9_STEPS_QUICK = (2.5e-5, 1e-4, 2.5e-4, 4e-4, 2e-3)


def c9_step_sweep(design, road, steps=C9_STEPS, rho: float = RHO_C9) -> list[dict]:
    """C9 judged at each fixed step: one row per step (s) with both energy fractions and the verdict.

    Each row: ``dt`` (s), ``dt_over_bound`` (dt / (2 delta / rho)), ``hf_fraction_layer``,
    ``hf_fraction_sign``, ``verdict`` (the unchanged C9 rule of :func:`qcar_lib.studies.claims.judge_all`
    fed these runs alone) and ``decides`` (True at :data:`C9_DT`, the step of the verdict).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    road : RoadProfile
        The Fig 5.1 road.
    steps : sequence of float
        Fixed steps, s (default :data:`C9_STEPS`).
    rho : float
        The sliding gain of the runs (default :data:`RHO_C9`).

    Returns
    -------
    list of dict
        One row per step, as above.
    """
    rows = []
    bound = layer_step_bound(design.pismc.delta, rho)
    for dt in steps:
        ch = chattering_from_runs(design, switching_runs(design, road, (rho,), dt), dt)
        ch = {**ch, "decided": ch.pop("thesis")}
        v = claims_mod.judge_all({"chattering": ch})["C9"]
        rows.append({"dt": float(dt), "dt_over_bound": float(dt / bound) if bound else None,
                     "hf_fraction_layer": ch["decided"]["hf_fraction_layer"],
                     "hf_fraction_sign": ch["decided"]["hf_fraction_sign"], "verdict": v["verdict"],
                     "decides": bool(np.isclose(dt, C9_DT))})
    return rows


# --------------------------------------------------------------------------------------------
# PISMC's force in its terms
# --------------------------------------------------------------------------------------------

def force_decomposition(design, res) -> dict:
    """PISMC's force (3.17) in its terms, over time: linear ``K xhat``, disturbance ``-(CB)^-1 C D f_hat``,
    switching ``-(CB)^-1 rho phi(sigma)``, and their sum (N, each shape (n_t,)).

    ``res`` is an observed PISMC run of ``design``; ``total_minus_u`` checks the sum against the
    simulated force.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    res : SimResult
        An observed PISMC run of ``design`` (one run).

    Returns
    -------
    dict
        ``linear``, ``disturbance``, ``switching``, ``total`` (N, each (n_t,)) and ``total_minus_u``
        (largest |total - u|, N).
    """
    p = design.pismc
    xh = res.x_hat if res.x_hat is not None else res.x
    terms = {"linear": xh @ p.K[0], "disturbance": -p.CD * res.f_hat / p.CB,
             "switching": -p.rho * saturation(res.sigma, p.delta) / p.CB}
    terms["total"] = terms["linear"] + terms["disturbance"] + terms["switching"]
    terms["total_minus_u"] = float(np.max(np.abs(terms["total"] - res.u)))
    return terms


def decomposition_summary(design, sims) -> dict:
    """Peak and RMS (N) of each term of PISMC's force, per scenario (``pismc_force_decomposition``).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    sims : dict
        :func:`run_scenarios` (the PISMC runs of ``fig5_1``, ``RP1``, ``RP2``).

    Returns
    -------
    dict
        Scenario -> term -> ``{'peak', 'rms'}`` (N) and ``total_minus_u_max_N``; ``switching_bound_N``
        (rho/|CB|, N).
    """
    out = {}
    for sc in ("fig5_1", "RP1", "RP2"):
        d = force_decomposition(design, sims[sc]["pismc"])
        out[sc] = {k: {"peak": float(peak(d[k])), "rms": float(rms(d[k]))}
                   for k in ("linear", "disturbance", "switching", "total")}
        out[sc]["total_minus_u_max_N"] = d["total_minus_u"]
    out["switching_bound_N"] = float(abs(design.pismc.rho / design.pismc.CB))
    return out
