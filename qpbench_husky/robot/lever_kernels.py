"""Compiled kernels of the MPC's lever arms and the whole-body CoM (numba, ``@njit(cache=True)``)
(layer: robot).

Two ways to the MPC's vectors d_i = foot_i - reference, r_i = thruster_i - reference and the thrust
axes e_i (all (4, 3), world frame, m):

- :func:`lever_arms_from_placements`: from Pinocchio's frame placements, after
  :meth:`~qpbench_husky.robot.kinematics.Kinematics.update` (the sparse and fallback re-plans);
- :func:`body_kinematics` / :func:`lever_arms_closed_form`: closed form from (base position,
  quaternion, joint angles), with the whole-body CoM, for the walking controller's dense re-plan
  (one compiled call, no Pinocchio in the MPC step).

The closed form uses the leg geometry table of :mod:`.leg_kernels` and the body table of
:func:`body_table`, shape (5, :data:`BODY_COLS`), metres and kilograms: rows 0..3 (legs FL, FR,
RL, RR) hold the thruster frame's origin in the shank frame (3) and the thrust axis in the shank
frame (3, the thruster frame's rotation applied to the thruster-local axis); row 4 holds the base
body's mass (1), its centre of mass in the base frame (3), the whole robot's mass (1) and 0.
:func:`body_table` reads them from the Pinocchio model and refuses a model whose bodies or frames
the kernels do not describe; ``tests/test_body_kernels.py`` checks the kernels against Pinocchio.

Imported by :meth:`~qpbench_husky.robot.kinematics.Kinematics.lever_arms` on first use (the replay
and the reports import no numba) and by the walking controller's module, so that the import, which
loads the machine code (:func:`warm_up`), happens at set-up.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from . import leg_kernels
from .leg_kernels import GEOM_COLS, _leg_in_hip_frame, _ry, quat_to_rotation

# The closed-form kernels call leg_kernels' compiled functions: their cache must follow that file.
leg_kernels.drop_cache_if_dependencies_changed(__file__, [leg_kernels.__file__])

__all__ = ["BODY_COLS", "body_table", "body_kinematics", "lever_arms_closed_form", "lever_arms_from_placements",
           "warm_up"]

#: Columns of the body table (see the module docstring).
BODY_COLS = 6
_THR, _AXIS = 0, 3          # leg rows: thruster origin in the shank, thrust axis in the shank
_BASE = 4                   # the base row: mass, CoM (3), total mass


def body_table(model: Any, joint_ids: list[int], thruster_frame_ids: list[int],
               thrust_axes_local: np.ndarray) -> np.ndarray:
    """The (5, BODY_COLS) body table of a Pinocchio ``model`` with a free-flyer base: ``joint_ids``
    the 12 leg joints in package order, ``thruster_frame_ids`` the 4 thruster frames,
    ``thrust_axes_local`` (4, 3) the thrust axes in the thruster frames. Raises ValueError unless
    the model's only bodies are the base (joint 1, a free flyer at the root) and the 12 leg joints,
    each leg hangs from the base, and each thruster frame is fixed in its leg's shank (the leg
    chain itself is checked by :func:`~.leg_kernels.leg_geometry_table`)."""
    if model.njoints != 14 or model.joints[1].shortname() != "JointModelFreeFlyer" or model.parents[1] != 0:
        raise ValueError("the whole-body kernels expect a free-flyer base (joint 1) and 12 leg joints")
    if sorted(joint_ids) != list(range(2, 14)):
        raise ValueError("the leg joints are not the model's joints 2..13")
    if model.inertias[0].mass != 0.0:
        raise ValueError("the universe carries mass; the whole-body kernels do not describe it")
    root = model.jointPlacements[1]
    if not (np.array_equal(root.rotation, np.eye(3)) and not np.any(root.translation)):
        raise ValueError("the free-flyer joint is placed off the world origin")
    table = np.zeros((5, BODY_COLS))
    for leg in range(4):
        if model.parents[joint_ids[3 * leg]] != 1:
            raise ValueError(f"leg {leg}: the abduction joint does not hang from the base")
        frame = model.frames[thruster_frame_ids[leg]]
        if frame.parentJoint != joint_ids[3 * leg + 2]:
            raise ValueError(f"leg {leg}: the thruster frame is not fixed in the shank")
        table[leg, _THR:_THR + 3] = frame.placement.translation
        table[leg, _AXIS:_AXIS + 3] = frame.placement.rotation @ np.asarray(thrust_axes_local[leg], dtype=float)
    base = model.inertias[1]
    table[_BASE, 0] = base.mass
    table[_BASE, 1:4] = base.lever
    table[_BASE, 4] = sum(inertia.mass for inertia in model.inertias)
    return table


@njit(cache=True)
def body_kinematics(geom: np.ndarray, body: np.ndarray, pos: np.ndarray, quat_xyzw: np.ndarray, q: np.ndarray,
                    com_out: np.ndarray, feet_out: np.ndarray, thrusters_out: np.ndarray,
                    axes_out: np.ndarray) -> None:
    """Whole-body CoM (3,), foot positions (4, 3), thruster positions (4, 3) (m, world) and unit
    thrust axes (4, 3) (world) at the URDF root position ``pos`` (3,), orientation ``quat_xyzw``
    (4,) and joint angles ``q`` (12, package order), written into the outputs. ``geom`` is the
    (4, GEOM_COLS) leg table, ``body`` the (5, BODY_COLS) body table."""
    rot = np.empty((3, 3))
    quat_to_rotation(quat_xyzw, rot)
    mb = body[_BASE, 0]
    # Mass-weighted sum of the bodies' CoMs, base frame (the base's own first).
    s0, s1, s2 = mb * body[_BASE, 1], mb * body[_BASE, 2], mb * body[_BASE, 3]
    for leg in range(4):
        g = geom[leg]
        a, h, k = q[3 * leg], q[3 * leg + 1], q[3 * leg + 2]
        ca, sa = math.cos(a), math.sin(a)
        ch, sh, ck, sk = math.cos(h), math.sin(h), math.cos(k), math.sin(k)
        foot, _, thigh_com, shank_com = _leg_in_hip_frame(geom, leg, h, k)
        # Thruster: knee origin + Ry(k) t in the thigh, pitch origin + Ry(h) (.) in the hip link.
        t0, t1, t2 = _ry(ck, sk, body[leg, _THR], body[leg, _THR + 1], body[leg, _THR + 2])
        t0, t1, t2 = _ry(ch, sh, t0 + g[6], t1 + g[7], t2 + g[8])
        thr = (t0 + g[3], t1 + g[4], t2 + g[5])
        # Axis: Ry(h) Ry(k) of the shank-fixed axis, in the hip link frame.
        e0, e1, e2 = _ry(ck, sk, body[leg, _AXIS], body[leg, _AXIS + 1], body[leg, _AXIS + 2])
        e0, e1, e2 = _ry(ch, sh, e0, e1, e2)
        # Hip link frame -> base frame: abad origin + Rx(a) v (points), Rx(a) v (the axis).
        pts = (foot, thr)
        for j in range(2):
            p = pts[j]
            b0 = g[0] + p[0]
            b1 = g[1] + ca * p[1] - sa * p[2]
            b2 = g[2] + sa * p[1] + ca * p[2]
            out = feet_out if j == 0 else thrusters_out
            for i in range(3):
                out[leg, i] = pos[i] + rot[i, 0] * b0 + rot[i, 1] * b1 + rot[i, 2] * b2
        v1, v2 = ca * e1 - sa * e2, sa * e1 + ca * e2
        for i in range(3):
            axes_out[leg, i] = rot[i, 0] * e0 + rot[i, 1] * v1 + rot[i, 2] * v2
        # Leg bodies: hip link (CoM in its own frame), thigh and shank (in the hip link frame).
        bodies = ((g[13], g[14], g[15]), thigh_com, shank_com)
        for j in range(3):
            m, c = g[12 + 4 * j], bodies[j]
            s0 += m * (g[0] + c[0])
            s1 += m * (g[1] + ca * c[1] - sa * c[2])
            s2 += m * (g[2] + sa * c[1] + ca * c[2])
    inv_m = 1.0 / body[_BASE, 4]
    c0, c1, c2 = s0 * inv_m, s1 * inv_m, s2 * inv_m
    for i in range(3):
        com_out[i] = pos[i] + rot[i, 0] * c0 + rot[i, 1] * c1 + rot[i, 2] * c2


@njit(cache=True)
def lever_arms_closed_form(geom: np.ndarray, body: np.ndarray, pos: np.ndarray, quat_xyzw: np.ndarray,
                           q: np.ndarray, about_com: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(reference (3,), d, r, e (4, 3)): the MPC's lever arms about the whole-body CoM when
    ``about_com``, else about the root position ``pos``; arguments as :func:`body_kinematics`."""
    com = np.empty(3)
    d = np.empty((4, 3))
    r = np.empty((4, 3))
    e = np.empty((4, 3))
    body_kinematics(geom, body, pos, quat_xyzw, q, com, d, r, e)
    reference = com if about_com else pos.copy()
    for k in range(4):
        for i in range(3):
            d[k, i] -= reference[i]
            r[k, i] -= reference[i]
    return reference, d, r, e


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
    """Call the kernels once with the argument types they get: Pinocchio's placements
    (C-contiguous translations, F-contiguous rotations) and the tables as
    :class:`~qpbench_husky.robot.kinematics.Kinematics` holds them (the leg table writable, the
    body table read-only), which loads (or compiles) those versions now."""
    t = np.zeros(3)
    rot = np.asfortranarray(np.eye(3))
    lever_arms_from_placements(t, t, t, t, t, t, t, t, rot, rot, rot, rot, np.zeros((4, 3)), np.zeros(3))
    geom, body = np.zeros((4, GEOM_COLS)), np.zeros((5, BODY_COLS))
    body[_BASE, 4] = 1.0
    body.setflags(write=False)
    lever_arms_closed_form(geom, body, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(12), True)


warm_up()
