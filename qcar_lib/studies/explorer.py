"""The explorer (issue 27): move a parameter and see Chapter 5's figures and verdicts change.

Two layers, so that the numbers can be tested without a browser:

* :func:`compute` turns one *setting* (a flat dict of plain values: :data:`THESIS` is the
  literal reading) into everything the explorer shows, through the library's own path:
  :func:`qcar_lib.sim.design.make_design`, :func:`qcar_lib.studies.chapter5.runs.run_scenarios`
  (passive, LQR and PISMC on the three roads of Chapter 5, and PISMC started off the surface),
  :func:`qcar_lib.studies.chapter5.runs.claim_inputs` and :func:`qcar_lib.studies.claims.judge_all`;
  PISMC's force in its terms is :func:`qcar_lib.studies.chapter5.runs.force_decomposition`. There is no
  second implementation of any computation here: a value shown is the library's value.
* :class:`Explorer` builds the ipywidgets app (controls, one Agg figure redrawn in place, the
  table of peaks and RMS, the verdicts of C1-C6 and C10, a status line). A setting that cannot be
  built shows its reason and keeps the last good figures. Renders are coalesced by
  :class:`LatestWins`: a burst of changes renders the latest setting only.

The notebook ``notebooks/E1_explorer.ipynb`` displays :class:`qcar_lib.studies.explorer_app.Explorer`; ``make explore`` serves
it with Voila. The app lives in :mod:`qcar_lib.studies.explorer_app`,
so :func:`compute` works without ipywidgets.
"""

from __future__ import annotations

import os
import time
from collections.abc import MutableMapping
import numpy as np

from . import claims as claims_mod
from .chapter3 import design_dependence
from .chapter5.runs import claim_inputs, force_decomposition, run_scenarios
from ..sim.controllers import C_THESIS, DELTA_THESIS, RHO_THESIS
from ..sim.design import make_design, thesis_roads
from ..model.iso8608 import iso_road, require_road_class
from ..sim.lqr import Q_WEIGHT, R_WEIGHT
from ..sim.metrics import pct_change
from ..model.quarter_car import CRITERIA, QuarterCarParams, vehicle_expectation
from ..sim.observer import GAMMA_THESIS, K_OBS_THESIS
from ..model.options import OPTIONS, Interpretation
from ..model.road import MAX_ROAD_HEIGHT, RP1_HEIGHT, RP1_T1, RP1_T2, Bump, BumpRoad, pothole
from ..model._validate import require_finite, require_finite_positive, require_normal_positive

__all__ = ["limit_blas_threads", "start_from_parameters", "publish", "LIVE_ENV", "THESIS", "CLAIMS_SHOWN", "READINGS", "ROADS", "compute", "summary", "LatestWins",
           "plain_reason", "ISO_SPEED", "ISO_SEED", "c_entries", "c_entries_note"]

#: the claims one setting decides (C7: RP1/RP2 is shown too; C8, C9 need runs of their own)
CLAIMS_SHOWN = ("C1", "C2", "C3", "C4", "C5", "C6", "C10")

#: the options of qcar_lib.model.options with more than one buildable choice (each a dropdown); ``sensors``
#: has its own control under the observer
def _buildable_choices(o) -> list:
    # an option whose literal reading cannot be built (buildable=False with a literal) loses that choice
    return [c for c in (o.choices or ()) if o.buildable or o.literal is None or c != o.literal]


READINGS = tuple(n for n, o in OPTIONS.items() if len(_buildable_choices(o)) > 1 and n != "sensors")

#: the judged road (the scenario ``fig5_1``): the thesis's (option ``fig51_road``), the RP1 bump followed
#: by a pothole, or an ISO 8608 random road
ROADS = ("thesis", "bump_then_pothole", "iso8608")
ISO_SPEED = 20.0  # m/s, speed on the ISO 8608 road (as A2_robustness)
ISO_SEED = 8608  # seed of the ISO road's phases
POTHOLE_DELAY = 1.0  # s, from the start of the bump to the start of the pothole

