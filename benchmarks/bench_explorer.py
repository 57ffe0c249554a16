"""The explorer's latency (issue 27): from a changed value to the figure redrawn, against the targets.

Run by ``make bench`` (one BLAS/numba thread, as ``make explore``'s kernel), in two parts:

* **in process**: the app of ``qcar_lib.studies.explorer_app`` driven as the kernel drives it; each
  move sets one control and the render runs (design, simulations, verdicts, drawing: the Agg figure
  blitted, transfer: the PNG encoding and the widget values). Split and total per move, and this
  process's CPU time per move (``cpu_total``: what a move costs whatever the load).
* **in a real browser**: Voila serves ``notebooks/E1_explorer.ipynb`` on 127.0.0.1 and Debian's
  headless chromium (DevTools protocol, ``tests/browser.py``) makes the same moves as a reader
  (typing into a slider's readout, picking a dropdown entry); the page itself times each move from
  the event to the new image decoded (``performance.now``), and the kernel's split of that move is
  read from the status line. ``browser_share`` is the page's latency minus the kernel's total: the
  widget messages over the websocket, the PNG's decoding and the layout.

Median and 95th percentile against the targets (median <= 150 ms, p95 <= 300 ms), with the load
average (``os.getloadavg``) at the start and end of each part. Writes ``results/bench_explorer.json``
and the key ``explorer`` of ``results/benchmark.json`` and of its tracked copy
``benchmarks/benchmark.json`` (the other keys kept), and renders the latency block of
docs/explorer.md from that file (:func:`latency_section`).

    python benchmarks/bench_explorer.py [--rounds N] [--browser-rounds N]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

TARGET_MEDIAN_MS = 150.0
TARGET_P95_MS = 300.0

#: the moves of one round: (control, value), each a change from the previous setting
MOVES = [("rho", 10.0), ("rho", 1e3), ("rho", 1e5), ("delta", 30.0), ("delta", 15.0), ("k_sign", "lqr"),
         ("k_sign", "as_printed"), ("mb", 320.0), ("mb", 290.0), ("sensors", "full_state"),
         ("sensors", "acceleration_travel_and_body_displacement"), ("rho", 3.0), ("bump_height", 0.05),
         ("bump_height", 0.1), ("gamma", 3.0), ("gamma", 1.5)]


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_readme import README_DATA, marked_block  # noqa: E402  (a script beside it, not a package)

PAGE = ROOT / "docs" / "explorer.md"
BLOCK_START, BLOCK_END = "<!-- explorer-latency:start -->", "<!-- explorer-latency:end -->"
_BLOCK = re.compile(re.escape(BLOCK_START) + r"\n(.*?)\n?" + re.escape(BLOCK_END), re.S)
PARTS = ("design", "simulations", "verdicts", "drawing", "transfer", "total", "cpu_total")


def _stats(rows, parts):
    return {p: {"median_ms": statistics.median(r[p] for r in rows),
                "p95_ms": float(np.percentile([r[p] for r in rows], 95))} for p in parts}


def _met(stats, key):
    return stats[key]["median_ms"] <= TARGET_MEDIAN_MS and stats[key]["p95_ms"] <= TARGET_P95_MS


def in_process(rounds: int) -> dict:
    """The moves driven in this process: the kernel's split (ms) per move, median and p95."""
    from qcar_lib.studies import explorer_app

    load0 = os.getloadavg()
    app = explorer_app.Explorer(schedule=lambda cb: cb())  # each move renders at once (no burst here)
    for name, value in MOVES:  # warm-up: JIT and caches
        app.set(**{name: value})
    def run(forget):
        rows = []
        for _ in range(rounds):
            for name, value in MOVES:
                if forget:  # no history: each panel keeps only the background of its current limits
                    for cache in app.figure._backgrounds:
                        while len(cache) > 1:
                            cache.popitem(last=False)
                app.set(**{name: value})
                if app.error:
                    raise SystemExit(f"bench move {name}={value!r} was refused: {app.error}")
                rows.append({"move": f"{name}={value}", **{k: 1e3 * v for k, v in app.timings.items()},
                             "backgrounds_redrawn": app.figure.backgrounds_redrawn})
        return rows

    rows = run(forget=False)
    cold = run(forget=True)  # the moves' limits as new to the figure as a reader's first visit to them
    stats = _stats(rows, PARTS)
    return {"moves": len(rows), "load_average_start": list(load0), "load_average_end": list(os.getloadavg()),
            "stats": stats, "backgrounds_redrawn_mean": float(np.mean([r["backgrounds_redrawn"] for r in rows])),
            "targets_met": _met(stats, "total"),
            "no_history": {"stats": _stats(cold, ("drawing", "total", "cpu_total")),
                           "backgrounds_redrawn_mean": float(np.mean([r["backgrounds_redrawn"] for r in cold]))}}


