"""Every figure a notebook saves is shown inline in its executed copy, as an image.

The notebooks build figures with :class:`matplotlib.figure.Figure` directly (no pyplot), which
has no inline representation: before :class:`qcar_lib.publish.plotting.ReaderFigure`, five of the six
notebooks showed ``<Figure size 700x360 with 1 Axes>`` instead of their plots. Here each
notebook is executed in quick mode (``executed_notebooks`` in conftest.py: papermill in a
subprocess, the notebook's own ``python3`` kernel) and its executed copy is checked.
"""

import base64
import json

import nbformat
import numpy as np
import pytest
from matplotlib.figure import Figure

from conftest import NOTEBOOKS
from qcar_lib.publish import outputs, plotting
from qcar_lib.pipeline.website import notebook_figure_problems


@pytest.mark.parametrize("stem", [nb.stem for nb in NOTEBOOKS])
def test_executed_notebook_shows_every_saved_figure(executed_notebooks, stem):
    run = executed_notebooks[stem]
    assert run["returncode"] == 0, f"{stem} failed under papermill with the python3 kernel:\n{run['log']}"
    nb = nbformat.read(run["executed"], as_version=4)
    saved = sorted((run["output"] / "figures").glob("*.png"))
    assert saved, f"{stem} saved no figure"
    assert notebook_figure_problems(nb, saved) == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebooks_name_the_standard_python3_kernel(path):
    # a reader's `pip install -e .` (ipykernel) provides python3; nothing registers `qcar` outside make
    assert json.loads(path.read_text())["metadata"]["kernelspec"]["name"] == "python3"


def test_python3_kernel_is_found_without_make():
    from jupyter_client.kernelspec import KernelSpecManager

    spec = KernelSpecManager().get_kernel_spec("python3")
    assert spec.language == "python"


def _executed(outputs):
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("fig")
    cell.outputs = outputs
    nb.cells = [cell]
    return nb


def _png(fig):
    return {"output_type": "execute_result", "execution_count": 1, "metadata": {},
            "data": {"image/png": base64.b64encode(fig._repr_png_()).decode(), "text/plain": repr(fig)}}


@pytest.fixture
def saved_figure(tmp_path, monkeypatch):
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    t = np.linspace(0, 1, 50)
    fig = plotting.time_figure({"passive": (t, np.sin(6 * t))}, "road", "Fig 9.9: a test")
    png, _svg = outputs.save_figure(fig, 9, 9, "a_test")
    return fig, png


def test_inline_image_of_a_saved_figure_is_its_file(saved_figure):
    fig, png = saved_figure
    assert fig._repr_png_() == png.read_bytes()
    assert "<Figure size" not in repr(fig) and "Fig 9.9: a test" in repr(fig)
    assert notebook_figure_problems(_executed([_png(fig)]), [png]) == []


def test_checker_rejects_a_figure_printed_as_text(saved_figure):
    # what the notebooks did before: a plain Figure has no _repr_png_, so Jupyter printed its repr
    fig, png = saved_figure
    plain = Figure(figsize=(7, 3.6))
    plain.add_subplot()
    assert not hasattr(plain, "_repr_png_")
    text = {"output_type": "execute_result", "execution_count": 1, "metadata": {},
            "data": {"text/plain": repr(plain)}}
    problems = notebook_figure_problems(_executed([text]), [png])
    assert any("<Figure size" in p for p in problems)
    assert any("fig_9_9_a_test.png is saved but not shown" in p for p in problems)


def test_checker_rejects_an_image_of_another_figure(saved_figure):
    fig, png = saved_figure
    other = plotting.time_figure({"lqr": (np.arange(3.0), np.arange(3.0))}, "road", "another")
    assert notebook_figure_problems(_executed([_png(other)]), [png]) == [
        "fig_9_9_a_test.png is saved but not shown in the notebook"]


def test_checker_reports_an_error_output(saved_figure):
    fig, png = saved_figure
    err = {"output_type": "error", "ename": "ValueError", "evalue": "bad", "traceback": []}
    assert notebook_figure_problems(_executed([_png(fig), err]), [png]) == ["cell 0: ValueError: bad"]


def test_inline_image_is_the_saved_file(tmp_path, monkeypatch):
    """A saved ReaderFigure shows the saved bytes inline (the provenance metadata included), not a new drawing."""
    from qcar_lib.publish import outputs, plotting

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    import numpy as np

    fig = plotting.time_figure({"a": (np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 0.5]))}, "body_acceleration",
                               "a test figure")
    drawn_before = fig._repr_png_()
    png, _ = outputs.save_figure(fig, "t", 1, "inline_check")
    assert fig._repr_png_() == png.read_bytes()
    assert drawn_before != png.read_bytes()  # a fresh drawing lacks the saved metadata: the check can fail
