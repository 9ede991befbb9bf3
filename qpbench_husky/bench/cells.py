"""Running the cells of one chunk through a worker: the rows of a replay (layer: bench).

Per instance: validate first (:func:`qpbench_husky.log.validate.instance_defects`; an invalid instance
gives ``invalid-input`` rows and is never sent to a solver), compute the reference solution in the
worker process (its solvers may crash too), then run each cell in the worker and classify the answer
by our own KKT check (:mod:`~qpbench_husky.bench.kkt`, :mod:`~qpbench_husky.bench.classify`). A warm
cell starts from the previous step's answer shifted (:mod:`.warmstart`); cells that make the same
solver call share one measurement. Which cells, in which order and chunks: :mod:`.plan`.
"""

from __future__ import annotations

import logging
import statistics
import time
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from ..execution import WorkerFailure
from ..outcomes import ANSWERED_OUTCOMES
from .paths import EXTRA_PATH_COLUMNS
from .plan import CampaignConfig, CellSpec, Chunk, InstanceTask
from .profiles import PROFILES, solver_kwargs
from .protocol import SolveReply, SolveRequest
from .sources import ReplayInstance
from .timing import median_ci_rel
from .warmstart import (
    QPSOLVERS_INITVALS_IGNORED,
    WARM_COLD_NO_PREVIOUS,
    WARM_NOT_APPLICABLE,
    layout_from_meta,
    shift_solution,
)
from .worker import SolverWorker, take_worker

__all__ = ["run_chunk", "reported_infeasible", "AccuracyLane", "ignores_initvals"]

log = logging.getLogger(__name__)

#: Outcomes after which the solver's x is carried to the next step as a warm start (a controller
#: would use any answer its solver returned).
_WARM_SOURCE_OUTCOMES = ANSWERED_OUTCOMES


def reported_infeasible(status_text: str, exception: str | None) -> bool:
    """Whether the solver said the problem is infeasible (or unbounded), from its status text or the
    error it raised (quadprog: "constraints are inconsistent")."""
    text = f"{status_text} {exception or ''}".lower()
    return any(word in text for word in ("infeasib", "inconsistent", "unbounded"))


def _problem_sizes(problem: Any) -> dict[str, Any]:
    def rows(m: Any) -> int:
        return 0 if m is None else int(m.shape[0])

    return {"n_var": int(np.asarray(problem.q).size), "n_eq": rows(problem.A), "n_ineq": rows(problem.G),
            "has_box": problem.lb is not None or problem.ub is not None}


def _instance_columns(task: InstanceTask) -> dict[str, Any]:
    meta = task.instance.meta
    mask = meta.get("contact_mask")
    step = meta.get("step_index")
    horizon = meta.get("horizon")
    block = meta.get("block_size")
    t_s = meta.get("t_s")
    return {
        "dataset": task.dataset, "instance_id": task.instance.instance_id,
        "run_id": meta.get("run_id"), "scenario": meta.get("scenario"), "formulation": meta.get("formulation"),
        "horizon": int(horizon) if horizon is not None else None,
        "block_size": int(block) if block is not None else None,
        "step_index": int(step) if step is not None else None,
        "t_s": float(t_s) if t_s is not None else None,
        "contact_mask": "".join("1" if m else "0" for m in np.asarray(mask).ravel()) if mask is not None else None,
        **(_problem_sizes(task.instance.problem) if task.instance.problem is not None else {}),
    }


