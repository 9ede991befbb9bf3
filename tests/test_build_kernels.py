"""The compiled MPC build (controller/build_kernels.py, robot/lever_kernels.py) against independent
constructions: the numpy formulas they replaced (kept here or as the generic fallback), on random and
on closed-loop states; KKT of the QPs they build; the in-loop violation check."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from qpbench_husky.controller import mpc_qp
from qpbench_husky.controller.centroidal import GRAVITY_M_S2, CentroidalModel, DiscreteDynamics
from qpbench_husky.controller.cvxpy_qp import model_data_from_sparse_problem
from qpbench_husky.controller.gait import TrotGait
from qpbench_husky.controller.solve import _primal_violation_numpy, primal_violation, solve_checked
from qpbench_husky.robot import DEFAULT_PARAMS, Kinematics

INERTIA = np.array([[0.02, 0.001, 0.0], [0.001, 0.05, 0.002], [0.0, 0.002, 0.05]])


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _continuous_numpy(model: CentroidalModel, yaw: float, d: np.ndarray, r: np.ndarray, e: np.ndarray):
    """The previous numpy form of the centroidal model's (A_c, B_c, h_g)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    a_c = np.zeros((12, 12))
    a_c[0:3, 6:9] = rz.T
    a_c[3:6, 9:12] = np.eye(3)
    inv_i = rz @ np.linalg.inv(model.inertia_body_kg_m2) @ rz.T
    b_c = np.zeros((12, 16))
    for leg in range(4):
        dx, dy, dz = d[leg]
        b_c[6:9, 3 * leg:3 * leg + 3] = inv_i @ np.array([[0, -dz, dy], [dz, 0, -dx], [-dy, dx, 0]])
        b_c[9:12, 3 * leg:3 * leg + 3] = np.eye(3) / model.mass_kg
        b_c[6:9, 12 + leg] = inv_i @ np.cross(r[leg], e[leg])
        b_c[9:12, 12 + leg] = e[leg] / model.mass_kg
    h_g = np.zeros(12)
    h_g[11] = -GRAVITY_M_S2
    return a_c, b_c, h_g


def test_centroidal_kernel_matches_numpy_form() -> None:
    model = CentroidalModel(6.6, INERTIA)
    rng = np.random.default_rng(3)
    for yaw in (0.0, -0.0, 0.7, -2.5, 3.1):
        d, r, e = rng.normal(size=(4, 3)) * 0.2, rng.normal(size=(4, 3)) * 0.2, rng.normal(size=(4, 3))
        got = model.continuous(yaw, d, r, e)
        want = _continuous_numpy(model, yaw, d, r, e)
        for g, w in zip(got, want):
            assert _rel(g, w) < 1e-14
        dyn = model.discrete(yaw, d, r, e, 0.01)
        assert dyn.A.tobytes() == (np.eye(12) + 0.01 * got[0]).tobytes()
        assert dyn.B.tobytes() == (0.01 * got[1]).tobytes()
    with pytest.raises(ValueError, match="dt_s must be positive"):
        model.discrete(0.0, d, r, e, 0.0)


def _random_case(rng: np.random.Generator, cfg: mpc_qp.MPCConfig, model: CentroidalModel):
    d, r, e = rng.normal(size=(4, 3)) * 0.2, rng.normal(size=(4, 3)) * 0.2, rng.normal(size=(4, 3))
    dyn = model.discrete(rng.uniform(-3, 3), d, r, e, cfg.dt_s)
    schedule = rng.random((cfg.horizon, 4)) < 0.6
    x0 = rng.normal(size=12)
    x_ref = rng.normal(size=(cfg.horizon, 12))
    return dyn, schedule, x0, x_ref


def _dense_both(dyn: DiscreteDynamics, x0, x_ref, schedule, cfg: mpc_qp.MPCConfig, mass: float):
    layout = mpc_qp.decision_layout(schedule, cfg, "dense")
    got = mpc_qp.build_mpc_problem(dyn, x0, x_ref, schedule, cfg, mass, "dense", layout)
    u_nom = (mass * GRAVITY_M_S2) * layout.fz_share if cfg.input_cost == "nominal" else np.zeros(layout.n_input_var)
    want = mpc_qp._build_dense_numpy(dyn, x0, x_ref, layout.state_w, layout.r_diag, u_nom, layout,
                                     layout.lb_u, layout.ub_u)
    return got, want


