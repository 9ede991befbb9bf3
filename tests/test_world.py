"""The PyBullet world: defaults, terrain, friction, motors, thrusters, pushes, determinism."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

from qpbench_husky.robot.params import DEFAULT_PARAMS
from qpbench_husky.sim.world import BEAM_HEIGHT_M, BEAM_WIDTH_M, Push, World, WorldConfig

MASS_KG = DEFAULT_PARAMS.total_mass_kg


def _floating_world(**config: object) -> World:
    """A world with gravity off and the robot 1 m up: nothing but our forces moves it."""
    world = World(WorldConfig(**config))
    world.client.setGravity(0, 0, 0)
    world.set_base_pose(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]))
    return world


def _momentum(world: World) -> np.ndarray:
    """Total linear momentum of the robot (N s), summed over the base and every link."""
    c, rid = world.client, world.robot_id
    n = c.getNumJoints(rid)
    p = c.getDynamicsInfo(rid, -1)[0] * np.array(c.getBaseVelocity(rid)[0])
    states = c.getLinkStates(rid, list(range(n)), computeLinkVelocity=1, computeForwardKinematics=1)
    for j, s in enumerate(states):
        p += c.getDynamicsInfo(rid, j)[0] * np.array(s[6])
    return p


def _hold_pose_torque(world: World) -> np.ndarray:
    """Joint PD to the nominal pose (internal forces: they move no momentum)."""
    s = world.state()
    return 40.0 * (DEFAULT_PARAMS.nominal_joint_angles_rad() - s.joint_q_rad) - 1.0 * s.joint_qd_rad_s


def _momentum_history(world: World, n_steps: int, thrust_n: np.ndarray | None = None) -> np.ndarray:
    """Momentum before and after each of ``n_steps`` steps with the legs held in place."""
    out = [_momentum(world)]
    for _ in range(n_steps):
        world.step(_hold_pose_torque(world), thrust_n)
        out.append(_momentum(world))
    return np.array(out)


def test_defaults_are_headless_1khz_and_ground_is_flat() -> None:
    with World() as world:
        params = world.client.getPhysicsEngineParameters()
        assert params["fixedTimeStep"] == pytest.approx(1e-3)
        assert world.client.getConnectionInfo()["connectionMethod"] == pybullet.DIRECT
        assert world.beam_id is None
        state = world.state()
        assert state.base_pos_m[2] == pytest.approx(DEFAULT_PARAMS.stand_height_m, abs=1e-6)
        assert world.config.thrust_max_n == 20.0


def test_beam_has_the_configured_size_and_the_robot_starts_on_top() -> None:
    with World(WorldConfig(terrain="beam", beam_length_m=3.0, beam_start_x_m=-1.0)) as world:
        lo, hi = world.client.getAABB(world.beam_id)
        size = np.subtract(hi, lo)
        # AABBs carry Bullet's collision margin, a few millimetres.
        np.testing.assert_allclose(size, [3.0, BEAM_WIDTH_M, BEAM_HEIGHT_M], atol=0.01)
        assert lo[0] == pytest.approx(-1.0, abs=0.01)
        assert world.config.ground_top_z_m == BEAM_HEIGHT_M
        feet = world.foot_positions()
        np.testing.assert_allclose(feet[:, 2], BEAM_HEIGHT_M + DEFAULT_PARAMS.foot_radius_m, atol=1e-6)
        # Foot spheres (r = 0.02 m, under the hips at y = +-0.07 m) reach the beam's edges.
        assert np.all(np.abs(feet[:, 1]) - DEFAULT_PARAMS.foot_radius_m <= BEAM_WIDTH_M / 2 + 1e-9)


def test_friction_is_configurable() -> None:
    with World(WorldConfig(terrain="beam", ground_friction=0.3, foot_friction=0.45)) as world:
        c = world.client
        assert c.getDynamicsInfo(world.ground_id, -1)[1] == pytest.approx(0.3)
        assert c.getDynamicsInfo(world.beam_id, -1)[1] == pytest.approx(0.3)
        for link in world._foot_idx:
            assert c.getDynamicsInfo(world.robot_id, int(link))[1] == pytest.approx(0.45)


def test_unknown_terrain_is_rejected() -> None:
    with pytest.raises(ValueError, match="terrain 'ice'"):
        WorldConfig(terrain="ice")


def test_default_velocity_motors_are_disabled() -> None:
    # A joint spinning under zero commanded torque keeps spinning; PyBullet's default velocity
    # motors would brake it to a stop within a few steps.
    with _floating_world() as world:
        knee = int(world._joint_idx[2])
        world.client.resetJointState(world.robot_id, knee, -1.2, targetVelocity=2.0)
        for _ in range(50):
            world.step(np.zeros(12))
        assert world.state().joint_qd_rad_s[2] > 1.0


@pytest.mark.parametrize("side, legs, sign", [("left", [0, 2], -1.0), ("right", [1, 3], 1.0)])
def test_thrust_on_one_side_pushes_the_body_toward_the_other(side: str, legs: list[int], sign: float) -> None:
    n_steps, thrust_each_n = 100, 10.0
    thrust = np.zeros(4)
    thrust[legs] = thrust_each_n
    applied = np.zeros(3)  # impulse of the thrust vectors as they were applied, N s
    with _floating_world() as world:
        p0 = _momentum(world)
        for _ in range(n_steps):
            _, axes = world.thruster_frames()
            applied += (thrust[:, None] * axes).sum(axis=0) * 1e-3
            world.step(_hold_pose_torque(world), thrust)
        impulse = _momentum(world) - p0
        vy = world.state().base_lin_vel_m_s[1]
    # Two thrusters for 0.1 s: 2 N s, laterally inward; the axes tilt a few degrees as the
    # thrust bends the legs against the PD, and PyBullet damps velocities slightly.
    assert applied[1] == pytest.approx(sign * 2.0, rel=0.02)
    np.testing.assert_allclose(impulse, applied, atol=0.01 * 2.0)
    assert np.sign(vy) == sign


def test_thrusters_are_one_way_and_limited() -> None:
    n_steps = 50
    results = {}
    for name, command in {"none": None, "negative": [-5.0] * 4, "limit": [20.0] * 4, "over": [50.0] * 4}.items():
        with _floating_world() as world:
            results[name] = _momentum_history(world, n_steps, None if command is None else np.array(command))
            if name == "over":
                np.testing.assert_allclose(world.last_thrust_n, 20.0)
    np.testing.assert_array_equal(results["negative"], results["none"])
    np.testing.assert_array_equal(results["over"], results["limit"])
    assert not np.allclose(results["limit"], results["none"])


def test_push_acts_for_exactly_its_duration() -> None:
    force_n, start_s, duration_s = 10.0, 0.05, 0.1
    n_steps = 250
    with _floating_world(pushes=(Push((force_n, 0.0, 0.0), start_s, duration_s),)) as pushed:
        p_push = _momentum_history(pushed, n_steps)
    with _floating_world() as free:
        p_free = _momentum_history(free, n_steps)
    gained = (p_push - p_free)[:, 0]
    per_step = np.diff(gained)
    # Step k advances time from k ms to k+1 ms; the push is on for steps 50..149, each adding F dt.
    active = np.flatnonzero(per_step > 0.5 * force_n * 1e-3)
    np.testing.assert_array_equal(active, np.arange(50, 150))
    assert np.all(np.abs(per_step[:50]) < 1e-9)
    assert np.all(np.abs(per_step[150:]) < 0.02 * force_n * 1e-3)  # only velocity damping after
    assert gained[150] == pytest.approx(force_n * duration_s, rel=0.01)


def test_push_active_window() -> None:
    push = Push((1.0, 0.0, 0.0), start_s=1.0, duration_s=0.5)
    assert not push.active(0.999)
    assert push.active(1.0) and push.active(1.499)
    assert not push.active(1.5)


def test_same_seed_same_run_and_another_seed_differs() -> None:
    def run(seed: int) -> np.ndarray:
        with World(WorldConfig(seed=seed, initial_joint_noise_rad=0.05)) as world:
            q_nom = DEFAULT_PARAMS.nominal_joint_angles_rad()
            for _ in range(300):
                s = world.state()
                world.step(40.0 * (q_nom - s.joint_q_rad) - 1.0 * s.joint_qd_rad_s)
            s = world.state()
            return np.concatenate([s.base_pos_m, s.base_quat_xyzw, s.joint_q_rad])

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4


def test_contact_forces_carry_the_weight_when_standing() -> None:
    with World() as world:
        q_nom = DEFAULT_PARAMS.nominal_joint_angles_rad()
        for _ in range(1000):
            s = world.state()
            world.step(40.0 * (q_nom - s.joint_q_rad) - 1.0 * s.joint_qd_rad_s)
        forces = world.contact_forces()
        assert world.state().foot_contact.all()
        row = np.full(12, np.nan)
        assert world.contact_forces(row) is row and np.array_equal(row, forces.reshape(12))  # the trace's form
    assert forces[:, 2].sum() == pytest.approx(MASS_KG * 9.81, rel=0.02)
    assert np.all(forces[:, 2] > 0)


def test_state_reports_the_urdf_root_velocity() -> None:
    # The base's inertial frame is 1 cm below the URDF root, so a spinning base moves the root
    # differently from the point PyBullet reports; compare with a finite difference of the root.
    with _floating_world() as world:
        world.client.resetBaseVelocity(world.robot_id, [0.3, -0.2, 0.1], [2.0, -1.5, 1.0])
        before = world.state()
        world.step(_hold_pose_torque(world))
        after = world.state()
    finite_difference = (after.base_pos_m - before.base_pos_m) / 1e-3
    np.testing.assert_allclose(before.base_lin_vel_m_s, finite_difference, atol=2e-3)
    np.testing.assert_allclose(after.base_ang_vel_rad_s, [2.0, -1.5, 1.0], atol=0.05)


def test_recorder_camera_follows_the_base(tmp_path) -> None:
    from qpbench_husky.sim.record import Recorder

    with World() as world:
        recorder = Recorder(world, tmp_path / "follow.gif", fps=10)
        near = recorder.render()
        # 2.25 m is 4.5 squares of the 0.5 m checker: the floor pattern cannot line up again.
        world.set_base_pose(np.array([2.25, -0.75, DEFAULT_PARAMS.stand_height_m]), np.array([0.0, 0.0, 0.0, 1.0]))
        far = recorder.render()
        recorder.abort()
    assert near.shape == far.shape == (240, 320, 3)
    for frame in (near, far):
        centre = frame[90:150, 120:200].astype(float).mean(axis=2)
        assert centre.min() < 80  # the dark body box is in the middle of the picture
    # The robot looks the same but the checkered floor behind it moved.
    assert np.abs(near.astype(float) - far.astype(float)).mean() > 5.0
    assert not (tmp_path / "follow.gif").exists()  # aborted: nothing written