# -- the real browser --------------------------------------------------------------------------

_WATCH = """(() => {
  const img = document.querySelector('.widget-image');
  if (!img) return false;
  if (!window.__qcarWatch) {
    window.__qcarWatch = new MutationObserver(() => {
      const t = performance.now();
      img.decode().catch(() => null).then(() => { window.__qcarDone = {src: t, decoded: performance.now()}; });
    });
    window.__qcarWatch.observe(img, {attributes: true, attributeFilter: ['src']});
  }
  return true;
})()"""
_START = "(() => { window.__qcarDone = null; window.__qcarT0 = performance.now(); return true; })()"
_STATUS = """(() => { const e = document.getElementById('qcar-status');
  return e ? JSON.stringify({text: e.textContent, timings: e.dataset.timingsMs || null}) : null; })()"""


def _poll(b, expr, timeout, what):
    try:
        return b.poll(expr, timeout, interval=0.02)
    except TimeoutError:
        raise SystemExit(f"bench_explorer: the page never showed {what}") from None


def _render_number(b) -> int:
    st = json.loads(b.evaluate(_STATUS) or "null") or {}
    m = re.search(r"render (\d+)", st.get("text") or "")
    return int(m.group(1)) if m else 0


def _show_tab(b, title):
    """Click the tab ``title`` (a hidden control takes no keys), as a reader would."""
    rect = json.loads(b.evaluate(
        f"(() => {{ const t = [...document.querySelectorAll('.lm-TabBar-tab')].find(e => e.textContent.trim() === "
        f"{json.dumps(title)}); if (!t) return null; const r = t.getBoundingClientRect();"
        " return JSON.stringify({x: r.x + r.width / 2, y: r.y + r.height / 2}); })()") or "null")
    if rect is None:
        raise SystemExit(f"bench_explorer: no tab {title!r} on the page")
    for t in ("mousePressed", "mouseReleased"):
        b.call("Input.dispatchMouseEvent", type=t, x=rect["x"], y=rect["y"], button="left", clickCount=1)


def _browser_move(b, kind, label, value, helpers, tab):
    """One move as a reader makes it; returns the page's latency (ms) and the kernel's split of it."""
    _show_tab(b, tab)
    before = _render_number(b)
    if kind == "choice":
        b.evaluate(_START)
        if not helpers._choose(b, label, value):
            raise SystemExit(f"bench_explorer: no option {value!r} in the dropdown {label!r}")
    else:  # type into the slider's readout, then Enter (the clock starts at Enter)
        b.evaluate(f"(() => {{ const r = {helpers._control(label, 'slider')}.querySelector('.widget-readout');"
                   " r.focus(); const s = window.getSelection(); const g = document.createRange();"
                   " g.selectNodeContents(r); s.removeAllRanges(); s.addRange(g); return true; })()")
        b.call("Input.insertText", text=f"{value:g}")
        b.evaluate(_START)
        for t in ("rawKeyDown", "keyUp"):
            b.call("Input.dispatchKeyEvent", type=t, key="Enter", code="Enter", windowsVirtualKeyCode=13,
                   nativeVirtualKeyCode=13)
    done = json.loads(_poll(b, "window.__qcarDone ? JSON.stringify(Object.assign({t0: window.__qcarT0}, "
                               "window.__qcarDone)) : null", 120.0, f"the image after {label}={value!r}"))
    _poll(b, f"(() => {{ const m = /render (\\d+)/.exec((document.getElementById('qcar-status') || {{}})"
             f".textContent || ''); return !!m && +m[1] > {before}; }})()", 30.0, "the status of the render")
    split = json.loads(json.loads(b.evaluate(_STATUS))["timings"])
    page = done["decoded"] - done["t0"]
    return {"page": page, "image_arrived": done["src"] - done["t0"], **split,
            "browser_share": page - split["total"]}


