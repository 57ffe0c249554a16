"""make report: every figure and notebook page the index links to exists, and links are relative."""

import json
import re

import nbformat
import pytest

from qcar_lib.site import build_site, figure_label


@pytest.fixture
def fake_build(tmp_path):
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# A page"), nbformat.v4.new_code_cell("1 + 1")]
    nbformat.write(nb, nbdir / "01_model.ipynb")
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "results").mkdir()
    for name in ("fig_5_7_sliding_surface.png", "fig_2_3_road_bump.png", "fig_4_b1_road_estimate_lqr.png"):
        (out / "figures" / name).write_bytes(b"\x89PNG fake")
    claims = {"C1": {"claim": "PISMC < LQR", "where": "5.1.1", "rule": "peak |x| < ...", "verdict": "not reproduced"}}
    (out / "results" / "04_simulations.json").write_text(json.dumps({"claims": claims}))
    (out / "results" / "replication_report.md").write_text("# report\n")
    return nbdir, out, tmp_path / "site"


def test_every_link_of_the_index_exists(fake_build):
    nbdir, out, site = fake_build
    index = build_site(nbdir, site, outputs=out)
    text = index.read_text()
    links = re.findall(r"(?:href|src)='([^']+)'", text)
    assert links, "index has no links"
    for link in links:
        assert not link.startswith(("/", "http")), link  # opens from disk
        assert (site / link).exists(), link
    assert "01_model.html" in links and "figures/fig_5_7_sliding_surface.png" in links
    assert "not reproduced" in text and "replication_report.html" in links


def test_gallery_is_in_thesis_order():
    names = ["fig_5_10_a.png", "fig_5_2_b.png", "fig_2_3_c.png", "fig_5_b1_d.png"]
    assert sorted(names, key=lambda n: figure_label(n)[0]) == ["fig_2_3_c.png", "fig_5_2_b.png", "fig_5_10_a.png",
                                                                "fig_5_b1_d.png"]
    assert figure_label("fig_5_7_sliding_surface.png")[1] == "Fig 5.7"


def test_missing_build_folder_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="make figures"):
        build_site(tmp_path / "nope", tmp_path / "site", outputs=tmp_path)
