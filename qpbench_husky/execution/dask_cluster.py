"""Tasks on an existing Dask ``distributed`` cluster (``--scheduler ADDRESS``) (layer: execution).

Each task runs its work in a child process of its own (:class:`~.process.ChildProcess`) on the Dask
worker, so a segfaulting or hanging solver is contained exactly as in a local run and never takes the
Dask worker down. Results come back as the tasks' results and are handed to a sink in the submitting
process, which keeps the results file single-writer. The cluster's workers need this package and the
solvers installed. ``distributed`` is imported only when a cluster is used.
"""

from __future__ import annotations

import atexit
import contextlib
import socket
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

from ..errors import InputError

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["check_scheduler", "connected", "dask_workers", "run_tasks", "KeptWorkers"]


def check_scheduler(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast with one line when the address is not SCHEME://... or nothing listens at a tcp://
    address (Dask itself would retry until its timeout, or raise); other schemes are left to Dask."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        raise InputError(f"--scheduler {address}: expected an address such as tcp://HOST:PORT")
    if scheme != "tcp":
        return
    if ":" not in rest:
        raise InputError(f"--scheduler {address}: no port (expected tcp://HOST:PORT)")
    host, _, port = rest.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except ValueError:
        raise InputError(f"--scheduler {address}: bad port {port!r}") from None
    except OSError as exc:
        raise InputError(f"--scheduler {address}: cannot connect ({exc.strerror or exc})") from None


@contextlib.contextmanager
def connected(address: str, timeout_s: float) -> Iterator[Client]:
    """A client of the scheduler at ``address``, closed on leaving the block; :class:`InputError`
    (one line) when it cannot connect within ``timeout_s`` (s)."""
    from distributed import Client

    try:
        # distributed's Client is not annotated (an untyped call in a typed context under --strict).
        client = Client(address, timeout=timeout_s)  # type: ignore[no-untyped-call, unused-ignore]
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler {address}: cannot connect ({exc})") from None
    try:
        yield client
    finally:
        client.close()  # type: ignore[no-untyped-call, unused-ignore]


def dask_workers(client: Client) -> int:
    """How many workers the client's scheduler has now."""
    return len(client.scheduler_info().get("workers", {}))


def run_tasks(client: Client, task: Callable[..., Any], items: Iterable[Any], sink: Callable[[Any], None],
              *args: Any) -> None:
    """Submit ``task(item, *args)`` for every item (never cached: each runs) and hand each result to
    ``sink`` as its task finishes, in completion order; a task's exception is raised here."""
    from distributed import as_completed

    futures = [client.submit(task, item, *args, pure=False) for item in items]
    for future in as_completed(futures):  # type: ignore[no-untyped-call, unused-ignore]  # not annotated
        sink(future.result())


class _Closable(Protocol):
    def close(self) -> None: ...


C = TypeVar("C", bound=_Closable)


class KeptWorkers(Generic[C]):
    """One worker per Dask worker thread, kept across tasks (a child's start-up is paid once), used
    by one task at a time per Dask worker process (runs must not share cores). The children are
    stopped and reaped when the process exits (a child whose thread ended is dead already: it dies
    with the thread that started it)."""

    def __init__(self, factory: Callable[[], C]) -> None:
        self._factory = factory
        self._workers: dict[int, C] = {}
        self._lock = threading.Lock()
        atexit.register(self.close)  # a Dask worker process (or an in-process cluster's host) exits

    def run(self, work: Callable[[C], Any]) -> Any:
        """``work(worker)`` with this thread's worker, under the process's lock."""
        with self._lock:
            worker = self._workers.get(threading.get_ident())
            if worker is None:
                worker = self._workers[threading.get_ident()] = self._factory()
            return work(worker)

    def workers(self) -> list[C]:
        """The workers kept now (one per Dask worker thread that ran a task)."""
        with self._lock:
            return list(self._workers.values())

    def close(self) -> None:
        """Stop every kept worker's child."""
        with self._lock:
            while self._workers:
                self._workers.popitem()[1].close()
