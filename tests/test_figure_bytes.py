"""save_figure draws each file once (layout engine only in print_figure's first draw), with the bytes of a plain savefig."""

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.layout_engine import ConstrainedLayoutEngine

from qcar_lib.publish import outputs, plotting, provenance

META = {"png": {"Software": None, "Source": "test"}, "svg": {"Date": None, "Creator": None, "Description": "test"}}


def _figure():
    """A constrained-layout figure with text everywhere the layout makes room for (built anew each call)."""
    t = np.linspace(0.0, 2.0, 400)
    fig = plotting.ReaderFigure(figsize=(6.0, 4.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(t, np.sin(7 * t), label="passive")
    top.plot(t, 0.5 * np.cos(5 * t), label="PISMC")
    top.set_ylabel("body acceleration (m/s$^2$)")
    top.set_title("Fig 9.9: a wide title that constrained layout must make room for")
    top.legend(loc="upper right")
    bottom.plot(t, 1e-3 * t**2)
    bottom.set_xlabel("time (s)")
    bottom.set_ylabel("suspension travel (m)")
    fig.suptitle("a test of the one-draw save")
    return fig


def _files(fig, once):
    """PNG then SVG of one figure, as save_figure writes them."""
    return [outputs.figure_bytes(fig, ext, 120, META[ext], once=once) for ext in ("png", "svg")]


def _count_axes_draws(monkeypatch):
    calls = []
    axes_draw = Axes.draw

    def counting(self, renderer):
        calls.append(self)
        return axes_draw(self, renderer)

    monkeypatch.setattr(Axes, "draw", counting)
    return calls


@pytest.mark.parametrize("build", [_figure, lambda: plotting.time_figure(
    {"passive": (np.linspace(0, 1, 50), np.sin(np.linspace(0, 6, 50)))}, "road", "Fig 9.9: a test")])
def test_one_draw_gives_the_bytes_of_a_plain_savefig(build):
    plain = _files(build(), once=False)
    assert _files(build(), once=True) == plain
    assert all(len(b) > 1000 for b in plain)


def test_save_figure_uses_the_one_draw_path_and_writes_plain_savefig_bytes(monkeypatch, tmp_path):
    import io

    fig = _figure()
    assert outputs._savefig_laid_out_once(fig, io.BytesIO(), format="png", dpi=120) is True
    assert "draw" not in vars(fig)  # the instance attribute is gone again
    calls = _count_axes_draws(monkeypatch)
    made_by = provenance.summary_text()
    meta = {"png": {"Software": None, "Source": made_by}, "svg": {"Date": None, "Creator": None, "Description": made_by}}
    reference = _figure()
    plain = [outputs.figure_bytes(reference, ext, 120, meta[ext], once=False) for ext in ("png", "svg")]
    assert len(calls) == 2 * 2 * 2  # 2 axes x 2 files, each drawn twice by a plain savefig
    calls.clear()
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path))
    fig = _figure()
    png, svg = outputs.save_figure(fig, 9, 9, "one_draw")
    assert len(calls) == 2 * 2  # once each
    assert [png.read_bytes(), svg.read_bytes()] == plain
    assert fig._repr_png_() == png.read_bytes()  # the inline display still shows the saved PNG


def test_a_figure_without_layout_engine_takes_the_plain_savefig():
    import io

    fig = plotting.ReaderFigure(figsize=(3.0, 2.0))
    fig.subplots().set_title("no layout engine")
    assert outputs._savefig_laid_out_once(fig, io.BytesIO(), format="png") is False


def _skip_layout(monkeypatch):
    monkeypatch.setattr(ConstrainedLayoutEngine, "execute", lambda self, fig: None)


def _layout_outside_savefig(monkeypatch):
    """The layout run once before savefig, at the figure's own dpi and canvas (not the saving context)."""
    real = outputs._savefig_laid_out_once

    def laid_out_before(fig, buf, **kwargs):
        fig.get_layout_engine().execute(fig)
        fig.set_layout_engine("none")
        return real(fig, buf, **kwargs)

    monkeypatch.setattr(outputs, "_savefig_laid_out_once", laid_out_before)


def _skip_real_draw(monkeypatch):
    monkeypatch.setattr(plotting.ReaderFigure, "draw", lambda self, renderer: None)


@pytest.mark.parametrize("broken", [_skip_layout, _layout_outside_savefig, _skip_real_draw])
def test_the_identity_check_rejects_a_broken_one_draw_save(broken, monkeypatch):
    plain = _files(_figure(), once=False)
    broken(monkeypatch)
    assert _files(_figure(), once=True) != plain


def test_figure_bytes_names_a_bad_format():
    with pytest.raises(ValueError, match=r"ext must be 'png' or 'svg'; got 'pdf'"):
        outputs.figure_bytes(_figure(), "pdf", 120, {})


def test_save_figure_logs_its_times_only_where_it_is_told(tmp_path, monkeypatch):
    # outside make figures' runner (JupyterLab, a test) nothing is logged; with the variable set,
    # one line a file: its format, its seconds, its name
    from matplotlib.figure import Figure

    from qcar_lib.publish import outputs

    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path / "out"))
    monkeypatch.delenv(outputs.FIGURE_TIMINGS_ENV, raising=False)
    fig = Figure(layout="constrained")
    fig.subplots().plot([0, 1], [0, 1])
    outputs.save_figure(fig, "T", 1, "line")
    assert not list(tmp_path.rglob("*.tsv"))
    log = tmp_path / "log" / "figure_saves.tsv"
    monkeypatch.setenv(outputs.FIGURE_TIMINGS_ENV, str(log))
    outputs.save_figure(fig, "T", 2, "line")
    rows = [line.split("\t") for line in log.read_text().splitlines()]
    assert [(r[0], r[2]) for r in rows] == [("png", "fig_T_2_line.png"), ("svg", "fig_T_2_line.svg")]
    assert all(float(r[1]) > 0 for r in rows)
