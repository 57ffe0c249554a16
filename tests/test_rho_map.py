"""The claims over rho (issue 25, section 4): the map is the ledger's rule on the ledger's runs at each rho.

Reference values: the issue's own measurements at the literal reading on the Fig 5.1 road (PISMC's
peak body acceleration, max |sigma| and the share of the run inside the layer at rho = 3, 300,
3000, 30000; LQR 9.45 and passive 8.15 m/s^2).
"""

import re
from pathlib import Path

import numpy as np
import pytest

from qcar_lib.studies.chapter5 import study as chapter5, rho_map
from qcar_lib.studies.chapter5.runs import run_scenarios
from qcar_lib.sim.design import make_design, thesis_roads
from qcar_lib.model.quarter_car import QuarterCarParams
from qcar_lib.model.options import literal_interpretation

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def base():
    interp = literal_interpretation()
    roads = thesis_roads(interp)
    sims = run_scenarios(make_design(), roads, include_rho=False)
    return interp, roads, sims


def _point(base, rho, delta=15.0):
    interp, roads, sims = base
    return rho_map.map_point(QuarterCarParams(), interp, rho, delta, sims, roads, 0.1)


@pytest.mark.parametrize("rho, peak, max_sigma, inside", [(3.0, 7.02, 572, 0.45), (300.0, 7.17, 542, 0.87),
                                                          (3000.0, 8.75, 304, 0.94), (30000.0, 10.78, 5.3, 1.00)])
def test_map_point_matches_the_issue_reference_values(base, rho, peak, max_sigma, inside):
    p = _point(base, rho)
    assert p["error"] == ""
    assert p["pismc"]["body_acceleration"]["peak"] == pytest.approx(peak, abs=0.006)
    assert p["max_abs_sigma"] == pytest.approx(max_sigma, rel=0.01)
    assert p["fraction_inside"] == pytest.approx(inside, abs=0.006)


def test_map_point_at_the_design_rho_gives_the_ledger_verdicts(base):
    # the same code path as the ledger: at rho = 3 C1-C4 and C10 as chapter5.compute judges them, and
    # C8 at rho = 1e5 (the thesis's Case 1 magnitude) as the ledger's C8
    res = chapter5.compute(include_chattering=False, reuse=base[2])
    at3, at1e5 = _point(base, 3.0), _point(base, 1e5)
    assert {c: at3["verdicts"][c] for c in ("C1", "C2", "C3", "C4", "C10")} == \
        {c: res["claims"][c]["verdict"] for c in ("C1", "C2", "C3", "C4", "C10")}
    assert at1e5["verdicts"]["C8"] == res["claims"]["C8"]["verdict"]
    # and the map does not copy the ledger: at rho = 1e5 PISMC slides and loses C2 to LQR
    assert at1e5["verdicts"]["C2"] != at3["verdicts"]["C2"]


def test_c8_positive_run_is_not_marked_diverged_by_its_batchmate(base):
    # rho = -1e6 diverges; rho = +1e6 in the same batched run does not (alone it runs to the end). The
    # batch-wide truncation flag used to mark both, so C8 came out "partly reproduced" at rho = 1e6
    p = _point(base, 1e6)
    assert p["c8"]["negative_diverged"] and not p["c8"]["positive_diverged"]
    assert p["verdicts"]["C8"] == "reproduced"


def test_point_that_cannot_be_run_is_not_testable_with_its_reason(base):
    # delta = 1.5 at rho = 1e6 needs a step of 1.5e-6 s: over the memory budget, refused before running
    p = _point(base, 1e6, delta=1.5)
    assert "BudgetExceeded" in p["error"]
    assert set(p["verdicts"].values()) == {"not testable"}


def test_bad_rho_or_delta_is_rejected_by_name(base):
    with pytest.raises(ValueError, match="rho must be a finite positive number; got -1.0"):
        _point(base, -1.0)
    with pytest.raises(ValueError, match="delta must be a finite positive number; got 0.0"):
        _point(base, 3.0, delta=0.0)
    with pytest.raises(ValueError, match="hi must be above lo"):
        rho_map.rho_grid(lo=10.0, hi=1.0)


def _fake(verdicts_by_rho, delta_factor=1.0):
    """A map built from given verdicts (to test the renderers, not the physics)."""
    rows = []
    for rho, v in verdicts_by_rho.items():
        rows.append({"rho": rho, "delta": 15.0 * delta_factor, "error": "",
                     "verdicts": dict(zip(rho_map.MAP_CLAIMS, v)), "max_abs_sigma": 100.0 / rho,
                     "fraction_inside": min(1.0, rho / 1000), "c8": {},
                     "pismc": {"body_acceleration": {"peak": 7.0 + np.log10(rho), "rms": 1.0}}})
    return {"delta_factor": delta_factor, "delta": 15.0 * delta_factor, "rows": rows}


