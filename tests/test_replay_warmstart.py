"""shift_solution: the previous MPC plan moved one step, on the controller's own decision layouts."""

from __future__ import annotations

import numpy as np
import pytest

from qpbench_husky.bench.cells import ignores_initvals
from qpbench_husky.bench.warmstart import (
    QPSOLVERS_INITVALS_IGNORED,
    WARM_COLD_NO_PREVIOUS,
    WARM_COLD_SIZE,
    WARM_SHIFTED,
    WARM_UNSHIFTED_LAYOUT,
    layout_from_meta,
    shift_solution,
)
from qpbench_husky.controller.mpc_qp import MPCConfig, decision_layout

TROT_A = np.array([True, False, False, True])


def _schedule(start: int, horizon: int = 5) -> np.ndarray:
    """Diagonal pairs swapping every 2 steps, so a one-step shift changes which legs are variables."""
    return np.array([TROT_A if ((start + k) // 2) % 2 == 0 else ~TROT_A for k in range(horizon)])


def _meta(step: int, formulation: str) -> tuple[dict, object]:
    layout = decision_layout(_schedule(step), MPCConfig(), formulation)
    meta = {"formulation": formulation, "horizon": 5, "step_index": step, "contact_schedule": _schedule(step),
            "first_input_index": layout.first_input_index}
    return meta, layout


@pytest.mark.parametrize("formulation", ["dense", "sparse"])
def test_inputs_move_one_step_and_the_last_is_repeated(formulation: str) -> None:
    meta0, lay0 = _meta(0, formulation)
    meta1, lay1 = _meta(1, formulation)
    np.testing.assert_array_equal(layout_from_meta(meta0).input_index, lay0.input_index)
    rng = np.random.default_rng(3)
    x0 = rng.standard_normal(lay0.n_var)
    x1, how = shift_solution(x0, meta0, meta1, lay1.n_var)
    assert how == WARM_SHIFTED and x1.shape == (lay1.n_var,)
    u_prev = lay0.inputs(x0)  # (N, 16), eliminated entries 0
    u_next = lay1.inputs(x1)
    active = lay1.input_index >= 0
    expected = np.vstack([u_prev[1:], u_prev[-1:]])
    np.testing.assert_array_equal(u_next[active], expected[active])
    if formulation == "sparse":
        s_prev, s_next = lay0.states(x0), lay1.states(x1)
        np.testing.assert_array_equal(s_next[:-1], s_prev[1:])
        np.testing.assert_array_equal(s_next[-1], s_prev[-1])


def test_leg_that_was_eliminated_starts_at_zero() -> None:
    meta1, lay1 = _meta(1, "dense")
    meta2, lay2 = _meta(2, "dense")  # step 2's window starts where the pair swaps
    x1 = np.ones(lay1.n_var)
    x2, how = shift_solution(x1, meta1, meta2, lay2.n_var)
    assert how == WARM_SHIFTED
    u2 = lay2.inputs(x2)
    # Position j of step 2's window is position j+1 of step 1's, so the schedules agree there; only
    # the repeated last position can have legs that step 1 had eliminated.
    u1 = lay1.inputs(x1)
    np.testing.assert_array_equal(u2[:-1][lay2.input_index[:-1] >= 0], u1[1:][lay2.input_index[:-1] >= 0])
    last = lay2.input_index[-1]
    newly_active = (last >= 0) & (lay1.input_index[-1] < 0)
    assert newly_active.any()
    assert np.all(u2[-1][newly_active] == 0.0)


def test_fallbacks_are_named() -> None:
    meta0, lay0 = _meta(0, "dense")
    x0 = np.arange(lay0.n_var, dtype=float)
    unknown = {"formulation": None}
    x, how = shift_solution(x0, unknown, unknown, lay0.n_var)
    assert how == WARM_UNSHIFTED_LAYOUT and np.array_equal(x, x0)
    x, how = shift_solution(x0, unknown, unknown, lay0.n_var + 3)
    assert how == WARM_COLD_SIZE and x is None
    x, how = shift_solution(None, meta0, meta0, lay0.n_var)
    assert how == WARM_COLD_NO_PREVIOUS and x is None
    x, how = shift_solution(np.full(lay0.n_var, np.nan), meta0, meta0, lay0.n_var)
    assert how == WARM_COLD_NO_PREVIOUS
    # a first_input_index that the schedule does not reproduce is not trusted
    bad = dict(meta0, first_input_index=np.arange(16))
    assert layout_from_meta(bad) is None


@pytest.mark.parametrize("solver", sorted(QPSOLVERS_INITVALS_IGNORED))
def test_solvers_declared_to_ignore_initvals_answer_bit_for_bit_the_same(solver: str) -> None:
    """The replay times these solvers once for cold and warm: that holds only while qpsolvers drops
    their initvals. A wrapper that starts using them fails here (any guess, even a far one)."""
    import warnings

    import qpsolvers

    if solver not in qpsolvers.available_solvers:
        pytest.skip(f"{solver} is not installed")
    rng = np.random.default_rng(3)
    m = rng.standard_normal((6, 6))
    problem = qpsolvers.Problem(m @ m.T + np.eye(6), rng.standard_normal(6), G=rng.standard_normal((4, 6)),
                                h=np.ones(4), lb=-np.ones(6), ub=np.ones(6))
    if solver == "hpipm_ocp":  # takes only QPs with an optimal-control structure: a logged sparse MPC QP
        from pathlib import Path

        from qpbench_husky.log.reader import open_dataset

        dataset = Path(__file__).resolve().parents[1] / "problems" / "beam-sparse"
        problem = next(iter(open_dataset(dataset).iter_instances())).problem
    guess = np.full(problem.q.shape[0], 0.7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cold = qpsolvers.solve_problem(problem, solver=solver)
        warm = qpsolvers.solve_problem(problem, solver=solver, initvals=guess)
    assert cold.found and warm.found
    assert cold.x.tobytes() == warm.x.tobytes()
    assert ignores_initvals(solver, "qpsolvers")


def test_warm_start_users_are_not_declared_mode_free() -> None:
    for solver in ("daqp", "osqp", "proxqp", "qpalm", "scs", "cvxopt"):
        assert not ignores_initvals(solver, "qpsolvers")
    assert ignores_initvals("quadprog", "native") and not ignores_initvals("daqp", "native")
    assert not ignores_initvals("quadprog", "cvxpy")
