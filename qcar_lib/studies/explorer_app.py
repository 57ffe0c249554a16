"""The explorer's app (issue 27): ipywidgets controls, one Agg figure redrawn in place, the table, the verdicts.

:class:`Explorer` renders a setting through :func:`qcar_lib.studies.explorer.compute` (the library's numbers);
a setting that cannot be built shows its reason (:func:`qcar_lib.studies.explorer.plain_reason`) and keeps
the last good figures; renders are coalesced by :class:`qcar_lib.studies.explorer.LatestWins`.
"""

from __future__ import annotations

import html
import io
import json
import os
import time
import warnings

from ..sim.controllers import LABELS
from .explorer import (LIVE_ENV, READINGS, ROADS, THESIS, LatestWins, _buildable_choices, _check_setting, c_entries_note,
                       compute, plain_reason)
from ..model.quarter_car import CRITERIA
from ..model.options import OPTIONS

__all__ = ["Explorer", "GROUPS", "table_html", "verdicts_html"]

_VERDICT_COLOUR = {"reproduced": "#1a7f37", "partly reproduced": "#9a6700", "not reproduced": "#cf222e",
                   "not testable": "#57606a"}
_COLOURS = {"passive": "0.55", "lqr": "tab:blue", "pismc": "tab:red"}
_CRIT_LABEL = {"body_acceleration": ("body acceleration", "m/s²"), "suspension_travel": ("suspension travel", "m"),
               "wheel_deflection": ("wheel deflection", "m")}


