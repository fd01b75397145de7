"""Progress a person can follow: a bar with a rate and an ETA on a terminal, plain lines elsewhere (CI logs,
files, worker processes), nothing when switched off. Long loops (demo recording, training steps, a run's
units) report through a Meter; how it shows is decided here, once.

HARNESS_PROGRESS=auto (default: a bar where the stream is a terminal and this is the main process, else
lines) | bar | plain | off. Plain lines come at most every HARNESS_PROGRESS_INTERVAL seconds (default
10), and at the end."""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import sys
import time

MODES = ("auto", "bar", "plain", "off")
BAR_WIDTH = 24


def mode(stream) -> str:
    """How progress shows on `stream`: "bar" | "plain" | "off"."""
    raw = os.environ.get("HARNESS_PROGRESS", "auto").strip().lower()
    if raw not in MODES:
        raw = "auto"
    if raw != "auto":
        return raw
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):
        tty = False
    # A worker's stderr is often the same terminal as its parent's: one bar redrawing per process would
    # overwrite the parent's. Workers write lines.
    return "bar" if tty and mp.parent_process() is None else "plain"


def interval() -> float:
    try:
        return max(0.0, float(os.environ.get("HARNESS_PROGRESS_INTERVAL", "10")))
    except ValueError:
        return 10.0


def clock(seconds: float) -> str:
    if not math.isfinite(seconds) or seconds < 0:
        return "--:--:--"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h:02d}:{rest // 60:02d}:{rest % 60:02d}"


def bar(fraction: float, width: int = BAR_WIDTH) -> str:
    fraction = min(1.0, max(0.0, fraction))
    full = int(fraction * width)
    return "#" * full + "-" * (width - full)


class Meter:
    """`total` steps of something; `advance()` as each is done, `close()` at the end (or use `with`)."""

    def __init__(self, total: int, label: str, unit: str = "it", stream=None, min_interval: float | None = None) -> None:
        self.total, self.label, self.unit = max(0, int(total)), label, unit
        self.stream = stream if stream is not None else sys.stderr
        self.mode = mode(self.stream)
        self.min_interval = interval() if min_interval is None else min_interval
        self.done = 0
        self.note = ""
        self.t0 = time.monotonic()
        self._last = -math.inf
        self._closed = False

    def advance(self, n: int = 1, note: str | None = None) -> None:
        self.done += n
        if note is not None:
            self.note = note
        now = time.monotonic()
        finished = self.done >= self.total
        if self.mode == "bar" and (now - self._last >= 0.1 or finished):
            self._write("\r\x1b[2K" + self.text(now))  # back to the line's start, clear it, redraw
            self._last = now
        elif self.mode == "plain" and (now - self._last >= self.min_interval or finished):
            self._write(self.text(now) + "\n")
            self._last = now
        if finished:
            self.close()

    def text(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        frac = self.done / self.total if self.total else 1.0
        note = f" | {self.note}" if self.note else ""
        head = f"[{self.label}] {bar(frac)} " if self.mode == "bar" else f"[{self.label}] "
        return (f"{head}{self.done}/{self.total} {self.unit} ({100 * frac:.0f}%) | {rate:.2f} {self.unit}/s | "
                f"elapsed {clock(elapsed)} | ETA {clock(eta)}{note}")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.mode == "bar":
            self._write("\n")  # leave the last bar on screen, the cursor below it

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stream: progress is never worth failing a run for
            self.mode = "off"

    def __enter__(self) -> "Meter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
