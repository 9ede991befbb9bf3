"""Closed-form leg kinematics, compiled with numba: foot positions, foot Jacobians, leg gravity torques,
damped least-squares leg IK and the lowest foot height, for the hot paths of the closed loop.

Each leg is a chain of three revolute joints: hip abduction about x, hip pitch about y, knee about y,
with joint placements that translate only (no rotation), a foot frame fixed in the shank and one rigid
body per joint (the shank's body includes the thruster and the foot, as Pinocchio merges fixed links).
:func:`leg_geometry_table` reads those numbers from the Pinocchio model and checks the assumptions,
so the kernels follow the URDF; ``tests/test_leg_kernels.py`` checks them against Pinocchio.

The geometry table ``geom`` has shape (4, :data:`GEOM_COLS`), one row per leg (FL, FR, RL, RR), in
metres and kilograms, in this column order: abduction joint origin in the base frame (3), pitch joint
origin in the hip link (3), knee origin in the thigh (3), foot in the shank (3), then per body (hip
link, thigh, shank) its mass (1) and centre of mass in its own frame (3).

Frames: ``rot`` (3, 3) is the base rotation (base -> world), ``pos`` (3,) the URDF root position (m,
world). Jacobians are d(foot, world) / d(abad, pitch, knee) with world-aligned axes, (3, 3). Joint
vectors use the package order (leg-major, abad/pitch/knee). Gravity is ``gravity_m_s2`` along -z.

Every kernel here is ``@njit(cache=True)``: Python call overhead, not arithmetic, is what the leg
control spends its time on (cProfile of the 10 s beam walk), and one compiled call replaces dozens
of Pinocchio and numpy calls per leg. Only the closed loop imports this module.

Layer: robot.
"""

from __future__ import annotations

import hashlib
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numba import njit

__all__ = ["GEOM_COLS", "drop_cache_if_dependencies_changed", "leg_geometry_table", "quat_to_rotation", "leg_foot_jacobian", "leg_gravity_torques",
           "leg_ik_dls", "solve3", "foot_positions_m"]

#: Columns of the geometry table (see the module docstring).
GEOM_COLS = 24
_HIP, _PITCH, _KNEE, _FOOT = 0, 3, 6, 9
_BODIES = (12, 16, 20)  # mass, then centre of mass (3), of the hip link, the thigh and the shank


_log = logging.getLogger(__name__)


def drop_cache_if_dependencies_changed(module_file: str | Path, dependency_files: Sequence[str | Path]) -> None:
    """Remove the numba cache files of the module ``module_file`` when the sources of
    ``dependency_files`` changed since they were written. numba keys a kernel's on-disk cache by its
    own file only, yet a kernel that calls compiled functions of other files carries their code:
    without this, editing those files would leave the old code running. Call it at the top of such a
    module, before its ``@njit(cache=True)`` definitions. A digest of the dependencies is kept beside
    the cache files (``__pycache__/<module>.deps-<python tag>``)."""
    here = Path(module_file)
    cache_dir = here.parent / "__pycache__"
    digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in dependency_files)).hexdigest()
    stamp = cache_dir / f"{here.stem}.deps-{sys.implementation.cache_tag}"
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for cached in cache_dir.glob(f"{here.stem}.*.nb[ic]"):
            cached.unlink(missing_ok=True)
        cache_dir.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError as exc:  # a read-only install: numba caches elsewhere (or compiles) on its own
        _log.debug("numba cache of %s not checked: %s", here.name, exc)