class _Figure:
    """One Agg figure of six panels whose lines are updated in place (``set_data``) and blitted.

    Drawing cost is mostly text (tick labels, titles, legends), not lines. So after the first full
    draw (constrained layout, then frozen) each panel keeps a background: its cell of the figure
    drawn without its lines and legend, for its current axis limits. A move then restores each
    panel's background, draws its lines (``draw_artist``) and pastes its legend's pixels back (the
    legends are opaque, so their pixels do not depend on the lines under them); only a panel whose
    limits changed to new values redraws its background (its ticks; the last few are kept). Limits are rounded to tick values
    (``axes.autolimit_mode = round_numbers``), so a small move often keeps them. Lines are thinned
    for display by :func:`qcar_lib.publish.plotting.minmax_decimate` to two samples per pixel column
    (peaks kept); the table and verdicts are computed from the full runs, never from these.

    Parameters
    ----------
    dpi : int
        Dots per inch of the 12 x 6.4 in figure.
    blit : bool
        False: every draw is a full ``canvas.draw()`` (the reference the blitted pixels are tested
        against).
    decimate : bool
        False: the lines keep every sample.
    """

    GRID = (2, 3)
    YLABEL_OFFSET_PT = 34.0  # pt, from the left spine to the y label
    BACKGROUNDS = 8  # backgrounds kept per panel (a reader moving a control back and forth finds them)

    def __init__(self, dpi: int = 72, blit: bool = True, decimate: bool = True):
        from ..publish.plotting import ReaderFigure

        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.blit, self.decimate = bool(blit), bool(decimate)
        self.fig = ReaderFigure(figsize=(12, 6.4), dpi=dpi, layout="constrained")
        FigureCanvasAgg(self.fig)  # drawn off screen; its RGBA buffer is encoded by png()
        axes = self.fig.subplots(*self.GRID, sharex=True)
        self.axes = axes.ravel()
        self.lines = {}
        legend = dict(loc="upper left", fontsize=8, framealpha=1.0, fancybox=False)  # opaque: blitted as pixels
        for ax, k in zip(self.axes[:3], CRITERIA):
            name, unit = _CRIT_LABEL[k]
            ax.set_title(name, y=1.0)
            ax.set_ylabel(unit)
            for c in ("passive", "lqr", "pismc"):
                (self.lines[(k, c)],) = ax.plot([], [], color=_COLOURS[c], lw=1, label=LABELS[c])
        self.axes[0].legend(**legend)
        ax = self.axes[3]
        ax.set_title("PISMC sliding variable σ, layer ±δ", y=1.0)
        (self.lines["sigma"],) = ax.plot([], [], color="tab:red", lw=1, label="σ")
        (self.lines["+delta"],) = ax.plot([], [], color="k", lw=0.8, ls="--", label="±δ")
        (self.lines["-delta"],) = ax.plot([], [], color="k", lw=0.8, ls="--")
        ax.legend(**legend)
        ax = self.axes[4]
        ax.set_title("PISMC force (3.17) in its terms", y=1.0)
        ax.set_ylabel("N")
        for k, col in (("linear", "tab:green"), ("disturbance", "tab:purple"), ("switching", "tab:orange"),
                       ("total", "k")):
            (self.lines[("force", k)],) = ax.plot([], [], color=col, lw=1, label=k)
        ax.legend(**legend)
        ax = self.axes[5]
        ax.set_title("judged road, its estimate (PISMC)", y=1.0)
        ax.set_ylabel("m")
        (self.lines["w"],) = ax.plot([], [], color="k", lw=1, label="road w")
        (self.lines["w_hat"],) = ax.plot([], [], color="tab:red", lw=1, ls="--", label="estimate ŵ")
        ax.legend(**legend)
        for ax in self.axes[3:]:
            ax.set_xlabel("t (s)")
        # drawing time goes to text: titles placed once (y given: no search for a free spot on every
        # draw) and few ticks
        from matplotlib.ticker import MaxNLocator, ScalarFormatter
        from matplotlib.transforms import ScaledTranslation

        for ax in self.axes:
            ax.yaxis.set_major_locator(MaxNLocator(5))
            ax.xaxis.set_major_locator(MaxNLocator(6))
            fmt = ScalarFormatter()
            fmt.set_powerlimits((-2, 3))  # short tick labels (a factor 1e-3 above the axis, not 0.0025)
            ax.yaxis.set_major_formatter(fmt)
            # the y label at a fixed place: it does not move with the tick labels' width, so it belongs
            # to the static layer (and the search of every panel's tick boxes for its place is gone)
            ax.yaxis.set_label_coords(0.0, 0.5, transform=ax.transAxes + ScaledTranslation(
                -self.YLABEL_OFFSET_PT / 72, 0, self.fig.dpi_scale_trans))
        self._frozen = False
        self._cells = self._blank = self._static = self._static_xlim = self._backgrounds = None
        self._legend_pixels = None
        self.backgrounds_redrawn = 0  # panels whose background was redrawn by the last draw()

    def _set(self, key, t, y) -> None:
        if self.decimate:
            from ..publish.plotting import minmax_decimate

            t, y = minmax_decimate(t, y, self._columns(self.lines[key].axes))
        self.lines[key].set_data(t, y)

    def _columns(self, ax) -> int:
        return max(1, int(round(ax.get_position().width * self.fig.bbox.width)))

    def update(self, view: dict) -> None:
        sims = view["sims"]["fig5_1"]
        for k in CRITERIA:
            for c in ("passive", "lqr", "pismc"):
                r = sims[c]
                self._set((k, c), r.t, r.criteria[k])
        r = sims["pismc"]
        d = view["design"].pismc.delta
        self._set("sigma", r.t, r.sigma)
        self.lines["+delta"].set_data([r.t[0], r.t[-1]], [d, d])
        self.lines["-delta"].set_data([r.t[0], r.t[-1]], [-d, -d])
        for k in ("linear", "disturbance", "switching", "total"):
            self._set(("force", k), r.t, view["forces"][k])
        self._set("w", r.t, r.x[:, 4])
        self._set("w_hat", r.t, r.x_hat[:, 4] if r.x_hat is not None else r.x[:, 4])
        import matplotlib

        with matplotlib.rc_context({"axes.autolimit_mode": "round_numbers"}):
            for ax in self.axes:
                ax.relim()
                ax.autoscale_view()
        self.axes[0].set_xlim(r.t[0], r.t[-1])

    def draw(self) -> None:
        """Render the figure on its Agg canvas (blitted after the first draw unless ``blit`` is False).

        The constrained layout is computed on the first draw only, then frozen: recomputing it on
        every move cost most of the drawing time, and the panels do not move when only the data do.
        """
        canvas = self.fig.canvas
        if not self._frozen:
            canvas.draw()
            if self.fig.get_layout_engine() is not None:
                self.fig.set_layout_engine("none")
            self._frozen = True
            if self.blit:
                self._capture()
            return
        if not self.blit:
            canvas.draw()
            return
        renderer = canvas.get_renderer()
        self.backgrounds_redrawn = 0
        for i, ax in enumerate(self.axes):
            xlim, ylim = tuple(ax.get_xlim()), tuple(ax.get_ylim())
            if xlim != self._static_xlim[i]:
                self._draw_static(i, renderer)
            background = self._lookup(i, (xlim, ylim))
            if background is None:
                self._draw_background(i, renderer)
                self.backgrounds_redrawn += 1
            else:
                canvas.restore_region(background)
            self._draw_dynamic(i, renderer)

    def _lookup(self, i: int, limits):
        """Panel ``i``'s background for ``limits`` if drawn before (and its x limits stayed), else None."""
        cache = self._backgrounds[i]
        if limits in cache:
            cache.move_to_end(limits)
            return cache[limits]
        return None

    # -- blitting: per panel, a static layer (frame, title, x axis, y label; kept while the x limits
    # stay), backgrounds (the static layer and the y ticks, one per limits, the last BACKGROUNDS kept) and the
    # dynamic part drawn on every move (lines, spines over them as in a full draw, the legend's pixels)
    def _capture(self) -> None:
        """After the first full draw: the panels' cells, a blank figure, each panel's layers."""
        from matplotlib.transforms import Bbox

        canvas = self.fig.canvas
        renderer = canvas.get_renderer()
        rows, cols = self.GRID
        tight = [ax.get_tightbbox(renderer) for ax in self.axes]
        W, H = self.fig.bbox.width, self.fig.bbox.height
        # a column's cell ends just right of its panels' decorations (the next column's y tick labels
        # grow leftwards); rows meet half-way between the top row's decorations and the bottom row's
        xs = [0.0] + [min(round(max(tight[r * cols + j].x1 for r in range(rows))) + 1,
                          round(min(self.axes[r * cols + j + 1].bbox.x0 for r in range(rows))))
                      for j in range(cols - 1)] + [W]
        ys = [H] + [round((min(tight[i * cols + c].y0 for c in range(cols))
                           + max(tight[(i + 1) * cols + c].y1 for c in range(cols))) / 2) for i in range(rows - 1)] + [0.0]
        self._cells = [Bbox.from_extents(xs[j], ys[r + 1], xs[j + 1], ys[r]) for r in range(rows) for j in range(cols)]
        for ax in self.axes:  # the figure without its panels: what a cell is cleared to
            ax.set_visible(False)
        canvas.draw()
        for ax in self.axes:
            ax.set_visible(True)
        n = len(self.axes)
        self._blank = [canvas.copy_from_bbox(c) for c in self._cells]
        from collections import OrderedDict

        self._static, self._static_xlim, self._legend_pixels = [None] * n, [None] * n, [None] * n
        self._backgrounds = [OrderedDict() for _ in range(n)]
        for i, ax in enumerate(self.axes):
            self._draw_static(i, renderer)
            self._draw_background(i, renderer)
            if ax.legend_ is not None:  # on the bare background, with its frame's outer edge (2 px)
                ax.draw_artist(ax.legend_)
                self._legend_pixels[i] = canvas.copy_from_bbox(ax.legend_.get_window_extent(renderer).padded(2))
            self._draw_dynamic(i, renderer)

    def _draw_static(self, i: int, renderer) -> None:
        canvas, ax = self.fig.canvas, self.axes[i]
        canvas.restore_region(self._blank[i])
        for a in (ax.patch, ax.xaxis, ax.yaxis.label, ax.title):
            ax.draw_artist(a)
        self._static[i] = canvas.copy_from_bbox(self._cells[i])
        self._static_xlim[i] = tuple(ax.get_xlim())
        self._backgrounds[i].clear()  # drawn on the old static layer

    def _draw_background(self, i: int, renderer) -> None:
        canvas, ax = self.fig.canvas, self.axes[i]
        canvas.restore_region(self._static[i])
        ax.yaxis.label.set_visible(False)
        try:
            ax.draw_artist(ax.yaxis)
        finally:
            ax.yaxis.label.set_visible(True)
        cache = self._backgrounds[i]
        cache[(tuple(ax.get_xlim()), tuple(ax.get_ylim()))] = canvas.copy_from_bbox(self._cells[i])
        while len(cache) > self.BACKGROUNDS:
            cache.popitem(last=False)

    def _draw_dynamic(self, i: int, renderer) -> None:
        ax = self.axes[i]
        for ln in ax.lines:
            ax.draw_artist(ln)
        for sp in ax.spines.values():
            ax.draw_artist(sp)
        if self._legend_pixels[i] is not None:
            self.fig.canvas.restore_region(self._legend_pixels[i])

    def png(self) -> bytes:
        """The last drawn canvas as PNG bytes (fast zlib level: the image is redrawn on every move)."""
        from PIL import Image

        canvas = self.fig.canvas
        buf = io.BytesIO()
        # RGB: the figure is opaque, so the alpha channel is dropped (a smaller PNG, encoded faster)
        Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert(
            "RGB").save(buf, format="png", compress_level=1)
        return buf.getvalue()


