"""Chapter 2 (notebook ``01_model``): the quarter-car model against the printed matrices, its ranks, a passive run.

The model itself (parameters of Table 2.1, the matrices of (2.11) and (2.24),
the modes and the transmissibility) is :mod:`qcar_lib.model.quarter_car`, shared by every
chapter; this module holds the chapter's checks of what the thesis prints:
the matrices of (5.1)/(5.2) entry by entry (:func:`compare_with_printed`), the
structural ranks behind "mismatched" in (2.24) (:func:`structural_ranks`,
:func:`mismatch_ranks`), and the passive car on a road (:func:`passive_run`).
"""

from __future__ import annotations

import numpy as np

from ..model.quarter_car import QuarterCarParams, active_matrices, criteria_matrices, passive_matrices

__all__ = ["PRINTED_A_PASSIVE", "PRINTED_A_ACTIVE", "PRINTED_B_ACTIVE", "PRINTED_F_PASSIVE", "compare_with_printed",
           "mismatch_ranks", "structural_ranks", "passive_run"]


# --- Reference values printed in the thesis (eqs. 5.1 and 5.2, Section 5.1) ---
# Entries as printed, rounded by the thesis to three significant figures.
PRINTED_A_PASSIVE = np.array(
    [
        [-3.45, 3.45, -58.0, 58.0],  # eq. (5.1), row 1
        [16.9, -16.9, 285.0, -3510.0],  # eq. (5.1), row 2
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
    ]
)


PRINTED_F_PASSIVE = np.array([[0.0], [3220.0], [0.0], [0.0]])  # eq. (5.1)