def in_browser(rounds: int) -> dict | None:
    """The moves made in headless chromium on the page Voila serves; None without chromium or voila."""
    sys.path.insert(0, str(ROOT / "tests"))
    from browser import Browser, VoilaServer, find_chromium

    import test_explorer_browser as helpers  # the page's controls, as the browser test finds them
    from qcar_lib.studies import explorer_app

    chromium, voila = find_chromium(), Path(sys.executable).with_name("voila")
    if chromium is None or not voila.exists():
        print(f"bench_explorer: no browser part (chromium {chromium}, voila {voila.exists()})")
        return None
    specs = explorer_app._control_specs()
    load0 = os.getloadavg()
    with VoilaServer(voila, ROOT / "notebooks" / "E1_explorer.ipynb", ROOT, ROOT / "build" / "bench_explorer_voila.log",
                     timeout=120.0) as server:
        url = server.url
        rows = []
        with Browser(chromium, width=1400, height=1900) as b:
            b.call("Page.navigate", url=url)
            _poll(b, "!!document.getElementById('qcar-verdict-C2')", 300.0, "the verdicts")
            _poll(b, _WATCH, 30.0, "the image")
            for r in range(rounds + 1):  # the first round warms the kernel up and is not counted
                for name, value in MOVES:
                    kind = "choice" if specs[name][0] == "choice" else "slider"
                    tab = next(t for t, names in explorer_app.GROUPS.items() if name in names)
                    row = _browser_move(b, kind, specs[name][1]["description"], value, helpers, tab)
                    if r:
                        rows.append({"move": f"{name}={value}", **row})
            if "qcar-error" in (b.evaluate("document.body.innerHTML") or ""):
                raise SystemExit("bench_explorer: a browser move was refused (the page shows an error)")
    stats = _stats(rows, ("page", "image_arrived", "browser_share") + PARTS)
    return {"moves": len(rows), "load_average_start": list(load0), "load_average_end": list(os.getloadavg()),
            "stats": stats, "targets_met": _met(stats, "page"), "chromium": chromium}


