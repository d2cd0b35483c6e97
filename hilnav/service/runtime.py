"""What runs the service: :class:`AsyncRuntime` (asyncio and threads, for ``hilnav``) and
:class:`VirtualRuntime` (one thread on a virtual clock, deterministic, for tests and ``hilnav soak``).

Both implement :class:`~hilnav.service.sources.Scheduler`: workers, file-descriptor readers and
periodic callbacks. Every callback they run is behind a :class:`Barrier` — an exception is counted
by name and logged (the first, the 10th, the 100th...), never fatal: nothing escapes a thread, a reader
or a timer. No interpreter tricks: ``sys.setswitchinterval(0.001)`` and ``gc.freeze()`` at start were
measured on the board's code path (the real :class:`AsyncRuntime` with the I2C worker thread:
``hilnav bench --what service --service-seconds 30``, each variant run 2-3 times alternately on the
2-core build guest): CPU 4.14 % of a core and p99 latency 7.1 ms without either, 4.39 % and 6.5 ms
(5.9-7.4) with both, 4.22 % / 7.0 ms with the switch interval alone, 4.37 % / 7.2 ms with the freeze
alone; no difference beyond the run-to-run spread, so CPython's defaults stand.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import logging
import math
import select
import signal
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from hilnav.service.protocols import Clock, SteppedClock
from hilnav.service.sources import worth_logging

T = TypeVar("T")

log = logging.getLogger("hilnav")

#: a worker of a clock faster than real time sleeps at least this long (real seconds), so that the
#: per-pass overhead does not grow with the speed (the FIFO simply holds more samples)
MIN_WORKER_SLEEP_S = 0.002


def name_os_thread(name: str) -> None:
    """Give the calling thread its name in the kernel too (``top -H``, ``ps -L``, /proc/PID/task/*/comm):
    Python's thread names stay inside the interpreter. prctl(PR_SET_NAME), 15 bytes; Linux only."""
    import ctypes

    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(15, name.encode()[:15], 0, 0, 0)


class Barrier:
    """Counts and logs the exceptions of named callbacks; :meth:`wrap` returns the guarded callable."""

    def __init__(self) -> None:
        self.faults: collections.Counter[str] = collections.Counter()

    def wrap(self, name: str, fn: Callable[..., Any], default: Any = None) -> Callable[..., Any]:
        def guarded(*args: Any) -> Any:
            try:
                return fn(*args)
            except Exception as exc:
                self.fault(name, exc)
                return default

        return guarded

    def fault(self, name: str, exc: BaseException) -> None:
        """Count ``exc`` of ``name``, and log it now and then."""
        self.faults[name] += 1
        n = self.faults[name]
        if worth_logging(n):
            log.error("%s failed (%d times so far); the service goes on", name, n, exc_info=exc)

    def job(self, name: str, job: Callable[[], T], done: Callable[[T], None]) -> None:
        """``job`` then ``done(result)``, here and now, behind the barrier (the virtual runtime's run_job)."""
        try:
            result = job()
        except Exception as exc:
            self.fault(name, exc)
            return
        self.wrap(name, done)(result)


class _Worker:
    def __init__(self, name: str, step: Callable[[], float], on_exit: Callable[[], None] | None,
                 wake: threading.Event | None) -> None:
        self.name = name
        self.step = step
        self.on_exit = on_exit
        self.wake = wake if wake is not None else threading.Event()
        self.thread: threading.Thread | None = None


class AsyncRuntime:
    """Workers are threads, readers ``loop.add_reader``, periodic callbacks asyncio tasks."""

    def __init__(self, clock: Clock, speed: float = 1.0) -> None:
        self.clock = clock
        self.speed = speed  # the clock's service seconds per real second (a scaled simulation's > 1)
        self.barrier = Barrier()
        self.loop: asyncio.AbstractEventLoop | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._stop = threading.Event()
        self._stopped = asyncio.Event()
        self._workers: list[_Worker] = []
        self._timers: list[tuple[str, float, Callable[[], None]]] = []
        self._scheduled: list[tuple[str, Callable[[], float], asyncio.Event]] = []
        self._readers: dict[int, Callable[[], None]] = {}
        self._tasks: list[asyncio.Task[Any]] = []

    # --- Scheduler ----------------------------------------------------------------------------------
    def start_worker(self, name: str, step: Callable[[], float], on_exit: Callable[[], None] | None = None,
                     wake: threading.Event | None = None) -> None:
        self._workers.append(_Worker(name, step, on_exit, wake))

    def watch(self, fd: int, callback: Callable[[], None]) -> None:
        assert self.loop is not None
        self.loop.add_reader(fd, self.barrier.wrap(f"reader {getattr(callback, '__qualname__', callback)}", callback))
        self._readers[fd] = callback

    def unwatch(self, fd: int, callback: Callable[[], None]) -> None:
        # ==, not is: a bound method is a new object at every attribute access (equal, never identical)
        if self.loop is not None and self._readers.get(fd) == callback:
            del self._readers[fd]
            with contextlib.suppress(Exception):
                self.loop.remove_reader(fd)

    def every(self, name: str, period_s: float, fn: Callable[[], None]) -> None:
        self._timers.append((name, period_s, self.barrier.wrap(name, fn)))

    def schedule(self, name: str, fn: Callable[[], float]) -> Callable[[], None]:
        """``fn`` on the loop, again after the service seconds it returns (at least 1 ms), or sooner when
        the returned ``wake()`` is called (from the loop)."""
        ev = asyncio.Event()
        self._scheduled.append((name, self.barrier.wrap(name, fn, 1.0), ev))
        return ev.set

    def call_soon_threadsafe(self, fn: Callable[[], None]) -> None:
        assert self.loop is not None
        with contextlib.suppress(RuntimeError):  # a loop that is closing takes nothing more
            self.loop.call_soon_threadsafe(self.barrier.wrap(getattr(fn, "__qualname__", "callback"), fn))

    def call_soon(self, fn: Callable[[], None]) -> None:
        assert self.loop is not None
        self.loop.call_soon(self.barrier.wrap(getattr(fn, "__qualname__", "callback"), fn))

    def run_job(self, name: str, job: Callable[[], T], done: Callable[[T], None]) -> None:
        """``job`` on the runtime's executor thread (one: jobs run in order), ``done`` on the loop after it."""
        assert self.loop is not None
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="hilnav-job", initializer=name_os_thread, initargs=("hilnav-job",))
        fut = self.loop.run_in_executor(self._executor, job)

        def finished(f: asyncio.Future[T]) -> None:  # on the loop
            if f.cancelled():
                return
            if (exc := f.exception()) is not None:
                self.barrier.fault(name, exc)
                return
            self.barrier.wrap(name, done)(f.result())

        fut.add_done_callback(finished)

    def fault_counts(self) -> dict[str, int]:
        return dict(self.barrier.faults)

    def stop(self) -> None:
        self._stopped.set()

    # --- running --------------------------------------------------------------------------------
    def bind(self, on_reload: Callable[[], None] | None = None) -> None:
        """Called inside the running loop, before the sources attach. SIGTERM and SIGINT stop; SIGHUP calls
        ``on_reload`` on the loop (behind the barrier), or is ignored without one: never the default action,
        which kills the process without a clean stop or a state save."""
        self.loop = asyncio.get_running_loop()
        self._stopped = asyncio.Event()
        hup = self.barrier.wrap("reload", on_reload) if on_reload is not None else lambda: log.info("SIGHUP ignored")
        for sig, handler, args in ((signal.SIGTERM, self._on_signal, (signal.SIGTERM,)),
                                   (signal.SIGINT, self._on_signal, (signal.SIGINT,)), (signal.SIGHUP, hup, ())):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                self.loop.add_signal_handler(sig, handler, *args)

    def _on_signal(self, sig: int) -> None:
        log.info("%s: stopping", signal.Signals(sig).name)
        self.stop()

    async def run(self, duration_s: float | None) -> None:
        """Start the workers and timers, wait for :meth:`stop` (or ``duration_s`` of service time), then
        stop everything."""
        try:
            for w in self._workers:
                w.thread = threading.Thread(target=self._work, args=(w,), name=w.name, daemon=True)
                w.thread.start()
            self._tasks = [asyncio.create_task(self._timer(*t)) for t in self._timers]
            self._tasks += [asyncio.create_task(self._sched(*s)) for s in self._scheduled]
            if duration_s is not None:
                self._tasks.append(asyncio.create_task(self._duration(duration_s)))
            await self._stopped.wait()
        finally:
            await self.shutdown()

    async def shutdown(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        self._stop.set()
        for w in self._workers:
            w.wake.set()
        for w in self._workers:
            if w.thread is not None:
                w.thread.join(timeout=2.0)
                if w.thread.is_alive():
                    log.error("worker %s did not stop within 2 s", w.name)
        for fd, cb in list(self._readers.items()):
            self.unwatch(fd, cb)
        if self._executor is not None:  # a job still running is waited for (its result dropped): no thread outlives
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def _work(self, w: _Worker) -> None:
        name_os_thread(w.name)
        step = self.barrier.wrap(f"worker {w.name}", w.step, 0.01)
        speed = self.speed
        try:
            while not self._stop.is_set():
                wait_s = step()
                w.wake.wait(max(wait_s / speed, MIN_WORKER_SLEEP_S) if speed > 1.0 else wait_s)
                w.wake.clear()
        finally:
            if w.on_exit is not None:
                self.barrier.wrap(f"worker {w.name} exit", w.on_exit)()

    async def _timer(self, name: str, period_s: float, fn: Callable[[], None]) -> None:
        while True:
            fn()
            await asyncio.sleep(period_s / self.speed)

    async def _sched(self, name: str, fn: Callable[[], float], ev: asyncio.Event) -> None:
        loop = asyncio.get_running_loop()
        while True:
            delay_s = max(fn(), 0.001) / self.speed
            ev.clear()
            timer = loop.call_later(delay_s, ev.set)
            try:
                await ev.wait()
            finally:
                timer.cancel()

    async def _duration(self, duration_s: float) -> None:
        t_end = self.clock.now() + duration_s
        while (left_s := t_end - self.clock.now()) > 0.0:
            # a scaled clock may pause through host stalls: sleep for what is left, then look again
            await asyncio.sleep(max(0.001, left_s / self.speed))
        log.info("--duration %g s reached", duration_s)
        self.stop()


class VirtualRuntime:
    """Everything in one thread on a :class:`sim.clock.VirtualClock`: :meth:`advance` moves the clock
    one ``period_s`` at a time and runs, in order, each worker's step once, what workers handed to the
    loop, the readers whose descriptor is readable, the periodic callbacks that are due and the
    scheduled ones that are due (or woken), as :class:`AsyncRuntime` would."""

    def __init__(self, clock: SteppedClock, period_s: float) -> None:
        self.clock = clock
        self.period_s = period_s
        self.barrier = Barrier()
        self._workers: list[_Worker] = []
        self._readers: dict[int, Callable[[], None]] = {}
        self._guarded: dict[int, Callable[[], None]] = {}
        self._timers: list[list[Any]] = []  # [name, period, fn, due]
        self._scheduled: list[list[Any]] = []  # [fn, due]
        self._soon: collections.deque[Callable[[], None]] = collections.deque()

    def start_worker(self, name: str, step: Callable[[], float], on_exit: Callable[[], None] | None = None,
                     wake: threading.Event | None = None) -> None:
        w = _Worker(name, self.barrier.wrap(f"worker {name}", step, 0.01), on_exit, wake)
        self._workers.append(w)

    def watch(self, fd: int, callback: Callable[[], None]) -> None:
        self._readers[fd] = callback
        self._guarded[fd] = self.barrier.wrap(f"reader {getattr(callback, '__qualname__', callback)}", callback)

    def unwatch(self, fd: int, callback: Callable[[], None]) -> None:
        if self._readers.get(fd) == callback:
            del self._readers[fd]
            del self._guarded[fd]

    def every(self, name: str, period_s: float, fn: Callable[[], None]) -> None:
        self._timers.append([name, period_s, self.barrier.wrap(name, fn), self.clock.now()])

    def schedule(self, name: str, fn: Callable[[], float]) -> Callable[[], None]:
        entry = [self.barrier.wrap(name, fn, 1.0), -math.inf]

        def wake() -> None:
            entry[1] = -math.inf

        self._scheduled.append(entry)
        return wake

    def call_soon_threadsafe(self, fn: Callable[[], None]) -> None:
        self._soon.append(fn)

    def call_soon(self, fn: Callable[[], None]) -> None:
        self._soon.append(fn)

    def run_job(self, name: str, job: Callable[[], T], done: Callable[[T], None]) -> None:
        """Inline: the job and ``done`` now, on this one thread, so that a virtual run stays deterministic."""
        self.barrier.job(name, job, done)

    def fault_counts(self) -> dict[str, int]:
        return dict(self.barrier.faults)

    def advance(self, duration_s: float) -> None:
        t_end = self.clock.now() + duration_s
        while self.clock.now() < t_end - 1e-9:
            self.clock.advance(self.period_s)
            self.step()

    def step(self) -> None:
        for w in self._workers:
            w.step()
        self.run_soon()
        if self._readers:
            try:
                ready = select.select(list(self._readers), [], [], 0.0)[0]
            except (OSError, ValueError):  # a descriptor closed under us: let each reader find out
                ready = list(self._readers)
            for fd in ready:
                cb = self._guarded.get(fd)
                if cb is not None:
                    cb()
        now = self.clock.now()
        for t in self._timers:
            if now >= t[3]:
                t[2]()
                t[3] = now + t[1]
        for entry in self._scheduled:
            if now >= entry[1]:
                entry[1] = now + max(entry[0](), 0.001)

    def run_soon(self) -> None:
        while self._soon:
            self.barrier.wrap("callback", self._soon.popleft())()

    def shutdown(self) -> None:
        for w in self._workers:
            if w.on_exit is not None:
                self.barrier.wrap(f"worker {w.name} exit", w.on_exit)()
        self._workers = []
        self.run_soon()
        self._readers.clear()
        self._guarded.clear()


__all__ = ["AsyncRuntime", "Barrier", "VirtualRuntime", "name_os_thread"]
