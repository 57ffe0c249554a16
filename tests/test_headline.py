"""The README's headline figures are what the code draws today (issue 12).

docs/img holds small PNG snapshots of Chapter 5 figures shown at the top of the README
(figures/ itself stays out of git). A fresh run must redraw them: same size, mean absolute pixel
difference at most ``TOLERANCE`` (0 on the machine that made them; the allowance covers font
rasterisation across platforms). Regenerate with ``python -m qcar_lib.pipeline.website --headline docs/img``
after a change that moves the curves.
"""

from pathlib import Path

import pytest

from qcar_lib.model.options import OPTIONS, Interpretation
from qcar_lib.pipeline.website import HEADLINE_FIGURES, headline_figures, image_difference

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOTS = ROOT / "docs" / "img"
TOLERANCE = 1e-3


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    return headline_figures(tmp_path_factory.mktemp("headline"))


def test_snapshots_match_a_fresh_run(fresh):
    assert len(fresh) == len(HEADLINE_FIGURES)
    for path in fresh:
        snap = SNAPSHOTS / path.name
        assert snap.is_file(), f"{snap} is missing: python -m qcar_lib.pipeline.website --headline docs/img"
        diff = image_difference(path, snap)
        assert diff <= TOLERANCE, (f"{path.name} differs from docs/img by {diff:.3g} (> {TOLERANCE}); the results "
                                   "moved: regenerate with python -m qcar_lib.pipeline.website --headline docs/img")


def test_readme_shows_every_snapshot():
    readme = (ROOT / "README.md").read_text()
    for snap in SNAPSHOTS.glob("*.png"):
        assert f"docs/img/{snap.name}" in readme, snap.name


def test_comparison_rejects_a_run_under_another_reading(fresh, tmp_path):
    # the other sign of K than the default (derived, so a change of default keeps this a counter-case)
    other_sign = next(c for c in OPTIONS["k_sign"][0] if c != OPTIONS["k_sign"][1])
    other = headline_figures(tmp_path, interp=Interpretation(k_sign=other_sign))
    body = next(p for p in other if "body_acceleration" in p.name)
    assert image_difference(body, SNAPSHOTS / body.name) > TOLERANCE
    assert image_difference(fresh[0], fresh[1]) > TOLERANCE  # two different figures never pass as one
