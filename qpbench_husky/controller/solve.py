"""Solving one MPC QP in the loop: any qpsolvers solver by name, checked, never crashing the sim
(layer: controller)."""

from __future__ import annotations

import functools
import logging
import time
import warnings
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..answer import Answer
from ..errors import MalformedAnswerError
from ..outcomes import FAILED, INACCURATE, SOLVED
from ..solvers import resolve_test_solver
from .lazy_kernels import build_kernels
from .mpc_qp import DecisionLayout
from .partial_qp import shift_states
from .types import SolveOutcome

__all__ = ["solve_checked", "as_solver_input", "shift_plan", "primal_violation"]

log = logging.getLogger(__name__)

#: In-loop acceptance: a solution whose constraints are violated by more than this (N, in the
#: problem's units) is rejected and the fallback used. Loose enough for first-order solvers at
#: their default tolerances, tight enough to catch a dropped constraint.
MAX_PRIMAL_VIOLATION = 1e-3


_NO_BOUND = np.zeros(0)
_DENSE_OR_NONE = (np.ndarray, type(None))


def primal_violation(problem: qpsolvers.Problem, x: np.ndarray) -> float:
    """Largest violation (inf-norm) of Gx <= h, Ax = b and lb <= x <= ub; NaN when x has a NaN or
    inf entry or a residual is NaN.

    Evaluated by compiled kernels (``build_kernels``: one call for dense or absent G and A,
    :func:`~.build_kernels.dense_primal_violation`; one pass per block for CSC matrices; no
    temporaries) for float64 arrays of matching shapes; anything else through numpy
    (:func:`_primal_violation_numpy`, whose value this is up to rounding)."""
    x = np.asarray(x)
    if x.dtype != np.float64 or x.ndim != 1:
        return _primal_violation_numpy(problem, x)
    n = x.shape[0]
    lb = _NO_BOUND if problem.lb is None else problem.lb
    ub = _NO_BOUND if problem.ub is None else problem.ub
    if not ((lb is _NO_BOUND or _is_vector(lb, n)) and (ub is _NO_BOUND or _is_vector(ub, n))):
        return _primal_violation_numpy(problem, x)
    inequalities, equalities = _checked_block(problem.G, problem.h, n), _checked_block(problem.A, problem.b, n)
    if inequalities is None or equalities is None:
        return _primal_violation_numpy(problem, x)
    k = build_kernels()
    (g, h), (a, b) = inequalities, equalities
    if type(g) is np.ndarray and type(a) is np.ndarray:  # the dense formulation: one call
        return float(k.dense_primal_violation(x, lb, ub, g, h, a, b))
    worst = k.box_violation(x, lb, ub, 0.0)
    for (m, v), equality in ((inequalities, False), (equalities, True)):
        if type(m) is np.ndarray:
            worst = k.max_violation_dense(m, x, v, equality, worst)
        else:
            worst = k.max_violation_csc(m.data, m.indices, m.indptr, x, v, equality, worst)
    return float(worst)


def _checked_block(m: Any, v: Any, n: int) -> tuple[Any, np.ndarray] | None:
    """(matrix, rhs) of one constraint block as the violation kernels take it: a float64 dense or
    CSC ``m`` (rows, n) with a float64 ``v`` (rows,); an absent block (either None) as zero rows.
    None when the block is something else (the numpy path handles it)."""
    if m is None or v is None:
        return _no_rows(n)
    if type(v) is not np.ndarray or v.dtype != np.float64 or v.ndim != 1 or m.shape != (v.shape[0], n) \
            or m.dtype != np.float64:
        return None
    if type(m) is np.ndarray or sp.isspmatrix_csc(m):
        return m, v
    return None


@functools.cache
def _no_rows(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A (0, n) matrix and a (0,) right-hand side: an absent constraint block."""
    return np.zeros((0, n)), np.zeros(0)


def _is_vector(a: object, n: int) -> bool:
    """Whether ``a`` is a float64 ndarray of shape (n,) (what the violation kernels take)."""
    return type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (n,)


def _primal_violation_numpy(problem: qpsolvers.Problem, x: np.ndarray) -> float:
    """:func:`primal_violation` in numpy, for any matrix type qpsolvers accepts."""
    if not np.all(np.isfinite(x)):
        return float("nan")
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
    if solver in qpsolvers.sparse_solvers:
        return problem
    if type(problem.P) in _DENSE_OR_NONE and type(problem.G) in _DENSE_OR_NONE and type(problem.A) in _DENSE_OR_NONE:
        return problem  # what has_sparse says, without its isinstance checks against scipy's classes
    if not problem.has_sparse:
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
            if ":" in solver:  # "module:function" test solver: f(problem, initvals=None, **kwargs)
                sol = resolve_test_solver(solver)(problem_in, initvals=initvals, **(settings or {}))
            else:
                sol = qpsolvers.solve_problem(problem_in, solver, initvals=initvals, **(settings or {}))
    except Exception as exc:  # noqa: BLE001 - any solver error is an outcome, recorded with its text
        elapsed = time.perf_counter() - t0
        log.debug("solver %s raised %s", solver, exc)
        return SolveOutcome(None, FAILED, elapsed, False, f"{type(exc).__name__}: {exc}")
    elapsed = time.perf_counter() - t0
    if sol is not None:
        try:
            sol = Answer.from_solution(sol)
        except MalformedAnswerError as exc:  # not an answer at all: nothing a controller could apply
            return SolveOutcome(None, FAILED, elapsed, False, str(exc))
    if sol is None or sol.x is None or not sol.found:
        return SolveOutcome(sol, FAILED, elapsed, False, "solver returned no solution")
    viol = primal_violation(problem, sol.x)  # NaN for a NaN/inf entry of x (or a NaN residual)
    if viol != viol and not np.all(np.isfinite(sol.x)):
        return SolveOutcome(sol, FAILED, elapsed, False, "solution has NaN or inf")
    if not viol <= MAX_PRIMAL_VIOLATION:  # also rejects a NaN residual
        return SolveOutcome(sol, INACCURATE, elapsed, False, f"constraint violation {viol:.2e}")
    return SolveOutcome(sol, SOLVED, elapsed, False, None)


def shift_plan(inputs_prev: np.ndarray, states_prev: np.ndarray | None, layout: DecisionLayout) -> np.ndarray:
    """Warm start for the next QP: the previous plan shifted one step (last step repeated), mapped
    into ``layout``. ``inputs_prev`` (N, 16) and, for a formulation with state variables, the
    previous plan's ``states_prev`` (len(layout.state_steps), 12), shifted by
    :func:`~.partial_qp.shift_states`."""
    u = np.concatenate([inputs_prev[1:], inputs_prev[-1:]])
    z = np.zeros(layout.n_var)
    for k in range(layout.horizon):
        cols = layout.active_cols[k]
        z[layout.input_index[k, cols]] = u[k, cols]
    if layout.state_steps and states_prev is not None:
        z[:layout.input_offset] = shift_states(states_prev, layout.state_steps).reshape(-1)
    return z
