"""Running chunks locally: one worker process per slot, rows collected on the calling thread.

With ``n_workers == 1`` (the default, and the right choice for timing) one thread drives one worker
process. With more, each thread drives its own worker process; the threads only wait on pipes, so
the GIL is not the bottleneck, but the solver processes compete for cores and caches: use it for
accuracy-only replays (``timing=False``); results record how they were run either way.

Layer: bench.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .campaign import AccuracyLane, CampaignConfig, Chunk, run_chunk
from .worker import accuracy_lane_wanted, take_worker

__all__ = ["run_local", "run_threads", "RowSink"]

log = logging.getLogger(__name__)

#: Called with the rows of one instance, on the thread that called the runner.
RowSink = Callable[[list[dict[str, Any]]], None]

_DONE = object()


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


def run_local(chunks: Sequence[Chunk], config: CampaignConfig, n_workers: int, sink: RowSink,
              execution: Mapping[str, Any]) -> None:
    """Run ``chunks`` on ``n_workers`` local worker processes, handing rows to ``sink`` as they come."""
    todo: queue.Queue[Chunk] = queue.Queue()
    for chunk in chunks:
        todo.put(chunk)

    # One timing worker: reference solves and KKT checks go to an accuracy lane on the second core.
    # Several workers (accuracy-only replays) keep everything in their own thread, as before.
    lane_wanted = accuracy_lane_wanted(n_workers)

    def drive(put: Callable[[Any], None], stop: threading.Event) -> None:
        with contextlib.ExitStack() as stack:
            lane = stack.enter_context(AccuracyLane(config.timeout_s)) if lane_wanted else None
            worker = stack.enter_context(take_worker(config.timeout_s))
            while not stop.is_set():
                try:
                    chunk = todo.get_nowait()
                except queue.Empty:
                    break
                for rows in run_chunk(chunk, config, worker, execution, lane):
                    put(rows)
                    if stop.is_set():
                        break

    run_threads(min(n_workers, len(chunks)), drive, sink, "replay-worker")
