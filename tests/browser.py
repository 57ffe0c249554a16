"""A headless chromium driven over the DevTools protocol, for tests of the rendered site.

``Browser().inspect(path)`` opens a local HTML file, waits for the page to load and for MathJax
to finish typesetting, and returns what the *rendered* page holds: every image with its
``naturalWidth``, the text left with a raw ``$`` outside code, the tables, every request the page
made (to prove it needs no network) and, optionally, a screenshot.

The browser is found on ``PATH`` (Debian's ``chromium``); :func:`find_chromium` returns None
when there is none, and the tests then skip with that reason.
"""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

# Runs inside the page. Text nodes under pre/code/script/style/MathJax's own output are skipped:
# a `$` there is code or already typeset math, not markdown math left raw.
_INSPECT_JS = r"""
(() => {
  const skip = el => el.closest('pre, code, script, style, textarea, .MathJax, .MathJax_Display, .MathJax_Preview, .MathJax_SVG, mjx-container, .jp-InputArea');
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  const raw = [];
  for (let n = walker.nextNode(); n; n = walker.nextNode()) {
    if (n.nodeValue.includes('$') && !skip(n.parentElement)) raw.push(n.nodeValue.trim().slice(0, 120));
  }
  const images = [...document.images].map(i => ({src: i.src.slice(0, 120), complete: i.complete, naturalWidth: i.naturalWidth}));
  const tables = [...document.querySelectorAll('table')].map(t => ({id: t.id, rows: t.rows.length,
      head: [...(t.rows[0] ? t.rows[0].cells : [])].map(c => c.textContent.trim())}));
  const math = document.querySelectorAll('.MathJax, .MathJax_Display, .MathJax_SVG, mjx-container').length;
  const links = [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href'));
  const pre = [...document.querySelectorAll('body > pre')].length;
  return JSON.stringify({raw_dollar: raw, images, tables, math, links, top_level_pre: pre, title: document.title});
})()
"""


# Runs inside the page: how each table that is wider than its box is shown. It "scrolls" when the
# nearest box that is too narrow for it lets it scroll sideways (overflow-x auto/scroll), it is
# "clipped" when that box hides what passes its edge (overflow-x hidden/clip), "page" when nothing
# stops it before the page itself (the whole page scrolls sideways). note: the text of the element
# right before the table, when it is the site's "wider than the page" line.
_WIDE_TABLES_JS = r"""
(() => {
  const out = [];
  for (const t of document.querySelectorAll('table')) {
    let el = t, state = 'fits';
    while (el && el !== document.documentElement) {
      const cs = getComputedStyle(el);
      if (el.scrollWidth > el.clientWidth + 1) {
        if (cs.overflowX === 'auto' || cs.overflowX === 'scroll') { state = 'scrolls'; break; }
        if (cs.overflowX === 'hidden' || cs.overflowX === 'clip') { state = 'clipped'; break; }
      }
      el = el.parentElement;
    }
    if (state === 'fits' && t.getBoundingClientRect().right > document.documentElement.clientWidth + 1) state = 'page';
    const prev = t.previousElementSibling;
    out.push({state, columns: t.rows[0] ? t.rows[0].cells.length : 0,
              head: [...(t.rows[0] ? t.rows[0].cells : [])].map(c => c.textContent.trim()).slice(-1)[0] || '',
              note: prev && prev.classList.contains('qcar-wide-note') ? prev.textContent : null});
  }
  return JSON.stringify(out);
})()
"""