#: the literal reading of the thesis: the explorer's start and what "reset to the thesis" restores
THESIS = {
    "rho": RHO_THESIS,  # sliding gain of (3.17), Section 5.1.1
    "delta": DELTA_THESIS,  # boundary layer of (3.17), Section 5.1.1
    "C_scale": 1.0,  # -, multiplies the whole sliding-surface row C
    **{f"C{i + 1}": float(c) for i, c in enumerate(C_THESIS[0])},  # Section 5.1.1, "Matrix C"
    "q_weight": Q_WEIGHT,  # LQR Q = q I, (5.3)
    "r_weight": R_WEIGHT,  # LQR R, (5.3)
    "observer_pole_scale": OPTIONS["observer_pole_scale"].default,  # -, option
    "gamma": GAMMA_THESIS,  # -, (4.2), Section 5.1.1
    "K_obs": K_OBS_THESIS,  # -, (4.2), Section 5.1.1
    "sensors": OPTIONS["sensors"].default,
    **QuarterCarParams().as_dict(),  # Table 2.1: kg, kg, N/m, N/m, N s/m
    "road": "thesis",
    "bump_height": RP1_HEIGHT,  # m, eq. (2.26)
    "bump_length": RP1_T2 - RP1_T1,  # s, eq. (2.26): 2.25 s to 2.5 s
    "pothole_depth": 0.05,  # m, the pothole of the road 'bump_then_pothole'
    "iso_class": "C",  # ISO 8608 class of the road 'iso8608'
    "rp2_second_bump_delay": OPTIONS["rp2_second_bump_delay"].default,  # s, option
    "t_end": OPTIONS["t_end"].default,  # s, option
    "dt": OPTIONS["dt"].default,  # s, option
    **{n: OPTIONS[n].default for n in READINGS},
}


_UNITS = {"mb": "kg", "mw": "kg", "kb": "N/m", "kw": "N/m", "cb": "N s/m"}  # Table 2.1's


def _check_setting(setting: dict) -> dict:
    from collections.abc import Mapping

    if not isinstance(setting, Mapping):
        raise TypeError(f"setting must be a dict of names of explorer.THESIS to values; got {setting!r:.200}")
    unknown = sorted(set(setting) - set(THESIS))
    if unknown:
        raise ValueError(f"setting has unknown names {unknown!r:.300}; expected names of explorer.THESIS")
    s = {**THESIS, **setting}
    for name, start in THESIS.items():  # each value of the kind of its start: a number for a number, ...
        v = s[name]
        if isinstance(start, (int, float)) and not isinstance(start, bool):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name} must be a number (like its start {start!r}); got {v!r:.200}")
            try:  # an int beyond a float (10**400) raised a bare OverflowError in the first float() below
                float(v)
            except OverflowError:
                shown = f"{v!r:.60}" if int(v).bit_length() < 4000 else f"an integer of {int(v).bit_length()} bits"
                raise ValueError(f"{name} = {shown}: too large for a float (at most about 1.8e308); expected a "
                                 f"finite number like its start {start!r}") from None
        elif isinstance(start, str) and not isinstance(v, str):
            raise TypeError(f"{name} must be a string (like its start {start!r}); got {v!r:.200}")
    if s["road"] not in ROADS:
        raise ValueError(f"road must be one of {list(ROADS)}; got {s['road']!r:.300}")
    # the vehicle by the notebooks' own rule (mw = 1e9 gave a passive peak of 0 and judged C1 on it)
    for name, nominal in QuarterCarParams().as_dict().items():
        problem = vehicle_expectation(float(s[name]), nominal)
        if problem:
            raise ValueError(f"{name} = {float(s[name])!r} {_UNITS[name]}: expected {problem}")
    # rho as 04_simulations' rule: non-zero (negative is Section 5.1.3's case; 0 drops the switching term
    # of (3.17)); K_obs as both notebooks': > 0 (0 drops the input estimate of (4.2), < 0 reverses it)
    rho = require_finite("rho", s["rho"])
    if rho == 0:
        raise ValueError("rho = 0.0: expected a finite non-zero number (the switching gain of (3.17); negative is "
                         "the case of Section 5.1.3, 0 leaves no switching term)")
    require_normal_positive("K_obs", s["K_obs"])
    # the road's sizes by the explorer's own names, as E1_explorer's parameters check them: a bump of
    # height 0 judged C1-C10 on a flat road, a negative one made C6's limit (a share of the height) negative
    for name in ("bump_height", "pothole_depth"):
        h = require_finite_positive(name, s[name], "m")
        if h > MAX_ROAD_HEIGHT:
            raise ValueError(f"{name} must be at most {MAX_ROAD_HEIGHT:g} m (qcar_lib.model.road.MAX_ROAD_HEIGHT "
                             f"says why; RP1 is {RP1_HEIGHT} m); got {h!r}")
    require_road_class("iso_class", s["iso_class"])
    return s


