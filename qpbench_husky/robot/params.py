"""Husky-beta-like quadruped: every dimension and mass, with the reason it was chosen.

The paper (Husky beta, thrust-assisted narrow-path walking) publishes only a few numbers: joint
actuators are Dynamixel XH540-W270-T (9.9 N m stall torque), four thrusters give 10.6 kg of
thrust at a thrust-to-weight ratio of about 1.6, so the robot weighs about 10.6 / 1.6 = 6.6 kg.
Everything else below is our choice, made to be plausible for a robot of that class and close
to the settings a throw-away prototype showed to walk (``shared/notes/prototype-findings.md``).

Frames: x forward, y left, z up. Legs are indexed 0..3 = FL, FR, RL, RR. Left legs have y > 0.

Layer: robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LEG_NAMES", "LEG_SIGN_X", "LEG_SIGN_Y", "RobotParams", "DEFAULT_PARAMS"]

LEG_NAMES: tuple[str, ...] = ("FL", "FR", "RL", "RR")
#: +1 for front legs, -1 for rear legs.
LEG_SIGN_X: tuple[int, ...] = (1, 1, -1, -1)
#: +1 for left legs, -1 for right legs.
LEG_SIGN_Y: tuple[int, ...] = (1, -1, 1, -1)


@dataclass(frozen=True)
class RobotParams:
    """Geometry (m), masses (kg) and actuator limits of the model.

    Masses add up to ``total_mass_kg`` = 4.0 + 4 * 0.65 = 6.6 kg, the weight implied by the
    paper's 10.6 kg of thrust at thrust-to-weight 1.6.
    """

    # Body: a box. 0.30 m long, 0.14 m wide, 0.08 m tall holds a battery, the compute board and
    # the servo bus; 4.0 kg is the 6.6 kg total less four 0.65 kg legs.
    body_size_m: tuple[float, float, float] = (0.30, 0.14, 0.08)
    body_mass_kg: float = 4.0
    # The battery sits low in the body: its centre of mass is 1 cm below the box centre. This also
    # makes PyBullet's base frame (the inertial frame) differ from the URDF root, which the
    # kinematics must correct for.
    body_com_offset_m: tuple[float, float, float] = (0.0, 0.0, -0.01)
    # Hips at the box corners, x = +-0.15 m, y = +-0.07 m (the prototype's layout). A narrow
    # stance matters: on a 0.1 m beam the feet must end up within +-0.05 m of the centre line.
    hip_x_m: float = 0.15
    hip_y_m: float = 0.07
    # Two 0.2 m segments: a 0.4 m leg, folded to 0.28 m of standing height.
    thigh_length_m: float = 0.20
    shank_length_m: float = 0.20
    foot_radius_m: float = 0.02
    # Per-leg mass split, 0.65 kg in all: the hip abduction servo (0.15), thigh with knee servo
    # (0.20), shank (0.19), thruster motor, ESC and propeller at the knee (0.10), foot pad (0.01).
    hip_mass_kg: float = 0.15
    thigh_mass_kg: float = 0.20
    shank_mass_kg: float = 0.19
    thruster_mass_kg: float = 0.10
    foot_mass_kg: float = 0.01
    # The propeller motor is mounted on the outside of the knee (paper, section II): 3 cm outward.
    thruster_offset_y_m: float = 0.03
    # Dynamixel XH540-W270-T stall torque (paper). Velocity limit is nominal: PyBullet does not
    # enforce it under torque control; it is recorded for the URDF's completeness.
    joint_torque_limit_nm: float = 9.9
    joint_velocity_limit_rad_s: float = 20.0
    # Per-thruster thrust bound used by the simulator and the MPC (issue: 20 N by default; the
    # hardware's 10.6 kg of total thrust is 26 N per thruster).
    thrust_max_n: float = 20.0
    # Nominal standing height of the base origin above the ground (m), feet under the hips.
    stand_height_m: float = 0.28

    @property
    def leg_mass_kg(self) -> float:
        return (self.hip_mass_kg + self.thigh_mass_kg + self.shank_mass_kg
                + self.thruster_mass_kg + self.foot_mass_kg)

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + 4 * self.leg_mass_kg

    def hip_position_m(self, leg: int) -> np.ndarray:
        """Hip joint position in the base frame, shape (3,)."""
        return np.array([LEG_SIGN_X[leg] * self.hip_x_m, LEG_SIGN_Y[leg] * self.hip_y_m, 0.0])

    def nominal_joint_angles_rad(self, foot_half_width_m: float | None = None) -> np.ndarray:
        """Standing posture, shape (12,): per leg (abduction, hip pitch, knee).

        Feet at ``stand_height_m`` below the base, straight under the hips, or, if
        ``foot_half_width_m`` is given, that far from the body's centre line (a narrow stance, for
        the beam), reached by hip abduction. The knee points backward: a positive hip pitch swings
        the thigh backward (rotation about +y), the knee folds the shank forward.
        """
        out = np.empty(12)
        for leg in range(4):
            # The foot-sphere centre is `foot_radius_m` above the ground.
            down = self.stand_height_m - self.foot_radius_m
            dy = 0.0 if foot_half_width_m is None else LEG_SIGN_Y[leg] * (foot_half_width_m - self.hip_y_m)
            # Abduction by phi turns (0, 0, -l) into (0, l sin phi, -l cos phi).
            abad = np.arctan2(dy, down)
            d = np.hypot(down, dy)
            l1, l2 = self.thigh_length_m, self.shank_length_m
            cos_knee = (d * d - l1 * l1 - l2 * l2) / (2 * l1 * l2)
            knee = -np.arccos(np.clip(cos_knee, -1.0, 1.0))
            hip = -np.arctan2(l2 * np.sin(knee), l1 + l2 * np.cos(knee))
            out[3 * leg:3 * leg + 3] = (abad, hip, knee)
        return out


DEFAULT_PARAMS = RobotParams()
