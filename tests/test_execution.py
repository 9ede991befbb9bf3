"""The execution layer on its own: framing, the child process, its failures, the pools, the Dask
helpers (a child module of the tests' own, ``execution_echo_child``)."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from qpbench_husky import execution
from qpbench_husky.errors import InputError, SolverError
from qpbench_husky.execution import (
    MAX_WORKERS,
    ChildProcess,
    DeadlineExpired,
    KeptWorkers,
    Prestarted,
    WorkerFailure,
    check_scheduler,
    check_workers,
    recv_blocking,
    recv_deadline,
    run_pool,
    send_message,
)

TESTS_DIR = Path(__file__).resolve().parent


@pytest.fixture(autouse=True)
def _tests_on_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """Children inherit the environment: they can import the echo child from tests/."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(TESTS_DIR), os.environ.get("PYTHONPATH")) if p))


class EchoChild(ChildProcess):
    child_module = "execution_echo_child"
    what = "echo child"


def test_the_package_exports_every_public_name_of_its_modules_with_a_docstring() -> None:
    import importlib

    exported = set(execution.__all__)
    assert len(exported) == len(execution.__all__)
    for module in ("child", "dask_cluster", "framing", "pool", "process"):
        names = set(importlib.import_module(f"qpbench_husky.execution.{module}").__all__)
        assert names <= exported, (module, names - exported)
    undocumented = [name for name in exported if callable(getattr(execution, name))
                    and not (getattr(execution, name).__doc__ or "").strip()]
    assert not undocumented


def test_framing_round_trips_and_reads_with_a_deadline() -> None:
    r, w = os.pipe()
    with os.fdopen(w, "wb") as out, os.fdopen(os.dup(r), "rb") as inp:
        message = {"x": list(range(1000)), "s": "é"}
        send_message(out, message)
        assert recv_deadline(r, time.monotonic() + 5) == message
        send_message(out, None)
        assert recv_blocking(inp) is None
        started = time.monotonic()
        with pytest.raises(DeadlineExpired):
            recv_deadline(r, time.monotonic() + 0.05)  # nothing sent
        assert time.monotonic() - started < 2
    with pytest.raises(EOFError):
        recv_deadline(r, time.monotonic() + 5)  # the writer closed
    os.close(r)


def test_a_child_answers_keeps_its_pipe_clean_and_runs_single_threaded() -> None:
    with EchoChild() as child:
        reply = child.exchange(("echo", [1, 2.5]), timeout_s=60)
        assert reply == ("echo", [1, 2.5], child.pid)
        assert child.exchange(("c-print", "banner from C\n"), timeout_s=10) == ("printed",)
        assert child.exchange(("echo", "after"), timeout_s=10)[1] == "after"  # the print went to stderr
        assert set(child.exchange(("threads",), timeout_s=10).values()) == {"1"}
        assert child.restarts == 0


def test_a_crash_is_a_failure_with_its_signal_and_the_next_request_restarts() -> None:
    with EchoChild() as child:
        first = child.exchange(("echo", 0), timeout_s=60)[2]
        crash = child.exchange(("segfault",), timeout_s=10)
        assert isinstance(crash, WorkerFailure) and crash.outcome == "crashed"
        assert crash.error == "worker died of SIGSEGV: about to fail"
        again = child.exchange(("echo", 1), timeout_s=60)
        assert again[1] == 1 and again[2] != first and child.restarts == 1


def test_a_hang_is_killed_at_its_deadline() -> None:
    with EchoChild() as child:
        child.ensure_started()
        pid = child.pid
        started = time.monotonic()
        hang = child.exchange(("hang",), timeout_s=0.3)
        assert isinstance(hang, WorkerFailure) and hang.outcome == "timeout"
        assert 0.3 <= hang.elapsed_s < 5 and time.monotonic() - started < 5
        assert child.pid is None and pid is not None
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # killed and reaped


def test_a_child_that_does_not_start_is_one_error_line() -> None:
    class Missing(ChildProcess):
        child_module = "no_such_module_for_a_child"
        what = "test child"

    with Missing() as child, pytest.raises(SolverError, match=r"^test child did not start: .*No module named"):
        child.ensure_started()
    with pytest.raises(TypeError, match="names no child_module"):
        ChildProcess().spawn()


