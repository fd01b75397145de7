"""A headless Chromium driven over the DevTools protocol (no playwright): open a page, collect its console
errors and uncaught exceptions, and measure what it rendered (tables, images, inline SVG).

    with Browser() as b:
        page = b.check(Path("report.html"))
        assert page.ok, page.problems

The browser is Debian's `chromium` (/usr/bin/chromium); `find_chromium()` is None where it is absent.
One websocket to the browser, pages attached in flat mode (every command carries its sessionId).
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

CHROMIUM = ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome")

# Runs in the page once it has loaded: open every <details>, wait for each image to decode (or fail), then
# measure. An image is rendered when it completed with a natural size and takes room on the page.
MEASURE = """
(async () => {
  document.querySelectorAll('details').forEach(d => d.open = true);
  await Promise.all([...document.images].map(i => i.decode().catch(() => null)));
  const box = e => { const r = e.getBoundingClientRect(); return [Math.round(r.width), Math.round(r.height)]; };
  const outer = [...document.querySelectorAll('svg')].filter(s => !s.parentElement.closest('svg'));
  return {
    tables: [...document.querySelectorAll('table')].map(t => ({size: box(t), rows: t.rows.length})),
    images: [...document.images].map(i => ({size: box(i), natural: [i.naturalWidth, i.naturalHeight],
                                            complete: i.complete, src: i.src.slice(0, 40), alt: i.alt})),
    svgs: outer.map(s => ({size: box(s), children: s.childElementCount,
                           label: s.getAttribute('aria-label') || ''})),
    scripts: document.scripts.length,
    external: [...document.querySelectorAll('[src],[href],link,iframe,object,embed')]
      .map(e => e.getAttribute('src') || e.getAttribute('href') || e.tagName)
      .filter(u => !(u.startsWith('data:') || u.startsWith('#'))),
    resources: performance.getEntriesByType('resource').map(r => r.name),
    title: document.title,
  };
})()
"""


def find_chromium() -> str | None:
    for name in CHROMIUM:
        path = shutil.which(name) if not os.path.isabs(name) else (name if os.access(name, os.X_OK) else None)
        if path:
            return path
    return None


class BrowserError(RuntimeError):
    pass


@dataclass
class PageCheck:
    url: str
    errors: list[str] = field(default_factory=list)  # console.error, uncaught exceptions, Log entries of level error
    tables: list[dict] = field(default_factory=list)
    images: list[dict] = field(default_factory=list)
    svgs: list[dict] = field(default_factory=list)
    scripts: int = 0
    external: list[str] = field(default_factory=list)
    resources: list[str] = field(default_factory=list)
    title: str = ""

    @property
    def broken_images(self) -> list[dict]:
        return [i for i in self.images if not i["complete"] or min(i["natural"]) <= 0 or min(i["size"]) <= 0]

    @property
    def empty_tables(self) -> list[dict]:
        return [t for t in self.tables if min(t["size"]) <= 0 or t["rows"] == 0]

    @property
    def empty_svgs(self) -> list[dict]:
        return [s for s in self.svgs if min(s["size"]) <= 0 or s["children"] == 0]

    @property
    def problems(self) -> list[str]:
        out = [f"console/exception: {e}" for e in self.errors]
        out += [f"broken image: {i}" for i in self.broken_images]
        out += [f"empty table: {t}" for t in self.empty_tables]
        out += [f"empty svg: {s}" for s in self.empty_svgs]
        out += [f"external resource: {u}" for u in self.external + self.resources]
        return out

    @property
    def ok(self) -> bool:
        return not self.problems


class Browser:
    """One headless Chromium for several page checks. A context manager: the process and its profile
    folder go away on exit."""

    def __init__(self, binary: str | None = None, timeout: float = 30.0) -> None:
        self.binary = binary or find_chromium()
        if self.binary is None:
            raise BrowserError("no chromium binary (apt-get install chromium)")
        self.timeout = timeout
        self._ids = itertools.count(1)
        self._events: list[dict] = []

    def __enter__(self) -> "Browser":
        from websockets.sync.client import connect

        self._profile = tempfile.mkdtemp(prefix="cdp-profile-")
        self._log = open(Path(self._profile) / "stderr.log", "wb")
        self.proc = subprocess.Popen(
            [self.binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
             "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--mute-audio",
             "--remote-debugging-port=0", f"--user-data-dir={self._profile}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=self._log, stderr=self._log)
        try:
            port_file = Path(self._profile) / "DevToolsActivePort"
            deadline = time.monotonic() + self.timeout
            while not (port_file.is_file() and len(port_file.read_text().splitlines()) >= 2):
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise BrowserError(f"chromium did not open its DevTools port: {self._stderr()[-2000:]}")
                time.sleep(0.05)
            port, path = port_file.read_text().splitlines()[:2]
            # entered as a context manager (websockets 17.1 warns otherwise); __exit__ below closes it
            self.ws = connect(f"ws://127.0.0.1:{port}{path}", max_size=None, open_timeout=self.timeout).__enter__()
        except BaseException:
            self._close_process()
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.ws.close()
        except Exception:
            pass
        self._close_process()

    def _close_process(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._log.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def _stderr(self) -> str:
        try:
            return (Path(self._profile) / "stderr.log").read_text(errors="replace")
        except OSError:
            return ""

    # --- the protocol ----------------------------------------------------------------------------------

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        """Send one command and return its result; events that arrive meanwhile are kept for `_wait_event`."""
        msg_id = next(self._ids)
        msg = {"id": msg_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self.ws.send(json.dumps(msg))
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._recv(deadline, method)
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._events.append(reply)

    def _recv(self, deadline: float, what: str) -> dict:
        left = deadline - time.monotonic()
        if left <= 0:
            raise BrowserError(f"timed out waiting for {what}")
        try:
            return json.loads(self.ws.recv(timeout=left))
        except TimeoutError:
            raise BrowserError(f"timed out waiting for {what}") from None

    def _wait_event(self, method: str, session: str) -> dict:
        deadline = time.monotonic() + self.timeout
        while True:
            for i, ev in enumerate(self._events):
                if ev.get("method") == method and ev.get("sessionId") == session:
                    return self._events.pop(i)
            self._events.append(self._recv(deadline, method))

    # --- checking a page ---------------------------------------------------------------------------------

    def check(self, page: Path | str, screenshot: Path | None = None, width: int = 1280) -> PageCheck:
        """Load `page` (a file or a URL) in a fresh tab; return its errors and what it rendered."""
        url = Path(page).resolve().as_uri() if not str(page).startswith(("file:", "http:", "https:", "data:",
                                                                          "about:")) else str(page)
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        try:
            for domain in ("Page", "Runtime", "Log"):
                self.send(f"{domain}.enable", session=session)
            self.send("Emulation.setDeviceMetricsOverride", {"width": width, "height": 900, "deviceScaleFactor": 1,
                                                             "mobile": False}, session=session)
            self._events = [e for e in self._events if e.get("sessionId") != session]  # about:blank's own
            nav = self.send("Page.navigate", {"url": url}, session=session)
            if nav.get("errorText"):
                raise BrowserError(f"cannot load {url}: {nav['errorText']}")
            self._wait_event("Page.loadEventFired", session)
            res = self.send("Runtime.evaluate", {"expression": MEASURE, "awaitPromise": True, "returnByValue": True},
                            session=session)
            if "exceptionDetails" in res:
                raise BrowserError(f"the measuring script failed: {res['exceptionDetails']}")
            data = res["result"]["value"]
            if screenshot is not None:
                shot = self.send("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True},
                                 session=session)
                Path(screenshot).write_bytes(base64.b64decode(shot["data"]))
            time.sleep(0.05)  # let late console messages arrive before the tab goes
            self.send("Runtime.evaluate", {"expression": "0"}, session=session)  # flushes queued events
            errors = [_error_text(ev) for ev in self._events if ev.get("sessionId") == session]
            return PageCheck(url=url, errors=[e for e in errors if e], tables=data["tables"], images=data["images"],
                             svgs=data["svgs"], scripts=data["scripts"], external=data["external"],
                             resources=data["resources"], title=data["title"])
        finally:
            self._events = [e for e in self._events if e.get("sessionId") != session]
            self.send("Target.closeTarget", {"targetId": target})


def _error_text(ev: dict) -> str | None:
    """The text of an event that reports an error, or None for any other event."""
    method, p = ev.get("method"), ev.get("params", {})
    if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
        return "console.error: " + " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
    if method == "Runtime.exceptionThrown":
        d = p.get("exceptionDetails", {})
        return "exception: " + str(d.get("exception", {}).get("description") or d.get("text"))
    if method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
        e = p["entry"]
        return f"log ({e.get('source')}): {e.get('text')} {e.get('url', '')}".strip()
    return None
