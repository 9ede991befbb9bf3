"""Reference solutions: agreement of several tight solves, and problems without an optimum."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as spa

from qpbench_husky.bench import reference as reference_module
from qpbench_husky.bench.reference import agree, problem_digest, reference_solution
from replay_support import FOREIGN_DIR, requires_foreign


def box_qp() -> qpsolvers.Problem:
    """x* = (0.5, 1, -1), cost -9.25 (see tests/test_kkt.py for the derivation)."""
    return qpsolvers.Problem(np.diag([2.0, 4.0, 1.0]), np.array([-2.0, -8.0, 3.0]),
                             lb=np.array([-1.0, -1.0, -1.0]), ub=np.array([0.5, 1.0, 1.0]))


def test_reference_of_a_known_qp_is_agreed_and_exact() -> None:
    ref = reference_solution(box_qp())
    assert ref.status == "agreed" and ref.reliable and not ref.disagreement
    assert len(ref.solvers_agreeing) >= 2
    assert ref.solvers_agreeing[0] == "quadprog"  # preferred: exact active-set solution
    np.testing.assert_allclose(ref.x, [0.5, 1.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(ref.z_box, [1.0, 4.0, -2.0], atol=1e-8)
    assert ref.cost == pytest.approx(-9.25, abs=1e-9)
    assert ref.kkt is not None and ref.kkt.max_residual() < 1e-9


def test_sparse_problem_gets_dense_copies_for_dense_only_solvers() -> None:
    dense = box_qp()
    sparse = qpsolvers.Problem(spa.csc_matrix(dense.P), dense.q, lb=dense.lb, ub=dense.ub)
    ref = reference_solution(sparse)
    assert ref.status == "agreed" and "quadprog" in ref.solvers_agreeing and "daqp" in ref.solvers_agreeing
    np.testing.assert_allclose(ref.x, [0.5, 1.0, -1.0], atol=1e-9)


def test_reference_is_a_pure_function_with_a_digest_key() -> None:
    a, b = reference_solution(box_qp()), reference_solution(box_qp())
    np.testing.assert_array_equal(a.x, b.x)
    assert a.to_dict() == b.to_dict()
    assert problem_digest(box_qp()) == problem_digest(box_qp())
    other = box_qp()
    other.q = other.q + np.array([0.0, 0.0, 1e-12])
    assert problem_digest(other) != problem_digest(box_qp())


def test_nonconvex_problem_has_no_reference() -> None:
    problem = qpsolvers.Problem(np.diag([1.0, -1.0]), np.zeros(2), lb=-np.ones(2), ub=np.ones(2))
    ref = reference_solution(problem)
    assert ref.status == "nonconvex" and ref.x is None and not ref.reliable


def test_infeasible_problem_is_certified() -> None:
    # x <= -1 and -x <= -1 (x >= 1)
    problem = qpsolvers.Problem(np.eye(1), np.zeros(1), G=np.array([[1.0], [-1.0]]), h=np.array([-1.0, -1.0]))
    ref = reference_solution(problem)
    assert ref.status == "infeasible" and ref.x is None and not ref.disagreement
    assert "certified" in ref.note


def test_unbounded_problem_is_certified() -> None:
    # P = diag(1, 0), q = (0, -1): cost -> -inf as x2 -> +inf, nothing bounds x2.
    problem = qpsolvers.Problem(np.diag([1.0, 0.0]), np.array([0.0, -1.0]), G=np.array([[1.0, 0.0]]),
                                h=np.array([1.0]))
    ref = reference_solution(problem)
    assert ref.status == "unbounded" and ref.x is None


def test_agreement_rule() -> None:
    x = np.array([100.0, -50.0])
    assert agree(1.0, x, 1.0 + 5e-8, x + 5e-5)  # x within 1e-6 * 100
    assert not agree(1.0, x, 1.0 + 5e-7, x)  # cost differs by more than 1e-7
    assert not agree(1.0, x, 1.0, x + 2e-4)  # x differs by more than 1e-6 * 100


def test_single_trustworthy_solver_is_flagged_as_disagreement(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only quadprog returns the right answer; every other candidate returns a shifted x."""
    real_solve = qpsolvers.solve_problem

    def fake_solve(problem: qpsolvers.Problem, solver: str, **kwargs: object) -> qpsolvers.Solution:
        solution = real_solve(problem, solver=solver, **kwargs)
        if solver != "quadprog" and solution.x is not None:
            solution.x = solution.x + 1e-3
        return solution

    monkeypatch.setattr(reference_module.qpsolvers, "solve_problem", fake_solve)
    ref = reference_solution(box_qp())
    assert ref.disagreement and ref.status == "disagreement" and not ref.reliable
    assert ref.solvers_agreeing == []
    np.testing.assert_allclose(ref.x, [0.5, 1.0, -1.0], atol=1e-9)  # the best-KKT candidate
    assert "KKT" in ref.note


@requires_foreign
def test_foreign_problems_have_agreed_references() -> None:
    for path in sorted(FOREIGN_DIR.glob("LIPMWALK*.npz")):
        ref = reference_solution(qpsolvers.Problem.load(str(path)))
        assert ref.status == "agreed", (path.name, ref.note)
        assert len(ref.solvers_agreeing) >= 2


def test_same_cost_different_x_is_noted(monkeypatch: pytest.MonkeyPatch) -> None:
    """min (x1 + x2 - 1)^2 / 2 has a line of minimisers; make one candidate return another point of it."""
    problem = qpsolvers.Problem(np.ones((2, 2)), np.array([-1.0, -1.0]), lb=np.zeros(2), ub=np.ones(2))
    real_solve = qpsolvers.solve_problem

    def fake_solve(p: qpsolvers.Problem, solver: str, **kwargs: object) -> qpsolvers.Solution:
        solution = real_solve(p, solver=solver, **kwargs)
        if solver == "piqp" and solution.x is not None:
            solution.x = np.array([0.25, 0.75]) if solution.x[0] > 0.3 else np.array([0.5, 0.5])
        return solution

    monkeypatch.setattr(reference_module.qpsolvers, "solve_problem", fake_solve)
    ref = reference_solution(problem)
    assert ref.status == "agreed"
    assert ref.cost == pytest.approx(-0.5, abs=1e-9)
    assert ref.same_cost_other_x == ["piqp"] and "not unique" in ref.note
