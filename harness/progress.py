"""A run's progress: units done, success so far, ETA -- a bar on a terminal, plain lines in CI logs
(harness/core/progress.py decides which, and HARNESS_PROGRESS overrides it)."""

from __future__ import annotations

import sys
import time

from harness.core.progress import bar, clock, mode


class Progress:
    def __init__(self, total: int, label: str, stream=None, min_interval: float = 5.0) -> None:
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.mode = mode(self.stream)
        self.tty = self.mode == "bar"
        self.min_interval = min_interval
        self.done = self.success = self.errors = self.scored = 0
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, success: bool | None, error: bool = False) -> None:
        """One unit finished: an episode (success True/False), a world-model unit (None: no success), or
        a unit that raised (error)."""
        if error:
            self.errors += 1
        else:
            self.done += 1
            self.scored += success is not None
            self.success += bool(success)
        if self.mode == "off":
            return
        now = time.monotonic()
        if self.tty or now - self._last >= self.min_interval or self.done + self.errors == self.total:
            self._last = now
            self._emit(now)

    def line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        finished = self.done + self.errors
        elapsed = now - self.t0
        rate = f"{self.success}/{self.scored} ({100 * self.success / self.scored:.0f}%)" if self.scored else "-"
        eta = elapsed / finished * (self.total - finished) if finished else float("nan")
        err = f" | {self.errors} errors" if self.errors else ""
        head = f"[{self.label}] {bar(finished / self.total if self.total else 1.0)} " if self.tty else f"[{self.label}] "
        return (f"{head}{finished}/{self.total} units | success {rate}{err} | "
                f"elapsed {clock(elapsed)} | ETA {clock(eta)}")

    def _emit(self, now: float) -> None:
        if self.tty:
            end = "\n" if self.done + self.errors >= self.total else ""
            self.stream.write("\r\x1b[2K" + self.line(now) + end)
        else:
            self.stream.write(self.line(now) + "\n")
        self.stream.flush()
