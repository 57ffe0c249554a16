"""Which entries of C can matter (issue 25, section 10): the derivation of qcar_lib.studies.chapter3 against simulation.

Reference values: the issue's measurements, doubling one entry of the thesis's C (Section 5.1.1) at a
time on the Fig 5.1 road at the literal reading: PISMC's peak body acceleration 7.0184 -> 7.0296,
6.9758, 7.0184, 7.0184, 7.1355 m/s^2.
"""

import numpy as np
import pytest

from qcar_lib.studies import chapter3
from qcar_lib.sim.design import make_design, thesis_roads


@pytest.fixture(scope="module")
def setup():
    d = make_design()
    return d, thesis_roads(d.interp)["fig5_1"]


def test_derivation_names_the_displacement_entries_inert_in_the_full_state_loop(setup):
    d, _ = setup
    dep = chapter3.design_dependence(d, observed=False)
    assert dep["inert"] == [2, 3] and dep["live"] == [0, 1, 4]
    assert [e["channels"] for e in dep["entries"]] == [["CB"], ["CB"], [], [], ["CD"]]


def test_doubling_an_entry_matches_the_issue_values_and_the_observer_only_class(setup):
    d, road = setup
    r = chapter3.perturbed_runs(d, road, observed=True)
    assert r["base"]["peak_body_acceleration"] == pytest.approx(7.0184, abs=1e-4)
    assert [x["peak_body_acceleration"] for x in r["rows"]] == pytest.approx([7.0296, 6.9758, 7.0184, 7.0184, 7.1355],
                                                                             abs=1e-4)
    assert [x["effect"] for x in r["rows"]] == ["live", "live", "observer correction only",
                                                "observer correction only", "live"]
    # the observer's correction is a real but small channel: far below every live entry's change
    small = max(x["max_rel_change"] for x in r["rows"] if x["effect"] != "live")
    assert 0 < small < 1e-4 < min(x["max_rel_change"] for x in r["rows"] if x["effect"] == "live")
    assert chapter3.dependence_check(r) == []


def test_full_state_inert_entries_leave_the_run_unchanged_to_rounding_and_live_ones_do_not(setup):
    d, road = setup
    r = chapter3.perturbed_runs(d, road, observed=False)
    assert chapter3.dependence_check(r) == []
    assert all(x["max_rel_change"] <= chapter3.ROUNDING_TOL for x in r["rows"] if x["effect"] == "none")
    assert all(x["max_rel_change"] > 1e-3 for x in r["rows"] if x["effect"] == "live")


def test_a_b_with_a_row_on_xb_makes_that_entry_live(setup):
    # the case built to break the derivation: B with a (small) row on xb; the fixed list [xb, xw] would be wrong
    d, road = setup
    B = d.B.copy()
    B[2, 0] = 1e-4
    r = chapter3.perturbed_runs(d, road, observed=False, B=B)
    assert r["prediction"]["inert"] == [3] and 2 in r["prediction"]["live"]
    assert r["rows"][2]["max_rel_change"] > 1e-3
    assert chapter3.dependence_check(r) == []
    # and the check itself rejects a wrong prediction: claim C3 has no effect under this B
    wrong = {**r, "rows": [dict(x, effect="none") if x["index"] == 2 else x for x in r["rows"]]}
    assert chapter3.dependence_check(wrong) and "C3 (xb): predicted no effect" in chapter3.dependence_check(wrong)[0]


def test_the_loop_depends_on_c_rho_delta_only_through_the_invariants(setup):
    # full state: CD/CB, rho/|CB| and delta/|CB|. Scaling (C, rho, delta) together, or moving C1 and C2 with CB
    # kept, leaves the run unchanged; moving them with CB changed does not
    d, road = setup
    C, rho, delta = d.pismc.C, d.pismc.rho, d.pismc.delta
    mb, mw = d.params.mb, d.params.mw
    same_cb = C + np.array([[100.0, 100.0 * mw / mb, 0, 0, 0]])
    other_cb = C + np.array([[100.0, -100.0 * mw / mb, 0, 0, 0]])
    r = chapter3.variant_runs(d, road, [(C, rho, delta), (3 * C, 3 * rho, 3 * delta), (same_cb, rho, delta),
                                        (other_cb, rho, delta)], observed=False)
    changes = [x["max_rel_change"] for x in r["rows"]]
    assert changes[1] <= chapter3.ROUNDING_TOL and changes[2] <= chapter3.ROUNDING_TOL
    assert changes[3] > 1e-3
    inv = [chapter3.sliding_dependence(d.A, d.B, d.D, c, rr, dl)["invariants"] for c, rr, dl in
           [(C, rho, delta), (same_cb, rho, delta), (other_cb, rho, delta)]]
    assert inv[1]["CD_over_CB"] == pytest.approx(inv[0]["CD_over_CB"], rel=1e-12)
    assert abs(inv[2]["CD_over_CB"] - inv[0]["CD_over_CB"]) > 1.0


def test_bad_input_is_rejected_by_name(setup):
    d, _ = setup
    with pytest.raises(ValueError, match="delta must be a finite positive number"):
        chapter3.sliding_dependence(d.A, d.B, d.D, d.pismc.C, 3.0, -1.0)
    with pytest.raises(ValueError, match="C gives CB = 0.0"):
        chapter3.sliding_dependence(d.A, d.B, d.D, np.zeros((1, 5)), 3.0, 15.0)


def test_a1_holds_the_entries_that_are_not_live_at_their_start(setup):
    from qcar_lib.studies import tuning as appendix_a1

    d, _ = setup
    assert appendix_a1.inert_c_parameters(d) == ("C3", "C4")
    roads = appendix_a1.tuning_roads()[:2]
    spec = appendix_a1.CostSpec(t_end=3.0, dt=0.005)
    res = appendix_a1.tune_pismc(d, roads, spec, starts=1, maxfev=12, fixed=("C3", "C4"))
    assert res["fixed"] == ("C3", "C4")
    assert res["theta"][2] == res["theta"][3] == 0.0
    assert res["best"]["values"]["C"][2:4].tolist() == d.pismc.C[0, 2:4].tolist()
    assert np.any(res["theta"][[0, 1, 4, 5, 6, 7]] != 0.0)  # the live ones were searched
    with pytest.raises(ValueError, match="fixed must name some"):
        appendix_a1.tune_pismc(d, roads, spec, starts=1, maxfev=2, fixed=("C9",))
