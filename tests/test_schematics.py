"""Tests for qcar_lib.publish.schematics (the thesis schematic figures)."""

import ast
import copy
import inspect
import io

import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure

from qcar_lib.publish import schematic_symbols, schematics
from qcar_lib.publish.schematics import SCHEMATICS

# Labels that must (and must not) appear in each figure.
QUARTER_CAR_LABELS = {"$m_b$", "$m_w$", "$k_b$", "$c_b$", "$k_w$",
                      "$x_b$", "$x_w$", "$w$"}
EXPECTED = {
    "1.1": {"car body", "spring", "damper", "wheel", "road"},
    "1.2": {"car body", "spring", "wheel", "road", "controller"},
    "1.3": {"car body", "wheel", "road", "controller", "actuator",
            "accelerometer"},
    "2.1": QUARTER_CAR_LABELS,
    "2.2": QUARTER_CAR_LABELS | {"$f_a$"},
}
FORBIDDEN = {
    "1.1": {"controller", "actuator", "$f_a$"},
    "1.2": {"actuator", "accelerometer", "$f_a$"},
    "1.3": {"$f_a$"},
    "2.1": {"$f_a$"},
    "2.2": set(),
}

FIG_IDS = sorted(EXPECTED)


def _texts(fig):
    """All strings of the Text artists (incl. annotations) on the axes."""
    return [t.get_text() for ax in fig.axes for t in ax.texts]


@pytest.fixture(autouse=True)
def _isolated_rcparams():
    """Restore rcParams after every test, so that a leak caused by one drawing
    function cannot hide (or be blamed on) another one."""
    with matplotlib.rc_context():
        yield


def _rc_snapshot():
    return copy.deepcopy(dict(matplotlib.rcParams))


def test_schematics_has_the_five_thesis_figures():
    assert list(SCHEMATICS) == ["1.1", "1.2", "1.3", "2.1", "2.2"]
    assert SCHEMATICS["1.1"] is schematics.draw_passive_suspension
    assert SCHEMATICS["1.2"] is schematics.draw_semi_active_suspension
    assert SCHEMATICS["1.3"] is schematics.draw_active_suspension
    assert SCHEMATICS["2.1"] is schematics.draw_quarter_car_passive
    assert SCHEMATICS["2.2"] is schematics.draw_quarter_car_active


@pytest.mark.parametrize("fig_id", FIG_IDS)
def test_returns_plain_figure_with_one_clean_axes(fig_id):
    fig = SCHEMATICS[fig_id]()
    assert isinstance(fig, Figure)
    # created directly, not through pyplot (no figure manager attached)
    assert fig.canvas.manager is None
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert not ax.axison
    assert ax.get_aspect() == 1.0
    # something was actually drawn
    assert len(ax.lines) + len(ax.patches) > 10
    # no title unless asked for
    assert fig._suptitle is None


@pytest.mark.parametrize("fig_id", FIG_IDS)
def test_title_keyword_sets_suptitle(fig_id):
    fig = SCHEMATICS[fig_id](title=f"Fig {fig_id}")
    assert fig._suptitle is not None
    assert fig._suptitle.get_text() == f"Fig {fig_id}"


@pytest.mark.parametrize("fig_id", FIG_IDS)
def test_expected_labels_present(fig_id):
    texts = set(_texts(SCHEMATICS[fig_id]()))
    missing = EXPECTED[fig_id] - texts
    assert not missing, f"Fig {fig_id} lacks labels {missing}"


@pytest.mark.parametrize("fig_id", FIG_IDS)
def test_unexpected_labels_absent(fig_id):
    texts = set(_texts(SCHEMATICS[fig_id]()))
    extra = FORBIDDEN[fig_id] & texts
    assert not extra, f"Fig {fig_id} has unexpected labels {extra}"


def test_semi_active_damper_is_adjustable_and_active_has_transducer():
    t12 = " ".join(_texts(schematics.draw_semi_active_suspension()))
    assert "adjustable" in t12
    t13 = _texts(schematics.draw_active_suspension())
    assert t13.count("accelerometer") == 2
    assert any("displacement" in t and "transducer" in t for t in t13)


@pytest.mark.parametrize("fig_id", FIG_IDS)
def test_renders_to_png(fig_id):
    buf = io.BytesIO()
    SCHEMATICS[fig_id]().savefig(buf, format="png")
    data = buf.getvalue()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 1000


@pytest.mark.parametrize("fig_id", FIG_IDS)
def test_labels_inside_axes_limits(fig_id):
    """Every label is placed within the visible data window."""
    fig = SCHEMATICS[fig_id]()
    ax = fig.axes[0]
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    for t in ax.texts:
        if t.get_text():
            x, y = t.get_position()
            assert x0 <= x <= x1 and y0 <= y <= y1, t.get_text()


@pytest.mark.parametrize("fig_id", FIG_IDS)
def test_rcparams_unchanged(fig_id):
    before = _rc_snapshot()
    fig = SCHEMATICS[fig_id](title="t")
    fig.savefig(io.BytesIO(), format="png")
    after = _rc_snapshot()
    changed = {k for k in before if before[k] != after[k]}
    assert not changed, f"rcParams changed: {sorted(changed)}"


@pytest.mark.parametrize("module", [schematics, schematic_symbols], ids=lambda m: m.__name__)
def test_module_does_not_use_pyplot_or_rcparams(module):
    tree = ast.parse(inspect.getsource(module))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add(node.module or "")
            imported |= {f"{node.module}.{a.name}" for a in node.names}
    assert not any("pyplot" in name for name in imported), imported
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    attrs = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert not {"plt", "pyplot", "rcParams", "rc"} & (names | attrs)


def test_spring_helper_zigzag_spans_endpoints():
    fig = Figure()
    ax = fig.add_subplot()
    schematic_symbols.draw_spring(ax, (0.0, 1.0), (0.0, 3.0), width=0.4)
    (line,) = ax.lines
    x, y = line.get_data()
    assert (x[0], y[0]) == (0.0, 1.0)
    assert (x[-1], y[-1]) == pytest.approx((0.0, 3.0))
    assert np.max(np.abs(x)) == pytest.approx(0.2)
    assert np.all(np.diff(y) >= 0)
