"""The robot model: URDF generation, both engines loading it, and Pinocchio kinematics checked
against PyBullet and against finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet
import pytest

from qpbench_husky.robot import (
    DEFAULT_PARAMS,
    FOOT_FRAMES,
    JOINT_NAMES,
    THRUSTER_FRAMES,
    IKError,
    Kinematics,
    default_urdf_path,
    urdf_text,
)
from qpbench_husky.robot.params import LEG_SIGN_Y
from qpbench_husky.sim.world import World, WorldConfig


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


@pytest.fixture(scope="module")
def world() -> World:
    w = World(WorldConfig())
    yield w
    w.close()


def _random_configuration(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A base pose away from identity and joint angles spread around the nominal pose."""
    pos = rng.uniform(-0.5, 0.5, 3) + np.array([0.0, 0.0, 1.0])
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    q = DEFAULT_PARAMS.nominal_joint_angles_rad() + rng.uniform(-0.5, 0.5, 12)
    return pos, quat, q


def _pose_pybullet(world: World, pos: np.ndarray, quat: np.ndarray, q: np.ndarray) -> None:
    world.set_base_pose(pos, quat)
    for k, j in enumerate(world._joint_idx):
        world.client.resetJointState(world.robot_id, int(j), float(q[k]))


def test_shipped_urdf_is_the_generated_one() -> None:
    assert default_urdf_path().read_text() == urdf_text()


def test_urdf_loads_in_both_engines_with_the_same_mass_and_joints(kin: Kinematics, world: World) -> None:
    assert kin.mass_kg == pytest.approx(6.6, abs=1e-9)
    assert DEFAULT_PARAMS.total_mass_kg == pytest.approx(6.6, abs=1e-9)
    c = world.client
    masses = [c.getDynamicsInfo(world.robot_id, -1)[0]]
    masses += [c.getDynamicsInfo(world.robot_id, j)[0] for j in range(c.getNumJoints(world.robot_id))]
    assert sum(masses) == pytest.approx(6.6, abs=1e-9)
    for name in JOINT_NAMES:
        assert kin.model.existJointName(name)
        joint = kin.model.joints[kin.model.getJointId(name)]
        assert kin.model.effortLimit[joint.idx_v] == pytest.approx(9.9)
    for frame in (*FOOT_FRAMES, *THRUSTER_FRAMES):
        assert kin.model.existFrame(frame)
    # PyBullet: every actuated joint is revolute with the 9.9 N m limit.
    for j in world._joint_idx:
        info = c.getJointInfo(world.robot_id, int(j))
        assert info[2] == pybullet.JOINT_REVOLUTE
        assert info[10] == pytest.approx(9.9)


def test_nominal_pose_puts_feet_under_the_hips_at_standing_height(kin: Kinematics) -> None:
    p = DEFAULT_PARAMS
    kin.update(np.array([0.0, 0.0, p.stand_height_m]), np.array([0.0, 0.0, 0.0, 1.0]),
               p.nominal_joint_angles_rad())
    feet = kin.foot_positions()
    for leg in range(4):
        hip = p.hip_position_m(leg)
        np.testing.assert_allclose(feet[leg, :2], hip[:2], atol=1e-9)
        assert feet[leg, 2] == pytest.approx(p.foot_radius_m, abs=1e-9)  # sphere resting on z = 0
    # Thrusters point laterally inward: left legs toward -y, right legs toward +y.
    np.testing.assert_allclose(kin.thrust_axes(), [[0.0, -s, 0.0] for s in LEG_SIGN_Y], atol=1e-9)


def test_foot_and_thruster_positions_agree_with_pybullet(kin: Kinematics, world: World) -> None:
    rng = np.random.default_rng(7)
    worst_foot = worst_thruster = worst_axis = 0.0
    for _ in range(20):
        pos, quat, q = _random_configuration(rng)
        _pose_pybullet(world, pos, quat, q)
        kin.update(pos, quat, q)
        # PyBullet reports the pose of its inertial frame; World.state corrects it to the URDF root.
        state = world.state()
        # (PyBullet's transform helpers round to single precision: ~1e-8 m at this range.)
        np.testing.assert_allclose(state.base_pos_m, pos, atol=1e-7)
        np.testing.assert_allclose(state.joint_q_rad, q, atol=1e-12)
        worst_foot = max(worst_foot, np.abs(world.foot_positions() - kin.foot_positions()).max())
        t_pos, t_axes = world.thruster_frames()
        worst_thruster = max(worst_thruster, np.abs(t_pos - kin.thruster_positions()).max())
        worst_axis = max(worst_axis, np.abs(t_axes - kin.thrust_axes()).max())
    assert worst_foot < 1e-6
    assert worst_thruster < 1e-6
    assert worst_axis < 1e-6


