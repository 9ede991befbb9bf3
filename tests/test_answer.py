"""One answer type: qpsolvers' residuals, the native backends and the worker all return it."""

from __future__ import annotations

import pickle

import numpy as np
import qpsolvers

from qpbench_husky.answer import Answer
from qpbench_husky.bench.native import native_backend
from qpbench_husky.bench.reference import reference_solution
from qpbench_husky.controller.solve import solve_checked
from replay_support import box_qp


def test_every_producer_returns_an_answer_with_its_own_residuals() -> None:
    problem, x_star, z_star = box_qp(np.array([0.5, 2.0, -1.0]))
    backend = native_backend("osqp")
    backend.setup(problem, "high_accuracy")
    answers = {"native": backend.solve(), "controller": solve_checked(problem, "quadprog").solution,
               "reference": reference_solution(problem).answer}
    for where, answer in answers.items():
        assert isinstance(answer, Answer), where
        assert answer.problem is problem, where
        np.testing.assert_allclose(answer.x, x_star, atol=1e-6, err_msg=where)
        # qpsolvers.Solution's own residuals, computed by the answer from its problem
        assert answer.primal_residual() < 1e-6 and answer.dual_residual() < 1e-6, where
        assert answer.duality_gap() < 1e-6, where
    assert answers["native"].update_kind == "setup" and answers["native"].solve_time_s > 0.0


def test_a_wrong_answer_shows_in_its_residuals() -> None:
    problem, x_star, _ = box_qp(np.array([0.5, 2.0, -1.0]))
    wrong = Answer(problem=problem, found=True, x=x_star + np.array([0.0, 0.5, 0.0]), z=np.zeros(3))
    assert wrong.primal_residual() == 0.5 and wrong.dual_residual() == 0.5  # x_1 = 1.5 > 1, P x + q = -0.5


def test_detached_answer_pickles_without_problem_or_extras() -> None:
    problem, _, _ = box_qp(np.array([0.5, 2.0, -1.0]))
    sol = qpsolvers.solve_problem(problem, "osqp")
    answer = Answer.from_solution(sol)
    assert answer.status == str(sol.extras["info"].status)[:80] and answer.extras is sol.extras
    copy = pickle.loads(pickle.dumps(answer.detached()))
    assert copy.problem is None and copy.extras == {} and answer.problem is problem
    np.testing.assert_array_equal(copy.x, answer.x)
