"""The evaluation workers of the process executor: spawned processes, one unit each at a time, watched
by the parent. Unlike a ProcessPoolExecutor, which breaks whole when one worker dies and cannot say which
unit killed it, this pool knows what each worker is running and since when: a worker that dies (a
segfault in a simulator, the OOM killer) fails that unit's episode with `worker_died`, one still busy
past the unit's wall-clock limit (stuck in C, where its own SIGALRM cannot reach) is killed and fails it
with `sim_hang`; either way a fresh worker takes its place and the other units go on.

`submit(unit)` returns a concurrent.futures.Future of the unit's Outcome, so the runner waits on these
and on its training pool's futures together.

A worker keeps the simulators it built (harness/episode.py WorkerState), so an idle worker is handed a
unit of a (task, regime) it ran, the latest first, else of one no other worker is on, else one of another
worker's: two workers on units sorted by task split the tasks between them, rather than each building
every task's simulator in turn (benchmarks/bench_scaling.py). It takes another worker's unit only where
that is quicker than leaving it to them, by the unit times seen so far: at the end of a run of short
episodes, building a simulator for the last one or two costs more than it saves."""

from __future__ import annotations

import itertools
import multiprocessing as mp
import threading
import time
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field
from multiprocessing.connection import wait

from harness.core.errors import ConfigError, EpisodeFault
from harness.units import EvalUnit

# How long past a unit's limit the parent waits for the worker's own SIGALRM before killing it.
KILL_GRACE_S = 5.0
# Workers in a row that die with no unit finished in between: past this the machine or the harness is at
# fault, not one unit, and each further death gives its unit back as an error (it stays pending).
DEATHS_IN_A_ROW = 3


def _worker_main(conn) -> None:
    from harness import executors

    executors.init_worker()
    # The parent's clock for a unit starts when the worker's does (after building its simulator and method).
    executors.worker_state().on_limit_start = lambda: conn.send(("start", None))
    while True:
        try:
            unit = conn.recv()
        except (EOFError, OSError):
            return
        if unit is None:
            return
        conn.send(("begin", None))
        conn.send(("done", executors.run_in_worker(unit)))


@dataclass
class _Worker:
    process: mp.Process
    conn: object
    job: tuple[EvalUnit, Future] | None = None
    begun: bool = False  # the worker has the job (its "begin" message): a death from then on is the unit's
    started: float | None = None  # when the job's wall-clock limit started (its "start" message)
    ran: list = field(default_factory=list)  # the simulator keys of the units it ran, the latest last
    sent: float = 0.0  # when the job was sent
    fresh: bool = False  # the job is its first of that simulator key (its time includes the build)

    def deadline(self) -> float | None:
        unit = self.job[0] if self.job else None
        if unit is None or not unit.timeout_s or self.started is None:
            return None
        return self.started + unit.timeout_s + KILL_GRACE_S


def sim_key(unit: EvalUnit) -> tuple:
    """What a worker builds once and reuses for every unit that shares it: the unit's simulator."""
    return (unit.task, unit.regime)


