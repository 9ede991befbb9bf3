"""Outcome classification: found-but-wrong answers, NaN answers, profiles, first-input error."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as spa

from qpbench_husky.bench.classify import Tolerance, classify, cost_error, first_input_error_n
from qpbench_husky.bench.convexity import detect_nonconvex
from qpbench_husky.bench.kkt import kkt_residuals
from qpbench_husky.bench.profiles import PROFILES, UnknownProfileError
from qpbench_husky.bench.reference import reference_solution
from qpbench_husky.errors import DatasetError, InputError


@pytest.fixture(scope="module")
def box() -> tuple[qpsolvers.Problem, object]:
    """The box QP of tests/test_kkt.py and its reference (x* = (0.5, 1, -1))."""
    problem = qpsolvers.Problem(np.diag([2.0, 4.0, 1.0]), np.array([-2.0, -8.0, 3.0]),
                                lb=np.array([-1.0, -1.0, -1.0]), ub=np.array([0.5, 1.0, 1.0]))
    return problem, reference_solution(problem)


def test_correct_answer_is_solved_at_every_profile(box) -> None:
    problem, ref = box
    kkt = kkt_residuals(problem, ref.x, ref.y, ref.z, ref.z_box)
    for profile in PROFILES:
        assert classify(True, ref.x, kkt, ref, profile) == "solved"


def test_wrong_answer_flagged_found_is_inaccurate(box) -> None:
    """A fake solver claims found for a point 0.1 off in x0 (feasible, not optimal)."""
    problem, ref = box
    x = ref.x + np.array([-0.1, 0.0, 0.0])
    kkt = kkt_residuals(problem, x, z_box=ref.z_box)
    assert classify(True, x, kkt, ref, "default") == "solved"  # within the default tolerance of 1 ...
    assert classify(True, x, kkt, ref, "low_accuracy") == "inaccurate"  # ... not within 1e-3


def test_found_answer_with_wrong_cost_is_inaccurate(box) -> None:
    problem, ref = box
    kkt = kkt_residuals(problem, ref.x, ref.y, ref.z, ref.z_box)
    off = dataclasses.replace(ref, cost=ref.cost + 20.0)  # 20 > 1 * max(1, |cost|)
    assert classify(True, ref.x, kkt, off, "default") == "inaccurate"
    unreliable = dataclasses.replace(off, status="disagreement", disagreement=True)
    assert classify(True, ref.x, kkt, unreliable, "default") == "solved"  # no cost check then


def test_cost_error_against_reference(box) -> None:
    _problem, ref = box  # cost -9.25
    absolute, relative = cost_error(-9.0, ref)
    assert absolute == pytest.approx(0.25, abs=1e-9) and relative == pytest.approx(0.25 / 9.25, abs=1e-9)
    unreliable = dataclasses.replace(ref, status="disagreement", disagreement=True)
    assert all(np.isnan(v) for v in cost_error(-9.0, unreliable))
    assert all(np.isnan(v) for v in cost_error(-9.0, None))


# found=True with a NaN x is invalid output: failed, like no answer at all
@pytest.mark.parametrize("found, expected", [(True, "failed"), (False, "failed")])
def test_nan_answer_is_never_solved(box, found: bool, expected: str) -> None:
    problem, ref = box
    x = np.array([0.5, np.nan, -1.0])
    kkt = kkt_residuals(problem, x, z_box=ref.z_box)
    for profile in PROFILES:
        assert classify(found, x, kkt, ref, profile) == expected
    assert classify(found, None, None, ref, "default") == expected


def test_failures_and_infeasibility_reports(box) -> None:
    problem, ref = box
    kkt = kkt_residuals(problem, ref.x, ref.y, ref.z, ref.z_box)
    assert classify(True, ref.x, kkt, ref, "default", exception=RuntimeError("boom")) == "failed"
    assert classify(False, None, None, ref, "default", reported_infeasible=True) == "infeasible-reported"
    assert classify(False, ref.x, kkt, ref, "default") == "failed"


def test_found_answer_to_a_problem_without_optimum_is_inaccurate() -> None:
    problem = qpsolvers.Problem(np.diag([1.0, -1.0]), np.zeros(2), lb=-np.ones(2), ub=np.ones(2))
    ref = reference_solution(problem)
    x = np.zeros(2)  # a stationary point, not a minimum
    kkt = kkt_residuals(problem, x, z_box=np.zeros(2))
    assert kkt.max_residual() == 0.0
    assert classify(True, x, kkt, ref, "high_accuracy") == "inaccurate"


def test_tolerance_is_strict_like_qpbenchmark(box) -> None:
    problem, ref = box
    x = ref.x + np.array([-1e-3, 0.0, 0.0])  # primal residual 0 (inside), dual residual 2e-3 exactly
    kkt = kkt_residuals(problem, x, z_box=ref.z_box)
    assert kkt.dual_residual == pytest.approx(2e-3)
    assert classify(True, x, kkt, ref, Tolerance.uniform(kkt.dual_residual)) == "inaccurate"
    assert classify(True, x, kkt, ref, 2.0 * kkt.dual_residual) == "solved"


def test_unknown_profile_is_an_input_error(box) -> None:
    problem, ref = box
    with pytest.raises(UnknownProfileError, match="unknown settings profile 'ultra'") as info:
        classify(True, ref.x, None, ref, "ultra")
    assert isinstance(info.value, InputError)


def test_first_input_error_in_newtons() -> None:
    x_ref = np.arange(20, dtype=float)
    x = x_ref.copy()
    x[3] += 2.5  # an input entry
    x[19] += 100.0  # not a first-step input
    index = np.full(16, -1)
    index[:10] = np.arange(10)  # inputs 10..15 eliminated (zero in both)
    assert first_input_error_n(x, x_ref, index) == pytest.approx(2.5)
    assert first_input_error_n(x_ref, x_ref, index) == 0.0
    assert first_input_error_n(None, x_ref, index) == np.inf
    assert first_input_error_n(np.full(20, np.nan), x_ref, index) == np.inf
    assert np.isnan(first_input_error_n(x, x_ref, None))  # foreign datasets: no index
    with pytest.raises(DatasetError, match="out of range"):
        first_input_error_n(x, x_ref, np.full(16, 25))


def test_detect_nonconvex() -> None:
    psd = qpsolvers.Problem(np.diag([1.0, 0.0]), np.zeros(2))
    indefinite = qpsolvers.Problem(np.array([[1.0, 2.0], [2.0, 1.0]]), np.zeros(2))  # eigenvalues 3, -1
    assert not detect_nonconvex(psd)
    assert detect_nonconvex(indefinite)
    assert detect_nonconvex(qpsolvers.Problem(spa.csc_matrix(indefinite.P), np.zeros(2)))
    # Skew part does not count: (P + P')/2 = I.
    assert not detect_nonconvex(qpsolvers.Problem(np.array([[1.0, 5.0], [-5.0, 1.0]]), np.zeros(2)))
