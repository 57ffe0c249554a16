"""Appendix A1: the cost is what it says, and the optimiser improves a deliberately poor design."""

import numpy as np
import pytest

from qcar_lib.studies import tuning as appendix_a1
from qcar_lib.model.road import rp1
from qcar_lib.sim.design import make_design

SPEC = appendix_a1.CostSpec(t_end=4.0)


@pytest.fixture(scope="module")
def setup():
    design = make_design()
    roads = [rp1(), rp1(0.05)]
    return design, roads, appendix_a1.passive_metrics(design, roads, SPEC)


def test_passive_scores_the_sum_of_the_weights(setup):
    # passive against itself: every ratio is 1, no constraint is active (peak travel 8.5 cm < 10 cm)
    design, roads, passive = setup
    from qcar_lib.sim.loop import build_loop

    loop = build_loop(design.passive, design.params, None, "none")
    c = appendix_a1.evaluate(loop, roads, passive, SPEC)
    assert c["J"] == pytest.approx(SPEC.w_acc + SPEC.w_wheel, rel=1e-12)


def test_constraint_penalty_is_quadratic_in_the_excess(setup):
    design, roads, passive = setup
    tight = appendix_a1.CostSpec(t_end=4.0, travel_limit=0.05, penalty=1.0)
    from qcar_lib.sim.loop import build_loop

    c = appendix_a1.evaluate(build_loop(design.passive, design.params, None, "none"), roads, passive, tight)
    peaks = passive["suspension_travel"]["peak"]
    expected = 2.0 + np.sum(np.maximum(0, peaks / 0.05 - 1) ** 2)  # hand-computed from the definition
    assert c["J"] == pytest.approx(expected, rel=1e-12)


def test_optimiser_improves_a_deliberately_poor_C(setup):
    design, roads, passive = setup
    # a poor start: C(3), C(4) ten times too small, C(5) ten times too large (log factors on the thesis C)
    poor = {"C": design.pismc.C[0] * np.array([1, 1, 0.1, 0.1, 10.0]), "rho": 3.0, "delta": 15.0, "gamma": 1.5}
    start = appendix_a1.pismc_cost(design, np.zeros(8), roads, SPEC, base=poor, passive=passive)["J"]
    res = appendix_a1.tune_pismc(design, roads, SPEC, starts=1, maxfev=40, base=poor)
    assert np.isfinite(start) and res["best"]["J"] < start - 1e-3
    assert res["start"]["J"] == pytest.approx(start, rel=1e-12)


def test_infeasible_parameters_cost_infinity_not_an_exception(setup):
    design, roads, passive = setup
    # C orthogonal to B makes CB = 0: the design is infeasible, the optimiser must see J = inf
    B = design.B[:, 0]
    C = np.array([1.0, B[0] / -B[1], 5.0, 5.0, 5.0])  # C . B = 0
    base = {"C": C, "rho": 3.0, "delta": 15.0, "gamma": 1.5}
    out = appendix_a1.pismc_cost(design, np.zeros(8), roads, SPEC, base=base, passive=passive)
    assert out["J"] == np.inf and "CB" in out["error"]


def test_bad_tuning_arguments_are_refused(setup):
    design, roads, _ = setup
    with pytest.raises(ValueError, match="starts"):
        appendix_a1.tune_pismc(design, roads, SPEC, starts=0)
    with pytest.raises(ValueError, match="maxfev"):
        appendix_a1.tune_lqr(design, roads, SPEC, maxfev=0)