@pytest.mark.parametrize("horizon,use_thrust,input_cost", [(5, True, "nominal"), (1, True, "nominal"),
                                                           (8, False, "nominal"), (3, True, "absolute"),
                                                           (20, True, "nominal"), (40, True, "nominal")])
def test_dense_kernel_matches_numpy_build_on_random_states(horizon: int, use_thrust: bool, input_cost: str) -> None:
    cfg = mpc_qp.MPCConfig(horizon=horizon, use_thrust=use_thrust, input_cost=input_cost)
    model = CentroidalModel(6.6, INERTIA)
    rng = np.random.default_rng(horizon)
    for _ in range(40):
        dyn, schedule, x0, x_ref = _random_case(rng, cfg, model)
        got, want = _dense_both(dyn, x0, x_ref, schedule, cfg, model.mass_kg)
        assert np.array_equal(got.P, got.P.T)  # exactly symmetric
        assert _rel(got.P, want.P) < 1e-12 and _rel(got.q, want.q) < 1e-12
        for name in ("G", "h", "lb", "ub"):
            assert np.array_equal(getattr(got, name), getattr(want, name))
        assert got.A is None and got.b is None


def test_dense_build_falls_back_for_other_dynamics() -> None:
    """Dynamics without the centroidal structure (A^2 != I + 2N) take the generic numpy build."""
    cfg = mpc_qp.MPCConfig()
    model = CentroidalModel(6.6, INERTIA)
    dyn, schedule, x0, x_ref = _random_case(np.random.default_rng(7), cfg, model)
    a = dyn.A.copy()
    a[7, 2] = 0.01  # omega driven by theta: A - I no longer nilpotent of order 2
    other = DiscreteDynamics(A=a, B=dyn.B, c=dyn.c)
    got, want = _dense_both(other, x0, x_ref, schedule, cfg, model.mass_kg)
    assert np.array_equal(got.P, want.P) and np.array_equal(got.q, want.q)


@pytest.fixture(scope="module")
def loop_instances():
    """(problem, meta) of every MPC step of a short sparse beam walk (closed-loop states)."""
    from qpbench_husky.closedloop.runner import run_scenario
    from qpbench_husky.closedloop.scenarios import RunOptions

    out = []
    run_scenario(RunOptions("beam", duration_s=0.5, solver="piqp", formulation="sparse"),
                 hooks=[lambda problem, outcome, meta: out.append((problem, meta))])
    return out


def test_kernel_builds_match_on_closed_loop_states(loop_instances) -> None:
    cfg = mpc_qp.MPCConfig()
    mass = Kinematics().mass_kg
    assert len(loop_instances) == 50
    for problem, meta in loop_instances[::3]:
        layout = mpc_qp.decision_layout(meta.contact_schedule, cfg, "sparse")
        data = model_data_from_sparse_problem(problem, layout, meta.x0, meta.x_ref)
        dyn = DiscreteDynamics(A=data.A, B=data.B, c=data.c)
        again = mpc_qp.build_mpc_problem(dyn, meta.x0, meta.x_ref, meta.contact_schedule, cfg, mass, "sparse")
        for name in ("P", "A", "G"):  # the sparse build is a gather of A and B: the same bits
            m, n = getattr(again, name), getattr(problem, name)
            assert (m != n).nnz == 0
        for name in ("q", "h", "b", "lb", "ub"):
            assert np.array_equal(getattr(again, name), getattr(problem, name))
        got, want = _dense_both(dyn, meta.x0, meta.x_ref, meta.contact_schedule, cfg, mass)
        assert _rel(got.P, want.P) < 1e-12 and _rel(got.q, want.q) < 1e-12


def test_kernel_dense_qp_kkt_and_same_solution_as_numpy_build(loop_instances) -> None:
    """Solved dense QPs of the kernel satisfy the KKT conditions and give the solution of the numpy
    build."""
    cfg = mpc_qp.MPCConfig()
    mass = Kinematics().mass_kg
    for problem, meta in loop_instances[10::10]:
        layout = mpc_qp.decision_layout(meta.contact_schedule, cfg, "sparse")
        data = model_data_from_sparse_problem(problem, layout, meta.x0, meta.x_ref)
        dense, numpy_dense = _dense_both(DiscreteDynamics(A=data.A, B=data.B, c=data.c), meta.x0, meta.x_ref,
                                         meta.contact_schedule, cfg, mass)
        sol = qpsolvers.solve_problem(dense, "quadprog")
        assert sol.found
        scale = 1.0 + np.max(np.abs(dense.q))
        assert sol.primal_residual() < 1e-9 and sol.dual_residual() < 1e-9 * scale
        assert abs(sol.duality_gap()) < 1e-7 * scale
        ref = qpsolvers.solve_problem(numpy_dense, "quadprog")
        np.testing.assert_allclose(sol.x, ref.x, rtol=0, atol=1e-7 * (1.0 + np.max(np.abs(ref.x))))


