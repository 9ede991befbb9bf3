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

from .lazy_kernels import build_kernels

__all__ = ["CentroidalModel", "DiscreteDynamics", "skew", "yaw_rotation", "GRAVITY_M_S2", "A_PATTERN"]

GRAVITY_M_S2 = 9.81

#: Structural pattern (12, 12) bool of the discrete A = I + dt A_c: the diagonal, the 3 x 3
#: theta-omega block (R_z^T: kept whole so the pattern does not change with yaw) and the p-p_dot
#: diagonal. A = I + N with N^2 = 0, so every power A^m has this pattern too.
A_PATTERN = np.eye(12, dtype=bool)
A_PATTERN[0:3, 6:9] = True
A_PATTERN[3:6, 9:12] |= np.eye(3, dtype=bool)
A_PATTERN.setflags(write=False)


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


@dataclass(frozen=True)
class CentroidalModel:
    """Mass (kg) and body-frame inertia about the model's CoM (3, 3) (kg m^2)."""

    mass_kg: float
    inertia_body_kg_m2: np.ndarray

    @functools.cached_property
    def inverse_inertia_body(self) -> np.ndarray:
        """I_b^-1 (3, 3) (1 / (kg m^2)), computed once."""
        return np.linalg.inv(self.inertia_body_kg_m2)

    def continuous(self, yaw_rad: float, d_m: np.ndarray, r_m: np.ndarray,
                   e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A_c (12, 12), B_c (12, 16) and h_g (12,) for lever arms d (4, 3), r (4, 3) and thrust
        directions e (4, 3), world frame: A_c's R_z^T (theta-omega) and identity (p-p_dot) blocks;
        B_c's omega rows I_w^-1 [d_i]x and I_w^-1 (r_i x e_i), its p_ddot rows 1/m and e_i / m."""
        d_m, r_m, e = (np.ascontiguousarray(v, dtype=float) for v in (d_m, r_m, e))
        return build_kernels().centroidal_ab(float(yaw_rad), d_m, r_m, e, self.inverse_inertia_body,
                                             float(self.mass_kg), GRAVITY_M_S2, 0.0)

    def discrete(self, yaw_rad: float, d_m: np.ndarray, r_m: np.ndarray, e: np.ndarray,
                 dt_s: float) -> DiscreteDynamics:
        """Forward-Euler discretisation with step ``dt_s`` > 0: A = I + dt A_c, B = dt B_c,
        c = dt h_g, from the very values :meth:`continuous` returns (so the same bits), in one
        compiled pass (``build_kernels.centroidal_ab``). ``d_m``, ``r_m``, ``e`` as there (float
        arrays)."""
        if not dt_s > 0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        a, b, c = build_kernels().centroidal_ab(yaw_rad, d_m, r_m, e, self.inverse_inertia_body, self.mass_kg,
                                                GRAVITY_M_S2, dt_s)
        return DiscreteDynamics(A=a, B=b, c=c)
