"""Attitude of the base from its quaternion (layer: sim).

The one roll/pitch/yaw conversion of the package lives in :mod:`qpbench_husky.state` (below the
simulator and the controller, so that the controller needs no PyBullet); re-exported here.
"""

from __future__ import annotations

from ..state import roll_pitch_yaw_rad

__all__ = ["roll_pitch_yaw_rad"]