def test_contact_schedule_kernel_matches_numpy_form() -> None:
    for gait in (TrotGait(), TrotGait(period_s=0.25, duty=0.6, start_s=0.1, offsets=(0.1, 0.6, 0.35, 0.85))):
        offsets = np.asarray(gait.offsets, dtype=float)
        for t_s in np.concatenate([np.arange(0.0, 3.0, 0.001), np.random.default_rng(0).uniform(-1, 30, 3000)]):
            t = t_s + 0.01 * np.arange(5)[:, None]
            want = (np.mod((t - gait.start_s) / gait.period_s + offsets, 1.0) < gait.duty - 1e-12) | (t < gait.start_s)
            assert np.array_equal(gait.contact_schedule(float(t_s), 5, 0.01), want)


def test_lever_arms_kernel_matches_per_frame_reads() -> None:
    kin = Kinematics()
    rng = np.random.default_rng(5)
    q_nom = DEFAULT_PARAMS.nominal_joint_angles_rad()
    for _ in range(20):
        quat = rng.normal(size=4)
        kin.update(rng.normal(size=3), quat / np.linalg.norm(quat), q_nom + 0.3 * rng.normal(size=12))
        ref = rng.normal(size=3)
        oMf = kin.data.oMf
        d = np.array([oMf[f].translation for f in kin._foot_ids]) - ref
        r = np.array([oMf[f].translation for f in kin._thruster_ids]) - ref
        e = np.array([oMf[f].rotation @ kin.thrust_axes_local[k] for k, f in enumerate(kin._thruster_ids)])
        got = kin.lever_arms(ref)
        for g, w in zip(got, (d, r, e)):
            assert g.shape == (4, 3)
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-15)
    # The placement arrays track update() (they alias Pinocchio's memory, or are re-read).
    before = kin.lever_arms(np.zeros(3))[0].copy()
    kin.update(np.array([0.3, 0.0, 0.3]), np.array([0.0, 0.0, 0.0, 1.0]), q_nom)
    after = kin.lever_arms(np.zeros(3))[0]
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, kin.foot_positions(), rtol=0, atol=0)


def test_walking_state_and_reference_kernels_match_python_forms() -> None:
    from qpbench_husky.controller.walking import WalkingConfig, WalkingController
    from qpbench_husky.state import RobotState

    ctrl = WalkingController(WalkingConfig(), 0.001)
    rng = np.random.default_rng(2)
    for _ in range(20):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        state = RobotState(t_s=float(rng.uniform(0, 2)), base_pos_m=rng.normal(size=3), base_quat_xyzw=quat,
                           base_lin_vel_m_s=rng.normal(size=3), base_ang_vel_rad_s=rng.normal(size=3),
                           joint_q_rad=DEFAULT_PARAMS.nominal_joint_angles_rad(), joint_qd_rad_s=np.zeros(12),
                           foot_contact=np.ones(4, dtype=bool))
        ctrl.kin.update(state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad)
        x0, origin = ctrl._mpc_state(state)
        p, v, w = state.base_pos_m, state.base_lin_vel_m_s, state.base_ang_vel_rad_s
        rr = ctrl.kin.com() - p
        v = v + (w[1] * rr[2] - w[2] * rr[1], w[2] * rr[0] - w[0] * rr[2], w[0] * rr[1] - w[1] * rr[0])
        assert x0.tobytes() == np.concatenate([state.rpy_rad, ctrl.kin.com(), w, v]).tobytes()
        x_ref = ctrl._reference(x0, state.t_s)
        cfg = ctrl.config
        t = state.t_s + cfg.mpc.dt_s * np.arange(1, cfg.mpc.horizon + 1)
        vs = cfg.v_des_m_s * np.clip((t - cfg.gait.start_s) / cfg.speed_ramp_s, 0.0, 1.0)
        np.testing.assert_allclose(x_ref[:, 9], vs, rtol=0, atol=1e-15)
        np.testing.assert_allclose(x_ref[:, 3], x0[3] + np.cumsum(vs) * cfg.mpc.dt_s, rtol=0, atol=1e-14)
        assert np.all(x_ref[:, 5] == cfg.terrain_top_z_m + ctrl.params.stand_height_m + ctrl._com_drop_m)


