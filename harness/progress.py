"""A one-line progress report: units done, success so far, ETA."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, label: str, stream=None, min_interval: float = 5.0) -> None:
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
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
        eta_s = time.strftime("%H:%M:%S", time.gmtime(eta)) if eta == eta else "--:--:--"
        err = f" | {self.errors} errors" if self.errors else ""
        return (f"[{self.label}] {finished}/{self.total} units | success {rate}{err} | "
                f"elapsed {time.strftime('%H:%M:%S', time.gmtime(elapsed))} | ETA {eta_s}")

    def _emit(self, now: float) -> None:
        end = "\r" if self.tty and self.done + self.errors < self.total else "\n"
        self.stream.write(self.line(now) + end)
        self.stream.flush()