def find_chromium() -> str | None:
    """Path of a chromium-type browser on PATH, or None."""
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """One headless chromium process; use as a context manager."""

    def __init__(self, executable: str | None = None, width: int = 1200, height: int = 900):
        import websocket  # websocket-client (pinned in environment/requirements.txt)

        self.executable = executable or find_chromium()
        if self.executable is None:
            raise FileNotFoundError(f"no chromium on PATH (tried {', '.join(CANDIDATES)})")
        self.profile = tempfile.mkdtemp(prefix="qcar-chromium-")
        self.proc = subprocess.Popen(
            [self.executable, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--disable-extensions", "--disable-background-networking", "--allow-file-access-from-files",
             f"--window-size={width},{height}", f"--user-data-dir={self.profile}", "--remote-debugging-port=0",
             "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self.profile) / "DevToolsActivePort"
        deadline = time.time() + 30
        while not port_file.exists() or not port_file.read_text().strip():
            if time.time() > deadline or self.proc.poll() is not None:
                self.close()
                raise RuntimeError(f"{self.executable} did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
        ws_url = next(p["webSocketDebuggerUrl"] for p in pages if p.get("type") == "page")
        self.ws = websocket.create_connection(ws_url, timeout=60, suppress_origin=True)
        self._id = 0
        self.events = []
        self.call("Page.enable")
        self.call("Network.enable")
        self.call("Runtime.enable")

    def call(self, method: str, **params):
        """Send one DevTools command and return its result (events seen meanwhile are kept)."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def evaluate(self, expression: str):
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"page script failed: {res['exceptionDetails']}")
        return res["result"].get("value")

    def poll(self, expression: str, timeout: float = 60.0, interval: float = 0.3):
        """The first truthy value of ``expression``, evaluated every ``interval`` s; TimeoutError after ``timeout`` s."""
        deadline = time.time() + timeout
        while True:
            v = self.evaluate(expression)
            if v:
                return v
            if time.time() > deadline:
                raise TimeoutError(f"the page never made {expression[:200]!r} true in {timeout:g} s")
            time.sleep(interval)

    def inspect(self, path, screenshot=None, timeout: float = 60.0) -> dict:
        """Open ``path`` (a local file), wait for load and MathJax, return what the page shows."""
        url = Path(path).resolve().as_uri()
        self.events.clear()
        self.call("Page.navigate", url=url)
        deadline = time.time() + timeout
        while self.evaluate("document.readyState") != "complete":
            if time.time() > deadline:
                raise TimeoutError(f"{url} did not finish loading in {timeout} s")
            time.sleep(0.1)
        # MathJax 2: a callback queued after every typeset job runs when they are all done
        self.evaluate("window.__qcarMath = !window.MathJax; if (window.MathJax && MathJax.Hub) "
                      "MathJax.Hub.Queue(() => { window.__qcarMath = true; }); true")
        while not self.evaluate("window.__qcarMath === true"):
            if time.time() > deadline:
                raise TimeoutError(f"MathJax did not finish on {url} in {timeout} s")
            time.sleep(0.2)
        self.evaluate("Promise.all([...document.images].map(i => i.decode().catch(() => null)))")
        out = json.loads(self.evaluate(_INSPECT_JS))
        out["requests"] = [e["params"]["request"]["url"] for e in self.events
                           if e.get("method") == "Network.requestWillBeSent"]
        urls = {e["params"]["requestId"]: e["params"]["request"]["url"] for e in self.events
                if e.get("method") == "Network.requestWillBeSent"}
        out["failed_requests"] = [f"{urls.get(e['params']['requestId'], '?')}: {e['params'].get('errorText')}"
                                  for e in self.events if e.get("method") == "Network.loadingFailed"]
        out["mathjax_loaded"] = bool(self.evaluate("!!(window.MathJax && MathJax.Hub)"))
        if screenshot is not None:
            h = int(self.evaluate("Math.min(document.documentElement.scrollHeight, 6000)"))
            shot = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                             clip={"x": 0, "y": 0, "width": 1200, "height": h, "scale": 1})
            Path(screenshot).parent.mkdir(parents=True, exist_ok=True)
            Path(screenshot).write_bytes(base64.b64decode(shot["data"]))
        return out

    def wide_tables(self, path) -> list:
        """Open ``path`` and say how each of its tables is shown (:data:`_WIDE_TABLES_JS`): a list of
        ``{"state": "fits" | "scrolls" | "clipped" | "page", "columns", "head" (its last header), "note"}``."""
        self.inspect(path)
        return json.loads(self.evaluate(_WIDE_TABLES_JS))

    def close(self):
        try:
            if getattr(self, "ws", None) is not None:
                self.ws.close()
        finally:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: the kernel's environment for the explorer served live (as ``make explore``): one BLAS/numba thread
EXPLORE_ENV = {"QCAR_EXPLORE": "1", "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1"}


class VoilaServer:
    """Voila serving ``notebook`` on 127.0.0.1 at a free port, as ``make explore`` does (a context manager).

    ``url`` is the page once it answers; a server that does not answer within ``timeout`` seconds, or
    exits, raises RuntimeError with the end of its log (written to ``log``).
    """

    def __init__(self, voila, notebook, cwd, log, timeout: float = 60.0):
        port = free_port()
        self.cmd = [str(voila), str(notebook), "--no-browser", "--Voila.ip=127.0.0.1", f"--port={port}",
                    "--strip_sources=True"]
        self.cwd, self.log, self.timeout = cwd, Path(log), timeout
        self.url = f"http://127.0.0.1:{port}/"
        self.proc = None

    def __enter__(self):
        import os

        self.log.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log, "wb") as fh:
            self.proc = subprocess.Popen(self.cmd, cwd=self.cwd, env={**os.environ, **EXPLORE_ENV}, stdout=fh,
                                         stderr=subprocess.STDOUT)
        deadline = time.time() + self.timeout
        while True:
            try:
                urllib.request.urlopen(self.url, timeout=5).close()
                return self
            except OSError:
                if time.time() > deadline or self.proc.poll() is not None:
                    self.__exit__()
                    raise RuntimeError(f"voila did not serve {self.url}:\n{self.log.read_text()[-2000:]}")
                time.sleep(0.5)

    def __exit__(self, *exc):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
