"""The walking controller's leg control, compiled with numba: the leg plan (stance feed-forward, swing
IK targets and rates, gains) and the joint PD that runs every simulator step (:func:`step_commands`).

The plan is one (5, 12) array, rows :data:`TAU_FF` (N m), :data:`Q_DES` (rad), :data:`QD_DES`
(rad/s), :data:`KP` (N m/rad), :data:`KD` (N m s/rad), columns in package joint order. The swing
geometry is that of :mod:`.gait` (the same functions, compiled here), the kinematics that of
:mod:`qpbench_husky.robot.leg_kernels`. ``tests/test_leg_kernels.py`` checks both kernels against
the numpy and Pinocchio formulas they replace.

Layer: controller.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..robot import leg_kernels
from ..robot.leg_kernels import leg_foot_jacobian, leg_gravity_torques, leg_ik_dls, quat_to_rotation, solve3
from . import gait
from .gait import bezier_control_points, bezier_swing_point, raibert_foot_target, stance_and_progress_into

__all__ = ["TAU_FF", "Q_DES", "QD_DES", "KP", "KD", "PLAN_CONSTANTS", "plan_legs", "step_commands"]

TAU_FF, Q_DES, QD_DES, KP, KD = range(5)
#: Names of the entries of plan_legs' ``constants`` (1-D float array, this order; SI units; a NaN
#: foot_y_limit_m means no clamp).
PLAN_CONSTANTS = ("swing_duration_s", "stance_duration_s", "swing_height_m", "raibert_gain", "ground_z_m",
                  "foot_y_limit_m", "path_y_m", "swing_kp", "swing_kd", "stance_kd", "ik_tol_m",
                  "ik_max_iter", "ik_damping", "jac_reg", "gait_start_s", "gait_period_s", "gait_duty",
                  "gait_offset_fl", "gait_offset_fr", "gait_offset_rl", "gait_offset_rr")

leg_kernels.drop_cache_if_dependencies_changed(__file__, [leg_kernels.__file__, gait.__file__])
_stance_and_progress = njit(cache=True)(stance_and_progress_into)
_raibert = njit(cache=True)(raibert_foot_target)
_bezier_control_points = njit(cache=True)(bezier_control_points)
_bezier_swing_point = njit(cache=True)(bezier_swing_point)


@njit(cache=True)
def plan_legs(geom: np.ndarray, gravity_m_s2: float, base_pos: np.ndarray, quat_xyzw: np.ndarray,
              base_vel: np.ndarray, q: np.ndarray, u0: np.ndarray, t_s: float, v_des_m_s: float, constants: np.ndarray, hip_nominal: np.ndarray, swing_start: np.ndarray,
              was_stance: np.ndarray, plan: np.ndarray) -> int:
    """Refresh ``plan`` (5, 12) in place and return the number of swing legs whose IK failed (they
    keep their last reachable joint target).

    Stance and swing progress are the trot's at ``t_s`` (s) (:func:`.gait.stance_and_progress_into`).
    Stance legs: tau_ff = g(q) - J^T u_g (``u0`` (16,), N, ground forces
    first), no stiffness, damping ``stance_kd``, target = the measured ``q`` (12,). Swing legs: the Raibert touchdown target of the nominal foot position
    ``hip_nominal`` (4, 3) (base frame), carried by the horizontal base velocity ``base_vel`` (3,) to
    touchdown; the Bezier swing from ``swing_start`` (4, 3) (world; set at lift-off, tracked with
    ``was_stance`` (4,) bool, both updated here) to it; the joint target its IK (damped least
    squares from the last target), the joint rate (J + jac_reg I)^-1 dp/dt; tau_ff = g(q).
    ``base_pos`` (3,) and ``quat_xyzw`` (4,) are the base pose; ``constants`` per PLAN_CONSTANTS.
    """
    (swing_t, stance_t, height, gain, ground_z, y_limit, path_y, swing_kp, swing_kd, stance_kd,
     ik_tol, ik_max_iter, ik_damping, jac_reg) = (
        constants[0], constants[1], constants[2], constants[3], constants[4], constants[5], constants[6],
        constants[7], constants[8], constants[9], constants[10], constants[11], constants[12], constants[13])
    stance, progress = np.empty(4, dtype=np.bool_), np.empty(4)
    _stance_and_progress(t_s, constants[14], constants[15], constants[16], constants[17:21], stance, progress)
    rot = np.empty((3, 3))
    quat_to_rotation(quat_xyzw, rot)
    foot, jac, tau_g = np.empty(3), np.empty((3, 3)), np.empty(3)
    v = np.array([base_vel[0], base_vel[1], 0.0])
    v_des = np.array([v_des_m_s, 0.0, 0.0])
    ground, rate = np.empty(3), np.empty(3)
    failures = 0
    for leg in range(4):
        c0 = 3 * leg
        q_leg = q[c0:c0 + 3]
        leg_foot_jacobian(geom, leg, rot, base_pos, q_leg, foot, jac)
        leg_gravity_torques(geom, leg, gravity_m_s2, rot, q_leg, tau_g)
        if stance[leg]:
            for j in range(3):
                plan[TAU_FF, c0 + j] = tau_g[j] - (jac[0, j] * u0[c0] + jac[1, j] * u0[c0 + 1]
                                                    + jac[2, j] * u0[c0 + 2])
                plan[KP, c0 + j] = 0.0
                plan[KD, c0 + j] = stance_kd
                plan[Q_DES, c0 + j] = q_leg[j]
                plan[QD_DES, c0 + j] = 0.0
            was_stance[leg] = True
            continue
        if was_stance[leg]:
            swing_start[leg, :] = foot
            was_stance[leg] = False
        remaining_s = (1.0 - progress[leg]) * swing_t
        # Where the nominal foot position will be at touchdown, projected onto the ground.
        h = hip_nominal[leg]
        for i in range(2):
            ground[i] = base_pos[i] + (rot[i, 0] * h[0] + rot[i, 1] * h[1] + rot[i, 2] * h[2]) + v[i] * remaining_s
        ground[2] = ground_z
        target = _raibert(ground, v, v_des, stance_t, gain)
        if y_limit == y_limit:  # not NaN: clamp to the path
            target[1] = min(max(target[1], path_y - y_limit), path_y + y_limit)
        ctrl = _bezier_control_points(swing_start[leg], target, height)
        pos, dpos_ds = _bezier_swing_point(ctrl, progress[leg])
        q_des = plan[Q_DES, c0:c0 + 3]
        err = leg_ik_dls(geom, leg, rot, base_pos, pos, q_des, ik_tol, int(ik_max_iter), ik_damping, q_des)
        if not err < ik_tol:
            failures += 1
        for i in range(3):
            jac[i, i] += jac_reg
            rate[i] = dpos_ds[i] / swing_t
        if not solve3(jac, rate, plan[QD_DES, c0:c0 + 3]):
            raise ValueError("singular swing-leg Jacobian")
        for j in range(3):
            plan[TAU_FF, c0 + j] = tau_g[j]
            plan[KP, c0 + j] = swing_kp
            plan[KD, c0 + j] = swing_kd
    return failures


@njit(cache=True)
def step_commands(plan: np.ndarray, lag_s: float, q: np.ndarray, qd: np.ndarray, u0: np.ndarray,
                  tau_out: np.ndarray, thrust_out: np.ndarray) -> None:
    """The commands of one simulator step, in one call: joint torques (12,) (N m) into ``tau_out``,
    tau = tau_ff + K_p (q_d + qd_d lag - q) + K_d (qd_d - qd) (operations in this order), with the
    targets of ``plan`` (5, 12) moved along their rates for ``lag_s`` (s) since the plan, the measured
    ``q`` (12,) (rad) and ``qd`` (12,) (rad/s); and the held thrusts, ``u0[12:16]`` (N), into
    ``thrust_out`` (4,)."""
    for i in range(12):
        pos_err = (plan[QD_DES, i] * lag_s + plan[Q_DES, i] - q[i]) * plan[KP, i]
        tau_out[i] = plan[TAU_FF, i] + pos_err + (plan[QD_DES, i] - qd[i]) * plan[KD, i]
    for i in range(4):
        thrust_out[i] = u0[12 + i]