def leg_geometry_table(model: object, joint_ids: list[int], foot_frame_ids: list[int]) -> np.ndarray:
    """The (4, GEOM_COLS) geometry table of a Pinocchio ``model``: ``joint_ids`` are the 12 joint
    ids in package order, ``foot_frame_ids`` the 4 foot frames. Raises ValueError when the model is
    not the chain the kernels assume (axes x, y, y; translation-only placements; feet on the shanks)."""
    table = np.empty((4, GEOM_COLS))
    for leg in range(4):
        ids = joint_ids[3 * leg:3 * leg + 3]
        for jid, axis in zip(ids, ("RX", "RY", "RY")):
            if model.joints[jid].shortname() != f"JointModel{axis}":  # type: ignore[attr-defined]
                raise ValueError(f"joint {jid}: expected a revolute joint about {axis[1].lower()}")
            if not np.array_equal(model.jointPlacements[jid].rotation, np.eye(3)):  # type: ignore[attr-defined]
                raise ValueError(f"joint {jid}: its placement rotates; the leg kernels assume translations")
        if list(model.parents[ids[1]:ids[1] + 1]) != [ids[0]] or model.parents[ids[2]] != ids[1]:  # type: ignore[attr-defined]
            raise ValueError(f"leg {leg}: joints are not a chain abad -> pitch -> knee")
        frame = model.frames[foot_frame_ids[leg]]  # type: ignore[attr-defined]
        if frame.parentJoint != ids[2] or not np.array_equal(frame.placement.rotation, np.eye(3)):
            raise ValueError(f"leg {leg}: the foot frame is not a translation of the shank")
        for col, jid in zip((_HIP, _PITCH, _KNEE), ids):
            table[leg, col:col + 3] = model.jointPlacements[jid].translation  # type: ignore[attr-defined]
        table[leg, _FOOT:_FOOT + 3] = frame.placement.translation
        for col, jid in zip(_BODIES, ids):
            inertia = model.inertias[jid]  # type: ignore[attr-defined]
            table[leg, col] = inertia.mass
            table[leg, col + 1:col + 4] = inertia.lever
    return table


