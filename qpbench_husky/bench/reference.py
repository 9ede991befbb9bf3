"""Reference solution of a QP: tight-tolerance solves by several solvers that must agree.

Candidates (through qpsolvers, in order of preference): quadprog and DAQP (dual active-set methods,
exact up to rounding when P is positive definite), then Clarabel, ProxQP and PIQP at 1e-10 absolute
tolerances with relative ones 0. Dense-only solvers get a dense copy of a sparse problem.

A candidate counts when the solver says found, ``x`` is finite and our own KKT check gives absolute
residuals (primal, dual, gap, dual infeasibility) <= 1e-6. Two candidates *agree* when

* ``|cost_1 - cost_2| <= 1e-7 * max(1, |cost_1|, |cost_2|)`` and
* ``||x_1 - x_2||_inf <= 1e-6 * max(1, ||x_1||_inf, ||x_2||_inf)``.

The reference is the preferred candidate of the largest group agreeing with one member (ties go to
the preferred solver); it needs at least two solvers (``status="agreed"``). Otherwise
``disagreement=True`` (``status="disagreement"``: the best-KKT candidate is returned but is not
trusted for cost checks), or the problem has no optimum: ``"nonconvex"`` (P has a negative
eigenvalue), ``"infeasible"`` / ``"unbounded"`` (Clarabel or ProxQP certify it), ``"no-solution"``.

:func:`reference_solution` is a pure function of the problem data; :func:`problem_digest` gives a
key for caching it.

Layer: bench.
"""

from __future__ import annotations

import hashlib
import logging
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as spa

from ..answer import Answer
from .convexity import detect_nonconvex
from .kkt import KKTReport, kkt_residuals

__all__ = ["ReferenceSolution", "reference_solution", "problem_digest", "REFERENCE_SOLVERS",
           "REFERENCE_SETTINGS", "COST_RTOL", "X_RTOL", "agree"]

_LOG = logging.getLogger(__name__)

#: Relative agreement tolerance on the cost (floor 1).
COST_RTOL = 1e-7
#: Relative agreement tolerance on x, infinity norm (floor 1).
X_RTOL = 1e-6
#: Absolute KKT residual a candidate must reach to count.
CANDIDATE_KKT_TOL = 1e-6
#: Largest problem handed to dense-only solvers as a dense copy.
_MAX_DENSE_N = 3000

_TIGHT = 1e-10
#: Candidate solvers in order of preference, with their tight settings.
REFERENCE_SETTINGS: dict[str, dict[str, Any]] = {
    "quadprog": {},
    "daqp": {"primal_tol": 1e-12, "dual_tol": 1e-12},
    "clarabel": {"tol_feas": _TIGHT, "tol_gap_abs": _TIGHT, "tol_gap_rel": 0.0, "max_iter": 500},
    "proxqp": {"eps_abs": _TIGHT, "eps_rel": 0.0, "eps_duality_gap_abs": _TIGHT, "eps_duality_gap_rel": 0.0,
               "check_duality_gap": True, "max_iter": 100_000},
    "piqp": {"eps_abs": _TIGHT, "eps_rel": 0.0, "eps_duality_gap_abs": _TIGHT, "eps_duality_gap_rel": 0.0,
             "check_duality_gap": True, "max_iter": 500},
}
REFERENCE_SOLVERS: tuple[str, ...] = tuple(REFERENCE_SETTINGS)
_DENSE_ONLY = ("quadprog", "daqp")


