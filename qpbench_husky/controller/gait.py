"""Trot scheduling, Raibert foot placement and Bezier swing trajectories (paper, section IV) (layer: controller)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .lazy_kernels import build_kernels

__all__ = ["TrotGait", "raibert_foot_target", "bezier_swing_point", "bezier_control_points", "stance_and_progress_into"]


@dataclass(frozen=True)
class TrotGait:
    """Trot: diagonal pairs (FL, RR) and (FR, RL) in anti-phase.

    All four legs stand until ``start_s``; then each leg's phase runs 0 -> 1 over ``period_s``,
    stance while phase < ``duty``. Times in s.
    """

    period_s: float = 0.3
    duty: float = 0.5
    start_s: float = 0.3
    #: Phase offsets per leg FL, FR, RL, RR. The (FR, RL) pair starts its swing first.
    offsets: tuple[float, float, float, float] = (0.0, 0.5, 0.5, 0.0)

    def __post_init__(self) -> None:
        if self.period_s <= 0 or not 0 < self.duty <= 1:
            raise ValueError("gait period must be > 0 and duty in (0, 1]")

    @property
    def stance_duration_s(self) -> float:
        return self.duty * self.period_s

    @property
    def swing_duration_s(self) -> float:
        return (1.0 - self.duty) * self.period_s

    @functools.cached_property
    def _offsets(self) -> np.ndarray:
        """``offsets`` as a read-only (4,) array (built once: the controller asks every step)."""
        out = np.asarray(self.offsets, dtype=float)
        out.setflags(write=False)
        return out

    def phase(self, t_s: float) -> np.ndarray:
        """Per-leg phase in [0, 1), (4,). Before ``start_s`` every leg is at phase 0 (stance)."""
        if t_s < self.start_s:
            return np.zeros(4)
        return np.mod((t_s - self.start_s) / self.period_s + self._offsets, 1.0)

    def in_stance(self, t_s: float) -> np.ndarray:
        """Planned contact (4,) bool at time ``t_s``."""
        return self.phase(t_s) < self.duty - 1e-12

    def contact_schedule(self, t_s: float, horizon: int, dt_s: float) -> np.ndarray:
        """Planned contacts (horizon, 4) bool for t, t + dt, ..."""
        # One compiled pass (the numpy form, 7 calls on (horizon, 4) arrays, cost ~6 us a step):
        #   t = t_s + dt k;  (mod((t - start) / period + offsets, 1) < duty - 1e-12) | (t < start)
        return build_kernels().phase_schedule(float(t_s), int(horizon), float(dt_s), self.start_s, self.period_s,
                                              self._offsets, self.duty - 1e-12)

    def swing_progress(self, t_s: float) -> np.ndarray:
        """Per-leg progress through the swing in [0, 1] (4,); 0 for legs in stance."""
        return self.stance_and_swing_progress(t_s)[1]

    def stance_and_swing_progress(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`in_stance` and :meth:`swing_progress` from one phase evaluation (the leg plan
        needs both): (4,) bool and (4,) float."""
        stance, progress = np.empty(4, dtype=bool), np.empty(4)
        stance_and_progress_into(t_s, self.start_s, self.period_s, self.duty, self._offsets, stance, progress)
        return stance, progress

    def gait_phase(self, t_s: float) -> float:
        """Phase of the gait cycle in [0, 1) (that of leg FL); 0 while standing."""
        return float(self.phase(t_s)[0])


def stance_and_progress_into(t_s: float, start_s: float, period_s: float, duty: float, offsets: np.ndarray,
                             stance_out: np.ndarray, progress_out: np.ndarray) -> None:
    """Per leg, whether it is in stance (``stance_out`` (4,) bool) and its progress through the swing
    in [0, 1] (``progress_out`` (4,); 0 in stance) at ``t_s``, for the trot of :class:`TrotGait`
    (phase (t - start) / period + offset mod 1, 0 before the start; stance while phase < duty).
    Scalar code, so that the leg-plan kernel (:mod:`.leg_plan_kernels`) compiles this very function;
    it runs as plain Python too."""
    for leg in range(4):
        ph = 0.0 if t_s < start_s else ((t_s - start_s) / period_s + offsets[leg]) % 1.0
        stance_out[leg] = ph < duty - 1e-12
        if ph >= duty:
            progress_out[leg] = min(max((ph - duty) / max(1.0 - duty, 1e-12), 0.0), 1.0)
        else:
            progress_out[leg] = 0.0


def raibert_foot_target(hip_ground_m: np.ndarray, v_m_s: np.ndarray, v_des_m_s: np.ndarray,
                        stance_duration_s: float, gain: float) -> np.ndarray:
    """p_d = p_ref + v T_s / 2 + k (v - v_d), on the ground plane: (3,) with z taken from p_ref.

    ``hip_ground_m`` is the nominal foot position under the hip (at touchdown), world frame.
    Per coordinate, as :func:`stance_and_progress_into`.
    """
    target = np.empty(3)
    for i in range(2):
        target[i] = hip_ground_m[i] + v_m_s[i] * stance_duration_s / 2.0 + gain * (v_m_s[i] - v_des_m_s[i])
    target[2] = hip_ground_m[2]
    return target


def bezier_control_points(start_m: np.ndarray, end_m: np.ndarray, height_m: float) -> np.ndarray:
    """Five control points (5, 3) of a 4th-order Bezier swing: P0 = P1 = start, P3 = P4 = end, so
    the velocity is zero at lift-off and touchdown; P2 is raised so the curve's midpoint is
    ``height_m`` above the mean of the end points. Per coordinate, as :func:`stance_and_progress_into`."""
    ctrl = np.empty((5, 3))
    for i in range(3):
        # B(1/2) = (P0 + 4 P1 + 6 P2 + 4 P3 + P4) / 16 = (5 start + 6 P2 + 5 end) / 16.
        apex = 0.5 * (start_m[i] + end_m[i]) + (height_m if i == 2 else 0.0)
        ctrl[0, i] = ctrl[1, i] = start_m[i]
        ctrl[2, i] = (16.0 * apex - 5.0 * start_m[i] - 5.0 * end_m[i]) / 6.0
        ctrl[3, i] = ctrl[4, i] = end_m[i]
    return ctrl


def bezier_swing_point(ctrl: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and velocity per unit s (3,) of the Bezier curve (control points ``ctrl`` (5, 3))
    at s in [0, 1] (clipped). Per coordinate, as :func:`stance_and_progress_into`."""
    s = min(max(s, 0.0), 1.0)
    r = 1.0 - s
    # Bernstein bases of degree 4 (position) and 3 (the derivative, a 3rd-order curve on 4 (P_k+1 - P_k)).
    b0, b1, b2, b3, b4 = r * r * r * r, 4.0 * s * r * r * r, 6.0 * s * s * r * r, 4.0 * s * s * s * r, s * s * s * s
    d0, d1, d2, d3 = r * r * r, 3.0 * s * r * r, 3.0 * s * s * r, s * s * s
    pos, vel = np.empty(3), np.empty(3)
    for i in range(3):
        p0, p1, p2, p3, p4 = ctrl[0, i], ctrl[1, i], ctrl[2, i], ctrl[3, i], ctrl[4, i]
        pos[i] = b0 * p0 + b1 * p1 + b2 * p2 + b3 * p3 + b4 * p4
        vel[i] = 4.0 * (d0 * (p1 - p0) + d1 * (p2 - p1) + d2 * (p3 - p2) + d3 * (p4 - p3))
    return pos, vel
