"""Running chunks locally: one worker process per slot, rows collected on the calling thread.

With ``n_workers == 1`` (the default, and the right choice for timing) one thread drives one worker
process. With more, each thread drives its own worker process; the threads only wait on pipes, so
the GIL is not the bottleneck, but the solver processes compete for cores and caches: use it for
accuracy-only replays (``timing=False``); results record how they were run either way. The pool is
:func:`qpbench_husky.execution.run_pool`.

Layer: bench.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from ..execution import run_pool
from .cells import AccuracyLane, run_chunk
from .plan import CampaignConfig, Chunk
from .worker import SolverWorker, accuracy_lane_wanted, take_worker

__all__ = ["run_local", "RowSink"]

#: Called with the rows of one instance, on the thread that called the runner.
RowSink = Callable[[list[dict[str, Any]]], None]


def run_local(chunks: Sequence[Chunk], config: CampaignConfig, n_workers: int, sink: RowSink,
              execution: Mapping[str, Any]) -> None:
    """Run ``chunks`` on ``n_workers`` local worker processes, handing rows to ``sink`` as they come."""
    # One timing worker: reference solves and KKT checks go to an accuracy lane on the second core.
    # Several workers (accuracy-only replays) keep everything in their own thread, as before.
    lane_wanted = accuracy_lane_wanted(n_workers)

    @contextlib.contextmanager
    def open_worker() -> Iterator[tuple[SolverWorker, AccuracyLane | None]]:
        with contextlib.ExitStack() as stack:
            lane = stack.enter_context(AccuracyLane(config.timeout_s)) if lane_wanted else None
            yield stack.enter_context(take_worker(config.timeout_s)), lane

    def work(slot: tuple[SolverWorker, AccuracyLane | None], chunk: Chunk) -> Iterator[list[dict[str, Any]]]:
        worker, lane = slot
        return run_chunk(chunk, config, worker, execution, lane)

    run_pool(chunks, min(n_workers, len(chunks)), open_worker, work, sink, "replay-worker")