@dataclass(frozen=True)
class ReferenceSolution:
    """Reference answer of one QP: ``answer`` the chosen candidate's
    :class:`~qpbench_husky.answer.Answer` (None when there is no solution), read through ``x`` (n,),
    multipliers ``y`` (m_eq,), ``z`` (m_in,), ``z_box`` (n,) in qpsolvers' convention;
    ``cost = 0.5 x'Px + q'x``.
    ``status`` is "agreed", "disagreement", "nonconvex", "infeasible", "unbounded" or "no-solution".
    ``same_cost_other_x`` lists candidates at the reference's cost (within 1e-7) with a different x:
    the minimiser is then likely not unique (singular P), and x-based errors such as |delta u_0|
    measure a choice among optimal solutions."""

    answer: Answer | None
    cost: float | None
    solvers_agreeing: list[str]
    disagreement: bool
    note: str
    status: str = "agreed"
    dissenting: list[str] = field(default_factory=list)
    candidate_costs: dict[str, float] = field(default_factory=dict)
    kkt: KKTReport | None = None
    same_cost_other_x: list[str] = field(default_factory=list)

    @property
    def x(self) -> np.ndarray | None:
        """Primal reference, (n,), or None."""
        return None if self.answer is None else self.answer.x

    @property
    def y(self) -> np.ndarray | None:
        """Equality multipliers, (m_eq,), or None."""
        return None if self.answer is None else self.answer.y

    @property
    def z(self) -> np.ndarray | None:
        """Inequality multipliers, (m_in,), or None."""
        return None if self.answer is None else self.answer.z

    @property
    def z_box(self) -> np.ndarray | None:
        """Box multipliers, (n,), or None."""
        return None if self.answer is None else self.answer.z_box

    @property
    def reliable(self) -> bool:
        """True when at least two solvers agree on it (safe for cost and |delta u_0| checks)."""
        return self.status == "agreed"

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (no arrays)."""
        return {"status": self.status, "cost": self.cost, "solvers_agreeing": list(self.solvers_agreeing),
                "dissenting": list(self.dissenting), "disagreement": self.disagreement, "note": self.note,
                "candidate_costs": dict(self.candidate_costs), "same_cost_other_x": list(self.same_cost_other_x)}


@dataclass(frozen=True)
class _Candidate:
    solver: str
    solution: qpsolvers.Solution
    kkt: KKTReport


def problem_digest(problem: qpsolvers.Problem) -> str:
    """SHA-256 of the problem data (matrices as dense-equivalent bytes of their stored form): a cache key."""
    digest = hashlib.sha256()
    for name in ("P", "q", "G", "h", "A", "b", "lb", "ub"):
        value = getattr(problem, name)
        digest.update(name.encode())
        if value is None:
            digest.update(b"none")
        elif spa.issparse(value):
            csc = spa.csc_matrix(value)
            csc.sum_duplicates()
            for part in (np.asarray(csc.shape), csc.indptr, csc.indices, csc.data):
                digest.update(np.ascontiguousarray(part).tobytes())
        else:
            array = np.ascontiguousarray(np.asarray(value, dtype=float))
            digest.update(np.asarray(array.shape).tobytes())
            digest.update(array.tobytes())
    return digest.hexdigest()


def agree(cost_1: float, x_1: np.ndarray, cost_2: float, x_2: np.ndarray) -> bool:
    """The agreement rule of the module docstring."""
    cost_ok = abs(cost_1 - cost_2) <= COST_RTOL * max(1.0, abs(cost_1), abs(cost_2))
    scale = max(1.0, float(np.max(np.abs(x_1), initial=0.0)), float(np.max(np.abs(x_2), initial=0.0)))
    return bool(cost_ok and float(np.max(np.abs(x_1 - x_2), initial=0.0)) <= X_RTOL * scale)


def _dense_copy(problem: qpsolvers.Problem) -> qpsolvers.Problem:
    def dense(M: Any) -> Any:
        return M.toarray() if spa.issparse(M) else M

    return qpsolvers.Problem(dense(problem.P), problem.q, dense(problem.G), problem.h, dense(problem.A),
                             problem.b, problem.lb, problem.ub)


def _infeasibility_verdict(solution: qpsolvers.Solution) -> str | None:
    """'infeasible' / 'unbounded' when Clarabel or ProxQP certified it, else None."""
    status = solution.extras.get("status")
    if status is None and "info" in solution.extras:
        status = getattr(solution.extras["info"], "status", None)
    text = str(status)
    if "PrimalInfeasible" in text or "PRIMAL_INFEASIBLE" in text:
        return "infeasible"
    if "DualInfeasible" in text or "DUAL_INFEASIBLE" in text:
        return "unbounded"
    return None


def reference_solution(problem: qpsolvers.Problem) -> ReferenceSolution:
    """Reference solution of a QP, by the rule of the module docstring.

    Parameters
    ----------
    problem : qpsolvers.Problem
        The QP (dense-only candidates get a dense copy of a sparse one).

    Returns
    -------
    ReferenceSolution
        The agreed answer (``status`` "agreed", ``reliable`` True), the best-KKT candidate
        ("disagreement"), or no answer ("nonconvex", "infeasible", "unbounded", "no-solution").
    """
    if detect_nonconvex(problem):
        return ReferenceSolution(None, None, [], False,
                                 "P has a negative eigenvalue: non-convex, no reference", status="nonconvex")
    candidates: list[_Candidate] = []
    verdicts: dict[str, str] = {}
    failures: list[str] = []
    dense_problem = None
    for solver in REFERENCE_SOLVERS:
        if solver not in qpsolvers.available_solvers:
            continue
        target = problem
        if solver in _DENSE_ONLY and problem.has_sparse:
            if problem.P.shape[0] > _MAX_DENSE_N:
                continue
            if dense_problem is None:
                dense_problem = _dense_copy(problem)
            target = dense_problem
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # conversion and status warnings: we check ourselves
                solution = qpsolvers.solve_problem(target, solver=solver, **REFERENCE_SETTINGS[solver])
        except (qpsolvers.QPError, ValueError, ArithmeticError, RuntimeError, np.linalg.LinAlgError) as exc:
            failures.append(f"{solver}: {type(exc).__name__} ({str(exc)[:60]})")
            _LOG.debug("reference candidate %s raised %r", solver, exc)
            continue
        verdict = _infeasibility_verdict(solution)
        if verdict:
            verdicts[solver] = verdict
        if not solution.found:
            failures.append(f"{solver}: not found")
            continue
        report = kkt_residuals(problem, solution.x, solution.y, solution.z, solution.z_box)
        if not (report.x_finite and report.max_residual() <= CANDIDATE_KKT_TOL):
            failures.append(f"{solver}: KKT max residual {report.max_residual():.1e}")
            continue
        candidates.append(_Candidate(solver, solution, report))
    costs = {c.solver: c.kkt.cost for c in candidates}
    if not candidates:
        status = "no-solution"
        for verdict in ("infeasible", "unbounded"):
            if verdict in verdicts.values():
                status = verdict
        by = ", ".join(s for s, v in verdicts.items() if v == status)
        note = f"{status} (certified by {by})" if by else "no candidate solved: " + "; ".join(failures)
        return ReferenceSolution(None, None, [], status == "no-solution", note, status=status)

    groups = []
    for anchor in candidates:
        members = [c for c in candidates
                   if c is anchor or agree(anchor.kkt.cost, anchor.solution.x, c.kkt.cost, c.solution.x)]
        groups.append((anchor, members))
    anchor, members = max(groups, key=lambda g: len(g[1]))  # max keeps the first (preferred) on ties
    others = [c.solver for c in candidates if c not in members]
    # Same optimal cost, different x: with a singular P the minimiser need not be unique.
    same_cost = [c.solver for c in candidates if c not in members and abs(c.kkt.cost - anchor.kkt.cost)
                 <= COST_RTOL * max(1.0, abs(c.kkt.cost), abs(anchor.kkt.cost))]
    if len(members) >= 2:
        status, chosen = "agreed", anchor
        note = f"{', '.join(c.solver for c in members)} agree"
        if others:
            note += f"; {', '.join(others)} differ"
        if same_cost:
            note += f" ({', '.join(same_cost)} at the same cost: minimiser not unique?)"
    else:
        status = "disagreement"
        chosen = min(candidates, key=lambda c: c.kkt.max_residual())
        note = "no two solvers agree; costs " + ", ".join(f"{s}={v:.10g}" for s, v in costs.items())
    if failures:
        note += "; " + "; ".join(failures)
    sol = chosen.solution

    def array(v: Any) -> np.ndarray | None:
        return None if v is None else np.array(v, dtype=float)

    # The chosen answer without the solver's raw extras (solver objects that need not pickle), to
    # the original problem (dense-only candidates solved a dense copy).
    answer = Answer(problem=problem, found=sol.found, obj=chosen.kkt.cost, x=array(sol.x), y=array(sol.y),
                    z=array(sol.z), z_box=array(sol.z_box), build_time=sol.build_time,
                    solve_time=sol.solve_time, status=f"reference: {chosen.solver}")
    return ReferenceSolution(
        answer=answer, cost=chosen.kkt.cost,
        solvers_agreeing=[c.solver for c in members] if status == "agreed" else [],
        disagreement=status != "agreed", note=note, status=status,
        dissenting=others if status == "agreed" else [c.solver for c in candidates],
        candidate_costs=costs, kkt=chosen.kkt, same_cost_other_x=same_cost)
