"""The readings of the multiverse (Appendix A3): its axes, their numbering and order, one reading judged.

Below :mod:`qcar_lib.appendix_a3` (the A3_multiverse notebook's study and its command line):
:func:`axes` lists every axis (each interpretation option with a list of choices, and the
numerical choices of :data:`NUMERIC_LEVELS`); :func:`reading` and :func:`reading_index` number the
readings in the mixed radix of the axes; :func:`reading_order` visits them in a seeded, stratified
order; :func:`evaluate` designs, simulates and judges one reading exactly as Chapter 5 does
(:func:`qcar_lib.chapter5.compute`), and :func:`evaluate_chunk` is the task a Dask worker runs.
"""

from __future__ import annotations

import math

import numpy as np

from .claims import CLAIMS
from .model import CRITERIA, QuarterCarParams
from .options import OPTIONS, Interpretation
from ._validate import require_index

__all__ = ["NUMERIC_LEVELS", "STRATA", "FIXED", "METRIC_SCENARIO", "METRIC_CONTROLLERS", "FAILED", "axes",
           "n_readings", "reading", "reading_index", "reading_order", "evaluate", "evaluate_chunk", "failed_rows"]

#: numerical choices swept by the multiverse (the values, in the option's unit), beside the default
NUMERIC_LEVELS: dict[str, tuple] = {
    "observer_pole_scale": (2.0, 4.0, 6.0, 10.0),  # -, the usual 2-6x rule and beyond
    "rp2_second_bump_delay": (0.25, 0.5, 1.0, 2.0),  # s, overlapping to well apart
    "t_end": (3.0, 5.0, 10.0),  # s, before RP2's second bump ends, the default, long settling
}
#: options whose combinations stratify the order (they decide the performance claims)
STRATA = ("k_sign", "disturbance_estimate")
#: options the multiverse does not vary: the integrator's step is a numerical setting, not a reading
FIXED = ("dt",)
#: the controllers and scenario of the key metrics stored per reading
METRIC_SCENARIO = "fig5_1"
METRIC_CONTROLLERS = ("passive", "lqr", "pismc")
#: verdict stored for a reading that could not be built or simulated
FAILED = "failed"


def axes() -> dict[str, tuple]:
    """Every axis of the multiverse: option name -> its levels, strata first.

    Interpretation options with choices take all of them (from
    :data:`~qcar_lib.options.OPTIONS`); numerical options take
    :data:`NUMERIC_LEVELS`. The order of the axes fixes the numbering of
    readings (mixed radix, the first axis most significant).

    Examples
    --------
    >>> ax = axes()
    >>> list(ax)[:2]
    ['k_sign', 'disturbance_estimate']
    >>> ax["t_end"]
    (3.0, 5.0, 10.0)
    """
    out: dict[str, tuple] = {}
    for name in STRATA:
        out[name] = tuple(OPTIONS[name][0])
    for name, (choices, _, _) in OPTIONS.items():
        if name in out or name in FIXED:
            continue
        if choices is not None:
            out[name] = tuple(choices)
        elif name in NUMERIC_LEVELS:
            out[name] = tuple(float(v) for v in NUMERIC_LEVELS[name])
    return out


def n_readings() -> int:
    """The size of the full factorial (the product of the axes' level counts)."""
    return math.prod(len(v) for v in axes().values())


def reading(index: int) -> dict:
    """The reading numbered ``index`` (mixed radix over :func:`axes`): option -> value.

    Examples
    --------
    >>> r = reading(0)
    >>> r["k_sign"] == axes()["k_sign"][0]
    True
    """
    ax = axes()
    index = require_index("index", index, math.prod(len(v) for v in ax.values()))
    out = {}
    for name, levels in reversed(list(ax.items())):
        index, k = divmod(index, len(levels))
        out[name] = levels[k]
    return {name: out[name] for name in ax}


def reading_index(values: dict) -> int:
    """Inverse of :func:`reading`: the number of the reading with these option values."""
    ax = axes()
    missing = [k for k in ax if k not in values]
    if missing:
        raise ValueError(f"reading needs a value for every axis; missing {missing}")
    index = 0
    for name, levels in ax.items():
        if values[name] not in levels:
            raise ValueError(f"{name} must be one of {list(levels)}; got {values[name]!r}")
        index = index * len(levels) + levels.index(values[name])
    return index


