"""Where closed-loop configurations run: a local pool of child processes, a Dask cluster, or inline.

Layer: closedloop. Every backend runs a configuration in a child process
(:class:`RunWorker`, a :class:`~qpbench_husky.execution.ChildProcess` running :mod:`.child`) under a
wall-time limit, so a crash or a hang becomes a row with
``status`` "crashed" or "timeout" and the rest goes on; the ``inline`` backend (tests, debugging)
runs in this process and contains Python exceptions only.

* ``process`` (default): ``n_workers`` threads, each driving its own child process; rows are handed
  to the sink on the calling thread as they finish.
* ``dask``: one task per configuration on an existing ``distributed`` cluster (``scheduler``
  address); each Dask worker process keeps one child of its own between tasks.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from ..execution import ChildProcess, KeptWorkers, WorkerFailure, connected, dask_workers, run_pool, run_tasks
from .experiment import RunConfig, key_columns, run_config

__all__ = ["RunWorker", "RowSink", "run_local", "run_dask", "run_inline", "failure_row"]

log = logging.getLogger(__name__)

#: Called with each finished row, on the thread that called the runner.
RowSink = Callable[[dict[str, Any]], None]


def failure_row(config: RunConfig, status: str, error: str, wall_s: float) -> dict[str, Any]:
    """The row of a configuration that did not finish (``status`` "crashed" or "timeout")."""
    return {**key_columns(config), "status": status, "error": error, "wall_s": wall_s}


class RunWorker(ChildProcess):
    """A restartable child process running :class:`RunConfig` requests (see :mod:`.child`)."""

    child_module = "qpbench_husky.closedloop.child"
    what = "closed-loop worker"

    def run(self, config: RunConfig, timeout_s: float) -> dict[str, Any]:
        """Run ``config``; its row, or a crashed/timeout row (the child is then restarted)."""
        started = time.monotonic()
        reply = self.exchange(config, timeout_s)
        if isinstance(reply, WorkerFailure):
            if reply.outcome == "timeout":
                return failure_row(config, "timeout", f"no result within {timeout_s:g} s; run killed",
                                   reply.elapsed_s)
            return failure_row(config, "crashed", reply.error, reply.elapsed_s)
        assert isinstance(reply, tuple) and len(reply) == 2, f"unexpected reply {type(reply).__name__}"
        kind, payload = reply
        if kind == "error":
            return failure_row(config, "crashed", str(payload), time.monotonic() - started)
        row: dict[str, Any] = dict(payload)
        row["worker_pid"] = self.pid
        return row


def run_inline(configs: Sequence[RunConfig], sink: RowSink) -> None:
    """Run in this process, one after another (no crash containment beyond Python exceptions)."""
    for config in configs:
        t0 = time.perf_counter()
        try:
            row = run_config(config)
        except Exception as exc:  # noqa: BLE001 - the run's error becomes its row, the rest goes on
            row = failure_row(config, "crashed", f"{type(exc).__name__}: {exc}"[:300], time.perf_counter() - t0)
        row.update(backend="inline", n_workers=1, worker_pid=os.getpid())
        sink(row)


def run_local(configs: Sequence[RunConfig], n_workers: int, timeout_s: float, sink: RowSink) -> None:
    """Run on ``n_workers`` local child processes, handing rows to ``sink`` as they come."""
    n_threads = max(1, min(n_workers, len(configs)))

    def work(worker: RunWorker, config: RunConfig) -> Iterator[dict[str, Any]]:
        row = worker.run(config, timeout_s)
        row.update(backend="process", n_workers=n_threads)
        yield row

    run_pool(configs, n_threads, RunWorker, work, sink, "closed-loop")


#: One child per Dask worker thread, kept across tasks (a run's child start-up is paid once).
_DASK_WORKERS: KeptWorkers[RunWorker] = KeptWorkers(RunWorker)


def _dask_task(config: RunConfig, timeout_s: float, n_workers: int) -> dict[str, Any]:
    """Runs on a Dask worker: this worker process's child runs the configuration."""
    row: dict[str, Any] = _DASK_WORKERS.run(lambda worker: worker.run(config, timeout_s))
    row.update(backend="dask", n_workers=n_workers)
    return row


def run_dask(configs: Sequence[RunConfig], scheduler: str, timeout_s: float, sink: RowSink) -> int:
    """Run on the Dask cluster at ``scheduler``; returns the number of Dask workers seen."""
    with connected(scheduler, 10.0) as client:
        n_workers = max(1, dask_workers(client))
        run_tasks(client, _dask_task, configs, sink, timeout_s, n_workers)
        return n_workers
