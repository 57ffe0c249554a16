"""The explorer's app (issue 27): ipywidgets controls, one Agg figure redrawn in place, the table, the verdicts.

:class:`Explorer` renders a setting through :func:`qcar_lib.studies.explorer.compute` (the library's numbers);
a setting that cannot be built shows its reason (:func:`qcar_lib.studies.explorer.plain_reason`) and keeps
the last good figures; renders are coalesced by :class:`qcar_lib.studies.explorer.LatestWins`.
"""

from __future__ import annotations

import html
import io
import os
import time
import warnings

from ..sim.controllers import LABELS
from .explorer import LIVE_ENV, READINGS, ROADS, THESIS, LatestWins, _buildable_choices, _check_setting, compute, plain_reason
from ..model.quarter_car import CRITERIA
from ..model.options import OPTIONS

__all__ = ["Explorer", "GROUPS", "table_html", "verdicts_html"]

_VERDICT_COLOUR = {"reproduced": "#1a7f37", "partly reproduced": "#9a6700", "not reproduced": "#cf222e",
                   "not testable": "#57606a"}
_COLOURS = {"passive": "0.55", "lqr": "tab:blue", "pismc": "tab:red"}
_CRIT_LABEL = {"body_acceleration": ("body acceleration", "m/s²"), "suspension_travel": ("suspension travel", "m"),
               "wheel_deflection": ("wheel deflection", "m")}


class _Figure:
    """One Agg figure of six panels whose lines are updated in place (``set_data``)."""

    def __init__(self, dpi: int = 72):
        from ..publish.plotting import ReaderFigure

        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.fig = ReaderFigure(figsize=(12, 6.4), dpi=dpi, layout="constrained")
        FigureCanvasAgg(self.fig)  # drawn off screen; its RGBA buffer is encoded by png()
        axes = self.fig.subplots(2, 3, sharex=True)
        self.axes = axes.ravel()
        self.lines = {}
        for ax, k in zip(self.axes[:3], CRITERIA):
            name, unit = _CRIT_LABEL[k]
            ax.set_title(name, y=1.0)
            ax.set_ylabel(unit)
            for c in ("passive", "lqr", "pismc"):
                (self.lines[(k, c)],) = ax.plot([], [], color=_COLOURS[c], lw=1, label=LABELS[c])
        self.axes[0].legend(loc="upper left", fontsize=8)
        ax = self.axes[3]
        ax.set_title("PISMC sliding variable σ, layer ±δ", y=1.0)
        (self.lines["sigma"],) = ax.plot([], [], color="tab:red", lw=1, label="σ")
        (self.lines["+delta"],) = ax.plot([], [], color="k", lw=0.8, ls="--", label="±δ")
        (self.lines["-delta"],) = ax.plot([], [], color="k", lw=0.8, ls="--")
        ax.legend(loc="upper left", fontsize=8)
        ax = self.axes[4]
        ax.set_title("PISMC force (3.17) in its terms", y=1.0)
        ax.set_ylabel("N")
        for k, col in (("linear", "tab:green"), ("disturbance", "tab:purple"), ("switching", "tab:orange"),
                       ("total", "k")):
            (self.lines[("force", k)],) = ax.plot([], [], color=col, lw=1, label=k)
        ax.legend(loc="upper left", fontsize=8)
        ax = self.axes[5]
        ax.set_title("judged road and its estimate (PISMC)", y=1.0)
        ax.set_ylabel("m")
        (self.lines["w"],) = ax.plot([], [], color="k", lw=1, label="road w")
        (self.lines["w_hat"],) = ax.plot([], [], color="tab:red", lw=1, ls="--", label="estimate ŵ")
        ax.legend(loc="upper left", fontsize=8)
        for ax in self.axes[3:]:
            ax.set_xlabel("t (s)")
        # drawing time goes to text: titles placed once (y given: no search for a free spot on every
        # draw) and few ticks
        from matplotlib.ticker import MaxNLocator

        for ax in self.axes:
            ax.yaxis.set_major_locator(MaxNLocator(5))
            ax.xaxis.set_major_locator(MaxNLocator(6))

    def update(self, view: dict) -> None:
        sims = view["sims"]["fig5_1"]
        for k in CRITERIA:
            for c in ("passive", "lqr", "pismc"):
                r = sims[c]
                self.lines[(k, c)].set_data(r.t, r.criteria[k])
        r = sims["pismc"]
        d = view["design"].pismc.delta
        self.lines["sigma"].set_data(r.t, r.sigma)
        self.lines["+delta"].set_data([r.t[0], r.t[-1]], [d, d])
        self.lines["-delta"].set_data([r.t[0], r.t[-1]], [-d, -d])
        for k in ("linear", "disturbance", "switching", "total"):
            self.lines[("force", k)].set_data(r.t, view["forces"][k])
        self.lines["w"].set_data(r.t, r.x[:, 4])
        self.lines["w_hat"].set_data(r.t, r.x_hat[:, 4] if r.x_hat is not None else r.x[:, 4])
        for ax in self.axes:
            ax.relim()
            ax.autoscale_view()
        self.axes[0].set_xlim(r.t[0], r.t[-1])

    def draw(self) -> None:
        """Render the figure on its Agg canvas.

        The constrained layout is computed on the first draw only, then frozen: recomputing it on
        every move cost most of the drawing time, and the panels do not move when only the data do.
        """
        self.fig.canvas.draw()
        if self.fig.get_layout_engine() is not None and not getattr(self, "_frozen", False):
            self.fig.set_layout_engine("none")
            self._frozen = True

    def png(self) -> bytes:
        """The last drawn canvas as PNG bytes (fast zlib level: the image is redrawn on every move)."""
        from PIL import Image

        canvas = self.fig.canvas
        buf = io.BytesIO()
        Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1).save(
            buf, format="png", compress_level=1)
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
        tabs = w.Tab(children=[w.VBox([self.controls[n] for n in names]) for names in GROUPS.values()],
                     layout=w.Layout(width="640px"))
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
        t3 = time.perf_counter()
        self.view, self.error = view, None
        self.renders += 1
        self.timings = {**timings, "drawing": t2 - t1, "transfer": t3 - t2, "total": t3 - t0,
                        "cpu_total": time.process_time() - c0}
        notes = sorted({" ".join(str(c.message).split())[:300] for c in caught})
        self.status.value = (f"<div id='qcar-status' class='qcar-ok' style='max-width:500px'>render {self.renders}: "
                             f"{1e3 * (t3 - t0):.0f} ms"
                             + "".join(f"<br><small>note: {html.escape(n)}</small>" for n in notes) + "</div>")
