"""The explorer served by Voila, driven in a real headless chromium (issue 27).

Voila serves notebooks/E1_explorer.ipynb on 127.0.0.1 at a free port (as ``make explore``); the
DevTools-protocol client of tests/browser.py types 1e5 into rho's readout and picks ``lqr`` for
``k_sign``, as a reader would, and the test reads back from the *rendered* page the peak body
acceleration and the verdicts of C2 and C4, against the library's own numbers for that setting
(tests/test_explorer.py's ``library_view``, which does not use qcar_lib.studies.explorer). A setting that
cannot be built (C2 making CB singular) must show its reason and keep the table. Screenshots go to
``build/screenshots/`` (out of git). Without chromium the test skips and says so.
"""

import base64
import json
import os
import re
import sys
import time
from pathlib import Path

import pytest

from browser import Browser, VoilaServer, find_chromium

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "build" / "screenshots"
CHROMIUM = find_chromium()
VOILA = Path(sys.executable).with_name("voila")

pytestmark = [pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (apt-get install -y chromium)"),
              pytest.mark.skipif(not VOILA.exists(), reason=f"no voila next to {sys.executable}")]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    log = tmp_path_factory.mktemp("voila") / "voila.log"
    try:
        with VoilaServer(VOILA, ROOT / "notebooks" / "E1_explorer.ipynb", ROOT, log) as srv:
            yield srv.url
    except RuntimeError as exc:
        pytest.fail(str(exc))


def _wait(b, expr, timeout=240.0, what=""):
    try:
        return b.poll(expr, timeout)
    except TimeoutError:
        raise TimeoutError(f"page never showed {what or expr}; status: "
                           f"{b.evaluate(_TEXT % '#qcar-status')!r}") from None


_TEXT = "(() => { const e = document.querySelector('%s'); return e ? e.textContent : null; })()"
_STATE = """(() => {
  const peak = document.querySelector('.qcar-body_acceleration-pismc-peak');
  const v = id => { const e = document.getElementById(id); return e ? e.dataset.verdict : null; };
  const st = document.getElementById('qcar-status');
  return JSON.stringify({peak: peak ? peak.dataset.value : null, peak_text: peak ? peak.textContent : null,
                         C2: v('qcar-verdict-C2'), C4: v('qcar-verdict-C4'), status: st ? st.textContent : null,
                         error: !!document.querySelector('.qcar-error'),
                         code: ['explorer_app.Explorer(', 'params.check(', 'import '].filter(c => document.body.innerText.includes(c)),
                         traceback: document.body.innerText.includes('Traceback')});
})()"""


def _state(b):
    return json.loads(b.evaluate(_STATE))


def _shot(b, name):
    SHOTS.mkdir(parents=True, exist_ok=True)
    h = int(b.evaluate("Math.min(document.documentElement.scrollHeight, 4000)"))
    data = b.call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                  clip={"x": 0, "y": 0, "width": 1400, "height": h, "scale": 1})
    (SHOTS / name).write_bytes(base64.b64decode(data["data"]))


def _control(label_text, kind):
    """JS selecting the widget of ``kind`` (slider/dropdown/text) whose label reads ``label_text``."""
    sel = {"slider": ".widget-slider", "dropdown": ".widget-dropdown", "text": ".widget-text"}[kind]
    return (f"[...document.querySelectorAll('{sel}')].find(w => {{ const l = w.querySelector('.widget-label');"
            f" return l && l.textContent.trim() === {json.dumps(label_text)}; }})")


def _type_into_readout(b, label, text):
    # a real key sequence on the slider's editable readout: focus, select all, type, Enter
    b.evaluate(f"(() => {{ const r = {_control(label, 'slider')}.querySelector('.widget-readout'); r.focus();"
               " const s = window.getSelection(); const g = document.createRange(); g.selectNodeContents(r);"
               " s.removeAllRanges(); s.addRange(g); return true; })()")
    b.call("Input.insertText", text=text)
    for t in ("rawKeyDown", "keyUp"):
        b.call("Input.dispatchKeyEvent", type=t, key="Enter", code="Enter", windowsVirtualKeyCode=13,
               nativeVirtualKeyCode=13)