class UnitQueue:
    """Waiting (unit, future, running) entries by simulator key, each key's in submission order; an
    entry put back (`appendleft`: its worker died starting it) goes before all others."""

    def __init__(self) -> None:
        self._front: deque = deque()
        self._by_key: dict[tuple, deque] = {}
        self._order = itertools.count()

    def append(self, entry: tuple) -> None:
        self._by_key.setdefault(sim_key(entry[0]), deque()).append((next(self._order), entry))

    def appendleft(self, entry: tuple) -> None:
        self._front.appendleft(entry)

    def __bool__(self) -> bool:
        return bool(self._front) or bool(self._by_key)

    def __len__(self) -> int:
        return len(self._front) + sum(len(q) for q in self._by_key.values())

    def __iter__(self):
        yield from self._front
        for _, entry in sorted(e for q in self._by_key.values() for e in q):
            yield entry

    def clear(self) -> None:
        self._front.clear()
        self._by_key.clear()

    def pop(self, ran: list = (), others: dict | None = None, steal=None) -> tuple | None:
        """The next entry for a worker that ran the keys `ran` (the latest last) while other workers are on
        the keys `others` (key -> how many): one put back; else one of the latest key it ran that is still
        waiting; else the oldest of a key no other worker is on; else the oldest of the keys another worker
        is on that `steal(key, waiting, workers on it)` allows (None: every key); None if none is."""
        if self._front:
            return self._front.popleft()
        others = others or {}
        key = next((k for k in reversed(ran) if k in self._by_key), None)
        if key is None:
            heads = [k for _, k in sorted((q[0][0], k) for k, q in self._by_key.items())]
            free = [k for k in heads if k not in others]
            taken = [k for k in heads if k in others and (steal is None or steal(k, len(self._by_key[k]), others[k]))]
            key = (free or taken or [None])[0]
            if key is None:
                return None
        q = self._by_key[key]
        _, entry = q.popleft()
        if not q:
            del self._by_key[key]
        return entry


