"""KKT residuals on QPs whose solutions and multipliers are known by hand."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as spa

from qpbench_husky.bench.kkt import estimate_duals, kkt_residuals
from replay_support import FOREIGN_DIR, requires_foreign


def box_qp() -> qpsolvers.Problem:
    """min 0.5 x' diag(2, 4, 1) x + q'x, -1 <= x <= ub. Unconstrained minimiser (1, 2, -3) is clipped
    to x* = (0.5, 1, -1): upper bounds active on x0, x1, lower on x2. Gradient at x* is (-1, -4, 2),
    so z_box* = (1, 4, -2) (positive = upper active, qpsolvers' convention)."""
    return qpsolvers.Problem(np.diag([2.0, 4.0, 1.0]), np.array([-2.0, -8.0, 3.0]),
                             lb=np.array([-1.0, -1.0, -1.0]), ub=np.array([0.5, 1.0, 1.0]))


BOX_X = np.array([0.5, 1.0, -1.0])
BOX_Z_BOX = np.array([1.0, 4.0, -2.0])


def equality_qp() -> qpsolvers.Problem:
    """min 0.5 (x1^2 + x2^2) s.t. x1 + x2 = 1: x* = (0.5, 0.5), y* = -0.5 (x + A'y = 0)."""
    return qpsolvers.Problem(np.eye(2), np.zeros(2), A=np.array([[1.0, 1.0]]), b=np.array([1.0]))


def test_box_qp_exact_solution_has_zero_residuals() -> None:
    report = kkt_residuals(box_qp(), BOX_X, z_box=BOX_Z_BOX)
    assert report.x_finite and not report.duals_estimated
    assert report.primal_residual == 0.0
    assert report.dual_residual == pytest.approx(0.0, abs=1e-15)
    assert report.duality_gap == pytest.approx(0.0, abs=1e-14)
    assert report.dual_infeasibility == 0.0
    # cost = 0.5 * (2*0.25 + 4*1 + 1*1) + (-1 - 8 - 3)
    assert report.cost == pytest.approx(0.5 * 5.5 - 12.0)


def test_box_qp_residuals_measure_the_perturbation() -> None:
    x = BOX_X + np.array([0.1, 0.0, 0.0])  # violates ub_0 by 0.1
    report = kkt_residuals(box_qp(), x, z_box=BOX_Z_BOX)
    assert report.primal_residual == pytest.approx(0.1)
    assert report.dual_residual == pytest.approx(0.2)  # P_00 * 0.1
    # gap: x'Px changes by 2*(0.6^2 - 0.5^2) = 0.22, q'x by -0.2
    assert report.duality_gap == pytest.approx(0.02)


def test_equality_qp_by_hand() -> None:
    report = kkt_residuals(equality_qp(), np.array([0.5, 0.5]), y=np.array([-0.5]))
    assert report.primal_residual == 0.0 and report.dual_residual == 0.0 and report.duality_gap == 0.0
    wrong = kkt_residuals(equality_qp(), np.array([0.5, 0.5]), y=np.array([0.5]))
    assert wrong.dual_residual == pytest.approx(1.0)
    assert wrong.duality_gap == pytest.approx(1.0)  # 0.5 + 1 * 0.5


def test_missing_duals_are_estimated_from_the_active_set() -> None:
    y, z, z_box = estimate_duals(box_qp(), BOX_X)
    assert y.shape == (0,) and z.shape == (0,)
    np.testing.assert_allclose(z_box, BOX_Z_BOX, atol=1e-12)
    report = kkt_residuals(box_qp(), BOX_X)
    assert report.duals_estimated
    assert report.dual_residual < 1e-12 and report.duality_gap < 1e-12
    eq = kkt_residuals(equality_qp(), np.array([0.5, 0.5]))
    assert eq.duals_estimated and eq.dual_residual < 1e-12


def test_wrong_shaped_duals_are_replaced_by_estimates() -> None:
    report = kkt_residuals(box_qp(), BOX_X, z_box=np.array([1.0, 4.0]))  # one entry short
    assert report.duals_estimated and report.dual_residual < 1e-12


def test_estimated_duals_cannot_hide_a_wrong_point() -> None:
    # x0 = 0 is strictly inside its bounds but the gradient there is -2: no multiplier can help.
    report = kkt_residuals(box_qp(), np.array([0.0, 1.0, -1.0]))
    assert report.duals_estimated and report.dual_residual == pytest.approx(2.0)


def test_p_is_symmetrised_first() -> None:
    # (P + P')/2 = 2 I; minimiser of x'Ix - 2(1,1)'x is (1, 1). The raw P would give Px + q = (1, -1).
    problem = qpsolvers.Problem(np.array([[2.0, 1.0], [-1.0, 2.0]]), np.array([-2.0, -2.0]))
    report = kkt_residuals(problem, np.array([1.0, 1.0]))
    assert report.dual_residual == 0.0
    assert report.cost == pytest.approx(-2.0)


@pytest.mark.parametrize("bad_x", [np.array([np.nan, 1.0, -1.0]), np.array([0.5, np.inf, -1.0]),
                                   np.array([0.5, 1.0]), None])
def test_nan_inf_or_wrong_shape_x_is_never_small(bad_x: np.ndarray | None) -> None:
    report = kkt_residuals(box_qp(), bad_x, z_box=BOX_Z_BOX)
    assert not report.x_finite
    assert report.primal_residual == np.inf and report.dual_residual == np.inf and report.duality_gap == np.inf


def test_nan_row_in_problem_gives_infinite_residual() -> None:
    G = np.array([[1.0, 0.0], [np.nan, np.nan]])
    problem = qpsolvers.Problem(np.eye(2), np.zeros(2), G=G, h=np.array([1.0, 1.0]))
    report = kkt_residuals(problem, np.zeros(2), z=np.zeros(2))
    assert report.primal_residual == np.inf


def test_wrong_sign_multiplier_is_caught() -> None:
    # min 0.5 (x - 1)^2 s.t. x <= 2: optimum x = 1 (inactive). x = 2 with z = -1 zeroes primal, dual and
    # gap residuals; only the sign check sees that z < 0 is not a valid multiplier.
    problem = qpsolvers.Problem(np.eye(1), np.array([-1.0]), G=np.eye(1), h=np.array([2.0]))
    report = kkt_residuals(problem, np.array([2.0]), z=np.array([-1.0]))
    assert report.primal_residual == 0.0 and report.dual_residual == 0.0 and report.duality_gap == 0.0
    assert report.dual_infeasibility == 1.0


def test_multiplier_on_infinite_bound_is_dual_infeasible() -> None:
    problem = qpsolvers.Problem(np.eye(2), np.array([1.0, 0.0]), lb=np.array([-np.inf, 0.0]),
                                ub=np.array([np.inf, 1.0]))
    # True optimum (-1, 0) with z_box = 0; claim instead x0 "at" its infinite lower bound.
    report = kkt_residuals(problem, np.array([-0.5, 0.0]), z_box=np.array([-0.5, 0.0]))
    assert report.primal_residual == 0.0 and report.dual_residual == 0.0
    assert report.dual_infeasibility == 0.5


def test_sparse_and_dense_problems_give_the_same_report() -> None:
    dense = box_qp()
    sparse = qpsolvers.Problem(spa.csc_matrix(dense.P), dense.q, lb=dense.lb, ub=dense.ub)
    x = BOX_X + 0.01
    assert kkt_residuals(dense, x, z_box=BOX_Z_BOX) == kkt_residuals(sparse, x, z_box=BOX_Z_BOX)


def test_scaled_residuals_are_invariant_to_problem_scaling() -> None:
    rng = np.random.default_rng(3)
    M = rng.standard_normal((4, 4))
    P, q, G, h = M @ M.T + np.eye(4), rng.standard_normal(4), rng.standard_normal((3, 4)), rng.random(3)
    x, z = rng.standard_normal(4), rng.random(3)
    base = kkt_residuals(qpsolvers.Problem(P, q, G, h), x, z=z)
    scaled = kkt_residuals(qpsolvers.Problem(1e3 * P, 1e3 * q, 1e3 * G, 1e3 * h), x, z=z)
    # Every term scales by 1e3 (G'z too, since G does): absolute figures scale, scaled ones do not.
    for name in ("primal_residual", "dual_residual", "duality_gap"):
        assert getattr(scaled, name) == pytest.approx(1e3 * getattr(base, name), rel=1e-9)
        assert getattr(scaled, name + "_scaled") == pytest.approx(getattr(base, name + "_scaled"), rel=1e-9)
    assert 0.0 < base.primal_residual_scaled <= 2.0 and 0.0 < base.dual_residual_scaled <= 5.0


@requires_foreign
@pytest.mark.parametrize("solver", ["quadprog", "clarabel", "osqp", "proxqp"])
def test_matches_qpsolvers_residuals_on_foreign_problems(solver: str) -> None:
    for path in sorted(FOREIGN_DIR.glob("LIPMWALK*.npz"))[:5]:
        problem = qpsolvers.Problem.load(str(path))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem, solver=solver)
        report = kkt_residuals(problem, sol.x, sol.y, sol.z, sol.z_box)
        assert report.primal_residual == pytest.approx(sol.primal_residual(), rel=1e-9, abs=1e-15)
        assert report.dual_residual == pytest.approx(sol.dual_residual(), rel=1e-9, abs=1e-15)
        assert report.duality_gap == pytest.approx(sol.duality_gap(), rel=1e-9, abs=1e-14)


