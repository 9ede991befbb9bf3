"""Execution: where benchmark work runs, isolated from the process that records it (layer: execution).

Both benchmarks use it, the replay (``bench/``: one solver call per request) and the closed loop
(``closedloop/``: one simulated run per request). It knows neither: it runs child processes and
moves pickled messages.

- :mod:`.process`: :class:`ChildProcess`, a restartable ``python -m MODULE`` child with BLAS pinned
  to one thread; a death or a missed deadline becomes a :class:`WorkerFailure` (``crashed`` with the
  signal, ``timeout``), and the next request starts a fresh child;
- :mod:`.child`: the child's side, :func:`open_channel` (dies with its parent, leaves Ctrl-C to it,
  keeps the protocol pipes clean of C-level prints) and its request loop;
- :mod:`.framing`: length-prefixed pickles, read with a deadline by the parent;
- :mod:`.pool`: local threads each driving a child of their own (:func:`run_pool`), children
  started ahead (:class:`Prestarted`), :func:`check_workers`;
- :mod:`.dask_cluster`: tasks on an existing Dask cluster (:func:`connected`, :func:`run_tasks`,
  :class:`KeptWorkers`), each contained in a child process on its Dask worker.

Importing it loads the standard library only (children are started before the parent imports
numpy or the solvers); ``distributed`` is imported when a cluster is used.
"""

from __future__ import annotations

from .child import ChildChannel, die_with_parent, open_channel
from .dask_cluster import KeptWorkers, check_scheduler, connected, dask_workers, run_tasks
from .framing import DeadlineExpired, recv_blocking, recv_deadline, send_message
from .pool import MAX_WORKERS, Prestarted, check_workers, run_pool, run_threads, usable_cores
from .process import STARTUP_TIMEOUT_S, ChildProcess, WorkerFailure, child_environment

__all__ = ["ChildProcess", "WorkerFailure", "child_environment", "STARTUP_TIMEOUT_S",
           "ChildChannel", "open_channel", "die_with_parent",
           "send_message", "recv_blocking", "recv_deadline", "DeadlineExpired",
           "run_threads", "run_pool", "check_workers", "usable_cores", "Prestarted", "MAX_WORKERS",
           "check_scheduler", "connected", "dask_workers", "run_tasks", "KeptWorkers"]
