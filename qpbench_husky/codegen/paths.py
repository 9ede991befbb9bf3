"""The replay paths ``cvxpy``, ``codegen`` and ``codegen-float32`` (registered in bench/paths.py).

Layer: codegen (just above bench). Run in the replay's worker process, one request (cell) at a time:

- ``cvxpy``: the instance's model data (A, B, c, x0, x_ref, u_nom) are recovered from the logged
  sparse-formulation QP and put into the CVXPY problem of its contact schedule
  (:mod:`~qpbench_husky.controller.cvxpy_qp`), solved by CVXPY with the cell's solver. The timed
  call is what a CVXPY user pays per step: parameter assignment + ``Problem.solve``. Dense instances
  cannot be replayed this way (the condensed QP does not determine B) and get a failed row saying so.
- ``codegen`` / ``codegen-float32``: the compiled C project of the cell's solver
  (:mod:`~qpbench_husky.codegen.project`), set up once per run and updated per step; the row's
  runtimes are the update + solve calls seen from Python, ``c_solve_time_s`` the solve timed inside
  C, plus the footprint and whether the library allocated after setup.

Answers go through the same KKT check as every other path.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..answer import Answer
from ..bench.protocol import SolveReply, SolveRequest
from ..bench.timing import time_call
from ..bench.warmstart import layout_from_meta
from ..controller.mpc_qp import MPCConfig
from .project import CODEGEN_SOLVERS, built_project

__all__ = ["solve_request", "supported_solvers", "prepare", "PRECISION_OF_PATH"]

PRECISION_OF_PATH = {"codegen": "float64", "codegen-float32": "float32"}
#: Seconds allowed for building and compiling one CVXPY problem (one per contact schedule).
CVXPY_SETUP_BUDGET_S = 120.0


def supported_solvers(path: str, solvers: Sequence[str]) -> tuple[str, ...]:
    """The solvers among ``solvers`` that ``path`` can run."""
    if path == "cvxpy":
        import cvxpy as cp

        from ..controller.cvxpy_qp import CVXPY_SOLVER_NAMES

        installed = set(cp.installed_solvers())
        return tuple(s for s in solvers if CVXPY_SOLVER_NAMES.get(s) in installed)
    precision = PRECISION_OF_PATH[path]
    return tuple(s for s in solvers if precision in CODEGEN_SOLVERS.get(s, ()))


def prepare(path: str, config: Any, shapes: Sequence[tuple[str, int]]) -> None:
    """Build the C projects a codegen path needs (cached), so no worker builds under a deadline."""
    if path == "cvxpy":
        return
    for solver in supported_solvers(path, config.solvers):
        for formulation, horizon in shapes:
            if formulation in ("dense", "sparse") and horizon >= 1:
                built_project(solver, formulation, PRECISION_OF_PATH[path], horizon)


def solve_request(req: SolveRequest, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
    """Answer one cell of an extra path (worker side)."""
    layout = layout_from_meta(req.meta or {})
    if layout is None:
        return SolveReply(exception=f"{req.path} path: instance meta does not give the MPC layout")
    if req.path == "cvxpy":
        return _solve_cvxpy(req, layout, chains, send)
    return _solve_c(req, layout, chains, send)


def _median(values: Sequence[float]) -> float | None:
    return statistics.median(values) if values else None


def _solve_cvxpy(req: SolveRequest, layout: Any, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
    first_use = "qpbench_husky.controller.cvxpy_qp" not in sys.modules
    if first_use:  # importing CVXPY takes seconds: part of the path's setup, not of the timed call
        send(("setup-started", CVXPY_SETUP_BUDGET_S))
    from ..controller.cvxpy_qp import CvxpyMPC, model_data_from_sparse_problem

    if first_use:
        send(("setup-done",))

    try:
        data = model_data_from_sparse_problem(req.problem, layout, req.meta["x0"], req.meta["x_ref"])
    except (ValueError, KeyError) as exc:
        return SolveReply(exception=f"cvxpy path: {exc}")
    models = chains.setdefault(f"cvxpy|{req.solver}|{req.profile}", {})
    model = models.get(id(layout))
    if model is None:
        # One-time work per contact schedule, outside the evaluated call's deadline (like a native
        # setup, but bounded separately): build the problem and let CVXPY compile it by one solve.
        send(("setup-started", CVXPY_SETUP_BUDGET_S))
        config = MPCConfig(horizon=layout.horizon, use_thrust=bool(np.all(layout.first_input_index[12:] >= 0)))
        try:
            model = CvxpyMPC(layout, config)
            model.solve(data, req.solver, **req.kwargs)
        except Exception as exc:  # noqa: BLE001 - a CVXPY/solver error is an outcome to record
            send(("setup-done",))
            return SolveReply(exception=f"{type(exc).__name__}: {exc}"[:300])
        models[id(layout)] = model
        models.setdefault("_layouts", []).append(layout)  # keep ids unique while cached
        send(("setup-done",))

    def step() -> Any:
        return model.solve(data, req.solver, **req.kwargs)

    t0 = time.perf_counter()
    try:
        x = step()
    except Exception as exc:  # noqa: BLE001 - a CVXPY/solver error is an outcome to record
        return SolveReply(exception=f"{type(exc).__name__}: {exc}"[:300], first_call_s=time.perf_counter() - t0)
    first = time.perf_counter() - t0
    status = str(model.problem.status)
    times: tuple[float, ...] = ()
    if req.timing and x is not None:
        send(("first-call-done", first))
        times = time_call(step, req.policy).times_s
    answer = Answer(problem=None, found=x is not None and status == "optimal", x=x, status=status)
    return SolveReply(answer=answer, first_call_s=first, times_s=times)


def _solve_c(req: SolveRequest, layout: Any, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
    from .footprint import footprint
    from .runtime import CSolver

    precision = PRECISION_OF_PATH[req.path]
    if precision not in CODEGEN_SOLVERS.get(req.solver, ()):
        return SolveReply(exception=f"no {req.path} build for {req.solver!r}")
    key = f"{req.path}|{req.chain or req.solver}"
    t0 = time.perf_counter()
    try:
        if key not in chains:
            project = built_project(req.solver, layout.formulation, precision, layout.horizon)
            chains[key] = (CSolver(project, req.profile), footprint(project))
        solver, fp = chains[key]
        res = solver.solve(req.problem, layout, req.initvals)
    except Exception as exc:  # noqa: BLE001 - a build or C-side error is an outcome to record
        chains.pop(key, None)
        return SolveReply(exception=f"{type(exc).__name__}: {exc}"[:300], first_call_s=time.perf_counter() - t0)
    first = time.perf_counter() - t0
    after_setup = [] if res.setup else [res.allocations]
    c_times, py_times = [res.c_solve_s], [res.call_s]
    if req.timing:
        send(("first-call-done", first))
        timing = time_call(lambda: solver.solve(req.problem, layout, req.initvals), req.policy,
                           record=lambda r: (r.c_solve_s, r.call_s, r.allocations, r.setup))
        c_times = [c for c, _, _, _ in timing.records]
        py_times = [p for _, p, _, _ in timing.records]
        after_setup += [a for _, _, a, s in timing.records if not s]
    columns = {"c_solve_time_s": _median(c_times), "code_size_bytes": fp.code_bytes,
               "data_size_bytes": fp.data_bytes,
               "allocates_after_setup": (sum(after_setup) > 0) if after_setup else None}
    answer = Answer(problem=None, found=res.found, x=res.x, y=res.y, z=res.z, z_box=res.z_box, status=res.status,
                    iterations=res.iterations, update_kind="setup" if res.setup else "matrices",
                    warm_started=req.initvals is not None)
    return SolveReply(answer=answer, first_call_s=first, times_s=tuple(py_times) if req.timing else (),
                      solve_time_s=_median(c_times), native_setup=res.setup, columns=columns)
