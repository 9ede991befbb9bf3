"""The measured robot state, shared by the simulator (which fills it) and the controllers (which read
it). Layer: base (below ``sim`` and ``controller``; pure numpy, so the controller never needs PyBullet)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["RobotState", "roll_pitch_yaw_rad", "roll_pitch_yaw_of"]


def roll_pitch_yaw_rad(quat_xyzw: Iterable[float]) -> tuple[float, float, float]:
    """Roll, pitch, yaw of a unit quaternion.

    Parameters
    ----------
    quat_xyzw : iterable of 4 floats (e.g. an array of shape (4,))
        Unit quaternion (x, y, z, w), PyBullet's order.

    Returns
    -------
    tuple of 3 floats
        (roll, pitch, yaw) in rad, the convention of ``pybullet.getEulerFromQuaternion``
        (R = Rz(yaw) Ry(pitch) Rx(roll)).

    Notes
    -----
    Scalar math, not numpy (:func:`roll_pitch_yaw_of`).
    """
    x, y, z, w = (float(v) for v in quat_xyzw)
    return roll_pitch_yaw_of(x, y, z, w)


def roll_pitch_yaw_of(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """:func:`roll_pitch_yaw_rad` of the quaternion (x, y, z, w) given as four floats. Plain scalar
    math, so that the run loop's per-step kernel (numba) compiles this very function."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


@dataclass
class RobotState:
    """Measured robot state. Base quantities refer to the URDF root (not PyBullet's inertial frame).

    Shapes: base_pos_m (3,), base_quat_xyzw (4,), base_lin_vel_m_s (3,) and base_ang_vel_rad_s (3,)
    in the world frame; joint_q_rad and joint_qd_rad_s (12,) in package joint order;
    foot_contact (4,) bool.
    """

    t_s: float
    base_pos_m: np.ndarray
    base_quat_xyzw: np.ndarray
    base_lin_vel_m_s: np.ndarray
    base_ang_vel_rad_s: np.ndarray
    joint_q_rad: np.ndarray
    joint_qd_rad_s: np.ndarray
    foot_contact: np.ndarray

    @property
    def rpy_rad(self) -> np.ndarray:
        """Roll, pitch, yaw (rad), shape (3,)."""
        return np.array(roll_pitch_yaw_rad(self.base_quat_xyzw))