def _fake_map(maps):
    acc = {"body_acceleration": {"peak": 9.45, "rms": 1.6}}
    return {"rhos": [r["rho"] for r in maps[0]["rows"]], "rho": 3.0, "delta": 15.0, "claims": list(rho_map.MAP_CLAIMS),
            "groups": {k: list(v) for k, v in rho_map.GROUPS.items()}, "quick": False, "lqr": acc,
            "passive": {"body_acceleration": {"peak": 8.15, "rms": 1.4}}, "maps": maps}


R, N = "reproduced", "not reproduced"
SPLIT = {1.0: (R, R, R, N, N, R), 100.0: (R, R, R, N, N, R), 1e4: (N, N, R, R, R, N), 1e6: (N, N, R, R, R, N)}


def test_sentence_says_where_each_group_holds_and_that_none_holds_jointly():
    m = _fake_map([_fake(SPLIT)])
    s = rho_map.map_sentence(m)
    assert "C1-C3 and C10 all hold only for rho <= 100" in s
    assert "at most 10 % of the run inside" in s
    assert "C4 and C8 both hold only for rho >= 1e+04" in s
    assert "at least 11 m/s^2 against LQR's 9.45" in s
    assert "no rho of the grid makes all six hold" in s
    j = rho_map.joint_consistency(m)["per_delta"][0]
    assert j["all_hold"] == [] and j["groups_hold"]["performance"] == [1.0, 100.0]


def test_sentence_rejects_a_map_where_all_six_hold():
    # the case built to break "no rho makes all six hold": at rho = 100 every claim is reproduced
    both = {**SPLIT, 100.0: (R,) * 6}
    m = _fake_map([_fake(both), _fake(SPLIT, 10.0)])
    s = rho_map.map_sentence(m)
    assert "no rho of the grid makes all six hold" not in s
    assert "all six hold only for rho in [100, 100]" in s
    assert "delta = 150: none" in s
    assert rho_map.joint_consistency(m)["per_delta"][0]["all_hold"] == [100.0]


def test_figure_shades_one_band_per_point_where_a_group_holds():
    m = _fake_map([_fake(SPLIT)])
    fig = rho_map.map_figure(m)
    top = fig.axes[0]
    from matplotlib.patches import Polygon, Rectangle

    bands = [p for p in top.patches if isinstance(p, (Polygon, Rectangle))]
    assert len(bands) == 4  # two points where C1-C3 and C10 hold, two where C4 and C8 hold
    broken = _fake_map([_fake({k: (N,) * 6 for k in SPLIT})])
    assert [p for p in rho_map.map_figure(broken).axes[0].patches if isinstance(p, (Polygon, Rectangle))] == []


def _block(text):
    m = re.search(rf"<!-- {rho_map.DOCS_BLOCK}:start -->\n(.*?)\n<!-- {rho_map.DOCS_BLOCK}:end -->", text, re.S)
    assert m, "docs/claims_over_rho.md has no generated block"
    return m.group(1)


def test_docs_page_block_is_the_one_a_fresh_map_computes(chapter5_rho_map):
    fresh = rho_map.docs_block(chapter5_rho_map)  # this session's map (tests/conftest.py), the README's too
    assert _block((ROOT / "docs" / "claims_over_rho.md").read_text()) == fresh


def test_docs_block_check_rejects_a_stale_page(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(f"x\n<!-- {rho_map.DOCS_BLOCK}:start -->\nold\n<!-- {rho_map.DOCS_BLOCK}:end -->\n")
    m = _fake_map([_fake(SPLIT)])
    assert _block(page.read_text()) != rho_map.docs_block(m)
    rho_map.update_docs(page, m)
    assert _block(page.read_text()) == rho_map.docs_block(m)


def test_summary_and_report_carry_the_sentence_only_when_given_the_map(base):
    from qcar_lib.studies.chapter5.replication_report import report_markdown, summary_for

    res = chapter5.compute(include_chattering=False, reuse=base[2])
    m = _fake_map([_fake(SPLIT)])
    plain, with_map = summary_for(res, None, None), summary_for(res, None, None, rho_map=m)
    assert with_map == plain + " " + rho_map.map_sentence(m)
    assert "Over rho from" not in plain
    args = (res["claims"], res["design"].interp, [], [])
    assert "## The claims together, over rho" not in report_markdown(*args)
    text = report_markdown(*args, rho_map=m)
    assert "## The claims together, over rho" in text and rho_map.map_markdown(m) in text
