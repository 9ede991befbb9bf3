"""Running chunks on an existing Dask distributed cluster (``--scheduler ADDRESS``).

Each chunk becomes one Dask task (:mod:`qpbench_husky.execution.dask_cluster`). On the Dask worker
the task starts its own :class:`~qpbench_husky.bench.worker.SolverWorker` child process, so a
segfaulting or hanging solver is contained exactly as in a local run and never takes the Dask worker
down. Rows come back as the task's result and are written by the submitting process, which keeps the
results file single-writer. The cluster's workers need this package and the solvers installed.

Layer: bench.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

from ..execution import check_scheduler, connected, dask_workers, run_tasks
from .cells import run_chunk
from .execute import RowSink
from .plan import CampaignConfig, Chunk
from .worker import SolverWorker

__all__ = ["run_dask", "run_chunk_collect"]

log = logging.getLogger(__name__)


def run_chunk_collect(chunk: Chunk, config: CampaignConfig, execution: Mapping[str, Any]) -> list[list[dict[str, Any]]]:
    """Run one chunk in a fresh worker process and return its rows, grouped per instance."""
    with SolverWorker(timeout_s=config.timeout_s) as worker:
        return list(run_chunk(chunk, config, worker, execution))


def run_dask(chunks: Sequence[Chunk], config: CampaignConfig, address: str, sink: RowSink,
             execution: Mapping[str, Any], connect_timeout_s: float = 5.0) -> dict[str, Any]:
    """Submit every chunk to the scheduler at ``address``; hand rows to ``sink`` as tasks finish.
    Returns a description of the cluster (for the session record)."""
    check_scheduler(address, connect_timeout_s)
    with connected(address, connect_timeout_s) as client:
        if config.timing:
            log.warning("timing on a Dask cluster: runtimes depend on what else its workers run "
                        "(use --no-timing for accuracy-only replays)")
        cluster = {"scheduler": address, "n_dask_workers": dask_workers(client)}

        def sink_rows(chunk_rows: list[list[dict[str, Any]]]) -> None:
            for rows in chunk_rows:
                sink(rows)

        run_tasks(client, run_chunk_collect, chunks, sink_rows, config, dict(execution))
        return cluster