def _roads(s: dict, interp: Interpretation) -> dict:
    t1, t2 = RP1_T1, RP1_T1 + float(s["bump_length"])
    if not np.isfinite(t2) or t2 <= t1:
        raise ValueError(f"bump_length must be a finite duration > 0 s; got {s['bump_length']!r:.300}")
    # the bump is repeated (RP2) or followed by a pothole at a fixed delay: name the explorer's controls,
    # not the road's internals ("second_bump_delay", "bumps must not overlap")
    for delay, what in ((float(s["rp2_second_bump_delay"]), "rp2_second_bump_delay (RP2's second bump)"),
                        *(((POTHOLE_DELAY, "POTHOLE_DELAY (the pothole of the road 'bump_then_pothole')"),)
                          if s["road"] == "bump_then_pothole" else ())):
        if t2 - t1 > delay:
            raise ValueError(f"bump_length = {float(s['bump_length'])!r} s is longer than {what} = {delay!r} s, so "
                             f"the two would overlap; expected bump_length <= {delay!r} s")
    roads = thesis_roads(interp, float(s["bump_height"]), t1, t2)
    if s["road"] == "bump_then_pothole":
        roads["fig5_1"] = BumpRoad([Bump(float(s["bump_height"]), t1, t2),
                                    pothole(float(s["pothole_depth"]), t1 + POTHOLE_DELAY, t2 + POTHOLE_DELAY)],
                                   name="bump, then a pothole")
    elif s["road"] == "iso8608":
        roads["fig5_1"] = iso_road(s["iso_class"], ISO_SPEED, np.random.default_rng(ISO_SEED), n_components=200)
    return roads


def design_of(setting: dict):
    """The :class:`~qcar_lib.sim.design.Design` and the roads of ``setting`` (names of :data:`THESIS`)."""
    s = _check_setting(setting)
    interp = Interpretation(**{n: s[n] for n in READINGS}, sensors=s["sensors"],
                            observer_pole_scale=float(s["observer_pole_scale"]), t_end=float(s["t_end"]),
                            dt=float(s["dt"]), rp2_second_bump_delay=float(s["rp2_second_bump_delay"]))
    params = QuarterCarParams(**{k: float(s[k]) for k in ("mb", "mw", "kb", "kw", "cb")})
    C = float(s["C_scale"]) * np.array([[float(s[f"C{i}"]) for i in range(1, 6)]])
    design = make_design(params, interp, C=C, rho=float(s["rho"]), delta=float(s["delta"]),
                         q_weight=float(s["q_weight"]), r_weight=float(s["r_weight"]),
                         gamma=float(s["gamma"]), K_obs=float(s["K_obs"]))
    return design, _roads(s, interp)


