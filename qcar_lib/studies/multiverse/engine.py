"""The multiverse's fast engine: many readings judged in one call, every shared run simulated once.

:func:`qcar_lib.studies.multiverse.readings.evaluate` is the reference: it judges one reading
through :func:`qcar_lib.studies.chapter5.study.compute`. :func:`evaluate_rows` gives, for every
reading, exactly that row (same keys, order and values; ``tests/test_multiverse_engine.py``
compares the two on a fixed sample of the seeded order), by the same calls in the same order,
with what a reading repeats taken out:

* the design is made once per reading (the reference makes it twice: for the stability check
  and in ``compute``), and its three judged loops are built once, for the eigenvalues and the runs;
* the Fig 5.1 road *is* RP1 or RP2 (:func:`qcar_lib.sim.design.thesis_roads`: the same object),
  so each controller runs RP1 and RP2 in one batch and the Fig 5.1 result is that road's run
  (the batch kernel's lanes are independent: the same numbers, bit for bit);
* readings that differ only in choices a loop does not read share its run: the passive and LQR
  loops do not read ``k_sign`` or ``disturbance_estimate``, so the ten readings of a "sibling
  group" (the same value of every other axis) run them once. A run is shared only when its
  inputs are equal bit for bit (every field of the loop, the roads' bumps, ``t_end`` and ``dt``:
  :func:`_run_key`), so sharing can never change a number; the readings are visited grouped by
  siblings, and the shared runs of a group are dropped when the group ends (memory stays bounded);
* the claims are judged without their tolerance margins (``judge_all(..., with_margins=False)``):
  a row keeps the verdicts only, and the margins never change a verdict.

The observer's pole placement and the Riccati solutions are memoised below (:mod:`qcar_lib.sim._memo`,
sized to the factorial's distinct inputs).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from ..claims import CLAIMS, judge_all
from ...model.options import Interpretation
from ...model.quarter_car import QuarterCarParams

__all__ = ["evaluate_rows", "sibling_key"]


def sibling_key(index: int, per: int) -> int:
    """The sibling group of reading ``index``: its number without the strata digits.

    The strata (``k_sign`` x ``disturbance_estimate``) are the most significant digits of a
    reading's number (:func:`qcar_lib.studies.multiverse.readings.axes`), so ``index % per``
    (``per`` = readings per stratum) is the same for readings that differ only there.

    Parameters
    ----------
    index : int
        Reading number.
    per : int
        Readings per stratum (``n_readings() // n_strata``), >= 1.

    Returns
    -------
    int
        The group, in ``[0, per)``.
    """
    return int(index) % int(per)


def _value_key(v):
    if isinstance(v, np.ndarray):
        return ("nd", v.shape, v.dtype.str, v.tobytes())
    if isinstance(v, dict):
        return ("dict",) + tuple((k, _value_key(x)) for k, x in sorted(v.items()))
    if isinstance(v, (list, tuple)):
        return (type(v).__name__,) + tuple(_value_key(x) for x in v)
    return (type(v).__name__, v)


def _road_key(road):
    bumps = getattr(road, "bumps", None)
    if bumps is None:
        return None  # not a bump road: never shared
    return (type(road).__name__, road.name, tuple((float(b.height), float(b.t1), float(b.t2)) for b in bumps))


def _run_key(loop, roads, t_end, dt):
    """Everything a run reads, exactly: every field of the loop, the roads' bumps, the span and step."""
    rk = tuple(_road_key(r) for r in roads)
    if any(k is None for k in rk):
        return None
    return (tuple((f.name, _value_key(getattr(loop, f.name))) for f in dataclasses.fields(loop)), rk,
            float(t_end), float(dt))


def _unstable(loops: dict) -> dict:
    from .readings import METRIC_CONTROLLERS, UNSTABLE_REL_TOL, loop_eigenvalues

    out = {}
    for c in METRIC_CONTROLLERS:
        ev = loop_eigenvalues(loops[c])
        if ev[0].real > UNSTABLE_REL_TOL * max(float(np.abs(ev).max()), 1.0):
            out[c] = complex(ev[0])
    return out


def _run_scenarios(design, roads, loops, include_rho: bool, shared: dict) -> dict:
    """:func:`qcar_lib.studies.chapter5.runs.run_scenarios` with the design's loops given and shared runs reused."""
    from ..chapter5.runs import RHO_CASES, SIGMA0_FACTOR, off_surface_z0, observed_loop, pismc_like
    from ...sim.controllers import CONTROLLERS
    from ...sim.simulate import resolving_step, simulate, simulate_batch, split

    scen = ("fig5_1", "RP1", "RP2")
    sims = {sc: {} for sc in scen}
    t_end, dt = design.interp.t_end, design.interp.dt
    same = [sc for sc in ("RP1", "RP2") if roads[sc] is roads["fig5_1"]]
    run_on = ("RP1", "RP2") if same else scen
    for c in CONTROLLERS:
        lp = loops[c]
        key = (c, _run_key(lp, [roads[sc] for sc in run_on], t_end, dt))
        res = shared.get(key) if key[1] is not None else None
        if res is None:
            res = split(simulate_batch(lp, [roads[sc] for sc in run_on], t_end=t_end, dt=dt))
            if c != "pismc" and key[1] is not None:  # PISMC reads every axis: no sibling shares it
                shared[key] = res
        for sc, r in zip(run_on, res):
            sims[sc][c] = r
        if same:
            sims["fig5_1"][c] = sims[same[0]][c]
    sims = {sc: sims[sc] for sc in scen}
    delta = design.pismc.delta
    lp = loops["pismc"]
    sims["fig5_1_off_surface"] = {"pismc": simulate(lp, roads["fig5_1"], t_end=t_end,
                                                    dt=resolving_step(lp, dt),
                                                    z0=off_surface_z0(lp, SIGMA0_FACTOR * delta),
                                                    on_divergence="truncate")}
    if include_rho:
        names = list(RHO_CASES)
        rloops, z0 = [], []
        for start in ("rest", "off_surface"):
            for name in names:
                lr = observed_loop(design, pismc_like(design, rho=RHO_CASES[name]), f"PISMC rho={RHO_CASES[name]:g}")
                rloops.append(lr)
                z0.append(np.zeros(lr.nz) if start == "rest" else off_surface_z0(lr, SIGMA0_FACTOR * delta))
        rdt = min(resolving_step(lr, dt) for lr in rloops)
        res = split(simulate_batch(rloops, roads["fig5_1"], t_end=t_end, dt=rdt, z0=np.array(z0),
                                   on_divergence="truncate"))
        for i, (start, name) in enumerate(itertools.product(("rest", "off_surface"), names)):
            sims[name if start == "rest" else f"{name}_off_surface"] = {"pismc": res[i]}
    return sims


def _row(index: int, params, all_claims: bool, shared: dict) -> dict:
    """One reading's row, as :func:`qcar_lib.studies.multiverse.readings.evaluate_values` makes it."""
    from .readings import METRIC_CONTROLLERS, METRIC_SCENARIO, _metric_columns, _not_judged, _unstable_message, reading
    from ..chapter5.runs import chattering_inputs, claim_inputs
    from ...sim.design import loop_for, make_design, thesis_roads

    values = reading(index)
    row: dict = {"index": int(index), **values, "all_claims": bool(all_claims)}
    try:
        p = QuarterCarParams(**(params or {}))
        interp = Interpretation(**values)
        design = make_design(p, interp)
        loops = {c: loop_for(design, c) for c in METRIC_CONTROLLERS}
        bad = _unstable(loops)
        if bad:
            _not_judged(row, "unstable", _unstable_message(bad))
            return row
        roads = thesis_roads(interp)
        sims = _run_scenarios(design, roads, loops, all_claims, shared)
        chat = chattering_inputs(design, roads["fig5_1"]) if all_claims else None
        inputs = claim_inputs(design, sims, roads["RP1"].bumps[0].height, roads, chat)
        claims = judge_all(inputs, with_margins=False)
        for cid in CLAIMS:
            row[cid] = claims[cid]["verdict"]
        met = inputs["metrics"][METRIC_SCENARIO]
        for col in _metric_columns():
            c, k, s = col.split("/")
            row[col] = float(met[c][k][s])
        row["status"] = "built"
        row["error"] = ""
    except Exception as exc:  # noqa: BLE001 - a reading that cannot be built is a result, recorded
        _not_judged(row, "failed", f"{type(exc).__name__}: {exc}")
    return row


def evaluate_rows(indices, params: dict | None = None, all_claims: bool = False) -> list[dict]:
    """The rows of ``indices``, each exactly :func:`~qcar_lib.studies.multiverse.readings.evaluate`'s, in the given order.

    The readings are visited grouped by :func:`sibling_key` (the group's shared passive and LQR
    runs are made once and dropped when it ends); the rows come back in the order of ``indices``.

    Parameters
    ----------
    indices : sequence of int
        Reading numbers (:func:`~qcar_lib.studies.multiverse.readings.reading`).
    params : dict, optional
        Vehicle parameters (``QuarterCarParams`` field -> SI value); default Table 2.1.
    all_claims : bool
        Also run the refined-step cases of C8 and C9.

    Returns
    -------
    list of dict
        One row per index (:func:`~qcar_lib.studies.multiverse.readings.evaluate`).
    """
    from .readings import STRATA, axes, n_readings

    ax = axes()
    per = n_readings() // int(np.prod([len(ax[s]) for s in STRATA]))
    idx = [int(i) for i in indices]
    visit = sorted(range(len(idx)), key=lambda k: (sibling_key(idx[k], per), k))
    rows: list = [None] * len(idx)
    shared: dict = {}
    group = None
    for k in visit:
        g = sibling_key(idx[k], per)
        if g != group:
            shared.clear()
            group = g
        rows[k] = _row(idx[k], params, all_claims, shared)
    return rows