# -- every kind of constraint at once, multipliers known by construction ----------------------------

X_STAR = np.array([0.25, 0.75, -0.5, 2.0])
Y_STAR = np.array([0.3])
Z_STAR = np.array([0.7, 0.0, 0.0])  # row 0 active, row 1 slack, row 2 has h = inf
Z_BOX_STAR = np.array([0.0, 0.6, 0.0, -0.4])  # x1 at its upper bound, x3 at its lower bound


def mixed_qp(sparse: bool = False, column: bool = False) -> qpsolvers.Problem:
    """min 0.5 x'x + q'x s.t. x0 + x1 = 1; x2 <= -0.5 (active), x0 <= 5, x3 <= inf;
    -1 <= x <= (1, 0.75, 1, 3), x3 >= 2 (active). q makes X_STAR, Y_STAR, Z_STAR, Z_BOX_STAR optimal:
    P x + q + A'y + G'z + z_box = 0."""
    A = np.array([[1.0, 1.0, 0.0, 0.0]])
    G = np.array([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    q = -(X_STAR + A.T @ Y_STAR + G.T @ Z_STAR + Z_BOX_STAR)
    vecs = dict(q=q, h=np.array([-0.5, 5.0, np.inf]), b=np.array([1.0]), lb=np.array([-1.0, -1.0, -1.0, 2.0]),
                ub=np.array([1.0, 0.75, 1.0, 3.0]))
    if column:
        vecs = {k: v.reshape(-1, 1) for k, v in vecs.items()}
    P = spa.csc_matrix(np.eye(4)) if sparse else np.eye(4)
    return qpsolvers.Problem(P, vecs["q"], spa.csc_matrix(G) if sparse else G, vecs["h"],
                             spa.csc_matrix(A) if sparse else A, vecs["b"], vecs["lb"], vecs["ub"])


@pytest.mark.parametrize(("sparse", "column"), [(False, False), (True, False), (False, True)])
def test_estimated_multipliers_are_the_true_ones_on_every_kind_of_constraint(sparse: bool, column: bool) -> None:
    problem = mixed_qp(sparse, column)
    exact = kkt_residuals(problem, X_STAR, Y_STAR, Z_STAR, Z_BOX_STAR)
    assert not exact.duals_estimated and exact.max_residual() < 1e-12
    y, z, z_box = estimate_duals(problem, X_STAR.reshape(-1, 1) if column else X_STAR)
    np.testing.assert_allclose(y, Y_STAR, atol=1e-9)
    np.testing.assert_allclose(z, Z_STAR, atol=1e-9)
    np.testing.assert_allclose(z_box, Z_BOX_STAR, atol=1e-9)
    estimated = kkt_residuals(problem, X_STAR.reshape(-1, 1) if column else X_STAR)
    assert estimated.duals_estimated and estimated.max_residual() < 1e-9
    assert estimated.cost == pytest.approx(exact.cost) == pytest.approx(0.5 * X_STAR @ X_STAR
                                                                          + problem.q.reshape(-1) @ X_STAR)


@pytest.mark.parametrize(("shift", "expected"), [
    (np.array([0.1, 0.0, 0.0, 0.0]), 0.1),  # the equality alone: x0 + x1 = 1.1
    (np.array([0.0, 0.0, 0.0, -0.2]), 0.2),  # x3 below its lower bound 2 (and below nothing else)
    (np.array([0.0, 0.05, 0.0, 0.0]), 0.05),  # x1 over its upper bound (and the equality by as much)
    (np.array([0.0, 0.0, 0.3, 0.0]), 0.3),  # x2 over the inequality's -0.5
])
def test_the_primal_residual_is_the_largest_violation_of_any_kind(shift: np.ndarray, expected: float) -> None:
    report = kkt_residuals(mixed_qp(), X_STAR + shift, Y_STAR, Z_STAR, Z_BOX_STAR)
    assert report.primal_residual == pytest.approx(expected)
    # Scaled by the largest of |Ax|, |b|, |Gx|, |h| (finite rows), |x| (box) and the bounds: here |x3| or 3.
    x = X_STAR + shift
    scale = max(abs(x[0] + x[1]), 1.0, np.max(np.abs(mixed_qp().G @ x)), 5.0, np.max(np.abs(x)), 3.0)
    assert report.primal_residual_scaled == pytest.approx(expected / scale)


def test_the_gap_and_its_scale_by_hand() -> None:
    problem = mixed_qp()
    z = Z_STAR + np.array([0.1, 0.0, 0.0])  # a multiplier on the active row, larger than it should be
    report = kkt_residuals(problem, X_STAR, Y_STAR, z, Z_BOX_STAR)
    terms = [X_STAR @ X_STAR, problem.q @ X_STAR, 1.0 * Y_STAR[0], -0.5 * z[0] + 5.0 * z[1],
             2.0 * -0.4, 0.75 * 0.6]
    assert report.duality_gap == pytest.approx(abs(sum(terms)))
    assert report.duality_gap_scaled == pytest.approx(abs(sum(terms)) / max(abs(t) for t in terms))
    assert report.dual_residual == pytest.approx(0.1)  # G'z moves x2's stationarity by 0.1


def test_multipliers_on_absent_constraints_are_dual_infeasible() -> None:
    problem = mixed_qp()
    on_inf_row = kkt_residuals(problem, X_STAR, Y_STAR, Z_STAR + np.array([0.0, 0.0, 0.25]), Z_BOX_STAR)
    assert on_inf_row.dual_infeasibility == pytest.approx(0.25)
    negative = kkt_residuals(problem, X_STAR, Y_STAR, Z_STAR - np.array([0.0, 0.125, 0.0]), Z_BOX_STAR)
    assert negative.dual_infeasibility == pytest.approx(0.125)
    no_rows = qpsolvers.Problem(np.eye(2), np.zeros(2), lb=np.zeros(2))  # no inequality rows at all
    assert kkt_residuals(no_rows, np.zeros(2), z_box=np.zeros(2)).dual_infeasibility == 0.0


def test_one_sided_bounds() -> None:
    """Only ub: lb is -inf (nothing below binds); only lb: its multipliers count like any bound's."""
    upper = qpsolvers.Problem(np.eye(2), np.array([-2.0, 0.0]), ub=np.array([1.0, 1.0]))
    report = kkt_residuals(upper, np.array([1.0, -50.0]), z_box=np.array([1.0, -50.0]))
    assert report.primal_residual == 0.0  # -50 is far below, and nothing bounds it from below
    assert report.dual_infeasibility == pytest.approx(50.0)  # a lower-bound multiplier on no lower bound
    lower = qpsolvers.Problem(np.eye(2), np.array([2.0, 0.0]), lb=np.array([-1.0, -1.0]))
    exact = kkt_residuals(lower, np.array([-1.0, 0.0]), z_box=np.array([-1.0, 0.0]))
    assert exact.max_residual() < 1e-12 and not exact.duals_estimated
    wrong = kkt_residuals(lower, np.array([-1.0, 0.0]), z_box=np.array([-3.0, 0.0]))
    assert wrong.dual_residual == pytest.approx(2.0)  # the given z_box is used, not dropped


@pytest.mark.parametrize("bad_x", [np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(3), None])
def test_a_failed_report_is_neither_finite_nor_estimated(bad_x: np.ndarray | None) -> None:
    report = kkt_residuals(mixed_qp(), bad_x)
    assert report.x_finite is False and report.duals_estimated is False


def test_max_residual_is_the_largest_of_the_four() -> None:
    from qpbench_husky.bench.kkt import KKTReport

    base = dict(primal_residual=0.0, dual_residual=0.0, duality_gap=0.0, dual_infeasibility=0.0,
                primal_residual_scaled=0.0, dual_residual_scaled=0.0, duality_gap_scaled=0.0, cost=0.0,
                duals_estimated=False, x_finite=True)
    for field in ("primal_residual", "dual_residual", "duality_gap", "dual_infeasibility"):
        assert KKTReport(**{**base, field: 2.5}).max_residual() == 2.5


@pytest.mark.parametrize(("problem", "x", "expected"), [
    # The bounds set the scale when they are the largest figure: |lb| 100, then |ub| 50.
    (qpsolvers.Problem(np.eye(2), np.zeros(2), lb=np.array([-100.0, -100.0]), ub=np.array([1.0, 1.0])),
     np.array([1.5, 0.0]), 0.5 / 100.0),
    (qpsolvers.Problem(np.eye(2), np.zeros(2), lb=np.array([-1.0, -1.0]), ub=np.array([50.0, 50.0])),
     np.array([-1.5, 0.0]), 0.5 / 50.0),
    # With bounds, |x| is a term of the scale ...
    (qpsolvers.Problem(np.eye(2), np.zeros(2), lb=np.array([-1.0, -1.0]), ub=np.array([1.0, 1.0])),
     np.array([10.0, 0.0]), 9.0 / 10.0),
    # ... without them it is not: |Gx| = 0.5 is the largest term, not |x| = 10.5 (nor 1).
    (qpsolvers.Problem(np.eye(2), np.zeros(2), G=np.array([[1.0, -1.0]]), h=np.array([0.0])),
     np.array([10.5, 10.0]), 1.0),
])
def test_the_primal_scale_takes_the_bounds_and_x_only_where_they_exist(problem, x, expected: float) -> None:
    report = kkt_residuals(problem, x, z=np.zeros(problem.G.shape[0]) if problem.G is not None else None,
                           z_box=np.zeros(2) if problem.lb is not None else None)
    assert report.primal_residual_scaled == pytest.approx(expected)


def test_bound_multipliers_of_a_problem_without_bounds_are_ignored() -> None:
    problem = equality_qp()
    exact = kkt_residuals(problem, np.array([0.5, 0.5]), y=np.array([-0.5]), z_box=np.array([3.0, 3.0]))
    assert exact.max_residual() < 1e-12
    y, z, z_box = estimate_duals(problem, np.array([0.5, 0.5]))
    assert z_box is None and z.size == 0 and y == pytest.approx([-0.5])


def test_a_positive_bound_multiplier_where_there_is_no_upper_bound_is_dual_infeasible() -> None:
    lower = qpsolvers.Problem(np.eye(2), np.array([2.0, 0.0]), lb=np.array([-1.0, -1.0]))
    assert kkt_residuals(lower, np.array([-1.0, 0.0]), z_box=np.array([-1.0, 0.75])).dual_infeasibility == 0.75


def test_the_estimate_keeps_multipliers_of_the_right_sign() -> None:
    """x on its upper bound while the minimiser is inside: the only multiplier that would make x
    stationary has the wrong sign, so the estimate leaves it at 0 and the dual residual shows the error."""
    problem = qpsolvers.Problem(np.eye(1), np.zeros(1), lb=np.array([-5.0]), ub=np.array([1.0]))
    y, z, z_box = estimate_duals(problem, np.array([1.0]))
    assert z_box == pytest.approx([0.0])
    report = kkt_residuals(problem, np.array([1.0]))
    assert report.dual_residual == pytest.approx(1.0) and report.dual_infeasibility == 0.0


def test_active_inequalities_with_positive_right_hand_sides_and_fixed_variables() -> None:
    # min 0.5|x|^2 - (1, 0, 1)'x ... s.t. x0 + x2 <= 1 (active at x0 = x2 = 0.5, z = 0.5); x1 fixed at 0.5
    # by lb = ub = 0.5, the cost pulling it to 0: its multiplier is the lower bound's, -0.5.
    problem = qpsolvers.Problem(np.eye(3), np.array([-1.0, 0.0, -1.0]), G=np.array([[1.0, 0.0, 1.0]]),
                                h=np.array([1.0]), lb=np.array([-2.0, 0.5, -2.0]), ub=np.array([2.0, 0.5, 2.0]))
    x = np.array([0.5, 0.5, 0.5])
    y, z, z_box = estimate_duals(problem, x)
    np.testing.assert_allclose(z, [0.5], atol=1e-9)
    np.testing.assert_allclose(z_box, [0.0, -0.5, 0.0], atol=1e-9)
    assert kkt_residuals(problem, x).max_residual() < 1e-9


def test_an_unconstrained_qp_needs_no_multiplier() -> None:
    problem = qpsolvers.Problem(np.diag([2.0, 1.0]), np.array([-2.0, 1.0]))
    y, z, z_box = estimate_duals(problem, np.array([1.0, -1.0]))
    assert y.size == 0 and z.size == 0 and z_box is None
    assert kkt_residuals(problem, np.array([1.0, -1.0])).max_residual() == 0.0
    assert kkt_residuals(problem, np.array([1.0, 0.0])).dual_residual == pytest.approx(1.0)


def _one_variable(kind: str, bound: float) -> qpsolvers.Problem:
    if kind == "ineq":
        return qpsolvers.Problem(np.eye(1), np.zeros(1), G=np.eye(1), h=np.array([bound]))
    if kind == "ub":
        return qpsolvers.Problem(np.eye(1), np.zeros(1), lb=np.array([-1e3]), ub=np.array([bound]))
    return qpsolvers.Problem(np.eye(1), np.zeros(1), lb=np.array([-bound]), ub=np.array([1e3]))


@pytest.mark.parametrize("kind", ["ineq", "ub", "lb"])
def test_activity_is_judged_relative_to_max_one_and_the_bound(kind: str) -> None:
    """A point 1e-3 inside a bound of magnitude 100, pushed against it with force 2: within the
    largest activity threshold (1e-2 x 100), so the estimate finds the multiplier (dual residual 0,
    the slack charged to the gap). A point 0.015 inside a bound of magnitude 0.5 is outside it
    (1e-2 x max(1, 0.5)): no multiplier, the push stays in the dual residual."""
    sign = -1.0 if kind == "lb" else 1.0
    far = _one_variable(kind, 100.0)
    x = np.array([sign * (100.0 - 1e-3)])
    far.q = np.array([-2.0 * sign]) - x
    report = kkt_residuals(far, x)
    assert report.duals_estimated and report.dual_residual < 1e-9 and report.duality_gap == pytest.approx(2e-3)
    near = _one_variable(kind, 0.5)
    x = np.array([sign * (0.5 - 0.015)])
    near.q = np.array([-2.0 * sign]) - x
    assert kkt_residuals(near, x).dual_residual == pytest.approx(2.0)
