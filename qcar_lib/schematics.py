"""Schematic figures of the thesis, drawn in code with matplotlib.

This module reproduces the five schematic (non-data) figures of the thesis:

* Fig 1.1 -- the passive suspension system,
* Fig 1.2 -- the semi-active suspension system,
* Fig 1.3 -- the active suspension system,
* Fig 2.1 -- the passive quarter-car model,
* Fig 2.2 -- the active quarter-car model.

Every public function builds and returns a fresh
:class:`matplotlib.figure.Figure` created directly (not through
:mod:`matplotlib.pyplot`), so no figure manager is registered, no window is
opened and no global state (``rcParams``, current figure, ...) is touched.
Save a figure with ``fig.savefig(path)``.

The mapping :data:`SCHEMATICS` relates thesis figure numbers (``"1.1"``, ...)
to the drawing functions.

All figures are assembled from a handful of private drawing helpers
(zig-zag spring, damper, actuator, mass box, wheel, ground hatch, arrow), so
the symbols look identical in every figure.
"""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from .plotting import ReaderFigure

__all__ = [
    "draw_passive_suspension",
    "draw_semi_active_suspension",
    "draw_active_suspension",
    "draw_quarter_car_passive",
    "draw_quarter_car_active",
    "SCHEMATICS",
]

# ---------------------------------------------------------------------------
# Style constants
# ---------------------------------------------------------------------------
_LW = 1.6  # line width of mechanical elements
_INK = "black"
_MASS_FACE = "#d9d9d9"
_BOX_FACE = "#f2f2f2"
_SIGNAL = "#1f4e9c"  # colour of signal (dashed) lines
_FORCE = "#b22222"  # colour of force arrows
_FS_LABEL = 13  # font size of symbol labels (mathtext)
_FS_TEXT = 10.5  # font size of plain-word labels


# ---------------------------------------------------------------------------
# Private drawing helpers
# ---------------------------------------------------------------------------
def _new_axes(figsize, title):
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


def _finish(ax, xlim, ylim):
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


def _spring(ax, p0, p1, width=0.32, n_coils=5, lead=0.18):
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
    ax.plot(pts[:, 0], pts[:, 1], color=_INK, lw=_LW, solid_joinstyle="miter")


def _damper(ax, p0, p1, width=0.34, adjustable=False):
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
        ax.plot([a[0], b[0]], [a[1], b[1]], color=_INK, lw=_LW,
                solid_capstyle="butt")
    if adjustable:
        # normal n points to the left of p0->p1, so +h -> -h runs from
        # lower left to upper right for an upright damper
        _arrow(ax, pt(c0 - 0.08 * length, 1.9 * h),
               pt(c1 + 0.08 * length, -1.9 * h), color=_INK, lw=1.3)


def _actuator(ax, p0, p1, width=0.42, text=None, box_frac=(0.3, 0.7)):
    """Draw a force actuator (a box on two rods) from ``p0`` to ``p1``."""
    p0, length, u, n = _frame(p0, p1)
    b0, b1 = box_frac[0] * length, box_frac[1] * length
    a = p0 + b0 * u
    b = p0 + b1 * u
    ax.plot([p0[0], a[0]], [p0[1], a[1]], color=_INK, lw=_LW)
    ax.plot([b[0], p1[0]], [b[1], p1[1]], color=_INK, lw=_LW)
    # Only axis-aligned (vertical) actuators are needed in the thesis figures.
    x0 = min(a[0], b[0]) - 0.5 * width * abs(n[0])
    y0 = min(a[1], b[1]) - 0.5 * width * abs(n[1])
    w = abs(b[0] - a[0]) + width * abs(n[0])
    hgt = abs(b[1] - a[1]) + width * abs(n[1])
    ax.add_patch(Rectangle((x0, y0), w, hgt, facecolor=_BOX_FACE,
                           edgecolor=_INK, lw=_LW, zorder=2))
    if text is not None:
        ax.text(x0 + 0.5 * w, y0 + 0.5 * hgt, text, ha="center", va="center",
                fontsize=_FS_TEXT, rotation=90, zorder=3)
    return x0, y0, w, hgt


