"""The MPC QP: dynamics, both formulations, constraints and the solved first input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from qpbench_husky.controller.centroidal import CentroidalModel, skew
from qpbench_husky.controller.gait import TrotGait
from qpbench_husky.controller.mpc_qp import MPCConfig, build_mpc_problem, decision_layout, friction_pyramid_rows
from qpbench_husky.controller.solve import primal_violation, shift_plan, solve_checked
from qpbench_husky.robot import DEFAULT_PARAMS, Kinematics

BASE = np.array([0.0, 0.0, 0.28])


@pytest.fixture(scope="module")
def setup():
    kin = Kinematics()
    kin.update(BASE, np.array([0.0, 0.0, 0.0, 1.0]), DEFAULT_PARAMS.nominal_joint_angles_rad())
    model = CentroidalModel(kin.mass_kg, kin.trunk_inertia(BASE))
    d, r, e = kin.lever_arms(BASE)
    return kin, model, d, r, e


def _x0(roll=0.02, z=0.27, vy=0.05):
    x0 = np.zeros(12)
    x0[0], x0[5], x0[10] = roll, z, vy
    return x0


def _x_ref(n):
    x = np.zeros((n, 12))
    x[:, 5] = 0.28
    x[:, 9] = 0.2
    return x


def test_continuous_model_matches_newton_euler(setup):
    """One input at a time: B_c maps it to the accelerations m a = F, I w_dot = r x F."""
    _, model, d, r, e = setup
    a_c, b_c, h_g = model.continuous(0.0, d, r, e)
    inv_i = np.linalg.inv(model.inertia_body_kg_m2)
    f = np.array([1.0, -2.0, 30.0])
    u = np.zeros(16)
    u[3:6] = f  # leg 1 (FR)
    np.testing.assert_allclose(b_c[9:12] @ u, f / model.mass_kg)
    np.testing.assert_allclose(b_c[6:9] @ u, inv_i @ np.cross(d[1], f))
    u = np.zeros(16)
    u[12 + 2] = 5.0  # thruster of RL
    np.testing.assert_allclose(b_c[9:12] @ u, 5.0 * e[2] / model.mass_kg)
    np.testing.assert_allclose(b_c[6:9] @ u, inv_i @ np.cross(r[2], 5.0 * e[2]))
    assert h_g[11] == pytest.approx(-9.81)
    np.testing.assert_allclose(a_c[3:6, 9:12], np.eye(3))
    np.testing.assert_allclose(skew(f) @ d[0], np.cross(f, d[0]))


def test_thrust_axes_point_inward(setup):
    _, _, _, _, e = setup
    assert e[0, 1] < -0.99 and e[2, 1] < -0.99   # left legs push toward -y
    assert e[1, 1] > 0.99 and e[3, 1] > 0.99     # right legs push toward +y


@pytest.mark.parametrize("t_s", [0.0, 0.35, 0.47, 0.52])
@pytest.mark.parametrize("use_thrust", [True, False])
def test_dense_and_sparse_give_the_same_first_input(setup, t_s, use_thrust):
    _, model, d, r, e = setup
    cfg = MPCConfig(use_thrust=use_thrust)
    schedule = TrotGait().contact_schedule(t_s, cfg.horizon, cfg.dt_s)
    dyn = model.discrete(0.1, d, r, e, cfg.dt_s)
    u0 = {}
    for formulation in ("dense", "sparse"):
        layout = decision_layout(schedule, cfg, formulation)
        problem = build_mpc_problem(dyn, _x0(), _x_ref(cfg.horizon), schedule, cfg, model.mass_kg,
                                    formulation, layout)
        for arr in (problem.P, problem.q, problem.G, problem.h, problem.lb, problem.ub):
            assert arr.dtype == np.float64
        if formulation == "sparse":
            assert sp.issparse(problem.P) and sp.issparse(problem.A) and sp.issparse(problem.G)
        sol = qpsolvers.solve_problem(problem, "proxqp", eps_abs=1e-11, eps_rel=0.0)
        assert sol.found
        assert primal_violation(problem, sol.x) < 1e-8
        u0[formulation] = layout.inputs(sol.x)[0]
    scale = np.abs(u0["dense"]).max()
    assert np.abs(u0["dense"] - u0["sparse"]).max() <= 1e-6 * scale


def test_sparse_states_follow_the_dynamics(setup):
    _, model, d, r, e = setup
    cfg = MPCConfig()
    schedule = TrotGait().contact_schedule(0.4, cfg.horizon, cfg.dt_s)
    dyn = model.discrete(0.0, d, r, e, cfg.dt_s)
    layout = decision_layout(schedule, cfg, "sparse")
    x0 = _x0()
    problem = build_mpc_problem(dyn, x0, _x_ref(cfg.horizon), schedule, cfg, model.mass_kg, "sparse", layout)
    sol = qpsolvers.solve_problem(problem, "clarabel")
    states, inputs = layout.states(sol.x), layout.inputs(sol.x)
    x = x0
    for k in range(cfg.horizon):
        x = dyn.A @ x + dyn.B @ inputs[k] + dyn.c
        np.testing.assert_allclose(states[k], x, atol=1e-6)


def test_swing_legs_and_disabled_thrust_are_eliminated(setup):
    cfg = MPCConfig(use_thrust=False)
    schedule = np.array([[True, False, False, True]] * 5)
    layout = decision_layout(schedule, cfg, "dense")
    assert layout.n_var == 5 * 6
    assert np.all(layout.first_input_index[[3, 4, 5, 6, 7, 8]] == -1)
    assert np.all(layout.first_input_index[12:] == -1)
    z = np.arange(layout.n_var, dtype=float) + 1.0
    u = layout.inputs(z)
    assert np.all(u[:, 3:9] == 0.0) and np.all(u[:, 12:] == 0.0)
    np.testing.assert_array_equal(u[0, [0, 1, 2, 9, 10, 11]], [1, 2, 3, 4, 5, 6])


def test_friction_pyramid_and_bounds_hold_at_the_optimum(setup):
    _, model, d, r, e = setup
    cfg = MPCConfig()
    schedule = TrotGait().contact_schedule(0.45, cfg.horizon, cfg.dt_s)
    # A large lateral velocity error asks for lateral force; the pyramid must cap it.
    x0 = _x0(roll=0.1, vy=1.5)
    layout = decision_layout(schedule, cfg, "dense")
    problem = build_mpc_problem(model.discrete(0.0, d, r, e, cfg.dt_s), x0, _x_ref(cfg.horizon), schedule,
                                cfg, model.mass_kg, "dense", layout)
    outcome = solve_checked(problem, "quadprog")
    assert outcome.status == "solved"
    u = layout.inputs(outcome.solution.x)
    for k in range(cfg.horizon):
        for leg in np.flatnonzero(schedule[k]):
            f = u[k, 3 * leg:3 * leg + 3]
            assert np.all(friction_pyramid_rows(cfg.mu) @ f <= 1e-7)
            assert -1e-9 <= f[2] <= cfg.fz_max_n + 1e-9
    assert np.all(u[:, 12:] >= -1e-9) and np.all(u[:, 12:] <= cfg.thrust_max_n + 1e-9)
    assert np.max(np.abs(u[0, [1, 4, 7, 10]])) > 1.0  # the lateral error is actually fought


def test_standing_mpc_carries_the_weight(setup):
    _, model, d, r, e = setup
    cfg = MPCConfig()
    schedule = np.ones((cfg.horizon, 4), dtype=bool)
    x0 = _x0(roll=0.0, z=0.28, vy=0.0)
    x_ref = np.tile(x0, (cfg.horizon, 1))
    layout = decision_layout(schedule, cfg, "dense")
    problem = build_mpc_problem(model.discrete(0.0, d, r, e, cfg.dt_s), x0, x_ref, schedule, cfg,
                                model.mass_kg, "dense", layout)
    u0 = layout.inputs(solve_checked(problem, "quadprog").solution.x)[0]
    assert u0[[2, 5, 8, 11]].sum() == pytest.approx(model.mass_kg * 9.81, rel=0.02)


def test_failed_solves_are_outcomes_not_crashes(setup):
    problem = qpsolvers.Problem(np.eye(2), np.zeros(2), np.array([[1.0, 0.0], [-1.0, 0.0]]),
                                np.array([-1.0, -1.0]))  # x0 <= -1 and x0 >= 1: infeasible
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        outcome = solve_checked(problem, "quadprog")
    assert outcome.status == "failed"
    assert solve_checked(problem, "no_such_solver").status == "failed"


def test_shift_plan_moves_inputs_one_step():
    cfg = MPCConfig()
    schedule = np.ones((5, 4), dtype=bool)
    layout = decision_layout(schedule, cfg, "dense")
    plan = np.arange(5 * 16, dtype=float).reshape(5, 16)
    z = shift_plan(plan, None, layout)
    u = layout.inputs(z)
    np.testing.assert_array_equal(u[:4], plan[1:])
    np.testing.assert_array_equal(u[4], plan[4])
