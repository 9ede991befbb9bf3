"""Centroidal single-rigid-body model with ground forces and knee thrusters (paper, section III).

State x = [roll, pitch, yaw, p (3), omega (3), p_dot (3)] (12,), world frame, SI units.
Input u = [u_g1, ..., u_g4 (3 each, N), u_t1, ..., u_t4 (N)] (16,).

Continuous dynamics, linearised as in the paper (small roll and pitch, yaw-only rotation R_z):

    theta_dot = R_z^T omega
    p_dot     = p_dot
    omega_dot = I_w^-1 (sum_i [d_i]x u_g,i + sum_i [r_i]x e_i u_t,i),  I_w = R_z I_b R_z^T
    p_ddot    = (sum_i u_g,i + sum_i e_i u_t,i) / m + g

with d_i the lever arm from the model's CoM to foot i, r_i that to thruster i and e_i the thrust
direction, all in the world frame. Discretised by forward Euler, x_{k+1} = x_k + (A_c x_k + B_c u_k +
h_g) dt, as in the paper.

Layer: controller.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["CentroidalModel", "DiscreteDynamics", "skew", "yaw_rotation", "GRAVITY_M_S2"]

GRAVITY_M_S2 = 9.81


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x, shape (3, 3), such that skew(a) @ b = a x b."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def yaw_rotation(yaw_rad: float) -> np.ndarray:
    """R_z(yaw), shape (3, 3)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class DiscreteDynamics:
    """x_{k+1} = A x_k + B u_k + c. Shapes: A (12, 12), B (12, 16), c (12,)."""

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray


_EYE3 = np.eye(3)
_YZX = np.array([1, 2, 0])
_ZXY = np.array([2, 0, 1])


def _skew_stack(v: np.ndarray) -> np.ndarray:
    """[v_i]x for each row of v (n, 3), shape (n, 3, 3)."""
    out = np.zeros((v.shape[0], 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


@dataclass(frozen=True)
class CentroidalModel:
    """Mass (kg) and body-frame inertia about the model's CoM (3, 3) (kg m^2)."""

    mass_kg: float
    inertia_body_kg_m2: np.ndarray

    @functools.cached_property
    def _inv_inertia_body(self) -> np.ndarray:
        return np.linalg.inv(self.inertia_body_kg_m2)

    @functools.cached_property
    def _force_to_accel(self) -> np.ndarray:
        """[1_3 / m, ..., 1_3 / m], (3, 12)."""
        return np.tile(np.eye(3) / self.mass_kg, 4)

    def continuous(self, yaw_rad: float, d_m: np.ndarray, r_m: np.ndarray,
                   e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A_c (12, 12), B_c (12, 16) and h_g (12,) for lever arms d (4, 3), r (4, 3) and thrust
        directions e (4, 3), world frame."""
        rz = yaw_rotation(yaw_rad)
        a_c = np.zeros((12, 12))
        a_c[0:3, 6:9] = rz.T
        a_c[3:6, 9:12] = _EYE3
        inv_i = rz @ self._inv_inertia_body @ rz.T  # (R_z I_b R_z^T)^-1
        b_c = np.zeros((12, 16))
        # Ground forces: omega rows get I^-1 [d_i]x, p_ddot rows get 1/m (all four legs at once).
        b_c[6:9, 0:12] = (inv_i @ _skew_stack(d_m)).transpose(1, 0, 2).reshape(3, 12)
        b_c[9:12, 0:12] = self._force_to_accel
        # Thrusts: scalar inputs along e_i, applied at r_i. (r x e written out: np.cross costs
        # ~40 us on (4, 3) arrays, more than the rest of this function.)
        r_cross_e = r_m[:, _YZX] * e[:, _ZXY] - r_m[:, _ZXY] * e[:, _YZX]
        b_c[6:9, 12:16] = inv_i @ r_cross_e.T
        b_c[9:12, 12:16] = e.T / self.mass_kg
        h_g = np.zeros(12)
        h_g[11] = -GRAVITY_M_S2
        return a_c, b_c, h_g

    @functools.cached_property
    def _discrete_parts(self) -> dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per time step: the parts of (A, B, c) that do not depend on the state (cache)."""
        return {}

    def discrete(self, yaw_rad: float, d_m: np.ndarray, r_m: np.ndarray, e: np.ndarray,
                 dt_s: float) -> DiscreteDynamics:
        """Forward-Euler discretisation with step ``dt_s``: A = I + dt A_c, B = dt B_c, c = dt h_g.

        Built block by block from :meth:`continuous`'s blocks, with the same floating-point
        operations on every entry (so the same bits); the constant blocks are made once per dt.
        """
        parts = self._discrete_parts.get(dt_s)
        if parts is None:
            a0 = np.eye(12)
            a0[3:6, 9:12] = 0.0 + dt_s * _EYE3
            b0 = np.zeros((12, 16))
            b0[9:12, 0:12] = dt_s * self._force_to_accel
            c0 = np.zeros(12)
            c0[11] = dt_s * -GRAVITY_M_S2
            parts = self._discrete_parts[dt_s] = (a0, b0, c0)
        a0, b0, c0 = parts
        rz = yaw_rotation(yaw_rad)
        a = a0.copy()
        # 0.0 + dt x, as in I + dt A_c: turns a -0.0 of R_z into +0.0 exactly as that sum does.
        a[0:3, 6:9] = 0.0 + dt_s * rz.T
        inv_i = rz @ self._inv_inertia_body @ rz.T
        b = b0.copy()
        b[6:9, 0:12] = dt_s * (inv_i @ _skew_stack(d_m)).transpose(1, 0, 2).reshape(3, 12)
        r_cross_e = r_m[:, _YZX] * e[:, _ZXY] - r_m[:, _ZXY] * e[:, _YZX]
        b[6:9, 12:16] = dt_s * (inv_i @ r_cross_e.T)
        b[9:12, 12:16] = dt_s * (e.T / self.mass_kg)
        return DiscreteDynamics(A=a, B=b, c=c0.copy())