def compute(setting: dict, timings: dict | None = None) -> dict:
    """Everything the explorer shows for one setting, computed by the library.

    Parameters
    ----------
    setting : dict
        Any subset of :data:`THESIS` (names -> plain values, SI); the rest from :data:`THESIS`.
    timings : dict, optional
        Filled with the seconds spent in ``design``, ``simulations`` and ``verdicts``.

    Returns
    -------
    dict
        ``design``, ``roads`` (scenario -> road), ``sims`` (scenario -> controller -> SimResult, as
        :func:`~qcar_lib.studies.chapter5.runs.run_scenarios` without the rho cases), ``inputs``
        (:func:`~qcar_lib.studies.chapter5.runs.claim_inputs`), ``verdicts`` (claim -> verdict dict of
        :func:`~qcar_lib.studies.claims.judge_all`, for :data:`CLAIMS_SHOWN`), ``forces`` (PISMC's force in
        its terms on the judged road, N, :func:`~qcar_lib.studies.chapter5.runs.force_decomposition`) and
        ``table`` (rows: controller, criterion, peak, RMS, their change against passive in %).

    Raises
    ------
    TypeError
        ``timings`` neither a dict nor None, before any computation.
    ValueError
        A setting that cannot be built (an unstable design, unobservable sensors, a step the
        budget refuses...), with the library's reason; a vehicle parameter outside the notebooks'
        range (:func:`~qcar_lib.model.quarter_car.vehicle_expectation`), ``rho = 0`` or
        ``K_obs <= 0`` (the notebooks' rules), before any simulation.
    qcar_lib.sim.simulate.SimulationDiverged
        A run that diverges (a ``RuntimeError``: e.g. LQR with ``k_sign='as_printed'`` and
        ``gain_source='printed'``); the app shows its reason as for a ValueError.

    Examples
    --------
    >>> v = compute({})                                   # the literal reading
    >>> v["verdicts"]["C2"]["verdict"], round(v["table"][0]["peak"], 2)   # passive peak body acc., m/s^2
    ('reproduced', 8.15)
    """
    if timings is not None and not isinstance(timings, MutableMapping):  # a list raised AttributeError at the end
        raise TypeError(f"timings = {repr(timings)[:200]} ({type(timings).__name__}): expected a dict to fill "
                        "with the seconds of each stage, or None")
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    design, roads = design_of(setting)
    t1 = time.perf_counter()
    sims = run_scenarios(design, roads, include_rho=False)
    t2 = time.perf_counter()
    inputs = claim_inputs(design, sims, float(_check_setting(setting)["bump_height"]), roads)
    verdicts = claims_mod.judge_all(inputs, with_margins=False)
    t3 = time.perf_counter()
    timings.update(design=t1 - t0, simulations=t2 - t1, verdicts=t3 - t2)
    judged = sims["fig5_1"]
    forces = force_decomposition(design, judged["pismc"])
    table = []
    for c in ("passive", "lqr", "pismc"):
        for k in CRITERIA:
            m, base = judged[c].metrics[k], judged["passive"].metrics[k]
            table.append({"controller": c, "criterion": k, "peak": float(m["peak"]), "rms": float(m["rms"]),
                          "peak_vs_passive_pct": float(pct_change(m["peak"], base["peak"])),
                          "rms_vs_passive_pct": float(pct_change(m["rms"], base["rms"]))})
    return {"design": design, "roads": roads, "sims": sims, "inputs": inputs,
            "verdicts": {c: verdicts[c] for c in CLAIMS_SHOWN}, "forces": forces, "table": table,
            "c_entries": c_entries(design)}


def c_entries(design) -> dict:
    """Which entries of the sliding surface C can change the runs of ``design`` (issue 25, section 10).

    From the loop's structure, by :func:`qcar_lib.studies.chapter3.design_dependence`: an entry
    ``C_j`` enters only where B, D, the observer's gain or a model mismatch has a row j.

    Parameters
    ----------
    design : Design
        From :func:`qcar_lib.sim.design.make_design` (the explorer's :func:`design_of`).

    Returns
    -------
    dict
        ``observed`` and ``full_state`` (the loop as the explorer runs it, with the observer, and the
        full-state loop): each maps ``inert``, ``observer_only`` and ``live`` to lists of names
        ``'C1'``..``'C5'``.
    """
    out = {}
    for key, observed in (("observed", design.observer is not None), ("full_state", False)):
        dep = design_dependence(design, observed=observed)
        out[key] = {k: [f"C{j + 1}" for j in dep[k]] for k in ("inert", "observer_only", "live")}
    return out


def c_entries_note(entries: dict) -> str:
    """One line for a reader, beside the C controls, from :func:`c_entries` (plain text)."""
    obs, full = entries["observed"], entries["full_state"]
    parts = []
    if obs["inert"]:
        parts.append(f"{', '.join(obs['inert'])}: no effect on these runs (no row of B, D or the observer's gain)")
    if obs["observer_only"]:
        verb = "acts" if len(obs["observer_only"]) == 1 else "act"
        parts.append(f"{', '.join(obs['observer_only'])}: {verb} only through the observer's correction"
                     + (" (no effect at all in the full-state loop)" if set(obs["observer_only"]) <= set(full["inert"])
                        else ""))
    if not parts:
        return "Every entry of C can change these runs (" + ", ".join(obs["live"]) + " live)."
    return "; ".join(parts) + ". Live: " + (", ".join(obs["live"]) or "none") + "."


def summary(view: dict) -> dict:
    """The key numbers of a :func:`compute` result as plain values (for results/E1_explorer.json)."""
    return {"verdicts": {c: v["verdict"] for c, v in view["verdicts"].items()},
            "table": view["table"],
            "max_abs_sigma": float(view["inputs"]["sigma"]["max_abs"]),
            "force_peaks_N": {k: float(np.max(np.abs(v))) for k, v in view["forces"].items()
                              if k != "total_minus_u"}}


