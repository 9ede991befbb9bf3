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
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .campaign import AccuracyLane, CampaignConfig, Chunk, run_chunk
from .worker import SolverWorker

__all__ = ["run_local", "RowSink"]

log = logging.getLogger(__name__)

#: Called with the rows of one instance, on the thread that called the runner.
RowSink = Callable[[list[dict[str, Any]]], None]

_DONE = object()


def run_local(chunks: Sequence[Chunk], config: CampaignConfig, n_workers: int, sink: RowSink,
              execution: Mapping[str, Any]) -> None:
    """Run ``chunks`` on ``n_workers`` local worker processes, handing rows to ``sink`` as they come."""
    todo: queue.Queue[Chunk] = queue.Queue()
    for chunk in chunks:
        todo.put(chunk)
    results: queue.Queue[Any] = queue.Queue(maxsize=256)
    stop = threading.Event()

    # One timing worker: reference solves and KKT checks go to an accuracy lane on the second core.
    # Several workers (accuracy-only replays) keep everything in their own thread, as before.
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    lane_wanted = n_workers == 1 and cores >= 2

    def drive() -> None:
        try:
            with contextlib.ExitStack() as stack:
                lane = stack.enter_context(AccuracyLane(config.timeout_s)) if lane_wanted else None
                worker = stack.enter_context(SolverWorker(timeout_s=config.timeout_s))
                while not stop.is_set():
                    try:
                        chunk = todo.get_nowait()
                    except queue.Empty:
                        break
                    for rows in run_chunk(chunk, config, worker, execution, lane):
                        results.put(rows)
                        if stop.is_set():
                            break
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread, which re-raises it
            results.put(exc)
        finally:
            results.put(_DONE)

    n_threads = max(1, min(n_workers, len(chunks)))
    threads = [threading.Thread(target=drive, name=f"replay-worker-{i}", daemon=True) for i in range(n_threads)]
    for t in threads:
        t.start()
    running = n_threads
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