def latency_section(e: dict) -> str:
    """The latency block of docs/explorer.md (markdown, no markers) from the key ``explorer`` of a benchmark."""
    def ld(v):
        return " / ".join(f"{x:.2f}" for x in v)

    p, br = e["in_process"], e.get("browser")
    lines = [f"Measured by `make bench` ({e['date']}, {e['cpu_count']} cores, BLAS threads {e['blas_threads']}); "
             f"targets: median <= {e['targets_ms']['median']:g} ms, p95 <= {e['targets_ms']['p95']:g} ms.", "",
             "| part | median (ms) | p95 (ms) |" + (" in the browser: median (ms) | p95 (ms) |" if br else ""),
             "|---|---|---|" + ("---|---|" if br else "")]
    names = {"design": "design", "simulations": "simulations", "verdicts": "verdicts", "drawing": "drawing",
             "transfer": "transfer (PNG, widget values)", "total": "kernel total", "cpu_total": "kernel CPU time"}
    for k, label in names.items():
        row = f"| {label} | {p['stats'][k]['median_ms']:.1f} | {p['stats'][k]['p95_ms']:.1f} |"
        if br:
            row += f" {br['stats'][k]['median_ms']:.1f} | {br['stats'][k]['p95_ms']:.1f} |"
        lines.append(row)
    if br:
        for k, label in (("browser_share", "websocket, decoding, layout"), ("page", "**changed value to image decoded**")):
            lines.append(f"| {label} | | | {br['stats'][k]['median_ms']:.1f} | {br['stats'][k]['p95_ms']:.1f} |")
    lines.append("")
    lines.append(f"In process: {p['moves']} moves, load average {ld(p['load_average_start'])} at the start and "
                 f"{ld(p['load_average_end'])} at the end; targets {'met' if _met(p['stats'], 'total') else '**not met**'} "
                 f"(kernel total). The moves repeat each round, so a panel finds its ticks drawn before "
                 f"({p['backgrounds_redrawn_mean']:.1f} of 6 panels redrew them a move on average).")
    nh = p.get("no_history")
    if nh:
        st = nh["stats"]
        lines.append(f"With no background kept from earlier moves (each move's limits new to the figure: "
                     f"{nh['backgrounds_redrawn_mean']:.1f} of 6 panels redraw their ticks a move), drawing "
                     f"{st['drawing']['median_ms']:.1f} ms median (p95 {st['drawing']['p95_ms']:.1f}), kernel total "
                     f"{st['total']['median_ms']:.1f} ms (p95 {st['total']['p95_ms']:.1f}), kernel CPU time "
                     f"{st['cpu_total']['median_ms']:.1f} ms (p95 {st['cpu_total']['p95_ms']:.1f}); targets "
                     f"{'met' if _met(st, 'total') else '**not met**'} (kernel total).")
    if br:
        lines.append(f"In the browser (headless chromium, Voila): {br['moves']} moves (after a first round, not "
                     "counted, that warms the kernel and draws every move's ticks), load average "
                     f"{ld(br['load_average_start'])} at the start and {ld(br['load_average_end'])} at the end; targets "
                     f"{'met' if _met(br['stats'], 'page') else '**not met**'} (changed value to image decoded).")
    else:
        lines.append("No browser part in this run (no chromium or voila).")
    lines.append(f"The kernel's CPU time per move ({p['stats']['cpu_total']['median_ms']:.0f} ms median) is what a move "
                 "costs on an idle core: on a loaded machine the wall time is longer by the waiting for a core.")
    return "\n".join(lines)


def page_block(text: str) -> str:
    """The text between the latency markers of docs/explorer.md; a clear error when they are missing."""
    return marked_block(text, BLOCK_START, BLOCK_END)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of the moves in process (16 each)")
    ap.add_argument("--browser-rounds", type=int, default=2, help="rounds of the moves in the browser (0: none)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    from qcar_lib.publish import outputs
    from qcar_lib.studies import explorer

    threads = explorer.limit_blas_threads(1)
    e = {"date": time.strftime("%Y-%m-%d"), "cpu_count": os.cpu_count(), "blas_threads": threads,
         "targets_ms": {"median": TARGET_MEDIAN_MS, "p95": TARGET_P95_MS}, "in_process": in_process(args.rounds)}
    if args.browser_rounds > 0:
        br = in_browser(args.browser_rounds)
        if br is not None:
            e["browser"] = br
    text = latency_section(e)
    print(text)
    # back-compatible summary (results/bench_explorer.json, as before)
    p = e["in_process"]
    outputs.write_results("bench_explorer", {"moves": p["moves"], "load_average": p["load_average_end"],
                                             "cpu_count": os.cpu_count(), "blas_threads": threads, "stats": p["stats"],
                                             "targets_ms": e["targets_ms"], "targets_met": p["targets_met"],
                                             "browser": e.get("browser")})
    # the key `explorer` of make bench's benchmark.json (written by bench_simulate just before), other keys kept
    results = outputs.output_dir() / "results" / "benchmark.json"
    base = json.loads((results if results.exists() else README_DATA).read_text(encoding="utf-8"))
    base["explorer"] = e
    path = outputs.write_results("benchmark", base)
    data = path.read_text(encoding="utf-8")
    outputs.atomic_write_text(README_DATA, data)
    page = PAGE.read_text(encoding="utf-8")
    page_block(page)
    block = latency_section(json.loads(data)["explorer"])
    outputs.atomic_write_text(PAGE, _BLOCK.sub(lambda _: f"{BLOCK_START}\n{block}\n{BLOCK_END}", page))
    return 0  # a report, not a gate: a busy machine must not fail `make bench` (the verdict is printed and saved)


if __name__ == "__main__":
    sys.exit(main())
