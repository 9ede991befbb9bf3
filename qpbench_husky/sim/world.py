"""PyBullet world: flat ground or a 0.1 m beam, the robot under torque control, knee thrusters, pushes.

Headless (``pybullet.DIRECT``) and 1 kHz by default. Each :class:`World` owns its own physics client,
so several can live in one process. PyBullet clears external forces after every step, so
:meth:`World.step` re-applies thrusts and any active push every step.

Two PyBullet conventions are corrected here so that callers see the URDF's conventions:
the base pose PyBullet reports is that of the base's *inertial* frame (not the URDF root), and its
joint indices differ from our joint order (mapped by name).

Layer: sim.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np


def _import_pybullet_quietly() -> ModuleType:
    """Import pybullet with file descriptor 2 silenced: its C module prints its build time on
    stderr at import, which would be an extra line before every one-line CLI error."""
    import sys

    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet as module
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return module


pybullet = _import_pybullet_quietly()
from pybullet_utils import bullet_client  # noqa: E402

from ..robot.params import DEFAULT_PARAMS, LEG_SIGN_Y, RobotParams
from ..robot.urdf import FOOT_FRAMES, JOINT_NAMES, THRUSTER_FRAMES, default_urdf_path
from ..state import RobotState  # re-exported: the state's home is qpbench_husky.state

__all__ = ["Push", "WorldConfig", "RobotState", "World", "BEAM_WIDTH_M", "BEAM_HEIGHT_M"]

BEAM_WIDTH_M = 0.1
BEAM_HEIGHT_M = 0.1


@dataclass(frozen=True)
class Push:
    """An external force on the base CoM: ``force_n`` (3,) world frame, from ``start_s`` for
    ``duration_s`` (active while start_s <= t < start_s + duration_s, t = time at the step's start)."""

    force_n: tuple[float, float, float]
    start_s: float
    duration_s: float

    def active(self, t_s: float) -> bool:
        # Compare on integer-ish step counts would need dt; a small epsilon absorbs float drift.
        return self.start_s - 1e-9 <= t_s < self.start_s + self.duration_s - 1e-9


@dataclass(frozen=True)
class WorldConfig:
    """What the world contains. ``terrain`` is ``"flat"`` or ``"beam"``."""

    terrain: str = "flat"
    timestep_s: float = 1e-3
    beam_length_m: float = 6.0
    #: x of the beam's rear end; the robot starts at x = 0, so the beam begins behind it.
    beam_start_x_m: float = -0.5
    ground_friction: float = 0.8
    foot_friction: float = 0.8
    thrust_max_n: float = DEFAULT_PARAMS.thrust_max_n
    pushes: tuple[Push, ...] = ()
    #: Std-dev (rad) of a random offset added to the initial joint angles; 0 for a fixed start.
    initial_joint_noise_rad: float = 0.0
    #: Start with the feet this far from the centre line (m); None = under the hips. The beam needs it.
    initial_foot_half_width_m: float | None = None
    seed: int = 0
    params: RobotParams = field(default_factory=lambda: DEFAULT_PARAMS)

    def __post_init__(self) -> None:
        if self.terrain not in ("flat", "beam"):
            raise ValueError(f"unknown terrain {self.terrain!r} (expected 'flat' or 'beam')")
        if self.timestep_s <= 0:
            raise ValueError(f"timestep must be positive, got {self.timestep_s}")

    @property
    def ground_top_z_m(self) -> float:
        """Height of the surface the robot stands on at start."""
        return BEAM_HEIGHT_M if self.terrain == "beam" else 0.0


class _DirectClient(bullet_client.BulletClient):
    """A headless ``BulletClient``. ``BulletClient`` itself connects with ``options=""``, which makes
    PyBullet print ``argv[0]=`` on stdout (breaking ``--json`` output); a plain connect does not."""

    def __init__(self) -> None:  # deliberately not calling BulletClient.__init__
        self._shapes: dict = {}
        self._pid = os.getpid()
        self._client = pybullet.connect(pybullet.DIRECT)


class World:
    """A running simulation. Construct, then call :meth:`state` and :meth:`step` in a loop."""

    def __init__(self, config: WorldConfig = WorldConfig()) -> None:
        self.config = config
        self._rng = np.random.default_rng(config.seed)
        self._client = _DirectClient()
        c = self._client
        c.setGravity(0, 0, -9.81)
        c.setTimeStep(config.timestep_s)
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
        self._step_count = 0
        #: Raw client id: the per-step calls go to pybullet's functions directly (see state()).
        self._cid: int = c._client
        self._contacts: tuple = ()
        self._contacts_step = -1
        self._zero_thrust = np.zeros(4)
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        self.ground_id = c.createMultiBody(0, plane)
        c.changeDynamics(self.ground_id, -1, lateralFriction=config.ground_friction)
        self.beam_id: int | None = None
        if config.terrain == "beam":
            half = [config.beam_length_m / 2, BEAM_WIDTH_M / 2, BEAM_HEIGHT_M / 2]
            col = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.6, 0.45, 0.3, 1])
            self.beam_id = c.createMultiBody(0, col, vis, basePosition=[
                config.beam_start_x_m + config.beam_length_m / 2, 0.0, BEAM_HEIGHT_M / 2])
            c.changeDynamics(self.beam_id, -1, lateralFriction=config.ground_friction)
        p = config.params
        start_z = config.ground_top_z_m + p.stand_height_m
        self.robot_id = c.loadURDF(str(default_urdf_path()), [0, 0, start_z],
                                   flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        self._map_links()
        # The base's inertial frame, relative to the URDF root: PyBullet reports this frame's pose.
        info = c.getDynamicsInfo(self.robot_id, -1)
        self._inertial_pos_local = np.array(info[3])
        self._inertial_quat_local = np.array(info[4])
        # ... and its inverse, the URDF root in the inertial frame, used by state() every step.
        self._root_in_inertial_pos, self._root_in_inertial_quat = c.invertTransform(
            info[3], info[4])
        q0 = p.nominal_joint_angles_rad(config.initial_foot_half_width_m)
        if config.initial_joint_noise_rad > 0:
            q0 = q0 + self._rng.normal(0.0, config.initial_joint_noise_rad, size=12)
        for k, j in enumerate(self._joint_idx):
            c.resetJointState(self.robot_id, int(j), float(q0[k]))
        # Torque control needs PyBullet's default velocity motors switched off (force 0).
        c.setJointMotorControlArray(self.robot_id, self._joint_idx.tolist(), pybullet.VELOCITY_CONTROL,
                                    forces=[0.0] * 12)
        for link in self._foot_idx:
            c.changeDynamics(self.robot_id, int(link), lateralFriction=config.foot_friction)
        self._set_root_pose(np.array([0.0, 0.0, start_z]), np.array([0.0, 0.0, 0.0, 1.0]))
        self.last_thrust_n = np.zeros(4)
        self.last_torque_nm = np.zeros(12)

    # -- set-up helpers ------------------------------------------------------------------------
    def _map_links(self) -> None:
        c = self._client
        by_joint: dict[str, int] = {}
        by_link: dict[str, int] = {}
        for j in range(c.getNumJoints(self.robot_id)):
            info = c.getJointInfo(self.robot_id, j)
            by_joint[info[1].decode()] = j
            by_link[info[12].decode()] = j  # a link's index equals its parent joint's index
        self._joint_idx = np.array([by_joint[n] for n in JOINT_NAMES])
        self._foot_idx = np.array([by_link[n] for n in FOOT_FRAMES])
        self._thruster_idx = np.array([by_link[n] for n in THRUSTER_FRAMES])
        # Plain-int lists for the per-step PyBullet calls, and link index -> leg for contacts.
        self._joint_list = [int(j) for j in self._joint_idx]
        self._foot_list = [int(j) for j in self._foot_idx]
        self._thruster_list = [int(j) for j in self._thruster_idx]
        self._leg_of_link = {link: leg for leg, link in enumerate(self._foot_list)}
        # Thrust points along -y of the shank frame on left legs and +y on right legs (inward).
        self._inward_sign = -np.array(LEG_SIGN_Y, dtype=float)
        self._inward_sign_list = [float(v) for v in self._inward_sign]

    def set_base_pose(self, pos_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        """Teleport the URDF root to ``pos_m`` (3,) with orientation ``quat_xyzw`` (4,), world frame;
        joint angles and velocities are kept. For tests and scripted starts."""
        self._set_root_pose(np.asarray(pos_m, dtype=float), np.asarray(quat_xyzw, dtype=float))

    def _set_root_pose(self, pos: np.ndarray, quat: np.ndarray) -> None:
        c = self._client
        ipos, iquat = c.multiplyTransforms(pos.tolist(), quat.tolist(), self._inertial_pos_local.tolist(),
                                           self._inertial_quat_local.tolist())
        c.resetBasePositionAndOrientation(self.robot_id, ipos, iquat)

    # -- properties ----------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated time (s) at the start of the next step."""
        return self._step_count * self.config.timestep_s

    @property
    def step_count(self) -> int:
        return self._step_count

    @property
    def client(self) -> bullet_client.BulletClient:
        return self._client

    @property
    def client_id(self) -> int:
        """PyBullet physics-client id, for calling ``pybullet.*(..., physicsClientId=...)`` directly."""
        return self._cid

    # -- state ---------------------------------------------------------------------------------
    def state(self) -> RobotState:
        """Measure the robot (exact, noise-free).

        This runs every simulator step, so it calls PyBullet's module functions directly (the
        ``BulletClient`` wrapper costs a few microseconds per call) and does the pose and velocity
        corrections on Python floats instead of small numpy arrays.
        """
        cid, rid = self._cid, self.robot_id
        ipos, iquat = pybullet.getBasePositionAndOrientation(rid, physicsClientId=cid)
        pos, quat = pybullet.multiplyTransforms(ipos, iquat, self._root_in_inertial_pos,
                                                self._root_in_inertial_quat, physicsClientId=cid)
        lin, ang = pybullet.getBaseVelocity(rid, physicsClientId=cid)
        # v_root = v_inertial + w x (p_root - p_inertial)
        rx, ry, rz = pos[0] - ipos[0], pos[1] - ipos[1], pos[2] - ipos[2]
        wx, wy, wz = ang
        lin_root = np.array((lin[0] + wy * rz - wz * ry, lin[1] + wz * rx - wx * rz,
                             lin[2] + wx * ry - wy * rx))
        js = pybullet.getJointStates(rid, self._joint_list, physicsClientId=cid)
        contact = np.zeros(4, dtype=bool)
        for pt in self._contact_points():
            leg = self._leg_of_link.get(pt[3])
            if leg is not None:
                contact[leg] = True
        return RobotState(
            t_s=self.t_s, base_pos_m=np.array(pos), base_quat_xyzw=np.array(quat),
            base_lin_vel_m_s=lin_root, base_ang_vel_rad_s=np.array(ang),
            joint_q_rad=np.array([s[0] for s in js]), joint_qd_rad_s=np.array([s[1] for s in js]),
            foot_contact=contact)

    def _contact_points(self) -> tuple:
        """The robot's contact points of the last step. PyBullet only recomputes them in
        ``stepSimulation``, so one query per step serves :meth:`state` and :meth:`contact_forces`."""
        if self._contacts_step != self._step_count:
            self._contacts = pybullet.getContactPoints(bodyA=self.robot_id, physicsClientId=self._cid)
            self._contacts_step = self._step_count
        return self._contacts

    def foot_positions(self) -> np.ndarray:
        """Foot-sphere centres from PyBullet, shape (4, 3), world (m)."""
        states = pybullet.getLinkStates(self.robot_id, self._foot_list, physicsClientId=self._cid)
        return np.array([s[4] for s in states])

    def thruster_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Thruster positions (4, 3) and thrust directions (4, 3), world frame. The direction is the
        shank-fixed, laterally inward axis, so the leg's posture turns it."""
        states = pybullet.getLinkStates(self.robot_id, self._thruster_list, physicsClientId=self._cid)
        pos = np.array([s[4] for s in states])
        # Column 1 of the link rotation (the shank's y axis in the world frame), written out from
        # the quaternion (x, y, z, w): cheaper than getMatrixFromQuaternion on this hot path.
        axes = np.array([(2.0 * (x * y - z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + x * w))
                         for x, y, z, w in (s[5] for s in states)])
        axes *= self._inward_sign[:, None]
        return pos, axes

    def contact_forces(self, out: np.ndarray | None = None) -> np.ndarray:
        """Ground reaction force on each foot, (4, 3) world (N), summed over contact points. With
        ``out`` (a (12,) array, leg-major) the forces are written there and ``out`` is returned (the
        run loop's trace rows). Sums on Python floats: the same additions in the same order as into
        a zero array, at half the cost of numpy scalar updates."""
        sums = [0.0] * 12
        for pt in self._contact_points():
            leg = self._leg_of_link.get(pt[3])
            if leg is None:
                continue
            # Contact normal points from B to A, so normal force on A (the robot) is +n * fn.
            fn, f1, f2 = pt[9], pt[10], pt[12]
            n, d1, d2 = pt[7], pt[11], pt[13]
            j = 3 * leg
            sums[j] += n[0] * fn + d1[0] * f1 + d2[0] * f2
            sums[j + 1] += n[1] * fn + d1[1] * f1 + d2[1] * f2
            sums[j + 2] += n[2] * fn + d1[2] * f1 + d2[2] * f2
        if out is None:
            return np.array(sums).reshape(4, 3)
        out[:] = sums
        return out

    # -- stepping ------------------------------------------------------------------------------
    def step(self, torque_nm: np.ndarray, thrust_n: np.ndarray | None = None) -> None:
        """Advance one timestep with joint torques (12,) and thruster commands (4,) in newtons.

        Torques are clipped to the actuator limit; thrusts to [0, thrust_max_n] (one-way thrusters).
        """
        cid, rid = self._cid, self.robot_id
        limit = self.config.params.joint_torque_limit_nm
        # minimum/maximum: same result as np.clip at half its overhead on 12 elements (hot path).
        tau = np.minimum(np.maximum(np.asarray(torque_nm, dtype=float), -limit), limit)
        pybullet.setJointMotorControlArray(rid, self._joint_list, pybullet.TORQUE_CONTROL,
                                           forces=tau.tolist(), physicsClientId=cid)
        self.last_torque_nm = tau
        if thrust_n is None:
            thrust = self._zero_thrust
        else:
            thrust = np.minimum(np.maximum(np.asarray(thrust_n, dtype=float), 0.0), self.config.thrust_max_n)
        self.last_thrust_n = thrust
        if thrust.any():
            # thruster_frames() and the force on Python floats: the same operations in the same
            # order (so the same bits), without building five small arrays every step.
            states = pybullet.getLinkStates(rid, self._thruster_list, physicsClientId=cid)
            for k, thrust_k in enumerate(thrust.tolist()):
                if thrust_k <= 0.0:
                    continue
                state = states[k]
                x, y, z, w = state[5]
                sign = self._inward_sign_list[k]
                force = [2.0 * (x * y - z * w) * sign * thrust_k, (1.0 - 2.0 * (x * x + z * z)) * sign * thrust_k,
                         2.0 * (y * z + x * w) * sign * thrust_k]
                pybullet.applyExternalForce(rid, self._thruster_list[k], force, state[4], pybullet.WORLD_FRAME,
                                            physicsClientId=cid)
        if self.config.pushes:
            t = self.t_s
            for push in self.config.pushes:
                if push.active(t):
                    ipos, _ = pybullet.getBasePositionAndOrientation(rid, physicsClientId=cid)
                    pybullet.applyExternalForce(rid, -1, list(push.force_n), ipos, pybullet.WORLD_FRAME,
                                                physicsClientId=cid)
        pybullet.stepSimulation(physicsClientId=cid)
        self._step_count += 1

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._client is not None:
            try:
                self._client.disconnect()
            except pybullet.error:
                pass  # already disconnected

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