def _box(ax, x0, y0, w, h, label=None, face=_MASS_FACE, fontsize=_FS_LABEL,
         lw=_LW):
    """Draw a rectangular block (mass, car body, controller) with a label."""
    ax.add_patch(Rectangle((x0, y0), w, h, facecolor=face, edgecolor=_INK,
                           lw=lw, zorder=2))
    if label is not None:
        ax.text(x0 + 0.5 * w, y0 + 0.5 * h, label, ha="center", va="center",
                fontsize=fontsize, zorder=3)


def _ground(ax, x0, x1, y, depth=0.16, spacing=0.16):
    """Draw a ground/road line at height ``y`` with hatching below it."""
    ax.plot([x0, x1], [y, y], color=_INK, lw=_LW + 0.4)
    for x in np.arange(x0 + depth, x1 + 1e-9, spacing):
        ax.plot([x, x - depth], [y, y - depth], color=_INK, lw=0.9)


def _arrow(ax, start, end, label=None, color=_INK, lw=1.4, label_offset=(0.1, 0.0),
           ha="left", va="center", fontsize=_FS_LABEL):
    """Draw an arrow from ``start`` to ``end``; optionally label its head."""
    ax.annotate("", xy=tuple(end), xytext=tuple(start),
                arrowprops=dict(arrowstyle="-|>", color=color, lw=lw,
                                shrinkA=0, shrinkB=0, mutation_scale=14))
    if label is not None:
        ax.text(end[0] + label_offset[0], end[1] + label_offset[1], label,
                color=color, ha=ha, va=va, fontsize=fontsize)


def _displacement(ax, x, y, label, length=0.6, tick=0.3):
    """Draw a displacement coordinate: a reference tick and an upward arrow.

    With ``tick=0`` no reference tick is drawn (e.g. for an arrow that
    starts on the road line).
    """
    if tick:
        ax.plot([x - 0.5 * tick, x + 0.5 * tick], [y, y], color=_INK, lw=1.0)
    _arrow(ax, (x, y), (x, y + length), label=label, label_offset=(0.1, -0.12),
           ha="left", va="center")


def _wheel(ax, centre, radius):
    """Draw a tyre (annulus) with a hub."""
    ax.add_patch(Circle(centre, radius, facecolor="#555555", edgecolor=_INK,
                        lw=_LW, zorder=2))
    ax.add_patch(Circle(centre, 0.55 * radius, facecolor="#e6e6e6",
                        edgecolor=_INK, lw=1.0, zorder=2))
    ax.add_patch(Circle(centre, 0.12 * radius, facecolor=_INK,
                        edgecolor=_INK, lw=1.0, zorder=3))


def _signal(ax, points):
    """Draw a dashed signal line through ``points`` ending in an arrow head."""
    pts = np.asarray(points, dtype=float)
    ax.plot(pts[:-1, 0], pts[:-1, 1], color=_SIGNAL, lw=1.2, ls=(0, (4, 3)))
    ax.annotate("", xy=tuple(pts[-1]), xytext=tuple(pts[-2]),
                arrowprops=dict(arrowstyle="-|>", color=_SIGNAL, lw=1.2,
                                ls=(0, (4, 3)), shrinkA=0, shrinkB=0,
                                mutation_scale=12))


def _sensor(ax, x, y, size=0.2):
    """Draw a small filled square (a sensor) centred on ``(x, y)``."""
    ax.add_patch(Rectangle((x - 0.5 * size, y - 0.5 * size), size, size,
                           facecolor=_SIGNAL, edgecolor=_INK, lw=0.8,
                           zorder=4))


def _label(ax, x, y, text, ha="center", va="center", fontsize=_FS_TEXT, **kw):
    """Place a plain text label."""
    ax.text(x, y, text, ha=ha, va=va, fontsize=fontsize, **kw)


# ---------------------------------------------------------------------------
# Chapter 1: suspension types (car body / wheel / road pictures)
# ---------------------------------------------------------------------------
# Common geometry of Figs 1.1-1.3 (road at y = 0).
_R_WHEEL = 0.75
_Y_AXLE = _R_WHEEL  # wheel centre
_Y_PLATE = 1.9  # lower attachment bar (wheel carrier)
_Y_BODY = 3.7  # underside of the car body
_H_BODY = 1.1