def _finite_or_none(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if not np.isnan(value) else None


def _evaluate(task: InstanceTask, cell: CellSpec, reply: SolveReply, reference: Any) -> dict[str, Any]:
    """Accuracy columns and outcome of an answer, by our own KKT check."""
    from .classify import classify, first_input_error_n
    from .kkt import kkt_residuals

    problem = task.instance.problem
    tolerance = PROFILES[cell.profile].tolerance  # classify() applies the same value by profile name
    answer = reply.answer
    x = None if answer is None or answer.x is None else np.asarray(answer.x, dtype=float)
    kkt = None
    if answer is not None and x is not None:
        kkt = kkt_residuals(problem, x, answer.y, answer.z, answer.z_box)
    infeasible = reported_infeasible(answer.status if answer is not None else "", reply.exception)
    outcome = classify(reply.found, x, kkt, reference, cell.profile, reply.exception, infeasible)
    row: dict[str, Any] = {"outcome": outcome, "found": reply.found, "reported_infeasible": infeasible,
                           "tolerance": tolerance}
    if kkt is not None:
        for name in ("primal_residual", "dual_residual", "duality_gap", "dual_infeasibility",
                     "primal_residual_scaled", "dual_residual_scaled", "duality_gap_scaled", "cost"):
            row[name] = float(getattr(kkt, name))
        row["duals_estimated"] = bool(kkt.duals_estimated)
    if reference is not None:
        row["reference_status"] = reference.status
        row["reference_cost"] = _finite_or_none(reference.cost)
        row["reference_solvers"] = ",".join(reference.solvers_agreeing)
        row["reference_disagreement"] = bool(reference.disagreement)
        # Cost and first-input errors only against a reference at least two solvers agree on.
        if reference.reliable and reference.cost is not None:
            if kkt is not None and np.isfinite(kkt.cost):
                row["cost_error"] = float(kkt.cost - reference.cost)
            index = task.instance.meta.get("first_input_index")
            if x is not None and index is not None and reference.x is not None:
                row["first_input_error_n"] = _finite_or_none(
                    first_input_error_n(x, reference.x, np.asarray(index, dtype=np.int64)))
    return row


def _timing_columns(reply: SolveReply, timed: bool) -> dict[str, Any]:
    # Plain Python on the few repeats: numpy's reductions cost more in call overhead than they save.
    times = [float(t) for t in reply.times_s]
    n = len(times)
    return {
        "timed": bool(timed and n > 0), "repeats": n,
        "runtime_min_s": min(times) if n else None,
        "runtime_median_s": statistics.median(times) if n else None,
        "runtime_ci_rel": _finite_or_none(median_ci_rel(times)) if n >= 2 else None,
        "first_call_s": _finite_or_none(reply.first_call_s),
        "build_time_s": reply.build_time_s, "solve_time_s": reply.solve_time_s,
        "setup_time_s": reply.setup_time_s, "native_setup": reply.native_setup,
        "native_update_kind": (reply.answer.update_kind or None) if reply.answer is not None else None,
        "worker_pid": reply.worker_pid,
        **{k: reply.columns[k] for k in EXTRA_PATH_COLUMNS if k in reply.columns},
    }


def _validation_errors(instance: ReplayInstance) -> list[str]:
    """The one validation of every reader (the problem and its logged metadata)."""
    from ..log.validate import instance_defects

    return instance_defects(instance.problem, instance.meta)


#: Warm-start memory of one chunk: (solver, profile, path) -> (instance id, the future of its row
#: (whose second item is the x to carry, or None), its meta). Resolved only when the next instance's
#: cell needs it, so the timing worker never waits for an answer's KKT check.
_WarmMemory = dict[tuple[str, str, str], tuple[str, Any, dict[str, Any]]]


def _warm_start(task: InstanceTask, cell: CellSpec, memory: _WarmMemory,
                layout_of: Any = None) -> tuple[np.ndarray | None, str, str | None]:
    """(initvals, how they were made, previous instance id) for a cell: None and "none" in cold mode;
    in warm mode the same solver's answer to the run's previous instance (from this chunk, or
    recorded by an earlier session) shifted by one step."""
    if cell.mode != "warm":
        return None, WARM_NOT_APPLICABLE, None
    chain = (cell.solver, cell.profile, cell.path)
    x_prev, meta_prev = None, task.prev_meta
    if chain in memory and memory[chain][0] == task.prev_instance_id:
        _, future, meta_prev = memory[chain]
        x_prev = future.result()[1]
    elif chain in task.seeds:
        x_prev = task.seeds[chain]
    if x_prev is None or meta_prev is None:
        return None, WARM_COLD_NO_PREVIOUS, None
    n_var = int(np.asarray(task.instance.problem.q).size)
    initvals, how = shift_solution(x_prev, meta_prev, task.instance.meta, n_var, layout_of)
    return initvals, how, task.prev_instance_id


def _result_columns(task: InstanceTask, cell: CellSpec, reply: SolveReply | WorkerFailure, reference: Any,
                    timing: bool) -> tuple[dict[str, Any], np.ndarray | None]:
    """Outcome, timing and accuracy columns of one cell, and the x to carry as the next warm start."""
    if isinstance(reply, WorkerFailure):
        return {"outcome": reply.outcome, "error": reply.error, "found": None, "first_call_s": reply.elapsed_s,
                "timed": False, "repeats": 0}, None
    columns = {**_timing_columns(reply, timing), **_evaluate(task, cell, reply, reference),
               "status_text": (reply.answer.status or None) if reply.answer is not None else None,
               "error": reply.exception}
    x = None if reply.answer is None or reply.answer.x is None else np.asarray(reply.answer.x, dtype=float)
    columns["x"] = None if x is None else x.tolist()
    return columns, (x if columns["outcome"] in _WARM_SOURCE_OUTCOMES else None)


def _invalid_rows(task: InstanceTask, base: dict[str, Any], problems: list[str]) -> list[dict[str, Any]]:
    return [{**base, **_cell_key(c), "outcome": "invalid-input", "order_in_instance": pos,
             "validation_errors": "; ".join(problems), "finished_unix_s": time.time(),
             "tolerance": PROFILES[c.profile].tolerance, "warm_start": WARM_NOT_APPLICABLE}
            for pos, c in task.cells]


def ignores_initvals(solver: str, path: str) -> bool:
    """Whether ``solver`` on solve ``path`` makes the same call with or without a warm start: its
    qpsolvers wrapper drops ``initvals`` (:data:`~.warmstart.QPSOLVERS_INITVALS_IGNORED`), or its
    native backend has no warm start (``supports_warm_start`` False)."""
    if path == "qpsolvers":
        return solver in QPSOLVERS_INITVALS_IGNORED
    if path == "native":
        from .native import NATIVE_BACKENDS

        backend = NATIVE_BACKENDS.get(solver)
        return backend is not None and not backend.supports_warm_start
    return False


def _share_key(cell: CellSpec, kwargs: Mapping[str, Any], mode_free: bool) -> tuple[Any, ...] | None:
    """What makes two cells of one instance the same solver call:

    * a solver whose settings do not change between profiles (quadprog: no tolerance parameter)
      makes the same call under each of them, so it is timed once and the other profiles' rows
      share that measurement (the stateless qpsolvers path only: a native backend is set up per
      profile);
    * a solver that ignores warm starts on a path (:func:`ignores_initvals`) makes the
      same call in cold and warm mode: timed once for both (native: on one backend object that sees
      every instance in step order, see :func:`_chain`).

    ``mode_free``: the cell's solver ignores warm starts on its path and both modes are replayed.
    The key holds the mode when the call depends on it; None: the cell is never shared."""
    mode = None if mode_free else cell.mode
    if cell.path == "native":
        return ("native", cell.solver, cell.profile) if mode_free else None
    if cell.path != "qpsolvers":
        return None
    return (cell.solver, mode, tuple(sorted((k, repr(v)) for k, v in kwargs.items())))


def _chain(dataset: str, run_id: Any, cell: CellSpec, mode_free: bool) -> str:
    """Name of the native solver object a cell runs on: one per run and cell kind, so cold and warm
    never share state, except for a backend without warm start (``mode_free``), whose cold and warm
    steps are the same calls: one object then serves both modes."""
    mode = "any" if mode_free else cell.mode
    return f"{dataset}|{run_id}|{cell.solver}|{cell.profile}|{mode}"


def _same_initvals(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b))


