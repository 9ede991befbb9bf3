"""The replay's worker: solver calls in a child process, so that a segfault or a hang becomes an
outcome (layer: bench).

:class:`SolverWorker` is a :class:`~qpbench_husky.execution.ChildProcess` running ``python -m
qpbench_husky.bench.worker_child`` (the child's side: solve paths, request loop); it sends one
:class:`~.protocol.SolveRequest` at a time and waits for the answer under a deadline. A dead child is
reported as ``crashed`` with its signal, one that misses its deadline is killed and reported as
``timeout``; either way the next request starts a fresh child.

Deadlines: the first solver call of a request (the one whose answer is evaluated) must finish within
``timeout_s``; the child then reports how many timed repeats it plans, and the repeats get a deadline
sized from the first call (see :meth:`SolverWorker.solve`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from ..execution import (
    ChildProcess,
    DeadlineExpired,
    Prestarted,
    WorkerFailure,
    recv_deadline,
    send_message,
    usable_cores,
)
from .protocol import ReferenceRequest, SolveReply, SolveRequest

__all__ = ["SolverWorker", "prestart_workers", "take_worker", "close_prestarted", "accuracy_lane_wanted",
           "local_children"]


class SolverWorker(ChildProcess):
    """A restartable child process that runs solver calls (:class:`~qpbench_husky.execution.ChildProcess`:
    one per thread, used by the thread that created it)."""

    child_module = "qpbench_husky.bench.worker_child"
    what = "replay worker"

    def __init__(self, timeout_s: float = 1.0) -> None:
        super().__init__(timeout_s)
        #: ``instance_key`` of the instance the running child holds (see SolveRequest)
        self._child_instance: str | None = None

    def child_stopped(self) -> None:
        """A fresh child holds no instance."""
        self._child_instance = None

    def solve(self, request: SolveRequest) -> SolveReply | WorkerFailure:
        """Run one cell. The evaluated call must finish within ``timeout_s``; the timing phase then
        gets ``timeout_s`` per call of its minimum count plus the policy's time budget (a hang there is still
        caught, later)."""
        proc = self.begin_request()
        assert proc.stdin is not None and proc.stdout is not None
        started = time.monotonic()
        key = request.instance_key
        wire = request
        if key is not None and key == self._child_instance:
            wire = dataclasses.replace(request, problem=None, meta=None)  # the child holds them
        try:
            send_message(proc.stdin, wire)
        except (BrokenPipeError, OSError):
            return self.failure(started, timed_out=False)
        self._child_instance = key
        fd = proc.stdout.fileno()
        deadline = started + self.timeout_s
        try:
            while True:
                msg = recv_deadline(fd, deadline)
                if isinstance(msg, tuple) and msg and msg[0] == "setup-started":
                    # A path with a slow one-time setup (CVXPY canonicalisation) announces it with its
                    # own bound; the evaluated call then gets timeout_s again from "setup-done".
                    deadline = time.monotonic() + float(msg[1])
                    continue
                if isinstance(msg, tuple) and msg and msg[0] == "deadline":
                    # A path that bounds its own calls (an emulator's instruction budget) names it.
                    deadline = time.monotonic() + float(msg[1])
                    continue
                if isinstance(msg, tuple) and msg and msg[0] == "setup-done":
                    deadline = time.monotonic() + self.timeout_s
                    continue
                if isinstance(msg, tuple) and msg and msg[0] == "first-call-done":
                    # Each further call (warm-up, repeats, one overrun) gets timeout_s too.
                    n_calls = request.policy.warmup + request.policy.min_repeats + 1
                    deadline = time.monotonic() + n_calls * self.timeout_s + request.policy.time_budget_s
                    continue
                assert isinstance(msg, SolveReply), f"unexpected message {type(msg).__name__}"
                if msg.outcome is not None:
                    return WorkerFailure(outcome=msg.outcome, error=msg.exception or msg.outcome,
                                         elapsed_s=time.monotonic() - started)
                if msg.answer is not None:
                    msg.answer.problem = request.problem  # sent without it (see SolveReply)
                return msg
        except DeadlineExpired:
            return self.failure(started, timed_out=True)
        except EOFError:
            return self.failure(started, timed_out=False)

    def reference(self, problem: Any, timeout_s: float) -> Any | WorkerFailure:
        """``reference_solution(problem)`` computed in the child (its solvers may crash too)."""
        return self.exchange(ReferenceRequest(problem), timeout_s)


# ------------------------------------------------------------------------- started ahead of use
def accuracy_lane_wanted(n_workers: int) -> bool:
    """Whether a local replay with ``n_workers`` runs its accuracy work (references, KKT checks) on a
    second core beside its one timing worker: one worker, and a second core to run it on."""
    return n_workers == 1 and usable_cores() >= 2


def local_children(n_workers: int) -> int:
    """Worker children a local replay with ``n_workers`` runs: one per worker, plus the accuracy
    lane's (see :func:`accuracy_lane_wanted`)."""
    return n_workers + (1 if accuracy_lane_wanted(n_workers) else 0)


#: Replay workers started ahead of use (see :class:`~qpbench_husky.execution.Prestarted`).
_PRESTARTED: Prestarted[SolverWorker] = Prestarted(SolverWorker)


def prestart_workers(n: int) -> None:
    """Have ``n`` worker children starting now (counting those already waiting), without waiting for
    them: a child's import of numpy, qpsolvers and every solver (~0.5 s) then runs on the other core
    while this process imports and loads its data. :func:`take_worker` hands them out; a child
    never taken is stopped by :func:`close_prestarted` (or at exit, or dies with this process).

    Call it from the thread that will outlive the workers' use (on Linux a child is killed when the
    thread that started it exits): the main thread."""
    _PRESTARTED.prestart(n)


def take_worker(timeout_s: float) -> SolverWorker:
    """A worker whose child was started ahead (:func:`prestart_workers`), else a new one (its child
    starts at its first request); ``timeout_s`` bounds one solver call."""
    worker = _PRESTARTED.take()
    worker.timeout_s = float(timeout_s)
    return worker


def close_prestarted() -> None:
    """Stop every started-ahead child nobody took."""
    _PRESTARTED.close()
