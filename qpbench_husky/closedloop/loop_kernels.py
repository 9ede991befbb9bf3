"""The run loop's per-step bookkeeping in one compiled call (numba): the attitude of the measured
state, its lowest foot (closed-form kinematics, for the beam's slip pre-check) and the running peak of
the applied thrusts; it also writes the state's foot-sphere centres, which the trace samples. ``tests/test_leg_kernels.py`` checks it against the Python and PyBullet values.

Imported by :func:`~qpbench_husky.closedloop.runner.run_scenario`'s loop only, so that importing the
run loop (e.g. for its result type) does not load numba.

Layer: closedloop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import state
from ..robot import leg_kernels
from ..robot.leg_kernels import foot_positions_m
from ..state import roll_pitch_yaw_of

__all__ = ["step_check"]

leg_kernels.drop_cache_if_dependencies_changed(__file__, [leg_kernels.__file__, state.__file__])
_roll_pitch_yaw = njit(cache=True)(roll_pitch_yaw_of)


@njit(cache=True)
def step_check(geom: np.ndarray, pos: np.ndarray, quat_xyzw: np.ndarray, q: np.ndarray, last_thrust_n: np.ndarray,
               peak_thrust_n: np.ndarray, pos_out: np.ndarray, rpy_out: np.ndarray,
               feet_out: np.ndarray) -> tuple[float, float, float, float, float]:
    """(roll, pitch, yaw) (rad, :func:`~qpbench_husky.state.roll_pitch_yaw_rad`'s very operations),
    the base height ``pos[2]`` (m) and the lowest foot-sphere centre (m, world; leg geometry table
    ``geom``, see :mod:`qpbench_husky.robot.leg_kernels`) of the state with root position ``pos``
    (3,), orientation ``quat_xyzw`` (4,) and joint angles ``q`` (12,). Also folds the thrusts applied
    over the last step, ``last_thrust_n`` (4,) (N), into ``peak_thrust_n`` (4,) in place, as
    ``np.maximum(peak, last, out=peak)`` (a NaN wins). Writes ``pos`` into ``pos_out`` (3,), the
    attitude into ``rpy_out`` (3,) and the four foot-sphere centres (m, world) into ``feet_out``
    (4, 3): the run loop's trace rows."""
    for i in range(4):
        v = last_thrust_n[i]
        if v > peak_thrust_n[i] or v != v:
            peak_thrust_n[i] = v
    roll, pitch, yaw = _roll_pitch_yaw(quat_xyzw[0], quat_xyzw[1], quat_xyzw[2], quat_xyzw[3])
    pos_out[0], pos_out[1], pos_out[2] = pos[0], pos[1], pos[2]
    rpy_out[0], rpy_out[1], rpy_out[2] = roll, pitch, yaw
    return roll, pitch, yaw, pos[2], foot_positions_m(geom, pos, quat_xyzw, q, feet_out)