def test_com_and_composite_inertia_agree_with_pybullet(kin: Kinematics, world: World) -> None:
    rng = np.random.default_rng(3)
    pos, quat, q = _random_configuration(rng)
    _pose_pybullet(world, pos, quat, q)
    kin.update(pos, quat, q)
    c, rid = world.client, world.robot_id
    bodies = []  # (mass, COM world position, inertial-frame rotation, principal inertia)
    base_com, base_orn = c.getBasePositionAndOrientation(rid)
    info = c.getDynamicsInfo(rid, -1)
    bodies.append((info[0], np.array(base_com), base_orn, np.array(info[2])))
    for j in range(c.getNumJoints(rid)):
        ls = c.getLinkState(rid, j, computeForwardKinematics=True)
        info = c.getDynamicsInfo(rid, j)
        bodies.append((info[0], np.array(ls[0]), ls[1], np.array(info[2])))
    mass = sum(b[0] for b in bodies)
    com = sum(b[0] * b[1] for b in bodies) / mass
    np.testing.assert_allclose(kin.com(), com, atol=1e-7)
    inertia = np.zeros((3, 3))
    for m, r, orn, principal in bodies:
        rot = np.array(c.getMatrixFromQuaternion(orn)).reshape(3, 3)
        d = r - com
        inertia += rot @ np.diag(principal) @ rot.T + m * (d @ d * np.eye(3) - np.outer(d, d))
    np.testing.assert_allclose(kin.composite_inertia(), inertia, atol=1e-7)


def test_foot_jacobians_match_finite_differences(kin: Kinematics) -> None:
    rng = np.random.default_rng(11)
    eps = 1e-6
    for _ in range(5):
        pos, quat, q = _random_configuration(rng)
        kin.update(pos, quat, q)
        jac = kin.foot_jacobians()
        numeric = np.empty((4, 3, 3))
        for leg in range(4):
            for j in range(3):
                dq = np.zeros(12)
                dq[3 * leg + j] = eps
                kin.update(pos, quat, q + dq)
                plus = kin.foot_positions()[leg]
                kin.update(pos, quat, q - dq)
                minus = kin.foot_positions()[leg]
                numeric[leg, :, j] = (plus - minus) / (2 * eps)
        np.testing.assert_allclose(jac, numeric, atol=1e-7)


def test_lever_arms_are_relative_to_the_reference(kin: Kinematics) -> None:
    p = DEFAULT_PARAMS
    base = np.array([0.1, -0.2, p.stand_height_m])
    kin.update(base, np.array([0.0, 0.0, 0.0, 1.0]), p.nominal_joint_angles_rad())
    d, r, e = kin.lever_arms(base)
    np.testing.assert_allclose(d, kin.foot_positions() - base, atol=1e-12)
    np.testing.assert_allclose(r, kin.thruster_positions() - base, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-12)
    # Feet hang straight below the hips: d_i = (+-0.15, +-0.07, -(0.28 - 0.02)).
    assert d[0] == pytest.approx([0.15, 0.07, -0.26], abs=1e-9)
    # Thrusters sit at the knees, 3 cm outside the leg plane.
    assert abs(r[0, 1]) == pytest.approx(0.07 + p.thruster_offset_y_m, abs=1e-9)


def test_leg_ik_reaches_a_foot_target_and_rejects_an_unreachable_one(kin: Kinematics) -> None:
    p = DEFAULT_PARAMS
    q0 = p.nominal_joint_angles_rad()
    base = np.array([0.0, 0.0, p.stand_height_m])
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    kin.update(base, quat, q0)
    target = kin.foot_positions()[2] + np.array([0.04, -0.02, 0.05])
    q_leg = kin.leg_ik(2, target, q0[6:9])
    q = q0.copy()
    q[6:9] = q_leg
    kin.update(base, quat, q)
    np.testing.assert_allclose(kin.foot_positions()[2], target, atol=1e-5)
    # The other legs did not move.
    np.testing.assert_allclose(kin.foot_positions()[[0, 1, 3]][:, 2], p.foot_radius_m, atol=1e-9)
    with pytest.raises(IKError, match="leg 1"):
        kin.leg_ik(1, base + np.array([0.15, -0.07, -1.0]), q0[3:6])


def test_pinocchio_maps_joints_by_name_not_by_order(kin: Kinematics) -> None:
    # Moving one joint in package order moves exactly that joint in Pinocchio's configuration.
    for k, name in enumerate(JOINT_NAMES):
        q = np.zeros(12)
        q[k] = 0.3
        kin.update(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), q)
        q_pin = kin.pinocchio_q()
        idx_q = kin.model.joints[kin.model.getJointId(name)].idx_q
        assert q_pin[idx_q] == pytest.approx(0.3)
        assert np.count_nonzero(q_pin[7:]) == 1
        assert pin.isNormalized(kin.model, q_pin)


def test_standing_pose_mass_properties_match_the_readme(kin: Kinematics) -> None:
    # docs/robot-and-controller.md, "Robot model": CoM 4.6 cm below and 2.7 cm behind the base origin, composite inertia
    # about the CoM diag(0.054, 0.138, 0.127) kg m^2.
    p = DEFAULT_PARAMS
    base = np.array([0.0, 0.0, p.stand_height_m])
    kin.update(base, np.array([0.0, 0.0, 0.0, 1.0]), p.nominal_joint_angles_rad())
    np.testing.assert_allclose(kin.com() - base, [-0.027, 0.0, -0.046], atol=5e-4)
    inertia = kin.composite_inertia()
    np.testing.assert_allclose(np.diag(inertia), [0.054, 0.138, 0.127], atol=1e-3)
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)