def _choose(b, label, option):
    return b.evaluate(f"(() => {{ const s = {_control(label, 'dropdown')}.querySelector('select');"
                      f" const i = [...s.options].findIndex(o => o.textContent.trim() === {json.dumps(option)});"
                      " if (i < 0) return false; s.selectedIndex = i;"
                      " s.dispatchEvent(new Event('change', {bubbles: true})); return true; })()")


def _set_text(b, label, value):
    return b.evaluate(f"(() => {{ const i = {_control(label, 'text')}.querySelector('input');"
                      f" i.value = {json.dumps(value)}; i.dispatchEvent(new Event('change', {{bubbles: true}}));"
                      " return true; })()")


def test_explorer_in_a_browser_moves_rho_and_k_sign_to_the_library_numbers(server):
    from test_explorer import library_view

    start, moved = library_view({}), library_view({"rho": 1e5, "k_sign": "lqr"})
    with Browser(CHROMIUM, width=1400, height=1900) as b:
        b.call("Page.navigate", url=server)
        _wait(b, "!!document.getElementById('qcar-verdict-C2')", what="the verdicts")
        s0 = _state(b)
        _shot(b, "explorer_start.png")
        assert s0["code"] == [] and not s0["traceback"], s0
        assert float(s0["peak"]) == start["sims"]["fig5_1"]["pismc"].metrics["body_acceleration"]["peak"]
        assert (s0["C2"], s0["C4"]) == (start["verdicts"]["C2"]["verdict"], start["verdicts"]["C4"]["verdict"])

        _type_into_readout(b, "ρ", "100000")
        _wait(b, "(document.getElementById('qcar-status') || {}).textContent.includes('render 2')",
              what="the render after rho")
        assert _choose(b, "k_sign", "lqr")
        _wait(b, "(document.getElementById('qcar-status') || {}).textContent.includes('render 3')",
              what="the render after k_sign")
        s1 = _state(b)
        _shot(b, "explorer_rho1e5_lqr.png")
        peak = moved["sims"]["fig5_1"]["pismc"].metrics["body_acceleration"]["peak"]
        assert float(s1["peak"]) == peak and s1["peak_text"] == f"{peak:.4g}", s1
        assert (s1["C2"], s1["C4"]) == (moved["verdicts"]["C2"]["verdict"], moved["verdicts"]["C4"]["verdict"])
        assert (s1["peak"], s1["C4"]) != (s0["peak"], s0["C4"])  # the move changed what the page shows

        # latest wins in the real kernel: five changes in one burst give one render, of the last (the start value)
        burst = ["observer", "exact", "none", "observer_road_rate", "road_height"]
        b.evaluate(f"(() => {{ const s = {_control('disturbance_estimate', 'dropdown')}.querySelector('select');"
                   f" for (const o of {json.dumps(burst)}) {{"
                   " s.selectedIndex = [...s.options].findIndex(x => x.textContent.trim() === o);"
                   " s.dispatchEvent(new Event('change', {bubbles: true})); } return true; })()")
        # at least render 4: the burst may render twice between two polls (render 4, then 5)
        _wait(b, "(() => { const m = /render (\\d+)/.exec((document.getElementById('qcar-status') || {}).textContent || ''); return !!m && +m[1] >= 4; })()",
              what="the render after the burst")
        time.sleep(8)  # any render still queued would land meanwhile
        s_burst = _state(b)
        renders = int(re.search(r"render (\d+)", s_burst["status"]).group(1)) - 3
        # the first change may render at once, the rest coalesce into one render of the last: 1 or 2
        # renders, not 5 (a queue of stale renders)
        assert 1 <= renders <= 2, s_burst
        assert (s_burst["peak"], s_burst["C2"], s_burst["C4"]) == (s1["peak"], s1["C2"], s1["C4"])

        # an unbuildable setting: C2 = C1 mw / mb makes CB = C1/mb - C2/mw zero
        assert _set_text(b, "C2", repr(200.0 * 59.0 / 290.0))
        _wait(b, "!!document.querySelector('.qcar-error')", what="the reason of the refusal")
        s2 = _state(b)
        _shot(b, "explorer_unbuildable.png")
        assert "cannot be built" in s2["status"] and not s2["traceback"], s2
        assert (s2["peak"], s2["C2"], s2["C4"]) == (s1["peak"], s1["C2"], s1["C4"])  # the last good figures stay
