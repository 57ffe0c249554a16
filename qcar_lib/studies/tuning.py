"""Appendix A1, the thesis's future work (Section 6.2): tune C, rho, delta and the observer's scalar
by optimisation instead of trial and error, and tune the LQR weights with the same cost.

Cost (a suspension engineer's, over a set of roads, not one bump)::

    J = mean over roads [ w_a rms(xb'') / rms_passive(xb'') + w_w rms(xw - w) / rms_passive(xw - w) ]
        + penalty * sum over roads [ max(0, peak|xb - xw| / travel_limit - 1)^2
                                    + max(0, peak|u| / force_limit - 1)^2 ]

RMS values are normalised by the passive car's on the same road, so J = w_a + w_w
for a controller that does exactly as well as passive. Constraints (stated limits):
suspension working space ``travel_limit`` = 0.10 m, actuator force ``force_limit`` = 2 kN.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize

from ..model.iso8608 import iso8608_harmonics
from ..sim.lqr import design_lqr
from ..sim.controllers import PISMC, LQR
from ..model.road import Bump, BumpRoad, HarmonicRoad, rp1, rp2
from ..sim.loop import build_loop
from ..sim.simulate import resolving_step, simulate_batch
from ..sim.design import Design

__all__ = ["CostSpec", "tuning_roads", "evaluate", "passive_metrics", "pismc_cost", "lqr_cost", "tune_pismc",
           "c_entry_effects", "inert_c_parameters",
           "tune_lqr", "with_lqr_gain", "loop_eigenvalues", "summary_row", "PISMC_PARAMETERS", "LQR_PARAMETERS"]

TRAVEL_LIMIT = 0.10  # m: suspension working space of a passenger car (about +-10 cm)
FORCE_LIMIT = 2000.0  # N: a quarter-car hydraulic actuator's rating (order of 2 kN)


@dataclass(frozen=True)
class CostSpec:
    """Weights, limits and simulation grid of the tuning cost (see the module docstring).

    ``dt`` = 2 ms: twice the figures' step, still on every bump edge and 125 steps per
    RP1 bump; the scheme's third order keeps the cost within ~1e-5 of the 1 ms value.
    """

    w_acc: float = 1.0
    w_wheel: float = 1.0
    travel_limit: float = TRAVEL_LIMIT
    force_limit: float = FORCE_LIMIT
    penalty: float = 10.0
    t_end: float = 5.0
    dt: float = 0.002

    def __post_init__(self):  # a 0 limit or NaN penalty made every cost null, a negative weight J < 0
        from ..model._validate import require_finite, require_finite_positive

        for name in ("travel_limit", "force_limit", "t_end", "dt"):
            require_finite_positive(name, getattr(self, name), "SI")
        for name in ("w_acc", "w_wheel", "penalty"):
            if require_finite(name, getattr(self, name)) < 0:
                raise ValueError(f"{name} must be a finite number >= 0; got {getattr(self, name)!r}")
        if self.w_acc == 0 and self.w_wheel == 0:
            raise ValueError("w_acc and w_wheel are both 0; expected at least one > 0 (else J = 0 for every design)")


def tuning_roads(seed: int = 62, iso_class: str = "C", speed: float = 20.0, n_components: int = 200) -> list:
    """The roads the cost averages over: RP1, RP2, a small and a long bump, and an ISO 8608 road.

    The ISO road (class ``iso_class`` at ``speed`` m/s) is a seeded realisation.

    Parameters
    ----------
    seed : int
        Seed of the ISO road's random phases.
    iso_class : str
        ISO 8608 class of the ISO road, 'A' to 'H'.
    speed : float
        Vehicle speed on the ISO road, m/s.
    n_components : int
        Number of sinusoids of the ISO road.

    Returns
    -------
    list of RoadProfile
        The five roads.
    """
    rng = np.random.default_rng(seed)
    iso = HarmonicRoad(*iso8608_harmonics(iso_class, speed, rng, n_components=n_components),
                       name=f"ISO 8608 class {iso_class}")
    return [rp1(), rp2(), BumpRoad([Bump(0.05, 2.25, 2.5)], name="5 cm bump"),
            BumpRoad([Bump(0.10, 2.0, 2.5)], name="long 10 cm bump"), iso]


def evaluate(loop, roads, passive_metrics, spec: CostSpec) -> dict:
    """Cost J of one loop on ``roads`` (one batched, metrics-only run) and its parts.

    Parameters
    ----------
    loop : Loop
        From :func:`qcar_lib.sim.loop.build_loop`.
    roads : sequence of RoadProfile
        :func:`tuning_roads`.
    passive_metrics : dict
        :func:`passive_metrics` on the same roads (the normalisation).
    spec : CostSpec
        Weights, limits and grid of the cost.

    Returns
    -------
    dict
        ``J`` (float, -), ``acc_ratio`` and ``wheel_ratio`` (per road, against passive, -),
        ``peak_travel`` (m) and ``peak_force`` (N), per road.
    """
    dt = resolving_step(loop, spec.dt)
    m = simulate_batch(loop, list(roads), t_end=spec.t_end, dt=dt, metrics_only=True).metrics
    acc = m["body_acceleration"]["rms"] / passive_metrics["body_acceleration"]["rms"]
    wheel = m["wheel_deflection"]["rms"] / passive_metrics["wheel_deflection"]["rms"]
    over_t = np.maximum(0.0, m["suspension_travel"]["peak"] / spec.travel_limit - 1.0)
    over_f = np.maximum(0.0, m["control_force"]["peak"] / spec.force_limit - 1.0)
    J = float(np.mean(spec.w_acc * acc + spec.w_wheel * wheel) + spec.penalty * np.sum(over_t ** 2 + over_f ** 2))
    if not np.isfinite(J):
        J = np.inf
    return {"J": J, "acc_ratio": acc, "wheel_ratio": wheel, "peak_travel": m["suspension_travel"]["peak"],
            "peak_force": m["control_force"]["peak"]}


def passive_metrics(design: Design, roads, spec: CostSpec = CostSpec()) -> dict:
    """Metrics of the passive car on ``roads`` (the cost's normalisation).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    roads : sequence of RoadProfile
        :func:`tuning_roads`.
    spec : CostSpec
        The grid (``t_end``, ``dt``, s).

    Returns
    -------
    dict
        Output -> ``{'peak', 'rms'}``, each of shape (len(roads),), SI.
    """
    loop = build_loop(design.passive, design.params, None, "none", B_plant=design.B)
    return simulate_batch(loop, list(roads), t_end=spec.t_end, dt=spec.dt, metrics_only=True).metrics


#: tuned PISMC parameters: C1..C5 (scaled from the thesis's), rho, delta, gamma
PISMC_PARAMETERS = ("C1", "C2", "C3", "C4", "C5", "rho", "delta", "gamma")
#: tuned LQR parameters: q1..q5 and r
LQR_PARAMETERS = ("q1", "q2", "q3", "q4", "q5", "r")


def _pismc_from(design: Design, theta, base):
    """PISMC (and observer) for log-scale factors ``theta`` on the ``base`` values."""
    th = np.clip(np.asarray(theta, float), -4.0, 4.0)  # at most e^4 ~ 55x from the start
    C = base["C"] * np.exp(th[:5])
    rho = base["rho"] * np.exp(th[5])
    delta = base["delta"] * np.exp(th[6])
    gamma = base["gamma"] * np.exp(th[7])
    ctrl = PISMC(design.A, design.B, design.K_pismc, C=C[None, :], rho=rho, delta=delta, D=design.D)
    obs = design.observer
    if gamma != obs.gamma:
        obs = replace(obs, gamma=gamma)
        if np.any(obs.effective_poles.real >= 0):
            raise ValueError(f"gamma = {gamma!r} destabilises the estimation error")
    return ctrl, obs, {"C": C, "rho": rho, "delta": delta, "gamma": gamma}


def pismc_cost(design: Design, theta, roads, spec: CostSpec = CostSpec(), base=None, passive=None) -> dict:
    """Cost of the PISMC with observer for parameters ``theta`` (log factors on ``base``).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (K, observer, reading).
    theta : array_like, shape (8,)
        Log factors of :data:`PISMC_PARAMETERS` (C1..C5, rho, delta, gamma), -.
    roads : sequence of RoadProfile
        :func:`tuning_roads`.
    spec : CostSpec
        The cost.
    base : dict, optional
        Parameter name -> the value ``theta = 0`` stands for; the thesis's by default.
    passive : dict, optional
        :func:`passive_metrics`, computed if absent.

    Returns
    -------
    dict
        :func:`evaluate`'s parts and ``values`` (the parameters), or ``{'J': inf, 'error'}`` when the
        loop cannot be built.
    """
    base = base or {"C": design.pismc.C[0], "rho": design.pismc.rho, "delta": design.pismc.delta,
                    "gamma": design.observer.gamma}
    passive = passive or passive_metrics(design, roads, spec)
    try:
        ctrl, obs, values = _pismc_from(design, theta, base)
        loop = build_loop(ctrl, design.params, obs, design.interp.disturbance_estimate, B_plant=design.B)
        out = evaluate(loop, roads, passive, spec)
    except (ValueError, RuntimeError) as exc:  # singular CB, unstable observer, divergence: infeasible
        return {"J": np.inf, "error": f"{type(exc).__name__}: {exc}"[:200]}
    return {**out, "values": values}


def lqr_cost(design: Design, theta, roads, spec: CostSpec = CostSpec(), passive=None,
             design_model: str = "passive4") -> dict:
    """Cost of the LQR with observer for weights ``q_i = 100 e^theta_i``, ``r = 0.1 e^theta_6``.

    Designed on the vehicle states (``passive4``) by default: the engineer's LQR. The
    thesis's ``A*`` model (eq. 3.21) couples ``A*`` to ``r`` and its tuning ends at the
    passive car (measured in A1_tuning).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    theta : array_like, shape (6,)
        Log factors of :data:`LQR_PARAMETERS` (q1..q5, r), -.
    roads : sequence of RoadProfile
        :func:`tuning_roads`.
    spec : CostSpec
        The cost.
    passive : dict, optional
        :func:`passive_metrics`, computed if absent.
    design_model : str
        The LQR design model (:func:`qcar_lib.sim.lqr.design_lqr`).

    Returns
    -------
    dict
        As :func:`pismc_cost` (``values`` holds the weights and ``K``).
    """
    passive = passive or passive_metrics(design, roads, spec)
    th = np.clip(np.asarray(theta, float), -6.0, 6.0)
    q = 100.0 * np.exp(th[:5])
    r = 0.1 * np.exp(th[5])
    try:
        d = design_lqr(design.params, r_weight=r, design_model=design_model,
                       b_matrix_choice=design.interp.b_matrix, q_diag=q)
        loop = build_loop(LQR(d.K), design.params, design.observer, "none", B_plant=design.B)
        out = evaluate(loop, roads, passive, spec)
    except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
        return {"J": np.inf, "error": f"{type(exc).__name__}: {exc}"[:200]}
    return {**out, "values": {"q": q, "r": r, "K": d.K[0]}}


def _multistart(fun, n_par, starts, rng, maxfev):
    x0s = [np.zeros(n_par)] + [rng.uniform(-1.5, 1.5, n_par) for _ in range(starts - 1)]
    runs = []
    for x0 in x0s:
        # the default simplex is 5 % of x0, i.e. nothing at x0 = 0: start with factors of e^0.7 ~ 2
        simplex = np.vstack([x0] + [x0 + 0.7 * e for e in np.eye(n_par)])
        res = minimize(lambda x: fun(x)["J"], x0, method="Nelder-Mead",
                       options={"maxfev": maxfev, "xatol": 1e-3, "fatol": 1e-5, "adaptive": True,
                                "initial_simplex": simplex})
        runs.append({"x0": x0, "x": res.x, "J": float(res.fun), "nfev": int(res.nfev)})
    best = min(runs, key=lambda r: r["J"])
    return best, runs


def c_entry_effects(design: Design) -> list[dict]:
    """Which entries of C can change the tuned loop (:func:`qcar_lib.studies.chapter3.design_dependence`, observer in the loop).

    Returns
    -------
    list of dict
        Per entry of C: ``parameter`` ('C1'..'C5'), ``state``, ``effect`` ('live', 'observer correction only' or
        'none') and ``channels`` (how it enters: 'CB', 'CD', 'observer correction', 'model mismatch').

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.

    Examples
    --------
    The thesis's design: the entries on xb and xw enter only through the observer's correction (B and D have
    no rows there, Section 5.1.1 / eq. 2.24):

    >>> from qcar_lib.sim.design import make_design
    >>> [(e["parameter"], e["effect"]) for e in c_entry_effects(make_design())][2:4]
    [('C3', 'observer correction only'), ('C4', 'observer correction only')]
    """
    from .chapter3 import design_dependence

    return [{"parameter": f"C{e['index'] + 1}", "state": e["state"], "effect": e["effect"], "channels": e["channels"]}
            for e in design_dependence(design, observed=True)["entries"]]


def inert_c_parameters(design: Design) -> tuple:
    """The C entries (names of :data:`PISMC_PARAMETERS`) that are not live: no effect, or only through the observer's
    correction (see :func:`c_entry_effects`); :func:`tune_pismc` can hold them at their start (``fixed``).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.

    Returns
    -------
    tuple of str
        E.g. ``('C3', 'C4')``.
    """
    return tuple(e["parameter"] for e in c_entry_effects(design) if e["effect"] != "live")
def _check_search(starts, maxfev, roads, spec) -> None:
    """starts and maxfev: whole numbers >= 1 whose search fits the step budget (before any simulation)."""
    from ..sim import budget

    for name, v in (("starts", starts), ("maxfev", maxfev)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"starts and maxfev must be whole numbers >= 1; got starts={starts!r}, maxfev={maxfev!r}")
    n_roads = len(list(roads))
    budget.check_search(int(starts), int(maxfev), n_roads * (spec.t_end / spec.dt + 1), f"the search on {n_roads} roads")


def tune_pismc(design: Design, roads, spec: CostSpec = CostSpec(), starts: int = 3, maxfev: int = 150,
               seed: int = 0, base=None, fixed=()) -> dict:
    """Nelder-Mead on log-scale factors of C, rho, delta and gamma, from several starts.

    The first start is ``base`` itself (the thesis's values by default); the others are
    seeded random log-factors in [-1.5, 1.5]. ``fixed``: names of :data:`PISMC_PARAMETERS`
    held at their ``base`` value (e.g. :func:`inert_c_parameters`: entries of C the loop does
    not depend on, so the search does not spend evaluations along them). Returns the best
    parameters, its cost parts, the cost of the start, every start's result and ``fixed``.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    roads : sequence of RoadProfile
        :func:`tuning_roads`.
    spec : CostSpec
        The cost.
    starts : int
        Number of Nelder-Mead starts.
    maxfev : int
        Cost evaluations per start.
    seed : int
        Seed of the random starts.
    base : dict, optional
        Parameter name -> start value; the thesis's by default.
    fixed : sequence of str
        Names of :data:`PISMC_PARAMETERS` held at ``base``.

    Returns
    -------
    dict
        ``best`` and ``start`` (:func:`pismc_cost`), ``theta`` (shape (8,)), ``runs`` and ``fixed``.
    """
    _check_search(starts, maxfev, roads, spec)
    fixed = tuple(fixed)
    unknown = [f for f in fixed if f not in PISMC_PARAMETERS]
    if unknown or len(set(fixed)) == len(PISMC_PARAMETERS):
        raise ValueError(f"fixed must name some (not all) of {PISMC_PARAMETERS}; got {fixed!r}"[:300])
    passive = passive_metrics(design, roads, spec)
    base = base or {"C": design.pismc.C[0], "rho": design.pismc.rho, "delta": design.pismc.delta,
                    "gamma": design.observer.gamma}
    free = [i for i, n in enumerate(PISMC_PARAMETERS) if n not in fixed]

    def full(x):
        th = np.zeros(len(PISMC_PARAMETERS))
        th[free] = x
        return th

    f = lambda th: pismc_cost(design, th, roads, spec, base, passive)  # noqa: E731
    best, runs = _multistart(lambda x: f(full(x)), len(free), starts, np.random.default_rng(seed), maxfev)
    theta = full(best["x"])
    runs = [{**r, "x": full(r["x"]), "x0": full(r["x0"])} for r in runs]
    return {"best": f(theta), "start": f(np.zeros(len(PISMC_PARAMETERS))), "theta": theta, "runs": runs,
            "fixed": fixed}


def tune_lqr(design: Design, roads, spec: CostSpec = CostSpec(), starts: int = 3, maxfev: int = 150,
             seed: int = 1, design_model: str = "passive4") -> dict:
    """Nelder-Mead on log-scale factors of the LQR weights q1..q5, r (same cost, same roads).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    roads : sequence of RoadProfile
        :func:`tuning_roads`.
    spec : CostSpec
        The cost.
    starts : int
        Number of Nelder-Mead starts.
    maxfev : int
        Cost evaluations per start.
    seed : int
        Seed of the random starts.
    design_model : str
        The LQR design model.

    Returns
    -------
    dict
        ``best`` and ``start`` (:func:`lqr_cost`), ``theta`` (shape (6,)) and ``runs``.
    """
    _check_search(starts, maxfev, roads, spec)
    passive = passive_metrics(design, roads, spec)
    f = lambda th: lqr_cost(design, th, roads, spec, passive, design_model)  # noqa: E731
    best, runs = _multistart(f, len(LQR_PARAMETERS), starts, np.random.default_rng(seed), maxfev)
    return {"best": f(best["x"]), "start": f(np.zeros(len(LQR_PARAMETERS))), "theta": best["x"], "runs": runs}


def with_lqr_gain(design: Design, K_lqr, k_sign: str | None = None) -> Design:
    """A copy of ``design`` whose LQR and PISMC use the gain ``K_lqr`` (``u = -K_lqr x``).

    PISMC takes it under ``k_sign`` (default: the design's option); ValueError if that
    sign leaves ``A + B K`` unstable (e.g. ``+K`` of a tuned LQR gain under the literal sign).

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    K_lqr : array_like, shape (1, 5) or (5,)
        LQR gain, N per state unit.
    k_sign : str, optional
        The option ``k_sign``; the design's by default.

    Returns
    -------
    Design
        The copy.
    """
    from ..sim.controllers import pismc_gain

    K_p = pismc_gain(np.asarray(K_lqr, float).reshape(1, 5), design.interp.k_sign if k_sign is None else k_sign)
    ctrl = PISMC(design.A, design.B, K_p, C=design.pismc.C, rho=design.pismc.rho, delta=design.pismc.delta,
                 D=design.D)
    return replace(design, K_lqr=np.asarray(K_lqr, float).reshape(1, 5), K_pismc=K_p, pismc=ctrl,
                   lqr=LQR(np.asarray(K_lqr, float).reshape(1, 5)))


def loop_eigenvalues(design: Design, values: dict) -> dict:
    """Stability of a tuned PISMC: sliding dynamics eig(A + BK) and the loop linearised in the layer.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design`.
    values : dict
        Parameter name (:data:`PISMC_PARAMETERS`) -> value, e.g. ``tune_pismc(...)["best"]["values"]``.

    Returns
    -------
    dict
        ``sliding_dynamics`` (5,) and ``linearised_loop`` (complex, 1/s, sorted).
    """
    base = {"C": np.ones(5), "rho": 1.0, "delta": 1.0, "gamma": 1.0}
    theta = np.concatenate([np.log(values["C"]), [np.log(values["rho"]), np.log(values["delta"]),
                                                   np.log(values["gamma"])]])
    ctrl, obs, _ = _pismc_from(design, theta, base)
    loop = build_loop(ctrl, design.params, obs, design.interp.disturbance_estimate, B_plant=design.B)
    lin = loop.M + np.outer(loop.E, loop.Sz) / loop.delta
    return {"sliding_dynamics": ctrl.poles, "linearised_loop": np.sort_complex(np.linalg.eigvals(lin))}


def summary_row(name: str, cost: dict) -> dict:
    """One table row of a cost evaluation: J, mean ratios to passive, worst peaks (m, N).

    Parameters
    ----------
    name : str
        The design's name in the table.
    cost : dict
        :func:`pismc_cost` or :func:`lqr_cost`.

    Returns
    -------
    dict
        ``design``, ``cost J`` and the table's numbers.
    """
    return {"design": name, "cost J": cost["J"], "mean acc / passive": float(np.mean(cost["acc_ratio"])),
            "mean wheel / passive": float(np.mean(cost["wheel_ratio"])),
            "max peak travel (m)": float(np.max(cost["peak_travel"])),
            "max peak force (N)": float(np.max(cost["peak_force"]))}


# --------------------------------------------------------------------------------------------
# The notebook's verdicts, computed and worded here (issue 26: the notebook calls and shows)
# --------------------------------------------------------------------------------------------

__all__ += ["lowest_cost", "tuning_text"]


def lowest_cost(rows: list[dict]) -> dict:
    """The row of :func:`summary_row` rows with the lowest cost J (the first of equals).

    Parameters
    ----------
    rows : list of dict
        :func:`summary_row` rows (``design``, ``cost J``, ...); a failed design has J = inf.

    Returns
    -------
    dict
        The row.

    Raises
    ------
    ValueError
        When ``rows`` is empty or no row has a finite J.

    Examples
    --------
    >>> lowest_cost([{"design": "a", "cost J": 2.0}, {"design": "b", "cost J": 1.5}, {"design": "c", "cost J": 3.0}])
    {'design': 'b', 'cost J': 1.5}
    """
    finite = [r for r in rows if np.isfinite(r["cost J"])]
    if not finite:
        raise ValueError(f"rows must hold at least one design with a finite cost J; got "
                         f"{[(r.get('design'), r.get('cost J')) for r in rows]!r}"[:300])
    return finite[int(np.argmin([r["cost J"] for r in finite]))]


def tuning_text(rows: list[dict], thesis_pismc: dict, pismc_t: dict, pismc_k: dict, lqr_t: dict,
                passive_J: float) -> str:
    """The notebook's sentence on the tuning: each tuned cost against the start, and the lowest.

    Parameters
    ----------
    rows : list of dict
        :func:`summary_row` of every design compared.
    thesis_pismc : dict
        :func:`pismc_cost` of the thesis's PISMC.
    pismc_t, pismc_k, lqr_t : dict
        :func:`tune_pismc` with the thesis's K and with the tuned LQR's K, and :func:`tune_lqr`.
    passive_J : float
        The passive car's cost (the weights' sum), -.

    Returns
    -------
    str
        Markdown, starting "**This run:**".
    """
    from ..publish.md_tables import signed_pct

    best = lowest_cost(rows)
    return (f"**This run:** tuning PISMC with the thesis's K takes J from {thesis_pismc['J']:.4g} to "
            f"{pismc_t['best']['J']:.4g} ({signed_pct(pismc_t['best']['J'], thesis_pismc['J'])}); with the tuned "
            f"LQR's K, {pismc_k['best']['J']:.4g}; the tuned LQR reaches {lqr_t['best']['J']:.4g}. Lowest cost: "
            f"*{best['design']}* (J = {best['cost J']:.4g}, passive = {passive_J:g}).")
