"""The symbols of the schematic figures: spring, damper, actuator, mass box, wheel, ground, arrows, labels.

Below :mod:`qcar_lib.publish.schematics` (the thesis's five schematic figures): every figure is
assembled from these helpers, so the symbols look identical in every figure. Each draws on
a given :class:`matplotlib.axes.Axes` (lengths in the schematic's own units) and touches no
global state; :func:`new_axes` makes the figure and its one equal-aspect, axis-less Axes.
"""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.patches import Circle, Rectangle

from .plotting import ReaderFigure

__all__ = ["LW", "INK", "MASS_FACE", "BOX_FACE", "SIGNAL", "FORCE", "FS_LABEL", "FS_TEXT", "new_axes", "finish_axes",
           "draw_spring", "draw_damper", "draw_actuator", "draw_box", "draw_ground", "draw_arrow", "draw_displacement",
           "draw_wheel", "draw_signal", "draw_sensor", "draw_label"]

# ---------------------------------------------------------------------------
# Style constants
# ---------------------------------------------------------------------------
LW = 1.6  # line width of mechanical elements
INK = "black"
MASS_FACE = "#d9d9d9"
BOX_FACE = "#f2f2f2"
SIGNAL = "#1f4e9c"  # colour of signal (dashed) lines
FORCE = "#b22222"  # colour of force arrows
FS_LABEL = 13  # font size of symbol labels (mathtext)
FS_TEXT = 10.5  # font size of plain-word labels


# ---------------------------------------------------------------------------
# Drawing helpers (the symbols)
# ---------------------------------------------------------------------------
def new_axes(figsize, title):
    """Create a Figure with a single equal-aspect, axis-less Axes."""
    fig = ReaderFigure(figsize=figsize)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if title is not None:
        _suptitle(fig, title)
    return fig, ax


def _suptitle(fig, title, fontsize=12.0):
    """Set ``title`` as the suptitle, wrapped to the figure's width (never clipped at its edges).

    A line holds about ``width_pt / (0.6 fontsize)`` characters (a generous
    average glyph width of the default sans-serif font); the axes shrink from
    the top to leave room for every line.
    """
    width_pt = fig.get_size_inches()[0] * 72.0
    lines = textwrap.wrap(title, width=max(16, int(width_pt / (0.6 * fontsize)))) or [""]
    fig.suptitle("\n".join(lines), fontsize=fontsize)
    top = 1.0 - (0.3 + 1.25 * len(lines)) * fontsize / 72.0 / fig.get_size_inches()[1]
    fig.subplots_adjust(top=top)


