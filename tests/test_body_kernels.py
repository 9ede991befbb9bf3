"""The closed-form whole-body kinematics (robot/lever_kernels.py): the body table refusing models the
kernels do not describe; the walking controller's dense MPC step running without Pinocchio. (The
kernels against Pinocchio on random configurations: tests/test_leg_kernels.py.)"""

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