def test_a_pool_runs_every_item_with_one_worker_per_thread_and_sinks_on_the_caller() -> None:
    opened: list[EchoChild] = []
    sink_threads: set[int] = set()
    got: list[tuple[int, int]] = []

    def open_worker() -> EchoChild:
        child = EchoChild()
        opened.append(child)
        return child

    def work(child: EchoChild, item: int) -> Iterator[tuple[int, int]]:
        reply = child.exchange(("echo", item), timeout_s=60)
        yield item, reply[2]
        yield -item, reply[2]

    def sink(out: tuple[int, int]) -> None:
        sink_threads.add(threading.get_ident())
        got.append(out)

    run_pool(list(range(1, 7)), 2, open_worker, work, sink, "test")
    assert sorted(i for i, _ in got) == sorted([*range(1, 7), *range(-6, 0)])
    assert sink_threads == {threading.get_ident()}
    assert len(opened) == 2 and len({pid for _, pid in got}) == 2  # each thread its own child
    assert all(child.pid is None for child in opened)  # closed when their thread was done


def test_a_failing_item_stops_the_pool_and_is_raised_on_the_caller() -> None:
    def work(child: Any, item: int) -> Iterator[int]:
        if item == 3:
            raise ValueError("item 3 is bad")
        yield item

    class Nothing:
        def __enter__(self) -> Nothing:
            return self

        def __exit__(self, *exc: object) -> None:
            pass

    with pytest.raises(ValueError, match="item 3 is bad"):
        run_pool(list(range(10)), 1, Nothing, work, lambda out: None)


def test_children_started_ahead_are_taken_first_and_the_rest_stopped() -> None:
    pool: Prestarted[EchoChild] = Prestarted(EchoChild)
    pool.prestart(2)
    first, second = pool.take(), pool.take()
    assert first.pid is not None and second.pid is not None  # spawned before they were taken
    third = pool.take()
    assert third.pid is None  # none waited: a new worker, started at its first request
    pool.prestart(1)
    waiting = pool.take()
    pid = waiting.pid
    pool.prestart(1)
    pool.close()
    for child in (first, second, waiting):
        child.close()
    assert pid is not None and pool.take().pid is None


def test_kept_workers_are_one_per_thread_and_closed() -> None:
    kept: KeptWorkers[EchoChild] = KeptWorkers(EchoChild)
    pids = [kept.run(lambda child: child.exchange(("echo", 0), timeout_s=60)[2]) for _ in range(2)]
    assert pids[0] == pids[1] and len(kept.workers()) == 1
    other: list[int] = []
    thread = threading.Thread(target=lambda: other.append(kept.run(lambda c: c.exchange(("echo", 0), 60)[2])))
    thread.start()
    thread.join()
    assert other[0] != pids[0] and len(kept.workers()) == 2
    kept.close()
    assert kept.workers() == []


@pytest.mark.parametrize("value", [0, -1, MAX_WORKERS + 1, 2.0, True, "2", None])
def test_check_workers_refuses_what_is_not_a_worker_count(value: object) -> None:
    with pytest.raises(InputError, match=rf"^--jobs must be >= 1 and <= {MAX_WORKERS}, got "):
        check_workers(value, "--jobs")


def test_check_workers_passes_a_count() -> None:
    assert check_workers(1) == 1 and check_workers(MAX_WORKERS) == MAX_WORKERS


@pytest.mark.parametrize(("address", "message"), [
    ("localhost:8786", "expected an address such as tcp://HOST:PORT"),
    ("tcp://localhost", "no port"),
    ("tcp://localhost:port", "bad port 'port'"),
    ("tcp://127.0.0.1:1", "cannot connect"),
])
def test_check_scheduler_refuses_in_one_line(address: str, message: str) -> None:
    with pytest.raises(InputError, match=f"^--scheduler {address}: .*{message}"):
        check_scheduler(address, timeout_s=2.0)
