"""After a (quick) run of the Chapter 5 notebook: every figure 5.1-5.26 and every claim is there."""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def chapter5_outputs(executed_notebooks):
    """Output folder of this session's quick run of 04_simulations (tests/conftest.py, executed once)."""
    run = executed_notebooks["04_simulations"]
    assert run["returncode"] == 0, run["log"]
    return run["output"]


def test_every_chapter5_figure_exists_and_is_not_empty(chapter5_outputs):
    from qcar_lib.studies.chapter5.figures import FIGURES

    for n, (slug, _) in FIGURES.items():
        for ext in ("png", "svg"):
            f = chapter5_outputs / "figures" / f"fig_5_{n}_{slug}.{ext}"
            assert f.exists() and f.stat().st_size > 1000, f


def test_results_hold_every_claim_with_rule_values_verdict(chapter5_outputs):
    from qcar_lib.studies.claims import CLAIMS, VERDICTS

    r = json.loads((chapter5_outputs / "results" / "04_simulations.json").read_text())
    assert set(r["claims"]) == set(CLAIMS)
    for cid, c in r["claims"].items():
        assert c["verdict"] in VERDICTS and c["rule"] and c["values"] is not None, cid
    for sc in ("fig5_1", "RP1", "RP2"):
        for ctrl in ("passive", "lqr", "pismc"):
            for crit in ("body_acceleration", "suspension_travel", "wheel_deflection", "control_force"):
                assert r["metrics"][sc][ctrl][crit]["peak"] >= 0
    assert "k_sign" in r["interpretation"]
    assert (chapter5_outputs / "results" / "replication_report.md").read_text().count("### C") == 10
