"""Kinematics of the robot on Pinocchio (free-flyer base).

All positions are in metres in the world frame unless a name says ``_base``; Jacobians are 3 x 3 per
leg (foot position with respect to that leg's abad, pitch and knee angles, world-aligned axes), since
the base-velocity columns are not needed by the controller. Joint vectors use the package order
:data:`~qpbench_husky.robot.urdf.JOINT_NAMES`; Pinocchio's own order is mapped by joint name.
The leg IK, and the walking controller's leg plan, use the closed-form leg kinematics of
:mod:`.leg_kernels` (numba), read from this Pinocchio model and checked against it; the walking
controller's dense re-plan takes the CoM and the lever arms from the closed form of
:mod:`.lever_kernels` (tables :attr:`Kinematics.leg_geometry` and :attr:`Kinematics.body_table`).

Layer: robot.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..errors import QpbenchError
from .params import DEFAULT_PARAMS, LEG_SIGN_Y, RobotParams
from .urdf import FOOT_FRAMES, JOINT_NAMES, THRUSTER_FRAMES, default_urdf_path

__all__ = ["Kinematics", "IKError", "leg_geometry_of_urdf"]


def _leg_geometry(model: Any, foot_frame_ids: list[int]) -> np.ndarray:
    """The leg kernels' geometry table of a Pinocchio ``model`` (see :mod:`.leg_kernels`)."""
    from . import leg_kernels  # numba: loaded by the closed loop only, not at this module's import

    return leg_kernels.leg_geometry_table(model, [model.getJointId(n) for n in JOINT_NAMES], foot_frame_ids)


@functools.lru_cache(maxsize=4)
def leg_geometry_of_urdf(urdf_path: Path | None = None) -> np.ndarray:
    """The (4, leg_kernels.GEOM_COLS) leg geometry table (m, kg) of the robot in ``urdf_path``
    (default: the shipped URDF), read-only; built once per path and process."""
    model = pin.buildModelFromUrdf(str(urdf_path or default_urdf_path()), pin.JointModelFreeFlyer())
    table = _leg_geometry(model, [model.getFrameId(f) for f in FOOT_FRAMES])
    table.setflags(write=False)
    return table


class IKError(QpbenchError):
    """Raised when leg inverse kinematics does not converge to the requested tolerance."""


