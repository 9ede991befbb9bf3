"""The compiled leg kernels against what they replace: Pinocchio (foot positions, Jacobians, gravity
torques, the damped least-squares IK; the whole-body CoM, thrusters, thrust axes and lever arms of
robot/lever_kernels.py), the numpy formulas of the gait and the joint PD, and PyBullet
(the run loop's foot pre-check)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpbench_husky.closedloop import stepping
from qpbench_husky.closedloop.loop_kernels import step_check
from qpbench_husky.closedloop.runner import run_scenario
from qpbench_husky.closedloop.scenarios import RunOptions
from qpbench_husky.controller import gait as gait_module
from qpbench_husky.controller.gait import TrotGait
from qpbench_husky.controller.leg_plan_kernels import KD, KP, Q_DES, QD_DES, TAU_FF, step_commands
from qpbench_husky.controller.walking import WalkingController
from qpbench_husky.robot import leg_kernels, lever_kernels
from qpbench_husky.robot.kinematics import IKError, Kinematics, leg_geometry_of_urdf
from qpbench_husky.robot.params import DEFAULT_PARAMS
from qpbench_husky.robot.urdf import JOINT_NAMES
from qpbench_husky.sim.world import World, WorldConfig
from qpbench_husky.state import roll_pitch_yaw_rad


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


def _random_configuration(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = rng.normal(0.0, 0.5, 3)
    quat = rng.normal(size=4)
    return pos, quat / np.linalg.norm(quat), rng.uniform(-1.5, 1.5, 12)


def _pinocchio_leg_ik(kin: Kinematics, leg: int, target: np.ndarray, q_start: np.ndarray, tol_m: float,
                      max_iter: int, damping: float = 1e-4) -> np.ndarray | None:
    """The previous Pinocchio implementation of Kinematics.leg_ik (None where it raised)."""
    data = kin.model.createData()
    iq, iv = kin._iq[3 * leg:3 * leg + 3], kin._iv[3 * leg:3 * leg + 3]
    fid = kin._foot_ids[leg]
    q = kin.pinocchio_q()
    q[iq] = q_start
    for _ in range(max_iter):
        jac = pin.computeFrameJacobian(kin.model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3, iv]
        pin.updateFramePlacement(kin.model, data, fid)
        err = target - data.oMf[fid].translation
        if np.linalg.norm(err) < tol_m:
            return q[iq].copy()
        q[iq] += jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(3), err)
    return None


def test_foot_positions_jacobians_and_gravity_torques_equal_pinocchio(kin: Kinematics) -> None:
    rng = np.random.default_rng(3)
    foot, jac, tau = np.empty(3), np.empty((3, 3)), np.empty(3)
    rot = np.empty((3, 3))
    for _ in range(30):
        pos, quat, q = _random_configuration(rng)
        kin.update(pos, quat, q)
        leg_kernels.quat_to_rotation(quat, rot)
        np.testing.assert_allclose(rot, kin.base_rotation(), rtol=0, atol=1e-15)
        feet, jacs, gravity = kin.foot_positions(), kin.foot_jacobians(), kin.joint_gravity_torques()
        for leg in range(4):
            q_leg = q[3 * leg:3 * leg + 3].copy()
            leg_kernels.leg_foot_jacobian(kin.leg_geometry, leg, rot, pos, q_leg, foot, jac)
            leg_kernels.leg_gravity_torques(kin.leg_geometry, leg, kin.gravity_m_s2, rot, q_leg, tau)
            np.testing.assert_allclose(foot, feet[leg], rtol=0, atol=1e-12)
            np.testing.assert_allclose(jac, jacs[leg], rtol=0, atol=1e-12)
            np.testing.assert_allclose(tau, gravity[3 * leg:3 * leg + 3], rtol=1e-9, atol=1e-12)
        all_feet = np.empty((4, 3))
        lowest = leg_kernels.foot_positions_m(kin.leg_geometry, pos, quat, q, all_feet)
        np.testing.assert_allclose(all_feet, feet, rtol=0, atol=1e-12)
        assert lowest == all_feet[:, 2].min()


def test_com_feet_thrusters_axes_and_lever_arms_equal_pinocchio(kin: Kinematics) -> None:
    rng = np.random.default_rng(21)
    com, feet, thrusters, axes = np.empty(3), np.empty((4, 3)), np.empty((4, 3)), np.empty((4, 3))
    for _ in range(50):
        pos, quat, q = _random_configuration(rng)
        kin.update(pos, quat, q)
        lever_kernels.body_kinematics(kin.leg_geometry, kin.body_table, pos, quat, q, com, feet, thrusters, axes)
        np.testing.assert_allclose(com, kin.com(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(feet, kin.foot_positions(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(thrusters, kin.thruster_positions(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(axes, kin.thrust_axes(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, rtol=0, atol=1e-12)
        for about_com in (True, False):
            reference, d, r, e = lever_kernels.lever_arms_closed_form(kin.leg_geometry, kin.body_table, pos, quat, q,
                                                                      about_com)
            want_ref = kin.com() if about_com else pos
            np.testing.assert_allclose(reference, want_ref, rtol=0, atol=1e-12)
            for got, want in zip((d, r, e), kin.lever_arms(want_ref)):
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # Pinocchio's CoM is the mass-weighted mean of every body: the base's own share is in the table.
    assert kin.body_table[4, 4] == pytest.approx(kin.mass_kg, rel=1e-15)


def test_foot_jacobians_follow_each_update(kin: Kinematics) -> None:
    """update() defers the Jacobians to the first foot_jacobians(): they must be those of the
    latest configuration, as computeFrameJacobian gives them on fresh data."""
    rng = np.random.default_rng(22)
    data = kin.model.createData()
    for _ in range(5):
        for _ in range(2):  # two updates in a row: the second one's configuration counts
            pos, quat, q = _random_configuration(rng)
            kin.update(pos, quat, q)
        qp = kin.pinocchio_q()
        for _call in range(2):  # computed once, then reused
            jacs = kin.foot_jacobians()
            for leg, fid in enumerate(kin._foot_ids):
                want = pin.computeFrameJacobian(kin.model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)[:3, kin._iv[3 * leg:3 * leg + 3]]
                np.testing.assert_allclose(jacs[leg], want, rtol=0, atol=1e-12)


def test_leg_ik_takes_the_same_steps_as_the_pinocchio_iteration(kin: Kinematics) -> None:
    rng = np.random.default_rng(4)
    q0 = DEFAULT_PARAMS.nominal_joint_angles_rad(0.03)
    base, quat = np.array([0.0, 0.0, 0.38]), np.array([0.01, -0.02, 0.005, 1.0]) / np.linalg.norm([0.01, -0.02, 0.005, 1.0])
    kin.update(base, quat, q0)
    feet = kin.foot_positions()
    reached = failed = 0
    for _ in range(60):
        leg = int(rng.integers(4))
        # Near targets (swing steps) and far ones (beyond the 0.4 m reach, or too few iterations).
        target = feet[leg] + rng.normal(0.0, 0.03 if rng.random() < 0.7 else 0.3, 3)
        q_start = q0[3 * leg:3 * leg + 3] + rng.normal(0.0, 0.05, 3)
        for tol_m, max_iter in ((1e-4, 5), (1e-6, 20)):
            expected = _pinocchio_leg_ik(kin, leg, target, q_start, tol_m, max_iter)
            if expected is None:
                with pytest.raises(IKError, match=f"leg {leg}"):
                    kin.leg_ik(leg, target, q_start, tol_m=tol_m, max_iter=max_iter)
                failed += 1
                continue
            q_leg = kin.leg_ik(leg, target, q_start, tol_m=tol_m, max_iter=max_iter)
            np.testing.assert_allclose(q_leg, expected, rtol=0, atol=1e-9)
            # Round trip through Pinocchio: the foot is at the target.
            q = q0.copy()
            q[3 * leg:3 * leg + 3] = q_leg
            kin.update(base, quat, q)
            assert np.linalg.norm(kin.foot_positions()[leg] - target) < tol_m
            kin.update(base, quat, q0)
            reached += 1
    assert reached > 40 and failed > 5  # both branches were exercised


def test_solve3_matches_numpy_and_refuses_a_singular_matrix() -> None:
    rng = np.random.default_rng(5)
    out = np.empty(3)
    for _ in range(50):
        a, b = rng.normal(size=(3, 3)), rng.normal(size=3)
        assert leg_kernels.solve3(a, b, out)
        np.testing.assert_allclose(out, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
    assert not leg_kernels.solve3(np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]), np.ones(3), out)


def test_geometry_table_refuses_a_chain_the_kernels_do_not_model(kin: Kinematics) -> None:
    model = kin.model.copy()
    ids = [model.getJointId(n) for n in JOINT_NAMES]
    model.jointPlacements[ids[4]] = pin.SE3(pin.utils.rpyToMatrix(0.1, 0.0, 0.0), np.array([0.0, 0.0, -0.2]))
    with pytest.raises(ValueError, match="placement rotates"):
        leg_kernels.leg_geometry_table(model, ids, kin._foot_ids)


def test_gait_functions_equal_their_numpy_formulas() -> None:
    gait = TrotGait()
    for t in np.linspace(0.0, 3.0, 997):
        ph = gait.phase(float(t))
        s = (ph - gait.duty) / max(1.0 - gait.duty, 1e-12)
        stance, progress = gait.stance_and_swing_progress(float(t))
        # The previous vector form, bit for bit.
        assert np.array_equal(stance, ph < gait.duty - 1e-12)
        assert np.array_equal(progress, np.where(ph >= gait.duty, np.clip(s, 0.0, 1.0), 0.0))
    rng = np.random.default_rng(6)
    for _ in range(50):
        start, end, height = rng.normal(size=3), rng.normal(size=3), float(rng.uniform(0.0, 0.1))
        apex = 0.5 * (start + end) + np.array([0.0, 0.0, height])
        ctrl_np = np.array([start, start, (16.0 * apex - 5.0 * start - 5.0 * end) / 6.0, end, end])
        ctrl = gait_module.bezier_control_points(start, end, height)
        np.testing.assert_allclose(ctrl, ctrl_np, rtol=1e-12, atol=1e-15)
        s = float(rng.uniform(-0.1, 1.1))
        sc = min(max(s, 0.0), 1.0)
        k = np.arange(5)
        basis4 = np.array([1.0, 4.0, 6.0, 4.0, 1.0]) * sc**k * (1.0 - sc) ** (4 - k)
        basis3 = np.array([1.0, 3.0, 3.0, 1.0]) * sc ** k[:4] * (1.0 - sc) ** (3 - k[:4])
        pos, vel = gait_module.bezier_swing_point(ctrl_np, s)
        np.testing.assert_allclose(pos, basis4 @ ctrl_np, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(vel, basis3 @ (4.0 * np.diff(ctrl_np, axis=0)), rtol=1e-12, atol=1e-13)
        hip, v, v_des = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        expected = hip + v * 0.15 / 2.0 + 0.1 * (v - v_des)
        expected[2] = hip[2]
        assert np.array_equal(gait_module.raibert_foot_target(hip, v, v_des, 0.15, 0.1), expected)


def test_step_commands_are_the_numpy_pd_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    tau, thrust = np.empty(12), np.empty(4)
    for _ in range(50):
        plan, q, qd, u0 = rng.normal(size=(5, 12)), rng.normal(size=12), rng.normal(size=12), rng.normal(size=16)
        lag = float(rng.uniform(0.0, 0.01))
        step_commands(plan, lag, q, qd, u0, tau, thrust)
        expected = plan[TAU_FF] + (plan[QD_DES] * lag + plan[Q_DES] - q) * plan[KP] + (plan[QD_DES] - qd) * plan[KD]
        assert np.array_equal(tau, expected) and np.array_equal(thrust, u0[12:16])


def _reference_plan_legs(ctrl: WalkingController, state, plan: np.ndarray, swing_start: np.ndarray,
                         was_stance: np.ndarray) -> int:
    """The previous leg plan on Pinocchio and numpy (in place on copies; returns its IK failures)."""
    cfg, kin = ctrl.config, Kinematics()
    kin.update(state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad)
    stance, progress = cfg.gait.stance_and_swing_progress(state.t_s)
    jac, tau_g, feet, rot = kin.foot_jacobians(), kin.joint_gravity_torques(), kin.foot_positions(), kin.base_rotation()
    failures = 0
    for leg in range(4):
        sl = slice(3 * leg, 3 * leg + 3)
        if stance[leg]:
            plan[TAU_FF, sl] = tau_g[sl] - jac[leg].T @ ctrl._u0[sl]
            plan[KP, sl], plan[KD, sl], plan[Q_DES, sl], plan[QD_DES, sl] = 0.0, cfg.stance_kd, state.joint_q_rad[sl], 0.0
            was_stance[leg] = True
            continue
        if was_stance[leg]:
            swing_start[leg], was_stance[leg] = feet[leg], False
        v = state.base_lin_vel_m_s.copy()
        v[2] = 0.0
        remaining = (1.0 - progress[leg]) * cfg.gait.swing_duration_s
        hip = state.base_pos_m + rot @ ctrl._hip_base[leg] + v * remaining
        ground = np.array([hip[0], hip[1], cfg.terrain_top_z_m + DEFAULT_PARAMS.foot_radius_m])
        target = ground + v * cfg.gait.stance_duration_s / 2.0 + cfg.raibert_gain * (v - [ctrl._v_des(state.t_s), 0, 0])
        target[2] = ground[2]
        if cfg.foot_y_limit_m is not None:
            target[1] = np.clip(target[1], cfg.path_y_m - cfg.foot_y_limit_m, cfg.path_y_m + cfg.foot_y_limit_m)
        apex = 0.5 * (swing_start[leg] + target) + [0.0, 0.0, cfg.swing_height_m]
        ctrl_pts = np.array([swing_start[leg], swing_start[leg], (16 * apex - 5 * swing_start[leg] - 5 * target) / 6,
                             target, target])
        s = float(progress[leg])
        k = np.arange(5)
        pos = (np.array([1.0, 4.0, 6.0, 4.0, 1.0]) * s**k * (1 - s) ** (4 - k)) @ ctrl_pts
        vel = (np.array([1.0, 3.0, 3.0, 1.0]) * s ** k[:4] * (1 - s) ** (3 - k[:4])) @ (4 * np.diff(ctrl_pts, axis=0))
        q_leg = _pinocchio_leg_ik(kin, leg, pos, plan[Q_DES, sl].copy(), 1e-4, 5)
        if q_leg is None:
            failures += 1
        else:
            plan[Q_DES, sl] = q_leg
        plan[QD_DES, sl] = np.linalg.solve(jac[leg] + 1e-6 * np.eye(3), vel / cfg.gait.swing_duration_s)
        plan[TAU_FF, sl], plan[KP, sl], plan[KD, sl] = tau_g[sl], cfg.swing_kp, cfg.swing_kd
    return failures


def test_leg_plan_equals_the_pinocchio_and_numpy_plan_along_a_beam_walk(monkeypatch: pytest.MonkeyPatch) -> None:
    checked = {"plans": 0, "swing": 0}
    original = WalkingController._plan_legs

    def plan_and_compare(self: WalkingController, state) -> None:
        plan, start, was = self._leg_plan.copy(), self._swing_start.copy(), self._was_stance.copy()
        failures_before = self._counts["ik_failures"]
        expected_failures = _reference_plan_legs(self, state, plan, start, was)
        original(self, state)
        np.testing.assert_allclose(self._leg_plan, plan, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(self._swing_start, start, rtol=0, atol=1e-12)
        assert np.array_equal(self._was_stance, was)
        assert self._counts["ik_failures"] - failures_before == expected_failures
        checked["plans"] += 1
        checked["swing"] += int((plan[KP] > 0).sum() // 3)

    monkeypatch.setattr(WalkingController, "_plan_legs", plan_and_compare)
    result = run_scenario(RunOptions("beam", duration_s=0.8))
    assert result.summary["survived"]
    assert checked["plans"] == 80 and checked["swing"] > 40


def test_step_check_equals_the_python_attitude_and_lags_pybullet_feet_by_one_step() -> None:
    geom = leg_geometry_of_urdf()
    rng = np.random.default_rng(8)
    feet, pos_row, rpy_row = np.empty((4, 3)), np.empty(3), np.empty(3)
    with World(WorldConfig(terrain="beam", initial_foot_half_width_m=0.03)) as world:
        worst = moved = 0.0
        foot_z_before = None
        for _ in range(300):
            state = world.state()
            last = world.last_thrust_n.copy()
            peak = rng.uniform(0.0, 3.0, 4)
            peak_np = np.maximum(peak, last)
            roll, pitch, yaw, base_z, foot_z = step_check(geom, state.base_pos_m, state.base_quat_xyzw,
                                                          state.joint_q_rad, last, peak, pos_row, rpy_row, feet)
            assert np.array_equal(pos_row, state.base_pos_m) and tuple(rpy_row) == (roll, pitch, yaw)
            assert foot_z == feet[:, 2].min()
            assert (roll, pitch, yaw) == roll_pitch_yaw_rad(state.base_quat_xyzw)  # the same bits
            assert base_z == state.base_pos_m[2] and np.array_equal(peak, peak_np)
            # PyBullet's link states are those of the state before the last step (of this state
            # before the first): what the run loop's pre-check relies on.
            pybullet_z = world.foot_positions()[:, 2].min()
            worst = max(worst, abs(pybullet_z - (foot_z if foot_z_before is None else foot_z_before)))
            if foot_z_before is not None:
                moved = max(moved, abs(foot_z - foot_z_before))
            foot_z_before = foot_z
            # Joint torques that swing the legs about, so the feet move.
            world.step(rng.normal(0.0, 2.0, 12), rng.uniform(0.0, 5.0, 4))
    assert worst < 1e-7 < stepping.FOOT_PRECHECK_MARGIN_M / 50 and moved > 1e-3
    peak = np.array([1.0, np.nan, 2.0, 0.0])
    step_check(geom, state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad, np.array([np.nan, 1.0, 3.0, 0.0]), peak,
               pos_row, rpy_row, feet)
    assert np.array_equal(peak, np.maximum(np.array([1.0, np.nan, 2.0, 0.0]), [np.nan, 1.0, 3.0, 0.0]), equal_nan=True)


def test_the_run_loop_and_the_controller_use_one_geometry_table(kin: Kinematics) -> None:
    assert kin.leg_geometry.shape == (4, leg_kernels.GEOM_COLS)
    assert np.array_equal(kin.leg_geometry, leg_geometry_of_urdf())
    assert not leg_geometry_of_urdf().flags.writeable  # shared by every run of the process


def test_a_kernel_cache_is_dropped_when_a_module_it_calls_changes(tmp_path) -> None:
    module, dependency = tmp_path / "kernels.py", tmp_path / "gait.py"
    module.write_text("# kernels\n")
    dependency.write_text("def f(x):\n    return x\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    own, other = cache / "kernels.plan-10.py311.nbi", cache / "gait.f-1.py311.nbi"

    def refresh() -> None:
        own.write_text("index")
        other.write_text("index")
        leg_kernels.drop_cache_if_dependencies_changed(module, [dependency])

    refresh()  # no digest yet: whatever is cached may be stale
    assert not own.exists() and other.exists()
    refresh()  # the dependency as it was: the cache stays
    assert own.exists()
    dependency.write_text("def f(x):\n    return 2 * x\n")
    refresh()
    assert not own.exists() and other.exists()
