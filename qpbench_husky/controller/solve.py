"""Solving one MPC QP in the loop: any qpsolvers solver by name, checked, never crashing the sim
(layer: controller)."""

from __future__ import annotations

import logging
import time
import warnings
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..answer import Answer
from ..outcomes import FAILED, INACCURATE, SOLVED
from .mpc_qp import DecisionLayout
from .types import SolveOutcome

__all__ = ["solve_checked", "as_solver_input", "shift_plan", "primal_violation"]

log = logging.getLogger(__name__)

#: In-loop acceptance: a solution whose constraints are violated by more than this (N, in the
#: problem's units) is rejected and the fallback used. Loose enough for first-order solvers at
#: their default tolerances, tight enough to catch a dropped constraint.
MAX_PRIMAL_VIOLATION = 1e-3


def primal_violation(problem: qpsolvers.Problem, x: np.ndarray) -> float:
    """Largest violation (inf-norm) of Gx <= h, Ax = b and lb <= x <= ub."""
    worst = 0.0
    if problem.G is not None and problem.h is not None and problem.h.size:
        worst = max(worst, float(np.max(problem.G @ x - problem.h)))
    if problem.A is not None and problem.b is not None and problem.b.size:
        worst = max(worst, float(np.max(np.abs(problem.A @ x - problem.b))))
    if problem.lb is not None:
        worst = max(worst, float(np.max(problem.lb - x)))
    if problem.ub is not None:
        worst = max(worst, float(np.max(x - problem.ub)))
    return worst


def as_solver_input(problem: qpsolvers.Problem, solver: str) -> qpsolvers.Problem:
    """The problem in the matrix type ``solver`` accepts: solvers that take only dense matrices
    (quadprog, daqp) get the sparse formulation's CSC matrices as dense arrays; qpsolvers would
    refuse them. Anything else is returned unchanged."""
    if solver in qpsolvers.sparse_solvers or not problem.has_sparse:
        return problem
    dense = [m.toarray() if sp.issparse(m) else m for m in (problem.P, problem.G, problem.A)]
    return qpsolvers.Problem(dense[0], problem.q, dense[1], problem.h, dense[2], problem.b, problem.lb, problem.ub)


def solve_checked(problem: qpsolvers.Problem, solver: str, initvals: np.ndarray | None = None,
                  settings: dict[str, Any] | None = None) -> SolveOutcome:
    """Solve through ``qpsolvers.solve_problem`` and check the answer ourselves.

    The problem is first put in a matrix type the solver accepts (:func:`as_solver_input`); that
    conversion is not part of ``solve_time_s``.

    Returns an outcome (:mod:`qpbench_husky.outcomes`) whose status is "solved" only if the solver
    returned a finite x that satisfies the constraints within :data:`MAX_PRIMAL_VIOLATION`;
    "inaccurate" when it claimed a finite solution that violates them, "failed" when it raised,
    claimed none, or gave NaN/inf entries (``error`` says which). ``used_fallback`` is left False: the caller
    decides what to apply when the status is not "solved".
    """
    problem_in = as_solver_input(problem, solver)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # qpsolvers warns on every dense->sparse conversion; the formulations are chosen on purpose.
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem_in, solver, initvals=initvals, **(settings or {}))
    except Exception as exc:  # noqa: BLE001 - any solver error is an outcome, recorded with its text
        elapsed = time.perf_counter() - t0
        log.debug("solver %s raised %s", solver, exc)
        return SolveOutcome(None, FAILED, elapsed, False, f"{type(exc).__name__}: {exc}")
    elapsed = time.perf_counter() - t0
    if sol is not None:
        sol = Answer.from_solution(sol)
    if sol is None or sol.x is None or not sol.found:
        return SolveOutcome(sol, FAILED, elapsed, False, "solver returned no solution")
    if not np.all(np.isfinite(sol.x)):
        return SolveOutcome(sol, FAILED, elapsed, False, "solution has NaN or inf")
    viol = primal_violation(problem, sol.x)
    if viol > MAX_PRIMAL_VIOLATION:
        return SolveOutcome(sol, INACCURATE, elapsed, False, f"constraint violation {viol:.2e}")
    return SolveOutcome(sol, SOLVED, elapsed, False, None)


def shift_plan(inputs_prev: np.ndarray, states_prev: np.ndarray | None, layout: DecisionLayout) -> np.ndarray:
    """Warm start for the next QP: the previous plan shifted one step (last step repeated), mapped
    into ``layout``. ``inputs_prev`` (N, 16) and, for the sparse formulation, ``states_prev`` (N, 12)."""
    u = np.concatenate([inputs_prev[1:], inputs_prev[-1:]])
    z = np.zeros(layout.n_var)
    for k in range(layout.horizon):
        cols = layout.active_cols[k]
        z[layout.input_index[k, cols]] = u[k, cols]
    if layout.formulation == "sparse" and states_prev is not None:
        z[:layout.input_offset] = np.concatenate([states_prev[1:], states_prev[-1:]]).reshape(-1)
    return z
