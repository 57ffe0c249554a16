"""Where outputs go when qcar_lib is not an editable install (issue 12).

A regular ``pip install .`` puts qcar_lib in site-packages; its figures must then go under the
project the reader works in (found from the working directory), or ``QCAR_OUTPUT_DIR``, and
never into site-packages. ``_PACKAGE_DIR`` is pointed at a fake site-packages to stand for it.
"""

import pytest

from qcar_lib.publish import outputs, project


@pytest.fixture
def installed(tmp_path, monkeypatch):
    site = tmp_path / "site-packages" / "qcar_lib"
    site.mkdir(parents=True)
    monkeypatch.setattr(project, "_PACKAGE_DIR", site)
    monkeypatch.delenv("QCAR_OUTPUT_DIR", raising=False)
    return tmp_path


def _project(folder):
    (folder / "notebooks").mkdir(parents=True)
    (folder / "pyproject.toml").write_text('[project]\nname = "qcar_lib"\nversion = "0.1.0"\n')
    return folder


def test_checkout_install_uses_the_checkout():
    assert outputs._is_project(outputs.repo_root()) and (outputs.repo_root() / "qcar_lib" / "publish" / "outputs.py").is_file()


def test_installed_package_writes_under_the_working_project(installed, monkeypatch):
    proj = _project(installed / "work" / "replication")
    monkeypatch.chdir(proj / "notebooks")  # papermill runs notebooks from notebooks/
    assert outputs.output_dir() == proj
    assert outputs.figure_path(2, 3, "road_bump").parent == proj / "figures"
    assert "site-packages" not in str(outputs.figure_path(2, 3, "road_bump"))


def test_installed_package_outside_a_project_is_a_clear_error(installed, monkeypatch):
    elsewhere = installed / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    with pytest.raises(RuntimeError, match="QCAR_OUTPUT_DIR"):
        outputs.output_dir()
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(elsewhere / "out"))
    assert outputs.output_dir() == elsewhere / "out"


def test_another_projects_pyproject_does_not_count(installed, monkeypatch):
    other = installed / "other"
    other.mkdir()
    (other / "pyproject.toml").write_text('[project]\nname = "something_else"\n')
    monkeypatch.chdir(other)
    with pytest.raises(RuntimeError, match="not a checkout"):
        outputs.repo_root()
