"""A unit's wall-clock limit (the suite's `episode_timeout_s`), enforced where the unit runs: SIGALRM in
the main thread of the local executor's process or of a worker. Code that keeps the interpreter in C for
longer than that is not interrupted here: the process executor's parent kills such a worker
(harness/worker_pool.py), from the moment the worker says the limit is armed."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Callable

from harness.core.errors import EpisodeTimeout


@contextmanager
def wall_clock_limit(seconds: float | None, on_start: Callable[[], None] | None = None):
    """Raise EpisodeTimeout in this thread once `seconds` of wall-clock time have passed; `on_start` is
    told when the clock starts (a worker tells its parent)."""
    if on_start is not None and seconds:
        on_start()
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def strike(signum, frame):
        raise EpisodeTimeout(seconds)

    previous = signal.signal(signal.SIGALRM, strike)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
