"""Attitude of the base from its quaternion (layer: sim).

The one roll/pitch/yaw conversion of the package: the simulator's :class:`RobotState`, the run loop
and the reports all use it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

__all__ = ["roll_pitch_yaw_rad"]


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
    Scalar math, not numpy: the run loop calls it every simulator step.
    """
    x, y, z, w = (float(v) for v in quat_xyzw)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
