"""A built C solver as a qpsolvers solver name, so the closed loop can run with it in the loop.

Layer: codegen (just above bench). :func:`register_c_solver` adds a name such as ``c-osqp-float32`` to
qpsolvers' registry (``solve_function``, ``available_solvers``, ``sparse_solvers``) in this process;
``RunOptions(solver=name)`` then drives the simulation with the compiled code. The controller
hands a solver only the ``qpsolvers.Problem``, so the decision layout is read back from the QP's
own structure (:func:`layout_of_problem`): each step's inputs are contiguous, a stance leg's 3
forces carry 4 friction rows, the 4 thrusts carry none. Which leg a force belongs to does not
change the QP, so stance legs are assigned to the first leg slots. This needs thrust enabled (the
thrust columns mark the step boundaries of the condensed QP).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import qpsolvers
import qpsolvers.solvers
import scipy.sparse as sp

from ..controller.mpc_qp import DecisionLayout, MPCConfig, decision_layout
from .project import built_project
from .runtime import CSolver

__all__ = ["register_c_solver", "unregister_c_solver", "register_solver_function", "layout_of_problem",
           "cached_layout_of_problem"]


def layout_of_problem(problem: qpsolvers.Problem, formulation: str, horizon: int) -> DecisionLayout:
    """A layout with the same variable structure as ``problem`` (an MPC QP built with thrust on).
    Raises ValueError when the structure cannot be read."""
    n = int(np.asarray(problem.q).size)
    offset = 12 * horizon if formulation == "sparse" else 0
    fx_cols: list[int] = []
    if problem.G is not None and problem.G.shape[0]:
        g = sp.csr_matrix(problem.G)
        for group in range(g.shape[0] // 4):
            cols = g[4 * group:4 * group + 4].indices
            fx_cols.append(int(cols.min()))
    force = np.zeros(n, dtype=bool)
    for c in fx_cols:
        force[c:c + 3] = True
    # Walk the input variables: per step, stance-leg triples then exactly 4 thrusts.
    schedule = np.zeros((horizon, 4), dtype=bool)
    pos = offset
    for k in range(horizon):
        legs = 0
        while pos < n and force[pos]:
            legs += 1
            pos += 3
        if legs > 4 or pos + 4 > n or force[pos:pos + 4].any():
            raise ValueError("QP structure is not an MPC QP with thrust enabled")
        schedule[k, :legs] = True
        pos += 4
    if pos != n:
        raise ValueError(f"QP has {n} variables, structure read accounts for {pos}")
    return decision_layout(schedule, MPCConfig(horizon=horizon, use_thrust=True), formulation)


def register_c_solver(solver: str, precision: str, formulation: str, horizon: int = 5,
                      profile: str = "default") -> str:
    """Build (cached) the C project and register it in qpsolvers under ``c-SOLVER-PRECISION``.
    Returns that name. The registered function returns a ``qpsolvers.Solution``."""
    name = f"c-{solver}-{precision}"
    c_solver = CSolver(built_project(solver, formulation, precision, horizon), profile)

    def solve(problem: qpsolvers.Problem, initvals: Any = None, verbose: bool = False,
              **kwargs: Any) -> qpsolvers.Solution:
        layout = cached_layout_of_problem(problem, formulation, horizon)
        res = c_solver.solve(problem, layout, None if initvals is None else np.asarray(initvals, dtype=float))
        sol = qpsolvers.Solution(problem)
        sol.found = res.found
        sol.x, sol.y, sol.z, sol.z_box = res.x, res.y, res.z, res.z_box
        sol.extras = {"status": res.status, "c_solve_s": res.c_solve_s, "iterations": res.iterations}
        return sol

    return register_solver_function(name, solve)


def register_solver_function(name: str, solve: Any) -> str:
    """Add ``solve(problem, initvals=None, verbose=False, **kwargs) -> qpsolvers.Solution`` to
    qpsolvers' registry (this process) under ``name``, as a solver taking sparse matrices (it gets the
    problem as the controller built it). Returns ``name``."""
    qpsolvers.solvers.solve_function[name] = solve
    if name not in qpsolvers.available_solvers:
        qpsolvers.available_solvers.append(name)
        qpsolvers.sparse_solvers.append(name)
    return name


def unregister_c_solver(name: str) -> None:
    """Remove a name added by :func:`register_c_solver` from qpsolvers' registry (this process)."""
    qpsolvers.solvers.solve_function.pop(name, None)
    for registry in (qpsolvers.available_solvers, qpsolvers.sparse_solvers):
        while name in registry:
            registry.remove(name)


def cached_layout_of_problem(problem: qpsolvers.Problem, formulation: str, horizon: int) -> DecisionLayout:
    """:func:`layout_of_problem`, cached by the QP's size and friction pattern (the same structures
    repeat with the gait)."""
    g = sp.csr_matrix(problem.G) if problem.G is not None else sp.csr_matrix((0, 0))
    key = (int(np.asarray(problem.q).size), g.shape[0], g.indices.tobytes())
    return _layout_cached(key, problem, formulation, horizon)


_CACHE: dict[tuple[Any, ...], DecisionLayout] = {}


def _layout_cached(key: tuple[Any, ...], problem: qpsolvers.Problem, formulation: str,
                   horizon: int) -> DecisionLayout:
    full = (*key, formulation, horizon)
    if full not in _CACHE:
        _CACHE[full] = layout_of_problem(problem, formulation, horizon)
    return _CACHE[full]