def table_html(view: dict) -> str:
    """The peak/RMS table (HTML): one row per controller and criterion, change against passive."""
    rows = []
    for r in view["table"]:
        name, unit = _CRIT_LABEL[r["criterion"]]
        cid = f"qcar-{r['criterion']}-{r['controller']}"
        ch = (("–", "–") if r["controller"] == "passive" else
              (f"{r['peak_vs_passive_pct']:+.1f} %", f"{r['rms_vs_passive_pct']:+.1f} %"))
        rows.append(f"<tr><td>{LABELS[r['controller']]}</td><td>{name} ({unit})</td>"
                    f"<td class='{cid}-peak' data-value='{r['peak']!r}'>{r['peak']:.4g}</td>"
                    f"<td class='{cid}-rms' data-value='{r['rms']!r}'>{r['rms']:.4g}</td>"
                    f"<td>{ch[0]}</td><td>{ch[1]}</td></tr>")
    return ("<table class='qcar-table' style='white-space:nowrap;margin-right:1em'><tr><th>controller</th><th>criterion</th><th>peak</th><th>RMS</th>"
            "<th>peak vs passive</th><th>RMS vs passive</th></tr>" + "".join(rows) + "</table>")


def verdicts_html(view: dict) -> str:
    """The verdicts of :data:`CLAIMS_SHOWN` (HTML), each with its claim and the ledger's note."""
    rows = []
    for cid, v in view["verdicts"].items():
        col = _VERDICT_COLOUR[v["verdict"]]
        rows.append(f"<tr><td><b>{cid}</b></td><td>{html.escape(v['claim'])}</td>"
                    f"<td id='qcar-verdict-{cid}' class='qcar-verdict' data-verdict='{v['verdict']}' "
                    f"style='color:{col};font-weight:bold'>{v['verdict']}</td>"
                    f"<td style='font-size:85%'>{html.escape(v['note'])[:300]}</td></tr>")
    return ("<table class='qcar-verdicts'><tr><th>claim</th><th>statement</th><th>verdict</th><th>note</th></tr>"
            + "".join(rows) + "</table>")


