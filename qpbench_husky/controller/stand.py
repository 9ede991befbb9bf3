"""Standing controller: joint PD to the nominal pose plus a gravity feed-forward through the feet.

Torque on leg i's three joints (abad, hip pitch, knee), in N m::

    tau_i = Kp (q_nom_i - q_i) - Kd qd_i + tau_ff_i,      tau_ff_i = -J_i^T f_i,

with ``J_i`` (3 x 3) the world-frame foot-position Jacobian of leg i with respect to its own
joints and ``f_i = (0, 0, m g / 4)`` the ground reaction force that carries a quarter of the
robot's weight. Sign: ``f_i`` is the force the ground exerts *on* the foot. By virtual work, joint
torques ``tau`` make the foot exert ``F`` on the ground when ``tau = J^T F``; the foot must push
the ground with ``F = -f_i`` (downward) for the ground to push back with ``f_i``, hence the minus.
The PD part removes what the feed-forward leaves (the legs' own weight, model error).

No thrust is used: standing needs none.

Layer: controller.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..robot.kinematics import Kinematics
from ..robot.params import DEFAULT_PARAMS, RobotParams
from ..sim.world import RobotState
from .types import StepHook

__all__ = ["StandController", "GRAVITY_M_S2"]

GRAVITY_M_S2 = 9.81


class StandController:
    """Implements :class:`~qpbench_husky.controller.base.Controller` for standing still.

    ``kp_nm_rad`` (N m/rad) and ``kd_nm_s_rad`` (N m s/rad) are per-joint gains; with the
    feed-forward carrying the weight the PD only has to hold the posture (``tests/test_stand.py``
    checks that it removes at least three quarters of the sag of PD alone at the same gains).
    ``feedforward`` can be switched off to compare against PD alone.
    """

    #: No QP: hooks given to :meth:`add_hook` are never called.
    solves_qp = False

    def __init__(self, params: RobotParams = DEFAULT_PARAMS, kinematics: Kinematics | None = None,
                 kp_nm_rad: float = 40.0, kd_nm_s_rad: float = 1.0, feedforward: bool = True) -> None:
        self.params = params
        self.kinematics = kinematics or Kinematics(params=params)
        self.kp_nm_rad = kp_nm_rad
        self.kd_nm_s_rad = kd_nm_s_rad
        self.feedforward = feedforward
        self.q_nominal_rad = params.nominal_joint_angles_rad()
        #: Ground reaction force per foot (N): a quarter of the whole robot's weight, upward.
        self.foot_force_n = np.array([0.0, 0.0, self.kinematics.mass_kg * GRAVITY_M_S2 / 4.0])
        self._steps = 0
        self._kinematics_s = 0.0

    def reset(self, state: RobotState) -> None:
        """Forget the counters; the nominal pose does not depend on the start state."""
        self._steps = 0
        self._kinematics_s = 0.0

    def feedforward_torque_nm(self, state: RobotState) -> np.ndarray:
        """``-J_i^T f_i`` for every leg at the measured configuration, shape (12,), N m."""
        kin = self.kinematics
        kin.update(state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad)
        jac = kin.foot_jacobians()  # (4, 3 xyz, 3 joints)
        # J_i^T f_i for every leg at once (f_i is the same for all legs): (4, 3, 3)^T @ (3,).
        return -(self.foot_force_n @ jac).reshape(12)

    def compute(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Joint torques (12,) in N m and thrust commands (4,) in N (always zero)."""
        tau = self.kp_nm_rad * (self.q_nominal_rad - state.joint_q_rad) - self.kd_nm_s_rad * state.joint_qd_rad_s
        if self.feedforward:
            t0 = time.perf_counter()
            tau += self.feedforward_torque_nm(state)
            self._kinematics_s += time.perf_counter() - t0
        self._steps += 1
        return tau, np.zeros(4)

    def add_hook(self, hook: StepHook) -> None:
        """Accepted for the protocol and never called: this controller solves no QP."""

    @property
    def trace(self) -> Mapping[str, Sequence[Any]]:
        """Empty: no MPC steps."""
        return {}

    @property
    def stats(self) -> dict[str, Any]:
        """``qp_failures`` (always 0: no QP), ``steps``, and ``timing_s`` with the kinematics time (s)."""
        return {"qp_failures": 0, "steps": self._steps, "timing_s": {"kinematics": self._kinematics_s}}