def test_violation_kernels_match_numpy_and_reject_nan() -> None:
    rng = np.random.default_rng(4)
    g = rng.normal(size=(7, 5))
    a = rng.normal(size=(3, 5))
    x = rng.normal(size=5)
    lb, ub = -np.ones(5), np.ones(5)
    for G, A in ((g, a), (sp.csc_matrix(g), sp.csc_matrix(a))):
        problem = qpsolvers.Problem(np.eye(5), np.zeros(5), G, rng.normal(size=7), A, rng.normal(size=3), lb, ub)
        assert primal_violation(problem, x) == pytest.approx(_primal_violation_numpy(problem, x), rel=1e-14)
        bad = x.copy()
        bad[2] = np.inf
        assert np.isnan(primal_violation(problem, bad))
    for G, A, b, bounds in ((g, None, None, (None, None)), (sp.csc_matrix(g), None, None, (lb, None)),
                            (None, a, rng.normal(size=3), (None, ub)), (g, sp.csc_matrix(a), np.zeros(3), (lb, ub))):
        problem = qpsolvers.Problem(np.eye(5), np.zeros(5), G, None if G is None else rng.normal(size=7), A, b, *bounds)
        assert primal_violation(problem, x) == pytest.approx(_primal_violation_numpy(problem, x), rel=1e-14)
    problem = qpsolvers.Problem(np.eye(5), np.zeros(5), g, np.full(7, np.nan), None, None, None, None)
    assert np.isnan(primal_violation(problem, x))  # a NaN residual never reads as satisfied
    csr = qpsolvers.Problem(np.eye(5), np.zeros(5), sp.csr_matrix(g), np.zeros(7))  # numpy path
    assert primal_violation(csr, x) == pytest.approx(float(np.max(g @ x)), rel=1e-14)


def _nan_solver(problem, initvals=None, **kwargs):
    sol = qpsolvers.Solution(problem)
    sol.found, sol.x = True, np.full(problem.q.shape, np.nan)
    return sol


def test_solve_checked_still_verifies_the_answer() -> None:
    cfg = mpc_qp.MPCConfig()
    model = CentroidalModel(6.6, INERTIA)
    dyn, _, x0, x_ref = _random_case(np.random.default_rng(9), cfg, model)
    schedule = TrotGait().contact_schedule(0.5, cfg.horizon, cfg.dt_s)
    problem = mpc_qp.build_mpc_problem(dyn, x0, x_ref, schedule, cfg, model.mass_kg, "dense")
    assert solve_checked(problem, "quadprog").status == "solved"
    out = solve_checked(problem, f"{__name__}:_nan_solver")
    assert out.status == "failed" and out.error == "solution has NaN or inf"