def _control_specs():
    """name -> (kind, kwargs) of every control; kinds: log, float, choice."""
    o = {n: _buildable_choices(OPTIONS[n]) for n in READINGS}
    specs = {
        "rho": ("log", dict(min=-2, max=6, step=0.01, description="ρ", readout_format=".3g")),
        "delta": ("log", dict(min=-1, max=3, step=0.01, description="δ", readout_format=".3g")),
        "C_scale": ("log", dict(min=-1, max=1, step=0.01, description="C scale", readout_format=".3g")),
        **{f"C{i}": ("float", dict(description=f"C{i}")) for i in range(1, 6)},
        "q_weight": ("log", dict(min=0, max=4, step=0.05, description="LQR q", readout_format=".3g")),
        "r_weight": ("log", dict(min=-3, max=1, step=0.05, description="LQR R", readout_format=".3g")),
        "observer_pole_scale": ("float_slider", dict(min=1.0, max=10.0, step=0.1, description="pole scale")),
        "gamma": ("log", dict(min=-1, max=1, step=0.02, description="γ", readout_format=".3g")),
        "K_obs": ("log", dict(min=0, max=3, step=0.02, description="K_obs", readout_format=".3g")),
        "sensors": ("choice", dict(options=list(OPTIONS["sensors"].choices), description="sensors")),
        "mb": ("float_slider", dict(min=150.0, max=600.0, step=1.0, description="mb (kg)")),
        "mw": ("float_slider", dict(min=20.0, max=120.0, step=1.0, description="mw (kg)")),
        "kb": ("float_slider", dict(min=5000.0, max=50000.0, step=100.0, description="kb (N/m)")),
        "kw": ("float_slider", dict(min=50000.0, max=400000.0, step=1000.0, description="kw (N/m)")),
        "cb": ("float_slider", dict(min=100.0, max=5000.0, step=10.0, description="cb (N s/m)")),
        "road": ("choice", dict(options=list(ROADS), description="road")),
        "bump_height": ("float_slider", dict(min=0.005, max=0.3, step=0.005, description="bump (m)",
                                             readout_format=".3f")),
        "bump_length": ("float_slider", dict(min=0.05, max=1.0, step=0.05, description="length (s)")),
        "pothole_depth": ("float_slider", dict(min=0.005, max=0.2, step=0.005, description="pothole (m)",
                                               readout_format=".3f")),
        "iso_class": ("choice", dict(options=list("ABCDEFGH"), description="ISO class")),
        "rp2_second_bump_delay": ("float_slider", dict(min=0.25, max=2.0, step=0.05, description="RP2 delay (s)")),
        "t_end": ("float_slider", dict(min=3.0, max=10.0, step=0.5, description="t_end (s)")),
        "dt": ("log", dict(min=-7, max=-2, step=0.5, description="dt (s)", readout_format=".1e")),
        **{n: ("choice", dict(options=o[n], description=n)) for n in READINGS},
    }
    return specs


