"""Compiled kernel of the MPC's lever arms (numba, ``@njit(cache=True)``) (layer: robot).

Imported by :meth:`~qpbench_husky.robot.kinematics.Kinematics.lever_arms` on first use (the replay
and the reports import no numba) and by the walking controller's module, so that the import, which
loads the machine code (:func:`warm_up`), happens at set-up.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["lever_arms_from_placements", "warm_up"]


@njit(cache=True)
def lever_arms_from_placements(f0: np.ndarray, f1: np.ndarray, f2: np.ndarray, f3: np.ndarray,
                               t0: np.ndarray, t1: np.ndarray, t2: np.ndarray, t3: np.ndarray,
                               r0: np.ndarray, r1: np.ndarray, r2: np.ndarray, r3: np.ndarray,
                               local: np.ndarray, reference_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d, r, e), each (4, 3), world frame: d_i = f_i - reference, r_i = t_i - reference,
    e_i = R_i local_i. ``f_i``, ``t_i`` (3,) foot and thruster positions (m), ``R_i`` (3, 3) thruster
    rotations, ``local`` (4, 3) the thrust axes in the thruster frames, ``reference_m`` (3,)."""
    d = np.empty((4, 3))
    r = np.empty((4, 3))
    e = np.empty((4, 3))
    feet = (f0, f1, f2, f3)
    thrusters = (t0, t1, t2, t3)
    rotations = (r0, r1, r2, r3)
    for k in range(4):
        f, t, rot = feet[k], thrusters[k], rotations[k]
        for i in range(3):
            d[k, i] = f[i] - reference_m[i]
            r[k, i] = t[i] - reference_m[i]
            e[k, i] = rot[i, 0] * local[k, 0] + rot[i, 1] * local[k, 1] + rot[i, 2] * local[k, 2]
    return d, r, e


def warm_up() -> None:
    """Call the kernel once with the argument types Pinocchio's placements have (C-contiguous
    translations, F-contiguous rotations), which loads (or compiles) that version now."""
    t = np.zeros(3)
    rot = np.asfortranarray(np.eye(3))
    lever_arms_from_placements(t, t, t, t, t, t, t, t, rot, rot, rot, rot, np.zeros((4, 3)), np.zeros(3))


warm_up()