class Kinematics:
    """Forward kinematics, foot Jacobians, CoM, composite inertia and MPC lever arms.

    Call :meth:`update` with the base pose and joint angles, then read the quantities. The object
    keeps one Pinocchio ``Data``; it is not thread-safe.
    """

    def __init__(self, urdf_path: Path | None = None, params: RobotParams = DEFAULT_PARAMS) -> None:
        self.params = params
        path = str(urdf_path or default_urdf_path())
        self.model = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        # idx_q / idx_v of each of our joints inside Pinocchio's configuration / velocity vectors.
        self._iq = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in JOINT_NAMES])
        self._iv = np.array([self.model.joints[self.model.getJointId(n)].idx_v for n in JOINT_NAMES])
        # Each leg's velocity columns; a slice when they are contiguous (they are for this URDF),
        # because basic slicing is several times cheaper than fancy indexing on the hot path.
        self._leg_v_cols: list[slice | np.ndarray] = []
        for leg in range(4):
            cols = self._iv[3 * leg:3 * leg + 3]
            contiguous = bool(np.all(np.diff(cols) == 1))
            self._leg_v_cols.append(slice(int(cols[0]), int(cols[0]) + 3) if contiguous else cols)
        self._foot_ids = [self.model.getFrameId(f) for f in FOOT_FRAMES]
        self._thruster_ids = [self.model.getFrameId(f) for f in THRUSTER_FRAMES]
        # Thrust direction in the thruster (= shank) frame: laterally inward, so the left legs'
        # thrusters push toward -y and the right legs' toward +y at the nominal posture.
        self.thrust_axes_local = np.array([[0.0, -s, 0.0] for s in LEG_SIGN_Y])
        self._q = pin.neutral(self.model)
        self.mass_kg = float(sum(inertia.mass for inertia in self.model.inertias))
        # The closed-form leg kinematics (numba; imported here, not at module import, so that code
        # that only reads parameters does not load the compiler).
        from . import leg_kernels

        self._leg_kernels = leg_kernels
        #: (4, leg_kernels.GEOM_COLS) leg geometry table of this model (m, kg), for the leg kernels.
        self.leg_geometry = _leg_geometry(self.model, self._foot_ids)
        #: Magnitude of the model's gravity (m/s^2), pointing along -z.
        self.gravity_m_s2 = float(-self.model.gravity.linear[2])
        #: What lever_arms reads, made on its first call (see _placement_views).
        self._lever_views: tuple[Any, Any, list[np.ndarray] | None, np.ndarray] | None = None
        from . import lever_kernels

        #: (5, lever_kernels.BODY_COLS) body table (m, kg) of this model: thrusters, thrust axes and
        #: the base's mass, for the closed-form CoM and lever arms; read-only.
        self.body_table = lever_kernels.body_table(
            self.model, [self.model.getJointId(n) for n in JOINT_NAMES], self._thruster_ids, self.thrust_axes_local)
        self.body_table.setflags(write=False)
        # Whether data.J matches the configuration of the last update (see foot_jacobians).
        self._jacobians_current = False

    # -- state ------------------------------------------------------------------------------
    def update(self, base_pos_m: np.ndarray, base_quat_xyzw: np.ndarray, joint_q_rad: np.ndarray) -> None:
        """Set the configuration: URDF-root position (3,), orientation quaternion (x, y, z, w) and
        the 12 joint angles in package order; recomputes the joint and frame placements. The
        joint Jacobians follow on the first :meth:`foot_jacobians` after it (from these placements,
        without a second forward pass), so callers that read only positions do not pay for them."""
        q = self._q
        q[0:3] = base_pos_m
        q[3:7] = base_quat_xyzw
        q[self._iq] = joint_q_rad
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        self._jacobians_current = False

    def pinocchio_q(self) -> np.ndarray:
        """The current Pinocchio configuration vector (copy)."""
        return self._q.copy()

    # -- positions ----------------------------------------------------------------------------
    def _frame_translations(self, frame_ids: list[int]) -> np.ndarray:
        """Translations (len(frame_ids), 3) of frames, world (m); rows filled in place, which is
        cheaper than building an array from a list of Pinocchio's vectors."""
        oMf = self.data.oMf
        out = np.empty((len(frame_ids), 3))
        for row, fid in enumerate(frame_ids):
            out[row] = oMf[fid].translation
        return out

    def foot_positions(self) -> np.ndarray:
        """Foot-sphere centres, shape (4, 3), world frame (m)."""
        return self._frame_translations(self._foot_ids)

    def thruster_positions(self) -> np.ndarray:
        """Thruster (propeller hub) positions, shape (4, 3), world frame (m)."""
        return self._frame_translations(self._thruster_ids)

    def thrust_axes(self) -> np.ndarray:
        """Unit thrust directions e_i, shape (4, 3), world frame: fixed in the shank, so the leg's
        posture turns them."""
        oMf, local = self.data.oMf, self.thrust_axes_local
        out = np.empty((4, 3))
        for k, fid in enumerate(self._thruster_ids):
            out[k] = oMf[fid].rotation @ local[k]
        return out

    def base_rotation(self) -> np.ndarray:
        """Rotation base -> world, shape (3, 3)."""
        return self.data.oMi[1].rotation.copy()

    def foot_positions_base(self) -> np.ndarray:
        """Foot positions relative to the base origin, expressed in the base frame, (4, 3)."""
        o = self.data.oMi[1]
        return (self.foot_positions() - o.translation) @ o.rotation

    # -- Jacobians ----------------------------------------------------------------------------
    def foot_jacobians(self) -> np.ndarray:
        """d(foot position, world)/d(leg joint angles), shape (4, 3, 3): [leg, xyz, (abad, pitch, knee)]."""
        if not self._jacobians_current:  # the placements are current: Jacobians without a new FK pass
            pin.computeJointJacobians(self.model, self.data)
            self._jacobians_current = True
        out = np.empty((4, 3, 3))
        for leg, fid in enumerate(self._foot_ids):
            j6 = pin.getFrameJacobian(self.model, self.data, fid, pin.LOCAL_WORLD_ALIGNED)
            out[leg] = j6[:3, self._leg_v_cols[leg]]
        return out

    def joint_gravity_torques(self) -> np.ndarray:
        """Joint torques (12,) (N m) that hold the leg links against gravity at the current posture:
        the joint part of Pinocchio's generalised gravity (each joint carries its descendants)."""
        g = pin.computeGeneralizedGravity(self.model, self.data, self._q)
        return g[self._iv].copy()

    # -- mass properties -----------------------------------------------------------------------
    def com(self) -> np.ndarray:
        """Whole-body centre of mass, shape (3,), world frame (m)."""
        # The placements are current after update(), so the q-less variant skips a second FK pass.
        return pin.centerOfMass(self.model, self.data, pin.KinematicLevel.POSITION, False).copy()

    def composite_inertia(self) -> np.ndarray:
        """Composite rigid-body inertia about the CoM, world-aligned axes, shape (3, 3) (kg m^2)."""
        pin.ccrba(self.model, self.data, self._q, np.zeros(self.model.nv))
        return self.data.Ig.inertia.copy()

    def trunk_inertia(self, about_m: np.ndarray) -> np.ndarray:
        """Inertia (3, 3) of the body and the four hip (abduction) links about the point ``about_m``
        (world), world-aligned axes, at the current configuration (kg m^2). The links that rotate
        with the body when the feet are pinned to the ground."""
        total = np.zeros((3, 3))
        for jid in [1] + [self.model.getJointId(n) for n in JOINT_NAMES if n.endswith("hip_abad")]:
            inertia = self.model.inertias[jid]
            placement = self.data.oMi[jid]
            rot = placement.rotation
            c = placement.act(inertia.lever) - about_m
            total += rot @ inertia.inertia @ rot.T + inertia.mass * (c @ c * np.eye(3) - np.outer(c, c))
        return total

    def lever_arms(self, reference_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The MPC's vectors: d_i = foot_i - reference, r_i = thruster_i - reference, e_i.

        ``reference_m`` is the point the centroidal model treats as its CoM (3,). Returns three
        (4, 3) arrays in the world frame.
        """
        views = self._lever_views
        if views is None or views[0] is not self.data:
            views = self._lever_views = self._placement_views()
        _, kernel, views_or_none, local = views
        if views_or_none is None:  # placements read afresh (see _placement_views)
            oMf = self.data.oMf
            views_or_none = ([oMf[f].translation for f in self._foot_ids]
                             + [oMf[f].translation for f in self._thruster_ids]
                             + [oMf[f].rotation for f in self._thruster_ids])
        return kernel(*views_or_none, local, np.asarray(reference_m, dtype=float))

    def _placement_views(self) -> tuple[Any, Any, list[np.ndarray] | None, np.ndarray]:
        """(data, kernel, placement arrays, local thrust axes (4, 3)) for :meth:`lever_arms`; the
        kernel (``robot/lever_kernels.py``, numba) takes the 4 foot and 4 thruster translations and
        the 4 thruster rotations. Pinocchio hands these out as arrays over ``data.oMf``'s own memory,
        which every :meth:`update` rewrites in place: holding them saves 12 conversions per call.
        That is checked here (same memory on a second read); where a Pinocchio build copies instead,
        the list is None and lever_arms reads the placements on each call."""
        from .lever_kernels import lever_arms_from_placements

        oMf = self.data.oMf
        local = np.ascontiguousarray(self.thrust_axes_local, dtype=float)

        def same_memory(a: np.ndarray, b: np.ndarray) -> bool:
            return bool(a.__array_interface__["data"][0] == b.__array_interface__["data"][0])

        views = ([oMf[f].translation for f in self._foot_ids] + [oMf[f].translation for f in self._thruster_ids]
                 + [oMf[f].rotation for f in self._thruster_ids])
        again = ([oMf[f].translation for f in self._foot_ids] + [oMf[f].translation for f in self._thruster_ids]
                 + [oMf[f].rotation for f in self._thruster_ids])
        shared = all(same_memory(a, b) for a, b in zip(views, again))
        return self.data, lever_arms_from_placements, views if shared else None, local

    # -- inverse kinematics -------------------------------------------------------------------
    def leg_ik(self, leg: int, foot_target_m: np.ndarray, q_start_rad: np.ndarray,
               tol_m: float = 1e-5, max_iter: int = 20, damping: float = 1e-4) -> np.ndarray:
        """Joint angles (3,) that put leg ``leg``'s foot at ``foot_target_m`` (world), holding the base
        pose at the last :meth:`update`. Damped least-squares Newton steps from ``q_start_rad`` (3,):
        dq = J^T (J J^T + damping I)^-1 (target - foot), at most ``max_iter``; raises
        :class:`IKError` if the target is not reached within ``tol_m`` (m).

        The foot position and Jacobian are the closed form of :mod:`.leg_kernels` (the same as
        Pinocchio's to rounding; ``tests/test_leg_kernels.py``), the whole iteration one compiled call.
        """
        q_out = np.empty(3)
        base = self.data.oMi[1]  # the base pose of the last update
        err_norm = self._leg_kernels.leg_ik_dls(
            self.leg_geometry, leg, base.rotation, base.translation, np.asarray(foot_target_m, dtype=float),
            np.asarray(q_start_rad, dtype=float), tol_m, max_iter, damping, q_out)
        if not err_norm < tol_m:
            raise IKError(f"leg {leg}: foot target {foot_target_m} not reached (error {err_norm:.2e} m)")
        return q_out