def test_replay_side_imports_no_numba() -> None:
    code = ("import sys, qpbench_husky.controller.mpc_qp, qpbench_husky.bench.warmstart, qpbench_husky.report; "
            "sys.exit(1 if 'numba' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def _pinocchio_dense_step(ctrl, state, layout):
    """The dense re-plan as it was before the closed-form kinematics: origin and lever arms from
    Pinocchio (after ctrl.kin.update), then the one-call ``build_kernels.dense_step``."""
    from qpbench_husky.controller.build_kernels import dense_step

    cfg, mpc = ctrl.config, ctrl.config.mpc
    com = cfg.lever_arm_origin == "com"
    origin = ctrl.kin.com() if com else state.base_pos_m
    d, r, e = ctrl.kin.lever_arms(origin)
    height = cfg.terrain_top_z_m + ctrl.params.stand_height_m + (ctrl._com_drop_m if com else 0.0)
    all_cols, var_step, g_template = mpc_qp.dense_kernel_inputs(layout)
    nu = all_cols.shape[0]
    P, q = np.empty((nu, nu)), np.empty(nu)
    u_scale = ctrl.model.mass_kg * GRAVITY_M_S2 if mpc.input_cost == "nominal" else 0.0
    x0, x_ref, ok = dense_step(
        state.base_quat_xyzw, origin, state.base_pos_m, state.base_lin_vel_m_s, state.base_ang_vel_rad_s, com,
        d, r, e, ctrl.model.inverse_inertia_body, ctrl.model.mass_kg, GRAVITY_M_S2, float(state.t_s), mpc.horizon,
        mpc.dt_s, cfg.gait.start_s, cfg.speed_ramp_s, cfg.v_des_m_s, float(cfg.path_y_m), float(height),
        layout.state_w, layout.r_diag, layout.fz_share, u_scale, all_cols, var_step, P, q)
    assert ok
    return x0, x_ref, mpc_qp.dense_problem(P, q, layout, g_template)


def test_walking_dense_step_matches_the_separate_build() -> None:
    """The one-call dense build from Pinocchio's lever arms gives the bits of x0, x_ref and the
    Problem that _mpc_state, lever arms, discrete, _reference and build_mpc_problem give; the
    controller's re-plan (closed-form kinematics in the same compiled call) gives them to 1e-12."""
    from qpbench_husky.controller.walking import WalkingConfig, WalkingController
    from qpbench_husky.state import RobotState

    for cfg in (WalkingConfig(), WalkingConfig(lever_arm_origin="base", mpc=mpc_qp.MPCConfig(input_cost="absolute"))):
        ctrl = WalkingController(cfg, 0.001)
        rng = np.random.default_rng(8)
        for _ in range(10):
            quat = np.array([0.02, -0.03, 0.3, 1.0]) + 0.05 * rng.normal(size=4)
            state = RobotState(t_s=float(rng.uniform(0, 2)), base_pos_m=np.array([0.1, 0.0, 0.3]) + 0.02 * rng.normal(size=3),
                               base_quat_xyzw=quat / np.linalg.norm(quat), base_lin_vel_m_s=0.2 * rng.normal(size=3),
                               base_ang_vel_rad_s=0.5 * rng.normal(size=3),
                               joint_q_rad=DEFAULT_PARAMS.nominal_joint_angles_rad() + 0.1 * rng.normal(size=12),
                               joint_qd_rad_s=np.zeros(12), foot_contact=np.ones(4, dtype=bool))
            ctrl.kin.update(state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad)
            mpc = cfg.mpc
            schedule = cfg.gait.contact_schedule(state.t_s, mpc.horizon, mpc.dt_s)
            layout = mpc_qp.decision_layout(schedule, mpc, "dense")
            x0_p, x_ref_p, problem_p = _pinocchio_dense_step(ctrl, state, layout)
            x0_s, origin = ctrl._mpc_state(state)
            d, r, e = ctrl.kin.lever_arms(origin)
            dyn = ctrl.model.discrete(float(x0_s[2]), d, r, e, mpc.dt_s)
            x_ref_s = ctrl._reference(x0_s, state.t_s)
            want = mpc_qp.build_mpc_problem(dyn, x0_s, x_ref_s, schedule, mpc, ctrl.model.mass_kg, "dense", layout)
            assert x0_p.tobytes() == x0_s.tobytes() and x_ref_p.tobytes() == x_ref_s.tobytes()
            for name in ("P", "q", "G", "h", "lb", "ub"):
                assert getattr(problem_p, name).tobytes() == getattr(want, name).tobytes()
            x0, x_ref, problem = ctrl._dense_step(state, layout)
            assert _rel(x0, x0_s) < 1e-12 and _rel(x_ref, x_ref_s) < 1e-12
            for name in ("P", "q"):
                assert _rel(getattr(problem, name), getattr(want, name)) < 1e-12
            for name in ("G", "h", "lb", "ub"):
                assert getattr(problem, name).tobytes() == getattr(want, name).tobytes()


def test_quat_rpy_kernel_is_roll_pitch_yaw_rad() -> None:
    from qpbench_husky.controller.build_kernels import quat_rpy
    from qpbench_husky.state import roll_pitch_yaw_rad

    rng = np.random.default_rng(11)
    quats = np.concatenate([rng.normal(size=(2000, 4)), [[0.0, 0.7071067811865476, 0.0, 0.7071067811865476]]])
    for quat in quats:
        quat = quat / np.linalg.norm(quat)
        assert quat_rpy(quat).tobytes() == np.array(roll_pitch_yaw_rad(quat)).tobytes()