def finish_axes(ax, xlim, ylim):
    """Fix the data limits of a schematic Axes."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)


def _frame(p0, p1):
    """Return start point, length, unit direction and unit normal of p0->p1."""
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    d = p1 - p0
    length = float(np.hypot(*d))
    u = d / length
    n = np.array([-u[1], u[0]])
    return p0, length, u, n


def draw_spring(ax, p0, p1, width=0.32, n_coils=5, lead=0.18):
    """Draw a zig-zag spring from point ``p0`` to point ``p1``.

    ``lead`` is the length of the straight end pieces, ``width`` the
    peak-to-peak width of the zig-zag.
    """
    p0, length, u, n = _frame(p0, p1)
    lead = min(lead, 0.25 * length)
    n_seg = 2 * n_coils
    ts = np.linspace(lead, length - lead, n_seg + 1)
    offs = np.zeros(n_seg + 1)
    offs[1:-1] = np.where(np.arange(1, n_seg) % 2 == 1, 0.5, -0.5) * width
    # Put the zig-zag vertices between the two lead pieces.
    pts = [p0]
    pts += [p0 + t * u + o * n for t, o in zip(ts, offs)]
    pts += [p0 + length * u]
    pts = np.array(pts)
    ax.plot(pts[:, 0], pts[:, 1], color=INK, lw=LW, solid_joinstyle="miter")


def draw_damper(ax, p0, p1, width=0.34, adjustable=False):
    """Draw a dashpot (viscous damper) from ``p0`` (cylinder) to ``p1`` (rod).

    If ``adjustable`` is true an oblique arrow is drawn through the cylinder,
    the usual symbol of a variable (semi-active) damper.
    """
    p0, length, u, n = _frame(p0, p1)
    h = 0.5 * width
    c0, c1 = 0.22 * length, 0.68 * length  # cylinder bottom / top
    piston = 0.52 * length

    def pt(t, o=0.0):
        return p0 + t * u + o * n

    lines = [
        (pt(0), pt(c0)),  # lower rod
        (pt(c0, -h), pt(c0, h)),  # cylinder bottom
        (pt(c0, -h), pt(c1, -h)),  # cylinder wall
        (pt(c0, h), pt(c1, h)),  # cylinder wall
        (pt(piston, -0.75 * h), pt(piston, 0.75 * h)),  # piston
        (pt(piston), pt(length)),  # piston rod
    ]
    for a, b in lines:
        ax.plot([a[0], b[0]], [a[1], b[1]], color=INK, lw=LW,
                solid_capstyle="butt")
    if adjustable:
        # normal n points to the left of p0->p1, so +h -> -h runs from
        # lower left to upper right for an upright damper
        draw_arrow(ax, pt(c0 - 0.08 * length, 1.9 * h),
               pt(c1 + 0.08 * length, -1.9 * h), color=INK, lw=1.3)


def draw_actuator(ax, p0, p1, width=0.42, text=None, box_frac=(0.3, 0.7)):
    """Draw a force actuator (a box on two rods) from ``p0`` to ``p1``."""
    p0, length, u, n = _frame(p0, p1)
    b0, b1 = box_frac[0] * length, box_frac[1] * length
    a = p0 + b0 * u
    b = p0 + b1 * u
    ax.plot([p0[0], a[0]], [p0[1], a[1]], color=INK, lw=LW)
    ax.plot([b[0], p1[0]], [b[1], p1[1]], color=INK, lw=LW)
    # Only axis-aligned (vertical) actuators are needed in the thesis figures.
    x0 = min(a[0], b[0]) - 0.5 * width * abs(n[0])
    y0 = min(a[1], b[1]) - 0.5 * width * abs(n[1])
    w = abs(b[0] - a[0]) + width * abs(n[0])
    hgt = abs(b[1] - a[1]) + width * abs(n[1])
    ax.add_patch(Rectangle((x0, y0), w, hgt, facecolor=BOX_FACE,
                           edgecolor=INK, lw=LW, zorder=2))
    if text is not None:
        ax.text(x0 + 0.5 * w, y0 + 0.5 * hgt, text, ha="center", va="center",
                fontsize=FS_TEXT, rotation=90, zorder=3)
    return x0, y0, w, hgt


def draw_box(ax, x0, y0, w, h, label=None, face=MASS_FACE, fontsize=FS_LABEL,
         lw=LW):
    """Draw a rectangular block (mass, car body, controller) with a label."""
    ax.add_patch(Rectangle((x0, y0), w, h, facecolor=face, edgecolor=INK,
                           lw=lw, zorder=2))
    if label is not None:
        ax.text(x0 + 0.5 * w, y0 + 0.5 * h, label, ha="center", va="center",
                fontsize=fontsize, zorder=3)


def draw_ground(ax, x0, x1, y, depth=0.16, spacing=0.16):
    """Draw a ground/road line at height ``y`` with hatching below it."""
    ax.plot([x0, x1], [y, y], color=INK, lw=LW + 0.4)
    for x in np.arange(x0 + depth, x1 + 1e-9, spacing):
        ax.plot([x, x - depth], [y, y - depth], color=INK, lw=0.9)


def draw_arrow(ax, start, end, label=None, color=INK, lw=1.4, label_offset=(0.1, 0.0),
           ha="left", va="center", fontsize=FS_LABEL):
    """Draw an arrow from ``start`` to ``end``; optionally label its head."""
    ax.annotate("", xy=tuple(end), xytext=tuple(start),
                arrowprops=dict(arrowstyle="-|>", color=color, lw=lw,
                                shrinkA=0, shrinkB=0, mutation_scale=14))
    if label is not None:
        ax.text(end[0] + label_offset[0], end[1] + label_offset[1], label,
                color=color, ha=ha, va=va, fontsize=fontsize)


def draw_displacement(ax, x, y, label, length=0.6, tick=0.3):
    """Draw a displacement coordinate: a reference tick and an upward arrow.

    With ``tick=0`` no reference tick is drawn (e.g. for an arrow that
    starts on the road line).
    """
    if tick:
        ax.plot([x - 0.5 * tick, x + 0.5 * tick], [y, y], color=INK, lw=1.0)
    draw_arrow(ax, (x, y), (x, y + length), label=label, label_offset=(0.1, -0.12),
           ha="left", va="center")


def draw_wheel(ax, centre, radius):
    """Draw a tyre (annulus) with a hub."""
    ax.add_patch(Circle(centre, radius, facecolor="#555555", edgecolor=INK,
                        lw=LW, zorder=2))
    ax.add_patch(Circle(centre, 0.55 * radius, facecolor="#e6e6e6",
                        edgecolor=INK, lw=1.0, zorder=2))
    ax.add_patch(Circle(centre, 0.12 * radius, facecolor=INK,
                        edgecolor=INK, lw=1.0, zorder=3))


def draw_signal(ax, points):
    """Draw a dashed signal line through ``points`` ending in an arrow head."""
    pts = np.asarray(points, dtype=float)
    ax.plot(pts[:-1, 0], pts[:-1, 1], color=SIGNAL, lw=1.2, ls=(0, (4, 3)))
    ax.annotate("", xy=tuple(pts[-1]), xytext=tuple(pts[-2]),
                arrowprops=dict(arrowstyle="-|>", color=SIGNAL, lw=1.2,
                                ls=(0, (4, 3)), shrinkA=0, shrinkB=0,
                                mutation_scale=12))


def draw_sensor(ax, x, y, size=0.2):
    """Draw a small filled square (a sensor) centred on ``(x, y)``."""
    ax.add_patch(Rectangle((x - 0.5 * size, y - 0.5 * size), size, size,
                           facecolor=SIGNAL, edgecolor=INK, lw=0.8,
                           zorder=4))


def draw_label(ax, x, y, text, ha="center", va="center", fontsize=FS_TEXT, **kw):
    """Place a plain text label."""
    ax.text(x, y, text, ha=ha, va=va, fontsize=fontsize, **kw)