GROUPS = {
    "PISMC and LQR": ("rho", "delta", "C_scale", "C1", "C2", "C3", "C4", "C5", "q_weight", "r_weight"),
    "observer": ("observer_pole_scale", "gamma", "K_obs", "sensors"),
    "car (Table 2.1)": ("mb", "mw", "kb", "kw", "cb"),
    "road": ("road", "bump_height", "bump_length", "pothole_depth", "iso_class", "rp2_second_bump_delay",
             "t_end", "dt"),
    "readings": READINGS,
}


class Explorer:
    """The ipywidgets app: controls, the figure, the table, the verdicts and a status line.

    Parameters
    ----------
    start : dict, optional
        The starting setting (names of :data:`THESIS`; by default the literal reading).
    schedule : callable, optional
        Passed to :class:`LatestWins` (tests pass a manual scheduler).
    dpi : int
        Resolution of the figure's PNG (dots per inch of a 12 x 6.4 in figure).

    Attributes
    ----------
    widget : ipywidgets.Widget
        The whole app, to ``display``.
    controls : dict
        name -> widget, one per name of :data:`THESIS`.
    view : dict or None
        The last good :func:`compute` result; ``error``: the reason of the last refusal, or None.
    timings : dict
        Seconds of the last render: design, simulations, verdicts, drawing, transfer.
    """

    def __init__(self, start: dict | None = None, schedule=None, dpi: int = 72):
        import ipywidgets as w

        self._w = w
        self.start = {**THESIS, **(start or {})}
        _check_setting(self.start)
        self.figure = _Figure(dpi=dpi)
        self.image = w.Image(format="png", layout=w.Layout(width="100%"))
        self.table = w.HTML()
        self.verdicts = w.HTML()
        self.status = w.HTML()
        self.view, self.error, self.timings, self.renders = None, None, {}, 0
        self.coalescer = LatestWins(self._render, schedule)
        self.controls = {}
        for name, (kind, kw) in _control_specs().items():
            self.controls[name] = self._make(kind, kw, self.start[name])
            self.controls[name].observe(self._changed, names="value")
        self.reset_button = w.Button(description="reset to the thesis", button_style="warning")
        self.reset_button.on_click(lambda _b: self.reset())
        self.c_note = w.HTML(layout=w.Layout(max_width="600px"))  # which entries of C are inert, per render
        tabs = w.Tab(children=[w.VBox([self.controls[n] for n in names] + ([self.c_note] if "C1" in names else []))
                               for names in GROUPS.values()], layout=w.Layout(width="640px"))
        for i, title in enumerate(GROUPS):
            tabs.set_title(i, title)
        head = []
        if os.environ.get(LIVE_ENV):  # served as a web app: the app alone, the notebook's prose hidden
            head = [w.HTML("<style>.jp-MarkdownCell {display: none;}</style>"
                           "<h2>The explorer: A. Ahmad (2005), quarter-car PISMC with a Corless-Tu observer</h2>"
                           "<p>Move a control: the design (Section 5.1) and the runs of Chapter 5 are recomputed "
                           "by qcar_lib and the figures, the table and the verdicts redrawn.</p>")]
        self.widget = w.VBox(head + [w.HBox([tabs, w.VBox([self.reset_button, self.status])]), self.image,
                                     w.HBox([self.table, self.verdicts])])
        self._render(self.setting())

    def _make(self, kind, kw, value):
        w = self._w
        style = {"description_width": "110px"}
        if kind == "log":
            return w.FloatLogSlider(value=value, base=10, continuous_update=False, style=style, **kw)
        if kind == "float_slider":
            return w.FloatSlider(value=value, continuous_update=False, style=style, **kw)
        if kind == "float":
            return w.FloatText(value=value, style=style, **kw)
        return w.Dropdown(value=value, style=style, **kw)

    def setting(self) -> dict:
        """The setting the controls show now."""
        return {n: c.value for n, c in self.controls.items()}

    def _changed(self, _change=None):
        if not getattr(self, "_resetting", False):
            self.coalescer.submit(self.setting())

    def set(self, **values) -> None:
        """Set controls (as a reader would) and submit the result once."""
        self._resetting = True
        try:
            for n, v in values.items():
                if n not in self.controls:
                    raise ValueError(f"no control named {n!r:.200}; expected one of {sorted(self.controls)}")
                self.controls[n].value = v
        finally:
            self._resetting = False
        self.coalescer.submit(self.setting())

    def reset(self) -> None:
        """Every control back to the literal reading (:data:`THESIS`)."""
        self.set(**THESIS)

    def _render(self, setting: dict) -> None:
        timings = {}
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                view = compute(setting, timings)
        except Exception as exc:  # any refusal of the library: its reason, the last figures kept
            self.error = plain_reason(exc)
            self.status.value = (f"<div id='qcar-status' class='qcar-error' style='color:#cf222e;max-width:500px'>"
                                 f"{html.escape(self.error)}<br><i>The figures below are of the last setting "
                                 "that could be built.</i></div>")
            return
        t1 = time.perf_counter()
        self.figure.update(view)
        self.figure.draw()
        t2 = time.perf_counter()
        self.image.value = self.figure.png()
        self.table.value = table_html(view)
        self.verdicts.value = verdicts_html(view)
        self.c_note.value = (f"<div id='qcar-c-entries' style='font-size:85%'><b>entries of C:</b> "
                             f"{html.escape(c_entries_note(view['c_entries']))}</div>")
        t3 = time.perf_counter()
        self.view, self.error = view, None
        self.renders += 1
        self.timings = {**timings, "drawing": t2 - t1, "transfer": t3 - t2, "total": t3 - t0,
                        "cpu_total": time.process_time() - c0}
        notes = sorted({" ".join(str(c.message).split())[:300] for c in caught})
        split = html.escape(json.dumps({k: round(1e3 * v, 3) for k, v in self.timings.items()}))  # ms, for bench_explorer
        self.status.value = (f"<div id='qcar-status' class='qcar-ok' data-timings-ms='{split}' "
                             f"style='max-width:500px'>render {self.renders}: "
                             f"{1e3 * (t3 - t0):.0f} ms"
                             + "".join(f"<br><small>note: {html.escape(n)}</small>" for n in notes) + "</div>")
