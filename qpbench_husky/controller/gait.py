"""Trot scheduling, Raibert foot placement and Bezier swing trajectories (paper, section IV) (layer: controller)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .lazy_kernels import build_kernels

__all__ = ["TrotGait", "raibert_foot_target", "bezier_swing_point", "bezier_control_points"]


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
        needs both)."""
        ph = self.phase(t_s)
        s = (ph - self.duty) / max(1.0 - self.duty, 1e-12)
        # minimum/maximum: the same values as np.clip at a fraction of its overhead on 4 elements.
        return ph < self.duty - 1e-12, np.where(ph >= self.duty, np.minimum(np.maximum(s, 0.0), 1.0), 0.0)

    def gait_phase(self, t_s: float) -> float:
        """Phase of the gait cycle in [0, 1) (that of leg FL); 0 while standing."""
        return float(self.phase(t_s)[0])


def raibert_foot_target(hip_ground_m: np.ndarray, v_m_s: np.ndarray, v_des_m_s: np.ndarray,
                        stance_duration_s: float, gain: float) -> np.ndarray:
    """p_d = p_ref + v T_s / 2 + k (v - v_d), on the ground plane: (3,) with z taken from p_ref.

    ``hip_ground_m`` is the nominal foot position under the hip (at touchdown), world frame.
    """
    target = hip_ground_m + v_m_s * stance_duration_s / 2.0 + gain * (v_m_s - v_des_m_s)
    target[2] = hip_ground_m[2]
    return target


def bezier_control_points(start_m: np.ndarray, end_m: np.ndarray, height_m: float) -> np.ndarray:
    """Five control points (5, 3) of a 4th-order Bezier swing: P0 = P1 = start, P3 = P4 = end, so
    the velocity is zero at lift-off and touchdown; P2 is raised so the curve's midpoint is
    ``height_m`` above the mean of the end points."""
    mid = 0.5 * (start_m + end_m)
    # B(1/2) = (P0 + 4 P1 + 6 P2 + 4 P3 + P4) / 16 = (5 start + 6 P2 + 5 end) / 16.
    apex = mid + np.array([0.0, 0.0, height_m])
    p2 = (16.0 * apex - 5.0 * start_m - 5.0 * end_m) / 6.0
    return np.array([start_m, start_m, p2, end_m, end_m])


_BINOM4 = np.array([1.0, 4.0, 6.0, 4.0, 1.0])
_BINOM3 = np.array([1.0, 3.0, 3.0, 1.0])
_K4, _K4_REV = np.arange(5), 4 - np.arange(5)
_K3, _K3_REV = np.arange(4), 3 - np.arange(4)


def bezier_swing_point(ctrl: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and velocity per unit s (3,) of the Bezier curve at s in [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    basis = _BINOM4 * s**_K4 * (1.0 - s) ** _K4_REV
    pos = basis @ ctrl
    d = 4.0 * (ctrl[1:] - ctrl[:-1])  # derivative: 3rd-order Bezier on differences
    basis3 = _BINOM3 * s**_K3 * (1.0 - s) ** _K3_REV
    return pos, basis3 @ d
