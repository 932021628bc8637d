"""Headless Chromium driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
JSON messages separated by NUL on file descriptors 3 and 4; no websocket, no network port).

Used by tests/test_report_html.py to open a report page at a given window width and read what
the browser did with it: the layout's width against the viewport's (horizontal scroll), each
formula's width against its box's, the space between the factors of each product, the page's
text, its MathML elements, console errors, network requests and a screenshot.  The page
needs no JavaScript; the one expression evaluated is the test's own, after the page has loaded.

    python tests/support/chromium.py PAGE.html OUT.png [WIDTH HEIGHT]   # a screenshot (docs/report.png)
"""
from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Debian's chromium, or another build on PATH
BINARIES = ("chromium", "chromium-browser", "google-chrome", "chrome")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--hide-scrollbars", "--remote-debugging-pipe")

#: what the test reads from the loaded page (DOM and layout; the page itself runs no script)
_PROBE = """JSON.stringify({
  text: document.body.innerText,
  math: document.querySelectorAll('math').length,
  mathDisplay: [...new Set([...document.querySelectorAll('math')].map(
      m => getComputedStyle(m).display))],
  keys: [...document.querySelectorAll('.q[data-key]')].map(
      q => [q.dataset.key, q.querySelector('math') !== null]),
  scripts: document.querySelectorAll('script').length,
  scrollWidth: document.documentElement.scrollWidth,
  clientWidth: document.documentElement.clientWidth,
  wider: [...document.querySelectorAll('body *')].filter(
      e => e.getBoundingClientRect().right > document.documentElement.clientWidth + 0.5
           && !e.closest('.formula')).map(e => e.tagName + '.' + e.className).slice(0, 5),
  formulas: [...document.querySelectorAll('.formula')].map(f => [
      f.closest('[data-key]') ? f.closest('[data-key]').dataset.key : '',
      f.scrollWidth, f.clientWidth]),
  products: [...document.querySelectorAll('mo')].filter(
      mo => mo.textContent === '\u2062' && mo.previousElementSibling && mo.nextElementSibling
  ).map(mo => [mo.previousElementSibling.textContent, mo.nextElementSibling.textContent,
               mo.nextElementSibling.getBoundingClientRect().left
               - mo.previousElementSibling.getBoundingClientRect().right]).slice(0, 5000),
})"""


def binary() -> str | None:
    for name in BINARIES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _high(fd: int) -> int:
    """``fd`` moved above the standard and pipe numbers (close-on-exec), so that the child's
    dup2 onto 3 and 4 cannot clobber it."""
    new = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 100)
    os.close(fd)
    return new


class Browser:
    """One headless Chromium; :meth:`open` loads a page in a new tab."""

    def __init__(self, path: str | None = None, timeout: float = 30.0):
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="dobc-chromium-")
        to_child_r, self._to_child = map(_high, os.pipe())
        self._from_child, from_child_w = map(_high, os.pipe())

        def pipes():  # in the child: its fd 3 reads our commands, its fd 4 writes the replies
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)

        self.proc = subprocess.Popen(
            [path or binary(), *FLAGS, f"--user-data-dir={self.profile}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            preexec_fn=pipes, close_fds=False)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buffer = b""
        self._next = 0
        self.events: list[dict] = []

    # -- the protocol
    def _read(self) -> dict:
        deadline = time.monotonic() + self.timeout
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._from_child], [], [], left)[0]:
                raise TimeoutError("chromium did not answer")
            chunk = os.read(self._from_child, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the pipe: "
                                   + self.proc.stderr.read().decode(errors="replace")[-2000:])
            self._buffer += chunk
        message, _, self._buffer = self._buffer.partition(b"\0")
        return json.loads(message)

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._next += 1
        message = {"id": self._next, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        while True:
            reply = self._read()
            if reply.get("id") == self._next:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            self.events.append(reply)

    def wait_for(self, method: str, session: str) -> dict:
        for i, e in enumerate(self.events):
            if e.get("method") == method and e.get("sessionId") == session:
                return self.events.pop(i)
        while True:
            e = self._read()
            if e.get("method") == method and e.get("sessionId") == session:
                return e
            self.events.append(e)

    # -- a page
    def open(self, url: str, width: int, height: int = 900) -> dict:
        """Load ``url`` in a window ``width`` × ``height`` CSS pixels and return what it shows:
        the probe's values, ``console`` (error messages), ``requests`` (URLs other than the
        page and data: URIs), ``layout`` (Page.getLayoutMetrics), ``png`` (a screenshot of the
        window) and ``pdf`` (the page printed on A4)."""
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        s = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.events.clear()
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable", session=s)
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
                  session=s)
        self.send("Page.navigate", {"url": url}, session=s)
        self.wait_for("Page.loadEventFired", s)
        layout = self.send("Page.getLayoutMetrics", session=s)
        probe = self.send("Runtime.evaluate", {"expression": _PROBE, "returnByValue": True},
                          session=s)["result"]["value"]
        png = base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"},
                                         session=s)["data"])
        pdf = base64.b64decode(self.send("Page.printToPDF", {"paperWidth": 8.27,
                                                             "paperHeight": 11.69},
                                         session=s)["data"])   # the print stylesheet, A4
        self.send("Target.closeTarget", {"targetId": target})
        out = json.loads(probe)
        mine = [e for e in self.events if e.get("sessionId") == s]
        out["console"] = _errors(mine)
        out["requests"] = [e["params"]["request"]["url"] for e in mine
                           if e.get("method") == "Network.requestWillBeSent"
                           and e["params"]["request"]["url"] != url
                           and not e["params"]["request"]["url"].startswith("data:")]
        out["layout"], out["png"], out["pdf"] = layout, png, pdf
        return out

    def close(self) -> None:
        try:
            self.send("Browser.close")
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self._to_child, self._from_child):
            os.close(fd)
        self.proc.stderr.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _errors(events: list[dict]) -> list[str]:
    """The console errors and uncaught exceptions among ``events``."""
    out = []
    for e in events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.exceptionThrown":
            out.append(p["exceptionDetails"].get("text", "exception"))
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append(" ".join(str(a.get("value", a.get("description"))) for a in p["args"]))
        elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
            out.append(p["entry"]["text"])
    return out


def main(argv: list[str]) -> int:
    page, out = Path(argv[0]).resolve(), Path(argv[1])
    width, height = (int(argv[2]), int(argv[3])) if len(argv) > 3 else (1000, 1500)
    if binary() is None:
        print("chromium is not installed (make tools installs it)", file=sys.stderr)
        return 1
    with Browser() as b:
        shown = b.open(page.as_uri(), width, height)
    out.write_bytes(shown["png"])
    print(f"wrote {out} ({width}x{height})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