@dataclass
class EpisodePool:
    workers: int
    _queue: UnitQueue = field(default_factory=UnitQueue)
    _pool: list = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _closed: bool = False
    _deaths: int = 0  # workers in a row that died (a finished unit resets it)
    # seconds from sending to result of the units run, by simulator key: (first units of a worker, others)
    _times: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ConfigError(f"--workers must be at least 1, got {self.workers}")
        self._ctx = mp.get_context("spawn")  # spawn: EGL/Vulkan contexts do not survive fork
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._pool = [self._spawn() for _ in range(self.workers)]
        self._thread = threading.Thread(target=self._watch, name="episode-pool", daemon=True)
        self._thread.start()

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        p = self._ctx.Process(target=_worker_main, args=(child,), daemon=True)
        p.start()
        child.close()
        return _Worker(p, parent)

    def submit(self, unit: EvalUnit) -> Future:
        fut: Future = Future()
        with self._lock:
            if self._closed:
                raise RuntimeError("the episode pool is shut down")
            self._queue.append((unit, fut, False))  # False: its future is not yet running
        self._wake_w.send(None)
        return fut

    def __enter__(self) -> "EpisodePool":
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    def shutdown(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for _, fut, running in self._queue:
                if running:
                    fut.set_result(None)  # never asked for again: the pool's user is gone
                else:
                    fut.cancel()
            self._queue.clear()
        self._wake_w.send(None)
        self._thread.join()
        for w in self._pool:
            try:
                w.conn.send(None)
            except OSError:
                pass
        for w in self._pool:
            w.process.join(timeout=5)
            if w.process.is_alive():
                w.process.kill()
                w.process.join()

    # The watcher thread: hands queued units to idle workers and settles each unit's future.
    def _watch(self) -> None:
        while True:
            with self._lock:
                if self._closed:
                    break
                for w in self._pool:
                    while w.job is None and self._queue:
                        others: dict = {}
                        for v in self._pool:
                            if v is not w and v.ran:
                                others[v.ran[-1]] = others.get(v.ran[-1], 0) + 1
                        entry = self._queue.pop(w.ran, others, self._worth_taking)
                        if entry is None:  # only other workers' units, quicker left to them: idle for now
                            break
                        unit, fut, running = entry
                        if not running and not fut.set_running_or_notify_cancel():
                            continue
                        w.job, w.begun, w.started = (unit, fut), False, None
                        key = sim_key(unit)
                        w.fresh, w.sent = key not in w.ran, time.monotonic()
                        if key in w.ran:
                            w.ran.remove(key)
                        w.ran.append(key)
                        w.conn.send(unit)
            busy = [w for w in self._pool if w.job is not None]
            deadlines = [d for d in (w.deadline() for w in busy) if d is not None]
            timeout = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            ready = wait([self._wake_r] + [w.conn for w in busy] + [w.process.sentinel for w in busy], timeout)
            if self._wake_r in ready:
                while self._wake_r.poll():
                    self._wake_r.recv()
            for i, w in enumerate(list(self._pool)):
                if w.job is None:
                    continue
                if w.conn in ready and self._receive(w):
                    continue
                if w.process.sentinel in ready or not w.process.is_alive():
                    self._died(i, w)
                elif (d := w.deadline()) is not None and time.monotonic() >= d:
                    w.process.kill()
                    w.process.join()
                    self._settle(i, w, EpisodeFault("sim_hang", f"the episode ran past its wall-clock limit of "
                                                    f"{w.job[0].timeout_s:g} s and its worker did not answer it; "
                                                    "the worker was killed"))

    def _receive(self, w: _Worker) -> bool:
        """Read what the worker sent; True if its unit is settled."""
        try:
            while w.conn.poll():
                kind, payload = w.conn.recv()
                if kind == "begin":
                    w.begun = True
                elif kind == "start":
                    w.started = time.monotonic()
                else:
                    unit, fut = w.job
                    firsts, others = self._times.setdefault(sim_key(unit), (deque(maxlen=20), deque(maxlen=50)))
                    (firsts if w.fresh else others).append(time.monotonic() - w.sent)
                    w.job, w.begun, w.started = None, False, None
                    self._deaths = 0
                    fut.set_result(payload)
                    return True
        except (EOFError, OSError):
            return False  # it died: its sentinel says so
        return False

    def _worth_taking(self, key: tuple, waiting: int, owners: int) -> bool:
        """Whether an idle worker that has not built `key`'s simulator should take one of its `waiting`
        units from the `owners` workers on it: if its build and the unit (b + d) end before the owners would
        reach it, on average (waiting / owners - 1/2) units away. d: the median unit time of the key seen so
        far, b: how much longer a worker's first unit of it took; no unit seen yet: take it."""
        firsts, others = self._times.get(key, ((), ()))
        if not others:
            return True
        d = _median(others)
        b = max(0.0, _median(firsts) - d) if firsts else 0.0
        return b < (waiting / owners - 0.5) * d

    def _died(self, i: int, w: _Worker) -> None:
        """A worker ended while it held a unit. Once it had begun the unit the death is the unit's: its
        episode fails with `worker_died`. Before that (its start-up) the unit goes back to the queue. Past
        DEATHS_IN_A_ROW deaths with nothing finished between them the unit comes back as an error instead."""
        from harness.executors import Outcome

        # its pipe can close a moment before the kernel reaps it: wait for the exit code that says why
        w.process.join(timeout=2.0)
        code, pid = w.process.exitcode, w.process.pid
        self._deaths += 1
        if self._deaths > DEATHS_IN_A_ROW:
            unit, fut = w.job
            self._replace(i, w)
            fut.set_result(Outcome(unit, "error", error=f"{self._deaths} worker processes in a row ended (the "
                                   f"last, pid {pid}, with {_exit_text(code)}): not one unit's fault"))
        elif w.begun:
            self._settle(i, w, EpisodeFault("worker_died", f"the worker process (pid {pid}) ended with "
                                            f"{_exit_text(code)} while running the unit"))
        else:
            unit, fut = w.job
            self._replace(i, w)
            with self._lock:
                self._queue.appendleft((unit, fut, True))

    def _replace(self, i: int, w: _Worker) -> None:
        w.conn.close()
        self._pool[i] = self._spawn()

    def _settle(self, i: int, w: _Worker, fault: EpisodeFault) -> None:
        """The unit's episode failed with `fault`; a fresh worker takes the place of this one."""
        from harness.episode import fault_record
        from harness.executors import Outcome

        unit, fut = w.job
        elapsed = time.monotonic() - w.started if w.started is not None else 0.0
        self._replace(i, w)
        fut.set_result(Outcome(unit, "ok", record=fault_record(unit, fault, wall_s=elapsed)))


def _median(xs) -> float:
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2


def _exit_text(code: int | None) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        import signal

        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"

