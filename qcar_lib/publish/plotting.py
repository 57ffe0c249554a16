"""Plotting helpers: each returns a new :class:`ReaderFigure`, touches no global state.

Signals are passed in SI; a helper converts at the edge (e.g. m to cm) and
says so in the axis label. Save with :func:`qcar_lib.publish.outputs.save_figure`.

Why :class:`ReaderFigure`: the figures are built with
:class:`matplotlib.figure.Figure` directly, not through :mod:`matplotlib.pyplot`
(no figure manager, no global state). Such a figure has no inline
representation of its own: IPython's PNG formatter for figures is only
registered when pyplot's inline backend is activated, so a bare ``fig`` at the
end of a cell printed ``<Figure size 700x360 with 1 Axes>``. A
:class:`ReaderFigure` renders itself as the PNG that
:func:`qcar_lib.publish.outputs.save_figure` writes (same dpi, same metadata, so the same
bytes), with its title as the text alternative.
"""

from __future__ import annotations

import io as _io

from matplotlib.figure import Figure

#: dots per inch of the inline PNG; equal to :func:`qcar_lib.publish.outputs.save_figure`'s default
DISPLAY_DPI = 120

__all__ = ["ReaderFigure", "DISPLAY_DPI", "figure_caption", "UNITS", "time_figure", "transmissibility_figure", "panel_figure", "bar_figure", "CRITERION_LABELS", "STYLE", "series_label", "style_of", "minmax_decimate"]

#: criterion -> (axis label with display unit, factor from SI to that unit)
UNITS = {
    "body_acceleration": ("body acceleration (m/s$^2$)", 1.0),
    "suspension_travel": ("suspension travel $x_b - x_w$ (cm)", 100.0),
    "wheel_deflection": ("wheel deflection $x_w - w$ (cm)", 100.0),
    "road": ("road height $w$ (cm)", 100.0),
    "road_rate": ("road rate $\\dot w$ (m/s)", 1.0),
    "control_force": ("actuator force $f_a$ (N)", 1.0),
    "sigma": ("sliding variable $\\sigma$ (-)", 1.0),
    "error_m": ("estimation error (mm)", 1000.0),
    "velocity_error": ("estimation error (m/s)", 1.0),
}


def figure_caption(fig: Figure) -> str:
    """The figure's title: its suptitle, else the first axes' title, else ``"figure"``."""
    sup = getattr(fig, "_suptitle", None)
    if sup is not None and sup.get_text():
        return sup.get_text()
    for ax in fig.axes:
        if ax.get_title():
            return ax.get_title()
    return "figure"


class ReaderFigure(Figure):
    """A :class:`matplotlib.figure.Figure` that Jupyter shows inline as a PNG.

    ``_repr_png_`` shows the bytes that :func:`qcar_lib.publish.outputs.save_figure` wrote, so
    the inline image of a saved figure is byte-identical to its file (a second
    drawing can differ by a pixel: a constrained layout is recomputed on each
    draw); a figure never saved renders at :data:`DISPLAY_DPI`. ``repr`` gives the title, never
    matplotlib's ``<Figure size ...>``.
    """

    def _repr_png_(self) -> bytes:
        saved = getattr(self, "_qcar_saved_png", None)
        if saved is not None:  # saved by qcar_lib.publish.outputs.save_figure: show the file's bytes, not a new drawing
            return saved
        buf = _io.BytesIO()
        self.savefig(buf, format="png", dpi=DISPLAY_DPI, metadata={"Software": None})
        return buf.getvalue()

    def __repr__(self) -> str:
        w, h = self.get_size_inches()
        return f"[figure: {figure_caption(self)} ({w:g} x {h:g} in)]"