class AccuracyLane:
    """Accuracy-only work beside the one timing worker: reference solves in a second worker process
    (its own thread, started at once so both children import in parallel) and the KKT evaluation of
    answers (another thread of this process). Both then run on the second core while the timing
    worker runs cells on the first; no second *timing* worker ever runs. Use as a context manager.
    """

    def __init__(self, timeout_s: float) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._timeout_s = timeout_s
        self._worker: SolverWorker | None = None
        self._ref_pool = ThreadPoolExecutor(1, thread_name_prefix="replay-reference")
        self._eval_pool = ThreadPoolExecutor(1, thread_name_prefix="replay-kkt")
        self._ref_pool.submit(self._own_worker)  # start the child now, on its own thread

    def _own_worker(self) -> SolverWorker:
        # Created and used on the reference thread only (the child dies with the thread that made it).
        if self._worker is None:
            self._worker = take_worker(self._timeout_s)
            self._worker.ensure_started()
        return self._worker

    def reference(self, problem: Any, timeout_s: float) -> Any:
        """Future of ``SolverWorker.reference(problem, timeout_s)`` on the accuracy worker."""
        return self._ref_pool.submit(lambda: self._own_worker().reference(problem, timeout_s))

    def evaluate(self, fn: Any, *args: Any) -> Any:
        """Future of ``fn(*args)`` on the evaluation thread."""
        return self._eval_pool.submit(fn, *args)

    def close(self) -> None:
        def stop() -> None:
            if self._worker is not None:
                self._worker.close()

        self._ref_pool.submit(stop).result()
        self._ref_pool.shutdown()
        self._eval_pool.shutdown()

    def __enter__(self) -> AccuracyLane:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Done:
    """A finished future (the inline path: no accuracy lane, everything on the calling thread)."""

    def __init__(self, value: Any) -> None:
        self._value = value

    def result(self) -> Any:
        return self._value


