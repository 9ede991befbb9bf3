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


# -- the rule's edges, one by one (mutation testing: scripts/mutation.py) ---------------------------

def _report(**changes: float) -> object:
    """A KKT report of a finite x with every residual 0 and cost 1, then ``changes``."""
    from qpbench_husky.bench.kkt import KKTReport

    fields = dict(primal_residual=0.0, dual_residual=0.0, duality_gap=0.0, dual_infeasibility=0.0,
                  primal_residual_scaled=0.0, dual_residual_scaled=0.0, duality_gap_scaled=0.0, cost=1.0,
                  duals_estimated=False, x_finite=True)
    return KKTReport(**{**fields, **changes})


@pytest.mark.parametrize("field", ["primal_residual", "dual_residual", "duality_gap", "dual_infeasibility"])
def test_a_residual_equal_to_the_tolerance_is_not_within_it(field: str) -> None:
    """qpbenchmark's rule is strict: r < tol. Just below is solved, equal is inaccurate."""
    tol = Tolerance(primal=1e-3, dual=1e-3, gap=1e-3, cost=1e-3)
    assert classify(True, [0.0], _report(**{field: 0.999e-3}), None, tol) == "solved"
    assert classify(True, [0.0], _report(**{field: 1e-3}), None, tol) == "inaccurate"


def test_the_cost_check_is_inclusive_and_relative_to_at_least_one(box) -> None:
    _, ref = box
    half = dataclasses.replace(ref, cost=0.5)  # |cost_ref| < 1: the bound is tol x 1
    tol = Tolerance.uniform(0.5)
    assert classify(True, [0.0], _report(cost=1.0), half, tol) == "solved"  # |1.0 - 0.5| = 0.5 <= 0.5
    assert classify(True, [0.0], _report(cost=1.01), half, tol) == "inaccurate"
    big = dataclasses.replace(ref, cost=-40.0)  # relative: tol x 40
    assert classify(True, [0.0], _report(cost=-20.5), big, tol) == "solved"
    assert classify(True, [0.0], _report(cost=-19.5), big, tol) == "inaccurate"


def test_an_answer_that_cannot_be_applied_is_failed_whatever_the_report_says() -> None:
    tol = Tolerance.uniform(1.0)
    assert classify(True, [0.0, float("nan")], _report(), None, tol) == "failed"  # report claims x_finite
    assert classify(True, [0.0, None], _report(), None, tol) == "failed"  # a hole in x
    assert classify(True, [0.0], None, None, tol) == "failed"  # no check of it
    assert classify(True, [0.0], _report(x_finite=False), None, tol) == "failed"
    assert classify(True, None, _report(), None, tol) == "failed"


def test_cost_error_is_relative_to_at_least_one(box) -> None:
    _, ref = box
    assert cost_error(1.0, dataclasses.replace(ref, cost=0.5)) == (0.5, 0.5)
    assert cost_error(-2.0, dataclasses.replace(ref, cost=-4.0)) == (2.0, 0.5)
    assert all(np.isnan(cost_error(1.0, None)))


def test_first_input_error_edges() -> None:
    x_ref = np.array([1.0, 2.0, 3.0])
    # Index 0 is a kept input like any other; -1 marks an eliminated one (0 on both sides).
    assert first_input_error_n(np.array([4.0, 2.0, 3.0]), x_ref, np.array([0, -1])) == 3.0
    assert first_input_error_n(np.array([4.0, 2.5, 3.0]), x_ref, np.array([-1, 1])) == 0.5
    # Column vectors and a 2-D index are flattened, not compared as shapes.
    assert first_input_error_n(np.array([[1.0], [2.5], [3.0]]), x_ref.reshape(-1, 1), np.array([[1, -1], [2, 0]])) \
        == 0.5
    assert first_input_error_n(np.array([5.0]), np.array([2.0]), np.array([-1, 0])) == 3.0  # one variable
    assert first_input_error_n(x_ref, x_ref, np.array([], dtype=int)) == 0.0  # nothing to compare
    assert first_input_error_n(np.array([1.0, None, 3.0]), x_ref, np.array([0])) == float("inf")
    assert np.isnan(first_input_error_n(x_ref, np.array([1.0, None, 3.0]), np.array([1])))
    with pytest.raises(DatasetError, match="out of range for 3 variables: min 0, max 3"):
        first_input_error_n(x_ref, x_ref, np.array([0, 3]))
    with pytest.raises(DatasetError, match="min -2"):
        first_input_error_n(x_ref, x_ref, np.array([-2, 0]))
    with pytest.raises(DatasetError, match="first_input_index must hold integers, got dtype float64"):
        first_input_error_n(x_ref, x_ref, np.array([0.0]))