CRITERION_LABELS = {k: v[0] for k, v in UNITS.items()}
#: line styles per series name; passive is the grey baseline.
STYLE = {
    "passive": dict(color="0.55", lw=1.2, ls="--"),
    "lqr": dict(color="tab:blue", lw=1.4),
    "pismc": dict(color="tab:red", lw=1.4),
    "plant": dict(color="k", lw=1.4),
    "observer": dict(color="tab:orange", lw=1.2, ls="--"),
    "true": dict(color="k", lw=1.4),
    "estimate": dict(color="tab:orange", lw=1.2, ls="--"),
    "+delta": dict(color="0.5", lw=0.9, ls=":"),
    "-delta": dict(color="0.5", lw=0.9, ls=":"),
}


def series_label(name: str) -> str:
    """How a reader sees a series: a controller's name (first word) shown as its label.

    >>> series_label("pismc delta=15")
    'PISMC delta=15'
    >>> series_label("observer")
    'observer'
    """
    from ..sim.controllers import label

    head, sep, rest = name.partition(" ")
    return label(head) + sep + rest


def style_of(name: str) -> dict:
    """The line style of a series: :data:`STYLE` of its first word, a controller's name or label.

    >>> style_of("PISMC rho=3") == style_of("pismc") == STYLE["pismc"]
    True
    """
    from ..sim.controllers import LABELS

    head = name.split(" ")[0]
    by_label = {v: k for k, v in LABELS.items()}
    return STYLE.get(head, STYLE.get(by_label.get(head, ""), {}))


def time_figure(series: dict, quantity: str, title: str, xlim=None, figsize=(7.0, 3.6),
                note: str | None = None) -> Figure:
    """One time plot of several signals of one quantity.

    Parameters
    ----------
    series : dict
        label -> ``(t, y)``, ``t`` in s and ``y`` in SI.
    quantity : str
        A key of :data:`UNITS` (sets the axis label and the display unit).
    title : str
        Figure title (include the thesis figure number).
    xlim : (float, float), optional
        Time window, s.
    note : str, optional
        A line of text under the axes (e.g. the option values).
    """
    if quantity not in UNITS:
        raise ValueError(f"quantity must be one of {sorted(UNITS)}; got {quantity!r}")
    label, factor = UNITS[quantity]
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    ax = fig.add_subplot()
    for name, (t, y) in series.items():
        style = style_of(name)
        ax.plot(t, factor * y, label=series_label(name), **style)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(label)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    if xlim is not None:
        ax.set_xlim(*xlim)
    if len(series) > 1:
        ax.legend(fontsize=8, loc="best")
    if note:
        fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.96))  # room for the note under the axes
        fig.text(0.01, 0.005, note, fontsize=6, color="0.4", ha="left", va="bottom")
    return fig


def transmissibility_figure(f_hz, mags: dict, modes_hz: dict, title: str,
                            figsize=(7.0, 6.0)) -> Figure:
    """Magnitude plots (log-log) of road-to-criterion transmissibilities, modes marked.

    Parameters
    ----------
    f_hz : array (n,)
        Frequencies, Hz.
    mags : dict
        criterion -> magnitude (n,), SI per metre of road; or criterion -> dict
        series label -> magnitude, to overlay several loops.
    modes_hz : dict
        mode name -> natural frequency, Hz (vertical lines).
    """
    units = {"body_acceleration": "(m/s$^2$)/m", "suspension_travel": "m/m", "wheel_deflection": "m/m"}
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    axes = fig.subplots(len(mags), 1, sharex=True)
    for ax, (name, m) in zip(axes, mags.items()):
        series = m if isinstance(m, dict) else {"passive": m}
        for label, y in series.items():
            ax.loglog(f_hz, y, label=series_label(label), **style_of(label))
        for mode, fm in modes_hz.items():
            ax.axvline(fm, color="0.6", lw=0.8, ls=":")
            ax.text(fm, ax.get_ylim()[1], f" {mode} {fm:.2f} Hz", fontsize=7, va="top", color="0.35")
        ax.set_ylabel(f"{name.replace('_', ' ')}\n{units.get(name, '')}", fontsize=8)
        ax.grid(True, which="both", alpha=0.25)
        if len(series) > 1:
            ax.legend(fontsize=7)
    axes[-1].set_xlabel("frequency (Hz)")
    fig.suptitle(title, fontsize=10)
    return fig