def reading_order(seed: int = 2005) -> np.ndarray:
    """Every reading number once, in the seeded, stratified order (see :mod:`qcar_lib.appendix_a3`).

    Parameters
    ----------
    seed : int
        Seed of the permutations (``numpy.random.default_rng``), >= 0.

    Returns
    -------
    numpy.ndarray of int64, shape (n_readings(),)
        ``order[k]`` is the reading visited at position ``k``.

    Examples
    --------
    >>> o = reading_order(1)
    >>> len(o) == n_readings() and len(set(o[:1000].tolist())) == 1000
    True
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer; got {seed!r}")
    ax = axes()
    n_strata = math.prod(len(ax[s]) for s in STRATA)
    per = n_readings() // n_strata  # the strata axes are the most significant digits
    rng = np.random.default_rng(int(seed))
    perms = np.stack([rng.permutation(per) for _ in range(n_strata)])  # (strata, per)
    k = np.arange(n_strata * per, dtype=np.int64)
    stratum = k % n_strata
    return stratum * per + perms[stratum, k // n_strata]


def _metric_columns() -> list[str]:
    return [f"{c}/{k}/{s}" for c in METRIC_CONTROLLERS for k in CRITERIA for s in ("peak", "rms")]


def evaluate(index: int, params: dict | None = None, all_claims: bool = False) -> dict:
    """Design, simulate and judge one reading; one row (never raises for a reading that fails).

    Parameters
    ----------
    index : int
        Reading number (:func:`reading`).
    params : dict, optional
        Vehicle parameters (``QuarterCarParams`` field -> SI value); default Table 2.1.
    all_claims : bool
        Also run the refined-step cases of C8 and C9 (else those two are "not testable").

    Returns
    -------
    dict
        ``index``, every axis value, ``C1`` ... ``C10`` (a verdict of
        :data:`~qcar_lib.claims.VERDICTS`, or ``"failed"``), the peak and RMS of the
        three criteria for passive, LQR and PISMC on the Fig 5.1 road
        (``"<controller>/<criterion>/<peak|rms>"``, SI; NaN when failed) and
        ``error`` (empty, or the exception's type and message).
    """
    from . import chapter5

    values = reading(index)
    row: dict = {"index": int(index), **values, "all_claims": bool(all_claims)}
    try:
        p = QuarterCarParams(**(params or {}))
        interp = Interpretation(**values)
        res = chapter5.compute(p, interp, include_rho=all_claims, include_chattering=all_claims)
        for cid in CLAIMS:
            row[cid] = res["claims"][cid]["verdict"]
        met = res["inputs"]["metrics"][METRIC_SCENARIO]
        for col in _metric_columns():
            c, k, s = col.split("/")
            row[col] = float(met[c][k][s])
        row["error"] = ""
    except Exception as exc:  # noqa: BLE001 - a reading that cannot be built is a result, recorded
        for cid in CLAIMS:
            row[cid] = FAILED
        for col in _metric_columns():
            row[col] = float("nan")
        row["error"] = f"{type(exc).__name__}: {exc}"[:300]
    return row


def evaluate_chunk(indices, params: dict | None = None, all_claims: bool = False) -> list[dict]:
    """:func:`evaluate` each of ``indices`` with one numba and BLAS thread (no oversubscription)."""
    try:
        import numba
        saved = numba.get_num_threads()
        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - numba is a dependency
        numba, saved = None, None
    try:
        return [evaluate(int(i), params, all_claims) for i in indices]
    finally:
        if numba is not None:
            numba.set_num_threads(saved)


def failed_rows(indices, message: str, all_claims: bool) -> list[dict]:
    """Rows for ``indices`` whose task died: every claim ``failed``, NaN metrics, ``message`` as the error."""
    rows = []
    for i in indices:
        row = {"index": int(i), **reading(int(i)), "all_claims": bool(all_claims)}
        row.update({cid: FAILED for cid in CLAIMS})
        row.update({col: float("nan") for col in _metric_columns()})
        row["error"] = message[:300]
        rows.append(row)
    return rows