def _chapter1_base(ax, body_half_width, plate_half_width, road=(-2.6, 2.6)):
    """Draw road, wheel, wheel carrier and car body shared by Figs 1.1-1.3."""
    _ground(ax, road[0], road[1], 0.0)
    _wheel(ax, (0.0, _Y_AXLE), _R_WHEEL)
    # wheel carrier: post from hub to a horizontal bar
    ax.plot([0, 0], [_Y_AXLE, _Y_PLATE], color=_INK, lw=_LW + 1.0, zorder=1)
    ax.plot([-plate_half_width, plate_half_width], [_Y_PLATE, _Y_PLATE],
            color=_INK, lw=_LW + 1.6, solid_capstyle="butt")
    _box(ax, -body_half_width, _Y_BODY, 2 * body_half_width, _H_BODY,
         label="car body", fontsize=_FS_TEXT + 1)
    _label(ax, -_R_WHEEL - 0.15, _Y_AXLE, "wheel", ha="right")
    _label(ax, road[1], -0.38, "road", ha="right")


def draw_passive_suspension(title=None):
    """Draw Fig 1.1, the passive suspension system.

    The car body is carried on a spring and a damper acting in parallel
    between the body and the wheel, which rolls on the road.

    Parameters
    ----------
    title : str, optional
        If given, set as the figure's suptitle.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure with a single Axes holding the schematic.
    """
    fig, ax = _new_axes((4.6, 4.8), title)
    _chapter1_base(ax, body_half_width=1.6, plate_half_width=1.0)
    xs, xd = -0.6, 0.6
    _spring(ax, (xs, _Y_PLATE), (xs, _Y_BODY))
    _damper(ax, (xd, _Y_PLATE), (xd, _Y_BODY))
    ymid = 0.5 * (_Y_PLATE + _Y_BODY)
    _label(ax, xs - 0.32, ymid, "spring", ha="right")
    _label(ax, xd + 0.32, ymid, "damper", ha="left")
    _finish(ax, (-2.7, 2.7), (-0.6, 5.1))
    return fig


def draw_semi_active_suspension(title=None):
    """Draw Fig 1.2, the semi-active suspension system.

    A spring acts in parallel with an adjustable (semi-active) damper; a
    controller varies the damping through a signal line (dashed).

    Parameters
    ----------
    title : str, optional
        If given, set as the figure's suptitle.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure with a single Axes holding the schematic.
    """
    fig, ax = _new_axes((6.0, 4.8), title)
    _chapter1_base(ax, body_half_width=1.6, plate_half_width=1.0)
    xs, xd = -0.6, 0.6
    _spring(ax, (xs, _Y_PLATE), (xs, _Y_BODY))
    _damper(ax, (xd, _Y_PLATE), (xd, _Y_BODY), adjustable=True)
    ymid = 0.5 * (_Y_PLATE + _Y_BODY)
    _label(ax, xs - 0.32, ymid, "spring", ha="right")
    _label(ax, xd + 0.5, _Y_PLATE + 0.3, "adjustable\ndamper", ha="left",
           va="center")
    # controller and its command line to the damper (cylinder centre)
    y_cyl = _Y_PLATE + 0.45 * (_Y_BODY - _Y_PLATE)
    cx, cw, ch = 2.5, 1.5, 0.6
    cy = y_cyl - 0.5 * ch
    _box(ax, cx, cy, cw, ch, label="controller", face=_BOX_FACE,
         fontsize=_FS_TEXT)
    _signal(ax, [(cx, y_cyl), (xd + 0.22, y_cyl)])
    _finish(ax, (-2.7, 4.2), (-0.6, 5.1))
    return fig