def panel_figure(panels, title: str, xlim=None, figsize=None) -> Figure:
    """Stacked time plots sharing the time axis.

    Parameters
    ----------
    panels : sequence of (quantity, series) or (quantity, series, ylabel)
        ``quantity`` a key of :data:`UNITS` (display unit and default axis
        label); ``series`` label -> ``(t, y)`` in SI; ``ylabel``, optional,
        replaces the axis label (say which signal the panel shows; keep the
        display unit of ``quantity`` in it).
    title : str
    """
    panels = [tuple(pn) for pn in panels]
    for pn in panels:
        if len(pn) not in (2, 3) or pn[0] not in UNITS:
            raise ValueError(f"each panel must be (quantity, series[, ylabel]) with quantity in {sorted(UNITS)}; got {pn[:1]!r}")
    fig = ReaderFigure(figsize=figsize or (7.0, 2.1 * len(panels) + 0.6), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (quantity, series, *custom) in zip(axes, panels):
        label, factor = UNITS[quantity]
        label = custom[0] if custom else label
        for name, (t, y) in series.items():
            ax.plot(t, factor * y, label=series_label(name), **style_of(name))
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
        if len(series) > 1:
            ax.legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("time (s)")
    if xlim is not None:
        axes[-1].set_xlim(*xlim)
    fig.suptitle(title, fontsize=10)
    return fig


def bar_figure(labels, values, ylabel: str, title: str, reference=None, figsize=(7.0, 3.8)) -> Figure:
    """Horizontal bars of one value per label; ``reference`` draws a dashed line (e.g. passive)."""
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    ax = fig.add_subplot()
    y = list(range(len(labels)))
    ax.barh(y, values, color="tab:blue")
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel(ylabel)
    if reference is not None:
        ax.axvline(reference, color="0.4", ls="--", lw=1)
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="x", alpha=0.3)
    return fig


def minmax_decimate(t, y, n_bins: int):
    """A line thinned for display to what ``n_bins`` pixel columns can show, its extremes kept.

    The samples are cut into ``n_bins`` runs of equal length; each run keeps its smallest and its
    largest sample (in time order), and the first and last samples are kept. Every local extreme
    that a pixel column could show stays, so the displayed peak (largest ``|y|``) and the displayed
    range equal the full line's: a narrow spike is never hidden (a plain stride can step over it).
    For display only: numbers shown beside a plot are computed from the full line.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Time (s) and value (any unit) of the line.
    n_bins : int
        Pixel columns available (>= 1); a line of at most ``2 n_bins`` samples is returned whole.

    Returns
    -------
    t_d, y_d : ndarray, shape (m,)
        The kept samples, in time order, ``m <= 2 n_bins + 2``.
    """
    import numpy as np

    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if t.ndim != 1 or y.shape != t.shape:
        raise ValueError(f"t and y must be 1-D arrays of one length; got shapes {t.shape} and {y.shape}")
    if isinstance(n_bins, bool) or not isinstance(n_bins, (int, np.integer)) or n_bins < 1:
        raise ValueError(f"n_bins must be an integer >= 1 (pixel columns); got {n_bins!r:.200}")
    n = y.size
    if n <= 2 * n_bins:
        return t, y
    size = -(-n // int(n_bins))  # samples a run, rounded up
    runs = -(-n // size)
    padded = np.concatenate([y, np.full(runs * size - n, y[-1])]).reshape(runs, size)
    base = np.arange(runs) * size
    keep = np.concatenate([[0, n - 1], np.minimum(base + padded.argmin(axis=1), n - 1),
                           np.minimum(base + padded.argmax(axis=1), n - 1)])
    keep = np.unique(keep)
    return t[keep], y[keep]