@njit(cache=True)
def quat_to_rotation(quat_xyzw: np.ndarray, out: np.ndarray) -> None:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w), written into ``out`` (Eigen's formula,
    as Pinocchio's free-flyer uses it)."""
    x, y, z, w = quat_xyzw[0], quat_xyzw[1], quat_xyzw[2], quat_xyzw[3]
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    out[0, 0], out[0, 1], out[0, 2] = 1.0 - (tyy + tzz), txy - twz, txz + twy
    out[1, 0], out[1, 1], out[1, 2] = txy + twz, 1.0 - (txx + tzz), tyz - twx
    out[2, 0], out[2, 1], out[2, 2] = txz - twy, tyz + twx, 1.0 - (txx + tyy)


@njit(cache=True)
def _ry(c: float, s: float, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """Ry(theta) v with c = cos(theta), s = sin(theta)."""
    return c * v0 + s * v2, v1, c * v2 - s * v0


@njit(cache=True)
def _leg_in_hip_frame(geom: np.ndarray, leg: int, h: float, k: float) -> tuple:
    """Points of leg ``leg`` in its hip link's frame (the frame after the abduction), for hip pitch
    ``h`` and knee ``k`` (rad): (foot, knee origin, thigh CoM, shank CoM), each a 3-tuple (m)."""
    g = geom[leg]
    ch, sh, ck, sk = math.cos(h), math.sin(h), math.cos(k), math.sin(k)
    # Shank points in the thigh frame: knee origin + Ry(k) p.
    f0, f1, f2 = _ry(ck, sk, g[_FOOT], g[_FOOT + 1], g[_FOOT + 2])
    f0, f1, f2 = f0 + g[_KNEE], f1 + g[_KNEE + 1], f2 + g[_KNEE + 2]
    s0, s1, s2 = _ry(ck, sk, g[21], g[22], g[23])
    s0, s1, s2 = s0 + g[_KNEE], s1 + g[_KNEE + 1], s2 + g[_KNEE + 2]
    # Thigh-frame points in the hip link frame: pitch origin + Ry(h) p.
    p0, p1, p2 = g[_PITCH], g[_PITCH + 1], g[_PITCH + 2]
    a0, a1, a2 = _ry(ch, sh, f0, f1, f2)
    b0, b1, b2 = _ry(ch, sh, g[_KNEE], g[_KNEE + 1], g[_KNEE + 2])
    c0, c1, c2 = _ry(ch, sh, g[17], g[18], g[19])
    d0, d1, d2 = _ry(ch, sh, s0, s1, s2)
    return ((a0 + p0, a1 + p1, a2 + p2), (b0 + p0, b1 + p1, b2 + p2), (c0 + p0, c1 + p1, c2 + p2),
            (d0 + p0, d1 + p1, d2 + p2))


@njit(cache=True)
def leg_foot_jacobian(geom: np.ndarray, leg: int, rot: np.ndarray, pos: np.ndarray, q_leg: np.ndarray,
                      foot_out: np.ndarray, jac_out: np.ndarray) -> None:
    """Foot position (3,) (m, world) and foot Jacobian (3, 3) (m/rad, world-aligned) of leg ``leg`` at
    the leg's joint angles ``q_leg`` (3,), written into ``foot_out`` and ``jac_out``."""
    ca, sa = math.cos(q_leg[0]), math.sin(q_leg[0])
    foot, knee, _, _ = _leg_in_hip_frame(geom, leg, q_leg[1], q_leg[2])
    g = geom[leg]
    # Jacobian columns in the hip link frame: x x (foot - abad origin), y x (foot - pitch origin),
    # y x (foot - knee origin); the abad and pitch axes pass through the hip link's origin and the
    # pitch origin.
    r1 = foot
    r2 = (foot[0] - g[_PITCH], foot[1] - g[_PITCH + 1], foot[2] - g[_PITCH + 2])
    r3 = (foot[0] - knee[0], foot[1] - knee[1], foot[2] - knee[2])
    cols = ((0.0, -r1[2], r1[1]), (r2[2], 0.0, -r2[0]), (r3[2], 0.0, -r3[0]))
    # Base frame: Rx(a) v; world: rot v (the hip link's rotation in the world is rot Rx(a)).
    fb0 = g[_HIP] + foot[0]
    fb1 = g[_HIP + 1] + ca * foot[1] - sa * foot[2]
    fb2 = g[_HIP + 2] + sa * foot[1] + ca * foot[2]
    for i in range(3):
        foot_out[i] = pos[i] + rot[i, 0] * fb0 + rot[i, 1] * fb1 + rot[i, 2] * fb2
    for j in range(3):
        v0, v1, v2 = cols[j]
        b1 = ca * v1 - sa * v2
        b2 = sa * v1 + ca * v2
        for i in range(3):
            jac_out[i, j] = rot[i, 0] * v0 + rot[i, 1] * b1 + rot[i, 2] * b2


@njit(cache=True)
def leg_gravity_torques(geom: np.ndarray, leg: int, gravity_m_s2: float, rot: np.ndarray, q_leg: np.ndarray,
                        out: np.ndarray) -> None:
    """Joint torques (3,) (N m) that hold leg ``leg``'s links against gravity at ``q_leg`` (3,) (each
    joint carries the bodies after it; Pinocchio's generalised gravity, leg rows), into ``out``."""
    ca, sa = math.cos(q_leg[0]), math.sin(q_leg[0])
    _, knee, thigh_com, shank_com = _leg_in_hip_frame(geom, leg, q_leg[1], q_leg[2])
    g = geom[leg]
    # World z in the hip link frame: Rx(a)^T rot^T e_z = Rx(a)^T rot[2, :].
    u0 = rot[2, 0]
    u1 = ca * rot[2, 1] + sa * rot[2, 2]
    u2 = ca * rot[2, 2] - sa * rot[2, 1]
    m_hip, m_thigh, m_shank = g[12], g[16], g[20]
    # tau_j = g sum_i m_i u . (axis_j x (c_i - o_j)); u . (x x r) = u2 r1 - u1 r2, u . (y x r) = u0 r2 - u2 r0.
    ab = (m_hip * (u2 * g[14] - u1 * g[15]) + m_thigh * (u2 * thigh_com[1] - u1 * thigh_com[2])
          + m_shank * (u2 * shank_com[1] - u1 * shank_com[2]))
    pitch = (m_thigh * (u0 * (thigh_com[2] - g[_PITCH + 2]) - u2 * (thigh_com[0] - g[_PITCH]))
             + m_shank * (u0 * (shank_com[2] - g[_PITCH + 2]) - u2 * (shank_com[0] - g[_PITCH])))
    kn = m_shank * (u0 * (shank_com[2] - knee[2]) - u2 * (shank_com[0] - knee[0]))
    out[0] = gravity_m_s2 * ab
    out[1] = gravity_m_s2 * pitch
    out[2] = gravity_m_s2 * kn


@njit(cache=True)
def solve3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> bool:
    """x with a x = b for a (3, 3) and b (3,) (Gaussian elimination with partial pivoting, as LAPACK's
    gesv), written into ``out``; False (``out`` untouched) when ``a`` is singular."""
    m = np.empty((3, 4))
    for i in range(3):
        for j in range(3):
            m[i, j] = a[i, j]
        m[i, 3] = b[i]
    for col in range(3):
        piv = col
        for r in range(col + 1, 3):
            if abs(m[r, col]) > abs(m[piv, col]):
                piv = r
        if m[piv, col] == 0.0:
            return False
        if piv != col:
            for j in range(4):
                m[col, j], m[piv, j] = m[piv, j], m[col, j]
        for r in range(col + 1, 3):
            f = m[r, col] / m[col, col]
            for j in range(col, 4):
                m[r, j] -= f * m[col, j]
    for i in range(2, -1, -1):
        acc = m[i, 3]
        for j in range(i + 1, 3):
            acc -= m[i, j] * out[j]
        out[i] = acc / m[i, i]
    return True


@njit(cache=True)
def leg_ik_dls(geom: np.ndarray, leg: int, rot: np.ndarray, pos: np.ndarray, target: np.ndarray,
               q_start: np.ndarray, tol_m: float, max_iter: int, damping: float, q_out: np.ndarray) -> float:
    """Damped least-squares IK of leg ``leg``: Newton steps dq = J^T (J J^T + damping I)^-1 (target -
    foot) from ``q_start`` (3,) until |target - foot| < ``tol_m`` (m) or ``max_iter`` steps. Writes the
    converged angles into ``q_out`` (3,) and returns the error norm (m). It failed unless the
    returned norm is < ``tol_m`` (it may be inf or NaN); then ``q_out`` is untouched."""
    q = q_start.copy()
    foot = np.empty(3)
    jac = np.empty((3, 3))
    err = np.empty(3)
    jjt = np.empty((3, 3))
    y = np.empty(3)
    err_norm = np.inf
    for _ in range(max_iter):
        leg_foot_jacobian(geom, leg, rot, pos, q, foot, jac)
        for i in range(3):
            err[i] = target[i] - foot[i]
        err_norm = math.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
        if err_norm < tol_m:
            q_out[:] = q
            return err_norm
        for i in range(3):
            for j in range(3):
                jjt[i, j] = jac[i, 0] * jac[j, 0] + jac[i, 1] * jac[j, 1] + jac[i, 2] * jac[j, 2]
            jjt[i, i] += damping
        if not solve3(jjt, err, y):
            return np.inf
        for j in range(3):
            q[j] += jac[0, j] * y[0] + jac[1, j] * y[1] + jac[2, j] * y[2]
    return err_norm


@njit(cache=True)
def foot_positions_m(geom: np.ndarray, pos: np.ndarray, quat_xyzw: np.ndarray, q: np.ndarray,
                     out: np.ndarray) -> float:
    """Foot-sphere centres (4, 3) (m, world) at the root position ``pos`` (3,), orientation
    ``quat_xyzw`` (4,) and joint angles ``q`` (12,), written into ``out``; returns the lowest
    centre's height (m)."""
    x, y, z, w = quat_xyzw[0], quat_xyzw[1], quat_xyzw[2], quat_xyzw[3]
    # The rotation matrix of the quaternion, row by row (world coordinates of base-frame vectors).
    r00, r01, r02 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)
    r10, r11, r12 = 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)
    r20, r21, r22 = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)
    lowest = np.inf
    for leg in range(4):
        ca, sa = math.cos(q[3 * leg]), math.sin(q[3 * leg])
        foot, _, _, _ = _leg_in_hip_frame(geom, leg, q[3 * leg + 1], q[3 * leg + 2])
        g = geom[leg]
        fb0 = g[_HIP] + foot[0]
        fb1 = g[_HIP + 1] + ca * foot[1] - sa * foot[2]
        fb2 = g[_HIP + 2] + sa * foot[1] + ca * foot[2]
        out[leg, 0] = pos[0] + r00 * fb0 + r01 * fb1 + r02 * fb2
        out[leg, 1] = pos[1] + r10 * fb0 + r11 * fb1 + r12 * fb2
        z_foot = pos[2] + r20 * fb0 + r21 * fb1 + r22 * fb2
        out[leg, 2] = z_foot
        if z_foot < lowest:
            lowest = z_foot
    return lowest