def draw_active_suspension(title=None):
    """Draw Fig 1.3, the active suspension system.

    A spring, a damper and a force actuator act in parallel between the car
    body and the wheel.  Two accelerometers (on the body and on the wheel)
    and a displacement transducer (suspension travel) feed a controller,
    which commands the actuator.

    Parameters
    ----------
    title : str, optional
        If given, set as the figure's suptitle.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure with a single Axes holding the schematic.
    """
    fig, ax = _new_axes((6.6, 6.0), title)
    _chapter1_base(ax, body_half_width=2.0, plate_half_width=1.95)
    xt, xs, xd, xa = -1.7, -0.9, 0.1, 1.3
    _spring(ax, (xs, _Y_PLATE), (xs, _Y_BODY))
    _damper(ax, (xd, _Y_PLATE), (xd, _Y_BODY))
    a_x0, a_y0, a_w, a_h = _actuator(ax, (xa, _Y_PLATE), (xa, _Y_BODY),
                                     width=0.52, text="actuator",
                                     box_frac=(0.2, 0.8))
    # force arrows: the actuator pushes the body up and the wheel down
    fx = xa - 0.5
    _arrow(ax, (fx, _Y_BODY - 0.5), (fx, _Y_BODY - 0.04), color=_FORCE)
    _arrow(ax, (fx, _Y_PLATE + 0.5), (fx, _Y_PLATE + 0.04), color=_FORCE)
    # displacement transducer: telescopic element between carrier and body
    gap = _Y_BODY - _Y_PLATE
    ax.add_patch(Rectangle((xt - 0.07, _Y_PLATE), 0.14, 0.6 * gap,
                           facecolor="white", edgecolor=_SIGNAL, lw=1.2,
                           zorder=2))
    ax.add_patch(Rectangle((xt - 0.035, _Y_PLATE + 0.45 * gap),
                           0.07, 0.55 * gap, facecolor=_SIGNAL,
                           edgecolor=_SIGNAL, lw=0.8, zorder=2))
    # accelerometers on top of the body and under the wheel carrier
    s_body = (0.7, _Y_BODY + _H_BODY + 0.1)
    s_wheel = (-1.4, _Y_PLATE - 0.18)
    _sensor(ax, *s_body)
    _sensor(ax, *s_wheel)
    _label(ax, s_body[0] + 0.2, s_body[1] + 0.05, "accelerometer",
           ha="left", va="bottom", fontsize=_FS_TEXT - 1)
    _label(ax, s_wheel[0], s_wheel[1] - 0.2, "accelerometer",
           ha="center", va="top", fontsize=_FS_TEXT - 1)
    y_tr = _Y_PLATE + 0.3 * gap
    _label(ax, -3.0, y_tr, "displacement\ntransducer", ha="right",
           va="center", fontsize=_FS_TEXT - 1)
    # controller above the body, with its signal lines
    cw, ch = 2.0, 0.65
    cx, cy = -0.5 * cw, _Y_BODY + _H_BODY + 0.85
    _box(ax, cx, cy, cw, ch, label="controller", face=_BOX_FACE,
         fontsize=_FS_TEXT)
    # body accelerometer -> controller
    _signal(ax, [(s_body[0], s_body[1] + 0.1), (s_body[0], cy)])
    # displacement transducer -> controller
    x1 = -2.5
    _signal(ax, [(xt - 0.07, y_tr), (x1, y_tr), (x1, cy + 0.3 * ch),
                 (cx, cy + 0.3 * ch)])
    # wheel accelerometer -> controller
    x2 = -2.8
    _signal(ax, [(s_wheel[0] - 0.1, s_wheel[1]), (x2, s_wheel[1]),
                 (x2, cy + 0.7 * ch), (cx, cy + 0.7 * ch)])
    # controller -> actuator
    x3 = 2.5
    y_cmd = 0.5 * (_Y_PLATE + _Y_BODY)
    _signal(ax, [(cx + cw, cy + 0.5 * ch), (x3, cy + 0.5 * ch),
                 (x3, y_cmd), (a_x0 + a_w, y_cmd)])
    _finish(ax, (-4.4, 2.8), (-0.6, cy + ch + 0.2))
    return fig


# ---------------------------------------------------------------------------
# Chapter 2: quarter-car models
# ---------------------------------------------------------------------------
# Common geometry of Figs 2.1-2.2 (road at y = 0).
_Y_MW = 1.5  # underside of the wheel mass
_H_MW = 0.8
_Y_MB = 4.0  # underside of the body mass
_H_MB = 1.1