class _InlineLane:
    """The accuracy work done in order on the calling thread, references on the timing worker."""

    def __init__(self, worker: SolverWorker) -> None:
        self._worker = worker

    def reference(self, problem: Any, timeout_s: float) -> _Done:
        return _Done(self._worker.reference(problem, timeout_s))

    def evaluate(self, fn: Any, *args: Any) -> _Done:
        return _Done(fn(*args))


def _reference_or_none(future: Any, instance_id: str) -> Any:
    ref = future.result()
    if isinstance(ref, WorkerFailure):
        log.warning("%s: no reference solution (%s: %s)", instance_id, ref.outcome, ref.error)
        return None
    return ref


def run_chunk(chunk: Chunk, config: CampaignConfig, worker: SolverWorker,
              execution: Mapping[str, Any], accuracy: AccuracyLane | None = None) -> Iterator[list[dict[str, Any]]]:
    """Run every cell of ``chunk`` through ``worker``; yields the rows of one instance at a time, in
    instance order.

    ``execution`` supplies the execution columns (session_id, backend, n_workers). Cells that would
    make the same solver call as one already run on the instance (see :func:`_share_key`; same
    warm start too, unless the solver ignores warm starts) reuse its reply; their rows name the
    profile and mode measured in ``timing_shared_with`` and ``timing_shared_mode`` and are
    classified at their own profile's tolerance.

    With an ``accuracy`` lane, each instance's reference is solved ahead on the lane's worker and
    answers are evaluated on its thread while ``worker`` times the next cells; the rows are the same.
    """
    lane: Any = accuracy if accuracy is not None else _InlineLane(worker)
    memory: _WarmMemory = {}
    tasks = chunk.tasks
    invalid: dict[int, list[str]] = {}
    refs: dict[int, Any] = {}

    def prefetch(i: int) -> None:
        """Validate instance i and queue its reference (one instance ahead of the timing)."""
        if i >= len(tasks) or i in invalid or i in refs:
            return
        inst = tasks[i].instance
        problems = list(inst.invalid) or _validation_errors(inst)
        if problems:
            invalid[i] = problems
        elif config.reference:
            refs[i] = lane.reference(inst.problem, config.reference_timeout_s)

    def evaluate(task: InstanceTask, cell: CellSpec, reply: SolveReply | WorkerFailure, ref_future: Any,
                 row: dict[str, Any]) -> tuple[dict[str, Any], np.ndarray | None]:
        reference = None if ref_future is None else _reference_or_none(ref_future, task.instance.instance_id)
        columns, x_next = _result_columns(task, cell, reply, reference, config.timing)
        return {**row, **columns, "finished_unix_s": time.time()}, x_next

    pending: list[Any] | None = None  # row futures of the previous instance
    both_modes = len(set(config.modes)) > 1
    layouts: dict[int, Any] = {}  # id(meta) -> its decision layout, for the metas of this chunk

    def layout_of(meta: Mapping[str, Any]) -> Any:
        # The chunk's tasks hold their metas for the whole chunk, so an id is never reused here.
        key = id(meta)
        if key not in layouts:
            layouts[key] = layout_from_meta(meta)
        return layouts[key]

    prefetch(0)
    for i, task in enumerate(tasks):
        inst = task.instance
        base = {**_instance_columns(task), **{k: execution.get(k) for k in ("session_id", "backend", "n_workers")},
                "seed": config.seed}
        if i in invalid:
            problems = invalid[i]
            log.info("%s: invalid instance, not sent to solvers: %s", inst.instance_id, "; ".join(problems))
            if pending is not None:
                yield [f.result()[0] for f in pending]
                pending = None
            yield _invalid_rows(task, base, problems)
            prefetch(i + 1)
            continue
        ref_future = refs.pop(i, None)
        prefetch(i + 1)
        futures = []
        measured: dict[tuple[Any, ...], tuple[np.ndarray | None, CellSpec, SolveReply | WorkerFailure]] = {}
        for pos, cell in task.cells:
            initvals, warm_how, warm_from = _warm_start(task, cell, memory, layout_of)
            kwargs = solver_kwargs(cell.solver, cell.profile)
            mode_free = both_modes and ignores_initvals(cell.solver, cell.path)
            share = _share_key(cell, kwargs, mode_free)
            shared_with = shared_mode = None
            if share is not None and share in measured and (mode_free or _same_initvals(measured[share][0], initvals)):
                _, source, reply = measured[share]
                shared_with, shared_mode = source.profile, source.mode
            else:
                reply = worker.solve(SolveRequest(
                    solver=cell.solver, profile=cell.profile, path=cell.path, problem=inst.problem,
                    initvals=initvals, kwargs=kwargs, timing=config.timing, policy=config.policy,
                    chain=_chain(task.dataset, inst.meta.get("run_id"), cell, mode_free), meta=inst.meta,
                    instance_key=f"{task.dataset}|{inst.instance_id}"))
                if share is not None:
                    measured[share] = (initvals, cell, reply)
            row = {**base, **_cell_key(cell), "order_in_instance": pos, "warm_start": warm_how,
                   "warm_from_instance": warm_from, "tolerance": PROFILES[cell.profile].tolerance,
                   "timing_shared_with": shared_with, "timing_shared_mode": shared_mode}
            future = lane.evaluate(evaluate, task, cell, reply, ref_future, row)
            futures.append(future)
            if cell.mode == "warm":  # the next step's warm start needs this answer's outcome
                memory[(cell.solver, cell.profile, cell.path)] = (inst.instance_id, future, inst.meta)
        if pending is not None:
            yield [f.result()[0] for f in pending]
        pending = futures
    if pending is not None:
        yield [f.result()[0] for f in pending]


def _cell_key(cell: CellSpec) -> dict[str, str]:
    return {"solver": cell.solver, "profile": cell.profile, "mode": cell.mode, "path": cell.path}
