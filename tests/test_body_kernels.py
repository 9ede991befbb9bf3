"""The closed-form whole-body kinematics (robot/lever_kernels.py: CoM, feet, thrusters, thrust axes,
lever arms) against Pinocchio on random configurations; the body table refusing models the kernels do
not describe; the walking controller's dense MPC step running without Pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpbench_husky.controller.walking import WalkingConfig, WalkingController
from qpbench_husky.robot import lever_kernels
from qpbench_husky.robot.kinematics import Kinematics
from qpbench_husky.robot.params import DEFAULT_PARAMS
from qpbench_husky.robot.urdf import JOINT_NAMES, THRUSTER_FRAMES, default_urdf_path
from qpbench_husky.state import RobotState


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


def _random_configuration(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = rng.normal(0.0, 0.5, 3)
    quat = rng.normal(size=4)
    return pos, quat / np.linalg.norm(quat), rng.uniform(-1.5, 1.5, 12)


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


def _model() -> pin.Model:
    return pin.buildModelFromUrdf(str(default_urdf_path()), pin.JointModelFreeFlyer())


def _table(model: pin.Model, thruster_frames: tuple[str, ...] = THRUSTER_FRAMES) -> np.ndarray:
    return lever_kernels.body_table(model, [model.getJointId(n) for n in JOINT_NAMES],
                                    [model.getFrameId(f) for f in thruster_frames], Kinematics().thrust_axes_local)


def test_body_table_refuses_models_the_kernels_do_not_describe() -> None:
    table = _table(_model())
    assert table.shape == (5, lever_kernels.BODY_COLS)
    fixed_base = pin.buildModelFromUrdf(str(default_urdf_path()))
    with pytest.raises(ValueError, match="free-flyer"):
        _table(fixed_base)
    heavy_universe = _model()
    heavy_universe.inertias[0] = pin.Inertia(0.5, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="universe carries mass"):
        _table(heavy_universe)
    with pytest.raises(ValueError, match="thruster frame is not fixed in the shank"):
        _table(_model(), tuple(f.replace("thruster", "thigh") for f in THRUSTER_FRAMES))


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
        for call in range(2):  # computed once, then reused
            jacs = kin.foot_jacobians()
            for leg, fid in enumerate(kin._foot_ids):
                want = pin.computeFrameJacobian(kin.model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)[:3, kin._iv[3 * leg:3 * leg + 3]]
                np.testing.assert_allclose(jacs[leg], want, rtol=0, atol=1e-12)


def test_dense_mpc_step_runs_without_pinocchio() -> None:
    """After reset, the walking controller's dense MPC steps never update Pinocchio (the CoM and lever
    arms come from the compiled re-plan, timed in qp_build) and their QPs solve."""
    ctrl = WalkingController(WalkingConfig(), 0.001)
    q_nom = DEFAULT_PARAMS.nominal_joint_angles_rad()
    state = RobotState(t_s=0.0, base_pos_m=np.array([0.0, 0.0, DEFAULT_PARAMS.stand_height_m]),
                       base_quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]), base_lin_vel_m_s=np.zeros(3),
                       base_ang_vel_rad_s=np.zeros(3), joint_q_rad=q_nom, joint_qd_rad_s=np.zeros(12),
                       foot_contact=np.ones(4, dtype=bool))
    ctrl.reset(state)
    calls = []
    original = ctrl.kin.update
    ctrl.kin.update = lambda *args: calls.append(args) or original(*args)  # type: ignore[method-assign]
    rng = np.random.default_rng(23)
    for step in range(3 * ctrl.replan_every):
        state = RobotState(t_s=0.001 * step, base_pos_m=state.base_pos_m + 1e-4 * rng.normal(size=3),
                           base_quat_xyzw=state.base_quat_xyzw, base_lin_vel_m_s=0.01 * rng.normal(size=3),
                           base_ang_vel_rad_s=0.01 * rng.normal(size=3), joint_q_rad=q_nom + 0.01 * rng.normal(size=12),
                           joint_qd_rad_s=np.zeros(12), foot_contact=np.ones(4, dtype=bool))
        ctrl.compute(state)
    assert calls == []
    assert ctrl.stats["mpc_steps"] == 3 and ctrl.stats["qp_failures"] == 0
    assert ctrl.stats["timing_s"]["kinematics"] == 0.0 and ctrl.stats["timing_s"]["qp_build"] > 0.0