def _quarter_car_base(ax, half_width_b, half_width_w):
    """Draw road, tyre spring, both masses and the displacement arrows."""
    xr = max(half_width_b, half_width_w) + 0.45
    _ground(ax, -xr, xr + 0.25, 0.0)
    _spring(ax, (0.0, 0.0), (0.0, _Y_MW), n_coils=4)
    _label(ax, 0.35, 0.5 * _Y_MW, r"$k_w$", ha="left", fontsize=_FS_LABEL)
    _box(ax, -half_width_w, _Y_MW, 2 * half_width_w, _H_MW, label=r"$m_w$")
    _box(ax, -half_width_b, _Y_MB, 2 * half_width_b, _H_MB, label=r"$m_b$")
    _displacement(ax, xr, _Y_MB + 0.5 * _H_MB, r"$x_b$")
    _displacement(ax, xr, _Y_MW + 0.5 * _H_MW, r"$x_w$")
    _displacement(ax, xr, 0.0, r"$w$", tick=0)
    return xr


def draw_quarter_car_passive(title=None):
    """Draw Fig 2.1, the passive quarter-car model.

    The sprung (body) mass :math:`m_b` is supported on the suspension spring
    :math:`k_b` and damper :math:`c_b` acting in parallel on the unsprung
    (wheel) mass :math:`m_w`, which rests on the road through the tyre
    spring :math:`k_w`.  Displacements :math:`x_b`, :math:`x_w` and the road
    displacement :math:`w` are drawn positive upwards.

    Parameters
    ----------
    title : str, optional
        If given, set as the figure's suptitle.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure with a single Axes holding the schematic.
    """
    fig, ax = _new_axes((4.4, 5.0), title)
    _quarter_car_base(ax, half_width_b=1.3, half_width_w=1.0)
    y0, y1 = _Y_MW + _H_MW, _Y_MB
    xs, xd = -0.55, 0.55
    _spring(ax, (xs, y0), (xs, y1))
    _damper(ax, (xd, y0), (xd, y1))
    ymid = 0.5 * (y0 + y1)
    _label(ax, xs - 0.3, ymid, r"$k_b$", ha="right", fontsize=_FS_LABEL)
    _label(ax, xd + 0.3, ymid, r"$c_b$", ha="left", fontsize=_FS_LABEL)
    _finish(ax, (-2.0, 2.45), (-0.4, 5.4))
    return fig


def draw_quarter_car_active(title=None):
    """Draw Fig 2.2, the active quarter-car model.

    As :func:`draw_quarter_car_passive`, with a force actuator acting in
    parallel with the suspension spring :math:`k_b` and damper :math:`c_b`.
    The actuator force :math:`f_a` pushes the body mass up and, in
    reaction, the wheel mass down (arrows).

    Parameters
    ----------
    title : str, optional
        If given, set as the figure's suptitle.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure with a single Axes holding the schematic.
    """
    fig, ax = _new_axes((4.8, 5.0), title)
    _quarter_car_base(ax, half_width_b=1.5, half_width_w=1.3)
    y0, y1 = _Y_MW + _H_MW, _Y_MB
    xs, xa, xd = -0.95, 0.0, 0.95
    _spring(ax, (xs, y0), (xs, y1))
    _actuator(ax, (xa, y0), (xa, y1), width=0.36, box_frac=(0.3, 0.7))
    _damper(ax, (xd, y0), (xd, y1))
    ymid = 0.5 * (y0 + y1)
    _label(ax, xs - 0.3, ymid, r"$k_b$", ha="right", fontsize=_FS_LABEL)
    _label(ax, xd + 0.3, ymid, r"$c_b$", ha="left", fontsize=_FS_LABEL)
    # f_a acts on the body upwards and on the wheel downwards
    fx = xa + 0.3
    _arrow(ax, (fx, y1 - 0.45), (fx, y1 - 0.03), color=_FORCE,
           label=r"$f_a$", label_offset=(0.06, -0.2), fontsize=_FS_LABEL)
    _arrow(ax, (fx, y0 + 0.45), (fx, y0 + 0.03), color=_FORCE,
           label=r"$f_a$", label_offset=(0.06, 0.2), fontsize=_FS_LABEL)
    _finish(ax, (-2.2, 2.65), (-0.4, 5.4))
    return fig


#: Thesis figure number -> drawing function.
SCHEMATICS = {
    "1.1": draw_passive_suspension,
    "1.2": draw_semi_active_suspension,
    "1.3": draw_active_suspension,
    "2.1": draw_quarter_car_passive,
    "2.2": draw_quarter_car_active,
}
