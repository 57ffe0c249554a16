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

All figures are assembled from the drawing helpers of
:mod:`qcar_lib.publish.schematic_symbols` (zig-zag spring, damper, actuator, mass box,
wheel, ground hatch, arrow), so the symbols look identical in every figure.
"""

from __future__ import annotations

from matplotlib.patches import Rectangle

from .schematic_symbols import (BOX_FACE, FORCE, FS_LABEL, FS_TEXT, INK, LW, SIGNAL, draw_actuator, draw_arrow, draw_box,
                                draw_damper, draw_displacement, draw_ground, draw_label, draw_sensor, draw_signal,
                                draw_spring, draw_wheel, finish_axes, new_axes)

__all__ = [
    "draw_passive_suspension",
    "draw_semi_active_suspension",
    "draw_active_suspension",
    "draw_quarter_car_passive",
    "draw_quarter_car_active",
    "SCHEMATICS",
]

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
    draw_ground(ax, road[0], road[1], 0.0)
    draw_wheel(ax, (0.0, _Y_AXLE), _R_WHEEL)
    # wheel carrier: post from hub to a horizontal bar
    ax.plot([0, 0], [_Y_AXLE, _Y_PLATE], color=INK, lw=LW + 1.0, zorder=1)
    ax.plot([-plate_half_width, plate_half_width], [_Y_PLATE, _Y_PLATE],
            color=INK, lw=LW + 1.6, solid_capstyle="butt")
    draw_box(ax, -body_half_width, _Y_BODY, 2 * body_half_width, _H_BODY,
         label="car body", fontsize=FS_TEXT + 1)
    draw_label(ax, -_R_WHEEL - 0.15, _Y_AXLE, "wheel", ha="right")
    draw_label(ax, road[1], -0.38, "road", ha="right")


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
    fig, ax = new_axes((4.6, 4.8), title)
    _chapter1_base(ax, body_half_width=1.6, plate_half_width=1.0)
    xs, xd = -0.6, 0.6
    draw_spring(ax, (xs, _Y_PLATE), (xs, _Y_BODY))
    draw_damper(ax, (xd, _Y_PLATE), (xd, _Y_BODY))
    ymid = 0.5 * (_Y_PLATE + _Y_BODY)
    draw_label(ax, xs - 0.32, ymid, "spring", ha="right")
    draw_label(ax, xd + 0.32, ymid, "damper", ha="left")
    finish_axes(ax, (-2.7, 2.7), (-0.6, 5.1))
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
    fig, ax = new_axes((6.0, 4.8), title)
    _chapter1_base(ax, body_half_width=1.6, plate_half_width=1.0)
    xs, xd = -0.6, 0.6
    draw_spring(ax, (xs, _Y_PLATE), (xs, _Y_BODY))
    draw_damper(ax, (xd, _Y_PLATE), (xd, _Y_BODY), adjustable=True)
    ymid = 0.5 * (_Y_PLATE + _Y_BODY)
    draw_label(ax, xs - 0.32, ymid, "spring", ha="right")
    draw_label(ax, xd + 0.5, _Y_PLATE + 0.3, "adjustable\ndamper", ha="left",
           va="center")
    # controller and its command line to the damper (cylinder centre)
    y_cyl = _Y_PLATE + 0.45 * (_Y_BODY - _Y_PLATE)
    cx, cw, ch = 2.5, 1.5, 0.6
    cy = y_cyl - 0.5 * ch
    draw_box(ax, cx, cy, cw, ch, label="controller", face=BOX_FACE,
         fontsize=FS_TEXT)
    draw_signal(ax, [(cx, y_cyl), (xd + 0.22, y_cyl)])
    finish_axes(ax, (-2.7, 4.2), (-0.6, 5.1))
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
    fig, ax = new_axes((6.6, 6.0), title)
    _chapter1_base(ax, body_half_width=2.0, plate_half_width=1.95)
    xt, xs, xd, xa = -1.7, -0.9, 0.1, 1.3
    draw_spring(ax, (xs, _Y_PLATE), (xs, _Y_BODY))
    draw_damper(ax, (xd, _Y_PLATE), (xd, _Y_BODY))
    a_x0, a_y0, a_w, a_h = draw_actuator(ax, (xa, _Y_PLATE), (xa, _Y_BODY),
                                     width=0.52, text="actuator",
                                     box_frac=(0.2, 0.8))
    # force arrows: the actuator pushes the body up and the wheel down
    fx = xa - 0.5
    draw_arrow(ax, (fx, _Y_BODY - 0.5), (fx, _Y_BODY - 0.04), color=FORCE)
    draw_arrow(ax, (fx, _Y_PLATE + 0.5), (fx, _Y_PLATE + 0.04), color=FORCE)
    # displacement transducer: telescopic element between carrier and body
    gap = _Y_BODY - _Y_PLATE
    ax.add_patch(Rectangle((xt - 0.07, _Y_PLATE), 0.14, 0.6 * gap,
                           facecolor="white", edgecolor=SIGNAL, lw=1.2,
                           zorder=2))
    ax.add_patch(Rectangle((xt - 0.035, _Y_PLATE + 0.45 * gap),
                           0.07, 0.55 * gap, facecolor=SIGNAL,
                           edgecolor=SIGNAL, lw=0.8, zorder=2))
    # accelerometers on top of the body and under the wheel carrier
    s_body = (0.7, _Y_BODY + _H_BODY + 0.1)
    s_wheel = (-1.4, _Y_PLATE - 0.18)
    draw_sensor(ax, *s_body)
    draw_sensor(ax, *s_wheel)
    draw_label(ax, s_body[0] + 0.2, s_body[1] + 0.05, "accelerometer",
           ha="left", va="bottom", fontsize=FS_TEXT - 1)
    draw_label(ax, s_wheel[0], s_wheel[1] - 0.2, "accelerometer",
           ha="center", va="top", fontsize=FS_TEXT - 1)
    y_tr = _Y_PLATE + 0.3 * gap
    draw_label(ax, -3.0, y_tr, "displacement\ntransducer", ha="right",
           va="center", fontsize=FS_TEXT - 1)
    # controller above the body, with its signal lines
    cw, ch = 2.0, 0.65
    cx, cy = -0.5 * cw, _Y_BODY + _H_BODY + 0.85
    draw_box(ax, cx, cy, cw, ch, label="controller", face=BOX_FACE,
         fontsize=FS_TEXT)
    # body accelerometer -> controller
    draw_signal(ax, [(s_body[0], s_body[1] + 0.1), (s_body[0], cy)])
    # displacement transducer -> controller
    x1 = -2.5
    draw_signal(ax, [(xt - 0.07, y_tr), (x1, y_tr), (x1, cy + 0.3 * ch),
                 (cx, cy + 0.3 * ch)])
    # wheel accelerometer -> controller
    x2 = -2.8
    draw_signal(ax, [(s_wheel[0] - 0.1, s_wheel[1]), (x2, s_wheel[1]),
                 (x2, cy + 0.7 * ch), (cx, cy + 0.7 * ch)])
    # controller -> actuator
    x3 = 2.5
    y_cmd = 0.5 * (_Y_PLATE + _Y_BODY)
    draw_signal(ax, [(cx + cw, cy + 0.5 * ch), (x3, cy + 0.5 * ch),
                 (x3, y_cmd), (a_x0 + a_w, y_cmd)])
    finish_axes(ax, (-4.4, 2.8), (-0.6, cy + ch + 0.2))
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
    draw_ground(ax, -xr, xr + 0.25, 0.0)
    draw_spring(ax, (0.0, 0.0), (0.0, _Y_MW), n_coils=4)
    draw_label(ax, 0.35, 0.5 * _Y_MW, r"$k_w$", ha="left", fontsize=FS_LABEL)
    draw_box(ax, -half_width_w, _Y_MW, 2 * half_width_w, _H_MW, label=r"$m_w$")
    draw_box(ax, -half_width_b, _Y_MB, 2 * half_width_b, _H_MB, label=r"$m_b$")
    draw_displacement(ax, xr, _Y_MB + 0.5 * _H_MB, r"$x_b$")
    draw_displacement(ax, xr, _Y_MW + 0.5 * _H_MW, r"$x_w$")
    draw_displacement(ax, xr, 0.0, r"$w$", tick=0)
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
    fig, ax = new_axes((4.4, 5.0), title)
    _quarter_car_base(ax, half_width_b=1.3, half_width_w=1.0)
    y0, y1 = _Y_MW + _H_MW, _Y_MB
    xs, xd = -0.55, 0.55
    draw_spring(ax, (xs, y0), (xs, y1))
    draw_damper(ax, (xd, y0), (xd, y1))
    ymid = 0.5 * (y0 + y1)
    draw_label(ax, xs - 0.3, ymid, r"$k_b$", ha="right", fontsize=FS_LABEL)
    draw_label(ax, xd + 0.3, ymid, r"$c_b$", ha="left", fontsize=FS_LABEL)
    finish_axes(ax, (-2.0, 2.45), (-0.4, 5.4))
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
    fig, ax = new_axes((4.8, 5.0), title)
    _quarter_car_base(ax, half_width_b=1.5, half_width_w=1.3)
    y0, y1 = _Y_MW + _H_MW, _Y_MB
    xs, xa, xd = -0.95, 0.0, 0.95
    draw_spring(ax, (xs, y0), (xs, y1))
    draw_actuator(ax, (xa, y0), (xa, y1), width=0.36, box_frac=(0.3, 0.7))
    draw_damper(ax, (xd, y0), (xd, y1))
    ymid = 0.5 * (y0 + y1)
    draw_label(ax, xs - 0.3, ymid, r"$k_b$", ha="right", fontsize=FS_LABEL)
    draw_label(ax, xd + 0.3, ymid, r"$c_b$", ha="left", fontsize=FS_LABEL)
    # f_a acts on the body upwards and on the wheel downwards
    fx = xa + 0.3
    draw_arrow(ax, (fx, y1 - 0.45), (fx, y1 - 0.03), color=FORCE,
           label=r"$f_a$", label_offset=(0.06, -0.2), fontsize=FS_LABEL)
    draw_arrow(ax, (fx, y0 + 0.45), (fx, y0 + 0.03), color=FORCE,
           label=r"$f_a$", label_offset=(0.06, 0.2), fontsize=FS_LABEL)
    finish_axes(ax, (-2.2, 2.65), (-0.4, 5.4))
    return fig


#: Thesis figure number -> drawing function.
SCHEMATICS = {
    "1.1": draw_passive_suspension,
    "1.2": draw_semi_active_suspension,
    "1.3": draw_active_suspension,
    "2.1": draw_quarter_car_passive,
    "2.2": draw_quarter_car_active,
}
