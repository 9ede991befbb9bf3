"""Local pools: threads that each drive a child process of their own, and children started ahead
(layer: execution).

The threads only wait on pipes, so the GIL is not the bottleneck; the children compete for cores and
caches (one worker is the right choice for timing). Every item a thread produces is handed to a sink
on the calling thread, so the results file keeps a single writer.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Generic, Protocol, TypeVar

from ..errors import InputError

__all__ = ["run_threads", "run_pool", "check_workers", "usable_cores", "Prestarted", "MAX_WORKERS"]

#: Most local worker processes a replay or a closed-loop grid may ask for (each child holds the
#: solvers, a few hundred MB; more than the cores only contend).
MAX_WORKERS = 64

_DONE = object()

T = TypeVar("T")
W = TypeVar("W")


def check_workers(n_workers: object, option: str = "--workers") -> int:
    """``n_workers`` if it is an integer from 1 to :data:`MAX_WORKERS`, else :class:`InputError`."""
    if not (isinstance(n_workers, int) and not isinstance(n_workers, bool) and 1 <= n_workers <= MAX_WORKERS):
        raise InputError(f"{option} must be >= 1 and <= {MAX_WORKERS}, got {n_workers!r}")
    return n_workers


def usable_cores() -> int:
    """Cores this process may run on (its affinity where the platform tells it)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_threads(n_threads: int, drive: Callable[[Callable[[Any], None], threading.Event], None],
                sink: Callable[[Any], None], name: str = "worker") -> None:
    """Run ``drive(put, stop)`` on ``n_threads`` threads; every item a thread puts is handed to
    ``sink`` on the calling thread as it comes. An exception in a thread is re-raised here; then
    ``stop`` is set and the threads are given 30 s to finish (each closes its own worker process)."""
    results: queue.Queue[Any] = queue.Queue(maxsize=256)
    stop = threading.Event()

    def run() -> None:
        try:
            drive(results.put, stop)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread, which re-raises it
            results.put(exc)
        finally:
            results.put(_DONE)

    threads = [threading.Thread(target=run, name=f"{name}-{i}", daemon=True) for i in range(max(1, n_threads))]
    for t in threads:
        t.start()
    running = len(threads)
    try:
        while running:
            item = results.get()
            if item is _DONE:
                running -= 1
            elif isinstance(item, BaseException):
                raise item
            else:
                sink(item)
    finally:
        stop.set()
        # Drain so no driver blocks on a full queue, then wait for them to close their workers.
        deadline = time.monotonic() + 30.0
        while any(t.is_alive() for t in threads) and time.monotonic() < deadline:
            try:
                results.get(timeout=0.1)
            except queue.Empty:
                pass
        for t in threads:
            t.join(timeout=1.0)


def run_pool(items: Sequence[T], n_threads: int, open_worker: Callable[[], contextlib.AbstractContextManager[W]],
             work: Callable[[W, T], Iterable[Any]], sink: Callable[[Any], None], name: str = "worker") -> None:
    """Process ``items`` on ``n_threads`` threads (:func:`run_threads`), each with its own worker
    from ``open_worker()`` (entered on the thread, closed when the thread has no item left): each
    takes the next item and hands every output of ``work(worker, item)`` to ``sink`` on the calling
    thread, and stops between two outputs once another thread failed."""
    todo: queue.Queue[T] = queue.Queue()
    for item in items:
        todo.put(item)

    def drive(put: Callable[[Any], None], stop: threading.Event) -> None:
        with open_worker() as worker:
            while not stop.is_set():
                try:
                    item = todo.get_nowait()
                except queue.Empty:
                    break
                for out in work(worker, item):
                    put(out)
                    if stop.is_set():
                        break

    run_threads(n_threads, drive, sink, name)


class _Spawnable(Protocol):
    def spawn(self) -> None: ...

    def close(self) -> None: ...


S = TypeVar("S", bound=_Spawnable)


class Prestarted(Generic[S]):
    """Children started ahead of use: ``prestart(n)`` has ``n`` of ``factory()``'s workers starting
    now, without waiting for them (a child's imports then run on the other core while this process
    imports and loads its data); ``take()`` hands them out, oldest first, or a new worker once none
    waits; ``close()`` (also at exit) stops those nobody took.

    Prestart from the thread that will outlive the workers' use (on Linux a child is killed when the
    thread that started it exits): the main thread."""

    def __init__(self, factory: Callable[[], S]) -> None:
        self._factory = factory
        self._waiting: list[S] = []
        atexit.register(self.close)  # whatever stops this process before they are taken

    def prestart(self, n: int) -> None:
        """Have ``n`` children starting (counting those already waiting)."""
        while len(self._waiting) < n:
            worker = self._factory()
            worker.spawn()
            self._waiting.append(worker)

    def take(self) -> S:
        """A worker started ahead, else a new one (its child starts at its first request)."""
        return self._waiting.pop(0) if self._waiting else self._factory()

    def close(self) -> None:
        """Stop every started-ahead child nobody took."""
        while self._waiting:
            self._waiting.pop().close()