PRINTED_A_ACTIVE = np.array(
    [
        [-3.45, 3.45, -58.0, 58.0, 0.0],  # eq. (5.2)
        [16.9, -16.9, 285.0, -3510.0, 3220.0],  # eq. (5.2)
        [1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)


# eq. (5.2) prints B(1) = 0.0345; 1/290 = 0.00345 (a factor-10 typo, docs/thesis.md).
PRINTED_B_ACTIVE = np.array([[0.0345], [-0.0169], [0.0], [0.0], [0.0]])


def _printed_tolerance(printed: np.ndarray) -> np.ndarray:
    """Half a unit in the last printed digit of three significant figures."""
    mag = np.where(printed == 0, 1.0, np.abs(printed))
    exponent = np.floor(np.log10(mag))
    tol = 0.5 * 10.0 ** (exponent - 2)
    return np.where(printed == 0, 1e-12, tol)  # zeros are structural, hence exact


def compare_with_printed(p: QuarterCarParams = QuarterCarParams()) -> list[dict]:
    """Entry-by-entry comparison of the computed matrices with eqs. (5.1)/(5.2).

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    list of dict
        One row per matrix entry: ``matrix``, ``row``, ``col`` (1-based),
        ``computed``, ``printed``, ``tolerance`` (half a unit of the last printed
        digit) and ``agrees`` (bool). The B typo of (5.2) shows as a disagreement.

    Examples
    --------
    >>> rows = compare_with_printed()
    >>> len(rows)                                  # 16 + 4 + 25 + 5 entries
    50
    >>> [(r["matrix"], r["row"], r["col"]) for r in rows if not r["agrees"]]
    [('B (5.2)', 1, 1)]
    """
    A, B, _ = active_matrices(p)
    Ap, Fp = passive_matrices(p)
    rows = []
    for name, comp, printed in (
        ("A_p (5.1)", Ap, PRINTED_A_PASSIVE),
        ("F_p (5.1)", Fp, PRINTED_F_PASSIVE),
        ("A (5.2)", A, PRINTED_A_ACTIVE),
        ("B (5.2)", B, PRINTED_B_ACTIVE),
    ):
        tol = _printed_tolerance(printed)
        for (i, j), value in np.ndenumerate(comp):
            rows.append(
                dict(matrix=name, row=i + 1, col=j + 1, computed=float(value),
                     printed=float(printed[i, j]), tolerance=float(tol[i, j]),
                     agrees=bool(abs(value - printed[i, j]) <= tol[i, j]))
            )
    return rows


def mismatch_ranks(p: QuarterCarParams = QuarterCarParams()) -> dict:
    """The mismatched-condition ranks of eq. (2.24): rank[B] and rank[B, D].

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    dict
        ``rank_B``, ``rank_BD`` (int) and ``mismatched`` (bool: the road does not enter through ``B``).

    Examples
    --------
    >>> mismatch_ranks()
    {'rank_B': 1, 'rank_BD': 2, 'mismatched': True}
    """
    _, B, D = active_matrices(p)
    rb = int(np.linalg.matrix_rank(B))
    rbd = int(np.linalg.matrix_rank(np.hstack([B, D])))
    return {"rank_B": rb, "rank_BD": rbd, "mismatched": rb != rbd}


def structural_ranks(p: QuarterCarParams = QuarterCarParams()) -> dict:
    """Controllability of (A, B) and observability of (A, criteria) for the active model.

    Parameters
    ----------
    p : QuarterCarParams, optional
        Plant parameters (SI); Table 2.1 by default.

    Returns
    -------
    dict
        ``rank_ctrb_AB``, ``rank_obsv_A_criteria`` and the state count ``n``.

    Examples
    --------
    The road mode (eigenvalue 0) is neither controllable by ``u`` nor seen by the criteria:

    >>> structural_ranks()
    {'rank_ctrb_AB': 4, 'rank_obsv_A_criteria': 4, 'n': 5}
    """
    A, B, _ = active_matrices(p)
    Cy, _ = criteria_matrices(p)
    import control as ct  # imported where used: `import control` costs ~0.8 s (scipy.signal, pyplot)

    return {"rank_ctrb_AB": int(np.linalg.matrix_rank(ct.ctrb(A, B))),
            "rank_obsv_A_criteria": int(np.linalg.matrix_rank(ct.obsv(A, Cy))), "n": 5}


def passive_run(p: QuarterCarParams, road, t_end: float, dt: float):
    """The passive car (no actuator) on ``road``: the run behind Figs 2.3 and 2.b1-2.b3.

    Parameters
    ----------
    p : QuarterCarParams
        The car (Table 2.1 by default in the notebook).
    road : RoadProfile
        E.g. :func:`qcar_lib.model.road.rp1` (eq. 2.26).
    t_end, dt : float
        Span and step, s.

    Returns
    -------
    SimResult
        Without a batch axis (:func:`qcar_lib.sim.simulate.simulate`).

    Examples
    --------
    >>> from qcar_lib.studies.chapter2 import passive_run
    >>> from qcar_lib.model.quarter_car import QuarterCarParams
    >>> from qcar_lib.model.road import rp1
    >>> res = passive_run(QuarterCarParams(), rp1(), t_end=3.0, dt=1e-3)
    >>> round(res.metrics["body_acceleration"]["peak"], 2), float(res.u.max())   # m/s^2, N
    (8.15, 0.0)
    """
    from ..sim.controllers import Passive
    from ..sim.loop import build_loop
    from ..sim.simulate import simulate

    return simulate(build_loop(Passive(), p, disturbance_estimate="none"), road, t_end=t_end, dt=dt)


# --------------------------------------------------------------------------------------------
# The notebook's verdicts, computed and worded here (issue 26: the notebook calls and shows)
# --------------------------------------------------------------------------------------------

__all__ += ["printed_comparison_text", "model_text"]


def printed_comparison_text(rows: list[dict], p: QuarterCarParams = QuarterCarParams()) -> str:
    """The notebook's sentence on :func:`compare_with_printed`: the disagreements and what B(1) is.

    Parameters
    ----------
    rows : list of dict
        :func:`compare_with_printed` of ``p``.
    p : QuarterCarParams
        The plant compared (its values are quoted).

    Returns
    -------
    str
        Markdown: the count of disagreements, each entry, and, when the rows hold the entry B(1,1),
        its ratio to the computed ``1/m_b`` (named the factor-10 typo of (5.2) when that ratio is 10
        within 0.1).

    Examples
    --------
    >>> text = printed_comparison_text(compare_with_printed())
    >>> text[:40], "the factor-10 typo of (5.2)" in text
    ('**1 disagreement(s) of 50 entries** (m_b', True)
    """
    disagree = [r for r in rows if not r["agrees"]]
    b1 = next((r for r in rows if r["matrix"].startswith("B") and r["row"] == 1 and r["col"] == 1), None)
    text = (f"**{len(disagree)} disagreement(s) of {len(rows)} entries** (m_b = {p.mb:g} kg, m_w = {p.mw:g} kg, "
            f"k_b = {p.kb:g} N/m, k_w = {p.kw:g} N/m, c_b = {p.cb:g} N s/m): "
            + "; ".join(f"{r['matrix']}[{r['row']},{r['col']}] computed {r['computed']:.5g}, printed {r['printed']:.5g}"
                        for r in disagree) + ".")
    if b1 is not None:
        ratio = b1["printed"] / b1["computed"]
        text += (f" The printed B(1) = {b1['printed']:.4g} is {ratio:.3g} times the computed 1/m_b = {b1['computed']:.4g}"
                 + (": the factor-10 typo of (5.2) (docs/thesis.md, Chapter 2)." if abs(ratio - 10) < 0.1 else "."))
    return text


def model_text(modes: dict, mismatch: dict) -> str:
    """The notebook's sentence on the two modes of the passive car and the mismatched condition.

    Parameters
    ----------
    modes : dict
        :func:`qcar_lib.model.quarter_car.modal_properties`: ``natural_frequencies_hz`` and ``damping_ratios``,
        each ``{'body', 'wheel'}`` (Hz, -).
    mismatch : dict
        :func:`mismatch_ranks` (its ``mismatched``, bool).

    Returns
    -------
    str
        Markdown, starting "**This run:**".

    Examples
    --------
    >>> m = {"natural_frequencies_hz": {"body": 1.2, "wheel": 9.5}, "damping_ratios": {"body": 0.3, "wheel": 0.2}}
    >>> model_text(m, {"mismatched": False}).endswith("the model is **not** mismatched, unlike (2.24).")
    True
    """
    fn, zeta = modes["natural_frequencies_hz"], modes["damping_ratios"]
    return (f"**This run:** body mode {fn['body']:.3g} Hz (damping ratio {zeta['body']:.3g}), wheel hop "
            f"{fn['wheel']:.3g} Hz (damping ratio {zeta['wheel']:.3g}); the model is "
            + ("mismatched, as (2.24) states." if mismatch.get("mismatched") else "**not** mismatched, unlike (2.24)."))
