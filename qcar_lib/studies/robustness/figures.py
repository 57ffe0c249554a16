"""Figures and tables of the robustness appendix (A2), from :mod:`qcar_lib.studies.robustness.study` results.

The figures (:func:`psd_figure`, :func:`comfort_figure`, :func:`monte_carlo_figure`) are new
:class:`qcar_lib.publish.plotting.ReaderFigure` objects and touch no global state; the tables are lists
of flat dicts for :func:`qcar_lib.publish.md_tables.markdown_table` (SI units, cm where the column says so).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullFormatter

from ...model.iso8608 import ISO_N_MAX, ISO_N_MIN
from ...publish.plotting import STYLE, ReaderFigure, series_label

__all__ = ["comfort_rows", "mc_summary", "percentile_rows", "noise_comparison_rows", "psd_figure", "comfort_figure",
           "monte_carlo_figure"]


# ---------------------------------------------------------------------------
# tables (lists of flat dicts for qcar_lib.publish.md_tables.markdown_table)
# ---------------------------------------------------------------------------

def comfort_rows(comfort: dict) -> list[dict]:
    """One row per class and controller of a :func:`qcar_lib.studies.robustness.study.ride_comfort_by_class` result (SI; cm for travel).

    Parameters
    ----------
    comfort : dict
        :func:`qcar_lib.studies.robustness.study.ride_comfort_by_class`: class -> controller -> values.

    Returns
    -------
    list of dict
        One row per class and controller.
    """
    rows = []
    for c, per in comfort.items():
        for name, v in per.items():
            rows.append({"class": c, "controller": name,
                         "a_w Wk-weighted (m/s^2)": v["iso2631_weighted_rms"],
                         "unweighted RMS (m/s^2)": v["unweighted_rms"],
                         "a_w / unweighted": v["iso2631_weighted_rms"] / v["unweighted_rms"],
                         "RMS travel (cm)": 100 * v["rms_suspension_travel"],
                         "RMS wheel defl. (cm)": 100 * v["rms_wheel_deflection"],
                         "RMS force (N)": v["rms_control_force"],
                         "inside layer (share)": v["fraction_inside_boundary_layer"]})
    return rows


def mc_summary(mc: dict) -> dict:
    """The JSON-sized part of a :func:`qcar_lib.studies.robustness.study.monte_carlo` result: percentiles and counts per controller.

    Parameters
    ----------
    mc : dict
        :func:`qcar_lib.studies.robustness.study.monte_carlo`.

    Returns
    -------
    dict
        Controller -> ``percentiles``, ``n_valid``, ``n_build_failed``, ``n_diverged`` and the build errors.
    """
    return {name: {"percentiles": ctl["percentiles"], "n_valid": ctl["n_valid"],
                   "n_build_failed": ctl["n_build_failed"], "n_diverged": ctl["n_diverged"],
                   "build_errors": ctl["build_errors"]}
            for name, ctl in mc["controllers"].items()}


def percentile_rows(mc: dict) -> list[dict]:
    """One row per controller and metric: 5/50/95 % of peak and RMS (SI units in the column names).

    Parameters
    ----------
    mc : dict
        :func:`qcar_lib.studies.robustness.study.monte_carlo`.

    Returns
    -------
    list of dict
        One row per controller and metric.
    """
    units = {"body_acceleration": "m/s^2", "suspension_travel": "m", "wheel_deflection": "m",
             "control_force": "N"}
    rows = []
    for name, ctl in mc["controllers"].items():
        for metric, stats in ctl["percentiles"].items():
            for s, p in stats.items():
                rows.append({"controller": name, "quantity": f"{s} {metric.replace('_', ' ')} ({units[metric]})",
                             "p5": p["p5"], "p50": p["p50"], "p95": p["p95"],
                             "valid / failed / diverged": f"{ctl['n_valid']} / {ctl['n_build_failed']} / "
                                                          f"{ctl['n_diverged']}"})
    return rows


def noise_comparison_rows(comfort_clean: dict, comfort_noisy: dict, mc_clean: dict, mc_noisy: dict) -> list[dict]:
    """Noise-free against noisy: ride comfort per class and the Monte Carlo medians, per controller.

    Parameters
    ----------
    comfort_clean, comfort_noisy : dict
        :func:`qcar_lib.studies.robustness.study.ride_comfort_by_class` without and with sensor noise.
    mc_clean, mc_noisy : dict
        :func:`qcar_lib.studies.robustness.study.monte_carlo` without and with sensor noise.

    Returns
    -------
    list of dict
        One row per case, controller and quantity: ``noise-free`` and ``noisy`` values (SI) and their ``ratio``.
    """
    rows = []
    for c in comfort_noisy:
        for name in comfort_noisy[c]:
            a, b = comfort_clean[c][name], comfort_noisy[c][name]
            rows.append({"case": f"class {c}", "controller": name,
                         "quantity": "a_w Wk-weighted (m/s^2)", "noise-free": a["iso2631_weighted_rms"],
                         "noisy": b["iso2631_weighted_rms"],
                         "ratio": b["iso2631_weighted_rms"] / a["iso2631_weighted_rms"]})
            rows.append({"case": f"class {c}", "controller": name, "quantity": "RMS force (N)",
                         "noise-free": a["rms_control_force"], "noisy": b["rms_control_force"],
                         "ratio": (b["rms_control_force"] / a["rms_control_force"]
                                   if a["rms_control_force"] > 0 else float("nan"))})
    for name in mc_noisy["controllers"]:
        for metric, s in (("body_acceleration", "rms"), ("control_force", "peak")):
            a = mc_clean["controllers"][name]["percentiles"][metric][s]["p50"]
            b = mc_noisy["controllers"][name]["percentiles"][metric][s]["p50"]
            rows.append({"case": "Monte Carlo median", "controller": name,
                         "quantity": f"{s} {metric.replace('_', ' ')}", "noise-free": a, "noisy": b,
                         "ratio": b / a if a > 0 else float("nan")})
    return rows


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------

def psd_figure(checks, title: str, figsize=(7.0, 4.2)) -> Figure:
    """Welch PSD of generated roads against the ISO 8608 PSD, one colour per class.

    Parameters
    ----------
    checks : sequence of dict
        Results of :func:`qcar_lib.studies.robustness.study.road_psd_check`.
    title : str
        Figure title.
    figsize : tuple of float
        Figure size, inches (width, height).

    Returns
    -------
    Figure
        A new figure (not saved).
    """
    checks = list(checks)
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    ax = fig.add_subplot()
    colours = ["tab:green", "tab:blue", "tab:orange", "tab:red", "tab:purple", "tab:brown", "tab:pink", "0.3"]
    for k, chk in enumerate(checks):
        col = colours[k % len(colours)]
        f, band = chk["f_hz"], chk["in_band"]
        ax.loglog(f[band], chk["psd_welch"][band], color=col, lw=1.0, label=f"class {chk['road_class']}")
        ax.loglog(f[band], chk["psd_iso"][band], color="k", lw=1.0, ls="--", alpha=0.7)
    if checks:
        lo, hi = checks[0]["band_hz"]
        for edge in (lo, hi):
            ax.axvline(edge, color="0.5", lw=0.8, ls=":")
        ax.set_xlim(lo / 1.5, hi * 1.5)
        n_seeds = len(checks[0]["seeds"])
        ax.text(0.99, 0.98, f"solid: generated road, Welch PSD (mean of {n_seeds} seeds)\n"
                "dashed: ISO 8608 $G_d(f/v)/v$\n"
                f"dotted: band {lo:.2f}-{hi:.1f} Hz = {ISO_N_MIN}-{ISO_N_MAX} cycles/m at {checks[0]['speed']:g} m/s",
                transform=ax.transAxes, fontsize=7, color="0.25", ha="right", va="top")
    ax.set_xlabel("temporal frequency f (Hz)")
    ax.set_ylabel("road height PSD (m$^2$/Hz)")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="lower left", title="ISO 8608", title_fontsize=7)
    ax.set_title(title, fontsize=10)
    return fig


def comfort_figure(comfort: dict, title: str, figsize=(7.5, 4.2)) -> Figure:
    """Grouped bars: Wk-weighted (solid) and unweighted (hatched) r.m.s. body acceleration.

    Parameters
    ----------
    comfort : dict
        Result of :func:`qcar_lib.studies.robustness.study.ride_comfort_by_class` (class -> controller -> values).
    title : str
        Figure title.
    figsize : tuple of float
        Figure size, inches (width, height).

    Returns
    -------
    Figure
        A new figure (not saved).
    """
    classes = list(comfort)
    ctrls = list(comfort[classes[0]]) if classes else []
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / max(1, 2 * len(ctrls))
    x = np.arange(len(classes))
    for j, name in enumerate(ctrls):
        col = STYLE.get(name, {}).get("color", None)
        aw = [comfort[c][name]["iso2631_weighted_rms"] for c in classes]
        au = [comfort[c][name]["unweighted_rms"] for c in classes]
        pos = x - 0.4 + width * (2 * j + 0.5)
        ax.bar(pos, aw, width, color=col, label=f"{series_label(name)}: Wk-weighted $a_w$")
        ax.bar(pos + width, au, width, color="white", edgecolor=col, hatch="///",
               label=f"{series_label(name)}: unweighted")
    ax.set_yscale("log")
    values = [v[k] for per in comfort.values() for v in per.values()
              for k in ("iso2631_weighted_rms", "unweighted_rms") if v[k] > 0]
    if values:  # 1-2-5 ticks in plain numbers across the data
        lo, hi = min(values), max(values)
        ticks = [b * 10.0 ** k for k in range(-4, 4) for b in (1, 2, 5) if lo / 2 <= b * 10.0 ** k <= hi * 2]
        ax.set_yticks(ticks)
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(x, [f"class {c}" for c in classes])
    ax.set_xlabel("ISO 8608 road class")
    ax.set_ylabel("r.m.s. body acceleration (m/s$^2$, log scale)")
    ax.grid(True, axis="y", which="both", alpha=0.25)
    ax.legend(fontsize=7, ncol=len(ctrls) or 1, loc="upper left")
    ax.set_title(title, fontsize=10)
    return fig


def monte_carlo_figure(mc: dict, title: str, statistic: str = "rms", figsize=(7.5, 3.6)) -> Figure:
    """Box plots (5-95 % whiskers) of the three criteria per controller over the Monte Carlo draws.

    Parameters
    ----------
    mc : dict
        Result of :func:`qcar_lib.studies.robustness.study.monte_carlo`.
    title : str
        Figure title.
    statistic : {'rms', 'peak'}
    figsize : tuple of float
        Figure size, inches (width, height).

    Returns
    -------
    Figure
        A new figure (not saved).
    """
    if statistic not in ("rms", "peak"):
        raise ValueError(f"statistic must be 'rms' or 'peak'; got {statistic!r}")
    panels = [("body_acceleration", "body acceleration (m/s$^2$)", 1.0),
              ("suspension_travel", "suspension travel (cm)", 100.0),
              ("wheel_deflection", "wheel deflection (cm)", 100.0)]
    ctrls = list(mc["controllers"])
    fig = ReaderFigure(figsize=figsize, layout="constrained")
    axes = fig.subplots(1, len(panels))
    for ax, (metric, label, factor) in zip(axes, panels):
        data = []
        for name in ctrls:
            v = mc["controllers"][name]["metrics"][metric][statistic]
            data.append(factor * v[np.isfinite(v)])
        bp = ax.boxplot(data, whis=(5, 95), showfliers=True, patch_artist=True, widths=0.6,
                        flierprops=dict(markersize=2, alpha=0.5), medianprops=dict(color="k", lw=1.4))
        for patch, name in zip(bp["boxes"], ctrls):
            patch.set_facecolor(STYLE.get(name, {}).get("color", "0.7"))
            patch.set_alpha(0.45)
        ax.set_xticks(range(1, len(ctrls) + 1), [series_label(c) for c in ctrls])
        ax.set_ylabel(f"{statistic.upper() if statistic == 'rms' else 'peak'} {label}", fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title, fontsize=10)
    return fig
