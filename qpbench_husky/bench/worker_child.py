"""The replay worker's child process: solver calls and the request loop (layer: bench).

Started by :class:`~qpbench_husky.bench.worker.SolverWorker` as ``python -m
qpbench_husky.bench.worker_child``; its pipes and signals are set up by
:func:`qpbench_husky.execution.open_channel`. Solver names are ``qpsolvers`` names, or ``"module:function"``
for a test solver: a function ``f(problem, initvals=None, **kwargs) -> qpsolvers.Solution``
importable in the child.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import logging
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

from ..answer import Answer
from ..execution import WorkerFailure, open_channel
from .paths import EXTRA_PATHS, is_extra_path
from .protocol import ReferenceRequest, SolveReply, SolveRequest

__all__ = ["resolve_solver", "child_main", "SOLVE_PATHS"]

log = logging.getLogger(__name__)


def resolve_solver(name: str) -> Callable[..., Any]:
    """A callable ``f(problem, initvals=None, **kwargs) -> qpsolvers.Solution`` for a solver name:
    ``qpsolvers.solve_problem`` bound to a qpsolvers name, or the function named by "module:function".
    Raises :class:`~qpbench_husky.errors.InputError` (:func:`~qpbench_husky.solvers.check_solver`)
    for a name that is neither."""
    from ..solvers import check_solver, resolve_test_solver

    check_solver(name, allow_test_solvers=True)
    if ":" in name:
        return resolve_test_solver(name)
    import qpsolvers

    # A partial adds no Python frame of its own: the timed call is solve_problem itself.
    return functools.partial(qpsolvers.solve_problem, solver=name)


def _median_or_none(values: list[float | None]) -> float | None:
    clean = [v for v in values if v is not None]
    return statistics.median(clean) if clean else None


def _qpsolvers_split(sol: Any) -> tuple[float | None, float | None]:
    return getattr(sol, "build_time", None), getattr(sol, "solve_time", None)


def _native_split(res: Answer) -> tuple[float, float]:
    return res.update_time_s + res.convert_time_s, res.solve_time_s


def _solve_qpsolvers(req: SolveRequest, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
    """One ``qpsolvers.solve_problem`` call per instance (``chains`` unused: no state)."""
    from ..errors import InputError, MalformedAnswerError
    from .timing import time_call

    try:
        solve = resolve_solver(req.solver)
    except InputError as exc:  # the parent checks names first; a child with another sys.path may not see it
        return SolveReply(exception=str(exc)[:300])
    call = functools.partial(solve, req.problem, initvals=req.initvals, **req.kwargs)
    t0 = time.perf_counter()
    try:
        sol = call()
    except Exception as exc:  # noqa: BLE001 - any solver error is an outcome to record, not a bug here
        return SolveReply(exception=f"{type(exc).__name__}: {exc}"[:300], first_call_s=time.perf_counter() - t0)
    first = time.perf_counter() - t0
    if sol is None:
        return SolveReply(exception="solver returned None", first_call_s=first)
    try:
        answer = Answer.from_solution(sol)  # refuses what is not an answer: a failed solve, not a crash
    except MalformedAnswerError as exc:
        return SolveReply(exception=str(exc), first_call_s=first)
    times: tuple[float, ...] = ()
    splits: tuple[Any, ...] = (_qpsolvers_split(sol),)
    if req.timing:
        send(("first-call-done", first))
        # The evaluated call above was this very call: it is the warm-up (first-touch faults, lazy
        # imports paid), so the timed repeats follow it directly.
        timing = time_call(call, req.policy, record=_qpsolvers_split, warmed_up=1)
        times, splits = timing.times_s, timing.records
    builds = [b for b, _ in splits]
    solves = [s for _, s in splits]
    return SolveReply(answer=answer.detached(), first_call_s=first, times_s=times,
                      build_time_s=_median_or_none(builds), solve_time_s=_median_or_none(solves))


def _solve_native(req: SolveRequest, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
    """Stateful path: one backend object per ``req.chain`` (set up on the chain's first instance or
    after a crash), then ``update(problem)`` + ``solve(initvals)`` per instance, the loop an embedded
    controller runs."""
    from .native import NATIVE_BACKENDS
    from .timing import time_call

    if req.solver not in NATIVE_BACKENDS:
        return SolveReply(exception=f"no native backend for {req.solver!r}")
    key = req.chain or req.solver
    backend = chains.get(key)
    t0 = time.perf_counter()
    try:
        if backend is None:
            backend = NATIVE_BACKENDS[req.solver]()
            backend.setup(req.problem, req.profile)
            chains[key] = backend
        else:
            backend.update(req.problem)
        res = backend.solve(req.initvals)
    except Exception as exc:  # noqa: BLE001 - a native solver error is an outcome to record
        chains.pop(key, None)
        return SolveReply(exception=f"{type(exc).__name__}: {exc}"[:300], first_call_s=time.perf_counter() - t0)
    first = time.perf_counter() - t0
    times: tuple[float, ...] = ()
    splits: tuple[Any, ...] = (_native_split(res),)
    if req.timing:
        send(("first-call-done", first))

        def step() -> Any:
            # What an embedded loop pays per step: push the new data, solve.
            backend.update(req.problem)
            return backend.solve(req.initvals)

        # The evaluated call loaded new data (or set the backend up), a code path the timed steps
        # (the same data pushed again) do not take: the policy's own warm-up step runs first.
        warm = req.initvals is not None
        # A backend whose solver carries state from step to step (qpOASES's hot start) restores it,
        # untimed, before each timed step; the others have nothing to restore.
        timing = time_call(step, req.policy, record=_native_split,
                           before_each=lambda: backend.before_repeat(warm))
        times, splits = timing.times_s, timing.records
    updates = [u for u, _ in splits]
    solves = [s for _, s in splits]
    setup = res.update_kind in ("setup", "resetup")
    return SolveReply(answer=res.detached(), first_call_s=first, times_s=times,
                      build_time_s=_median_or_none(updates), solve_time_s=_median_or_none(solves),
                      setup_time_s=res.setup_time_s if setup else None, native_setup=setup)


#: Solve path (a name of :data:`qpbench_husky.vocabulary.PATHS`) -> the child's function for it.
def _extra_path(path: str) -> Callable[[SolveRequest, dict[str, Any], Callable[[object], None]], SolveReply]:
    """The child's function for a path registered in ``bench/paths.py`` (its module is imported on
    first use only)."""
    def solve(req: SolveRequest, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
        from .paths import path_handler

        reply: SolveReply = path_handler(path)(req, chains, send)
        return reply

    return solve


SOLVE_PATHS: dict[str, Callable[[SolveRequest, dict[str, Any], Callable[[object], None]], SolveReply]] = {
    "qpsolvers": _solve_qpsolvers, "native": _solve_native, **{p: _extra_path(p) for p in EXTRA_PATHS}}


def _copy_problem(problem: Any) -> Any:
    """A qpsolvers.Problem with copies of ``problem``'s arrays: each cell gets data no earlier solver
    call can have touched, as when every cell brought its own pickled copy."""
    clone = copy.copy(problem)
    for name in ("P", "q", "G", "h", "A", "b", "lb", "ub"):
        value = getattr(problem, name, None)
        if value is not None:
            setattr(clone, name, value.copy())
    return clone


class _InstanceCache:
    """The instance (problem, meta) the parent sent last, under its ``instance_key``."""

    def __init__(self) -> None:
        self.key: str | None = None
        self.problem: Any = None
        self.meta: Any = None

    def resolve(self, req: SolveRequest) -> SolveRequest | SolveReply:
        """``req`` with its own copy of the instance's problem, or an error reply when ``req`` names an
        instance this child was never sent (a protocol bug: never answered from other data)."""
        if req.instance_key is None:
            return req
        if req.problem is not None:
            self.key, self.problem, self.meta = req.instance_key, req.problem, req.meta
        elif req.instance_key != self.key:
            return SolveReply(exception=f"worker protocol: instance {req.instance_key!r} was not sent")
        return dataclasses.replace(req, problem=_copy_problem(self.problem), meta=self.meta)


def child_main() -> None:
    """Serve requests until the parent sends None or closes the pipe."""
    channel = open_channel()
    import gc

    import qpsolvers  # noqa: F401 - import every solver now, not during the first timed call

    # Move everything imported so far out of the collector's sight: later collections then only
    # scan what the requests allocate.
    gc.collect()
    gc.freeze()

    send = channel.send
    send(("ready", os.getpid()))
    chains: dict[str, Any] = {}
    instances = _InstanceCache()
    for req in channel.requests():
        if isinstance(req, ReferenceRequest):
            from .reference import reference_solution

            try:
                send(reference_solution(req.problem))
            except Exception as exc:  # noqa: BLE001 - report, the parent records "no reference"
                send(WorkerFailure(outcome="failed", error=f"{type(exc).__name__}: {exc}"[:300], elapsed_s=0.0))
            continue
        assert isinstance(req, SolveRequest), f"unexpected request {type(req).__name__}"
        resolved = instances.resolve(req)
        solve_path = SOLVE_PATHS.get(req.path) or (_extra_path(req.path) if is_extra_path(req.path) else None)
        if isinstance(resolved, SolveReply):
            reply = resolved
        elif solve_path is None:
            reply = SolveReply(exception=f"path {req.path!r} is not available here")
        else:
            reply = solve_path(resolved, chains, send)
        reply.worker_pid = os.getpid()
        send(reply)


if __name__ == "__main__":
    from qpbench_husky.threads import pin_threads_env

    pin_threads_env()  # before numpy is imported (the parent sets these too)
    # Run the package's copy of this module, not __main__, so the replies' classes are the package's.
    from qpbench_husky.bench import worker_child as _child

    _child.child_main()