def limit_blas_threads(n: int = 1) -> int | None:
    """Set numpy's OpenBLAS to ``n`` threads in this process, after numpy is loaded.

    ``OPENBLAS_NUM_THREADS`` is read once, when numpy loads; a notebook's first cell runs after
    that, so this calls OpenBLAS's own setter (through ctypes, in the library numpy ships).
    ``make explore`` and ``make lab`` also set the variable for their kernels.

    Returns
    -------
    int or None
        The thread count OpenBLAS reports afterwards; None when no OpenBLAS setter is found.
    """
    import ctypes
    import glob

    import numpy

    libs = glob.glob(os.path.join(os.path.dirname(os.path.dirname(numpy.__file__)), "numpy.libs", "*openblas*"))
    for path in libs:
        lib = ctypes.CDLL(path)
        for setter, getter in (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
                               ("openblas_set_num_threads", "openblas_get_num_threads")):
            if hasattr(lib, setter):
                getattr(lib, setter)(int(n))
                return int(getattr(lib, getter)())
    return None


def start_from_parameters(values: dict) -> dict:
    """The explorer's start setting from the checked parameters of ``E1_explorer`` (``C`` -> ``C1``..``C5``).

    Parameters
    ----------
    values : dict
        ``params.check('E1_explorer', ...).values``: names of :data:`THESIS`, ``C`` a list of 5
        floats, and ``quick`` (ignored: the explorer's runs are short).

    Returns
    -------
    dict
        A setting for :func:`compute` / :class:`Explorer`.
    """
    out = {k: v for k, v in values.items() if k not in ("C", "quick")}
    C = list(values.get("C", C_THESIS[0]))
    if len(C) != 5:
        raise ValueError(f"C must hold 5 entries; got {C!r:.300}")
    out.update({f"C{i + 1}": float(c) for i, c in enumerate(C)})
    _check_setting(out)
    return out


#: set by ``make explore``: the notebook runs as a live app and publishes nothing
LIVE_ENV = "QCAR_EXPLORE"


def publish(app) -> object:
    """Save the default view of ``app`` (figure e1.1 and results/E1_explorer.json) unless live.

    Under ``make figures`` and the tests the explorer renders its start state headlessly and
    publishes it like every notebook; served by ``make explore`` (:data:`LIVE_ENV` set) it writes
    nothing. Returns the figure to show (or None when live).
    """
    from ..publish import outputs

    if os.environ.get(LIVE_ENV):
        return None
    if app.view is None:
        raise ValueError(f"the explorer's start setting could not be built: {app.error}")
    outputs.save_figure(app.figure.fig, "e1", 1, "explorer")
    outputs.write_results("E1_explorer", {"start": app.setting(), **summary(app.view)})
    return app.figure.fig


def plain_reason(exc: BaseException) -> str:
    """One paragraph saying why a setting cannot be built (the library's message, no traceback)."""
    msg = " ".join(str(exc).split()) or type(exc).__name__
    return f"This setting cannot be built: {msg[:600]}"


class LatestWins:
    """Coalesce a burst of settings so that only the latest is rendered.

    ``submit(setting)`` records the setting under a new generation number and asks ``schedule``
    to call :meth:`flush` later, once per burst; :meth:`flush` renders the latest setting only,
    and skips it when nothing newer arrived since the last render. In a kernel, ``schedule`` is
    the event loop's ``call_soon``: widget events already queued are handled (each only a
    ``submit``) before the render, so a burst gives at most two renders, the second of the latest
    setting (the first change of a burst may render before the rest arrive; measured in
    tests/test_explorer_browser.py), never a queue of stale ones.

    Parameters
    ----------
    render : callable
        ``render(setting)``, the expensive step.
    schedule : callable, optional
        ``schedule(callback)``; by default the running asyncio loop's ``call_soon``, or an
        immediate call when no loop runs.
    """

    def __init__(self, render, schedule=None):
        self.render = render
        self.schedule = schedule or _default_schedule
        self.generation = 0
        self.rendered = 0
        self.latest = None
        self._pending = False

    def submit(self, setting: dict) -> int:
        """Record ``setting`` as the latest; returns its generation."""
        self.generation += 1
        self.latest = dict(setting)
        if not self._pending:
            self._pending = True
            self.schedule(self.flush)
        return self.generation

    def flush(self) -> None:
        """Render the latest setting if it is newer than the last rendered."""
        self._pending = False
        if self.generation == self.rendered:
            return
        gen, setting = self.generation, self.latest
        self.rendered = gen
        self.render(setting)


def _default_schedule(callback):
    import asyncio

    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        try:
            loop = asyncio.get_event_loop()
        except RuntimeError:
            loop = None
    if loop is not None and loop.is_running():
        loop.call_soon(callback)
    else:
        callback()

