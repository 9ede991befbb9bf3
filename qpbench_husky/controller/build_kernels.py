"""Compiled kernels of the MPC's QP build (numba, ``@njit(cache=True)``) (layer: controller).

Python call overhead, not arithmetic, is the floor of a horizon-5 build (a few thousand flops): each
kernel here replaces tens of numpy calls by one. Imported lazily by :mod:`.mpc_qp`,
:mod:`.centroidal` and :mod:`.solve` (the replay imports the controller's layout code and must not
pay for numba), and eagerly by :mod:`.walking` so that loading the compiled code happens when the
controller is set up, not in its first MPC step (the import runs :func:`warm_up`).

Kernels (float64 arrays, SI units; shapes in each docstring):

- :func:`centroidal_ab`: the centroidal model's (A_c, B_c, h_g) or their forward-Euler
  discretisation (A, B, c), in one pass.
- :func:`dense_condensed`: P, q of the condensed (dense) QP, using A = I + N with N^2 = 0 (the
  centroidal model's structure: theta and p are driven by omega and p_dot only), so that
  A^m B = B + m N B in closed form and S_u^T W S_u reduces to two 16 x 16 Gram matrices.
- :func:`mpc_state`, :func:`ramp_reference`: the MPC's x0 and reference trajectory.
- :func:`dense_step`: the four above in one call (the walking controller's dense re-plan).
- :func:`phase_schedule`: a periodic gait's contact schedule over the horizon.
- :func:`max_violation_dense`, :func:`max_violation_csc`, :func:`box_violation`: the largest violation of Gx <= h, Ax = b, lb <= x <= ub of an answer
  (dense or CSC matrices), for the in-loop acceptance check.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["centroidal_ab", "dense_condensed", "phase_schedule", "mpc_state", "ramp_reference", "quat_rpy", "dense_step",
           "max_violation_dense", "max_violation_csc",
           "box_violation", "warm_up"]


@njit(cache=True)
def centroidal_ab(yaw_rad: float, d_m: np.ndarray, r_m: np.ndarray, e: np.ndarray, inv_inertia_body: np.ndarray,
                  mass_kg: float, gravity_m_s2: float, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_c (12, 12), B_c (12, 16), h_g (12,)) when ``dt_s`` <= 0, else (I + dt A_c, dt B_c, dt h_g).

    ``d_m``, ``r_m``, ``e`` (4, 3): lever arms to the feet and thrusters and the thrust directions
    (world frame); ``inv_inertia_body`` (3, 3) the inverse body inertia. The discrete form applies
    the scaling to the very values of the continuous form, so it is forward Euler bit for bit.
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    # inv_i = R_z I_b^-1 R_z^T, the world-frame inverse inertia.
    tmp = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            tmp[i, j] = rz[i, 0] * inv_inertia_body[0, j] + rz[i, 1] * inv_inertia_body[1, j] \
                + rz[i, 2] * inv_inertia_body[2, j]
    inv_i = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            inv_i[i, j] = tmp[i, 0] * rz[j, 0] + tmp[i, 1] * rz[j, 1] + tmp[i, 2] * rz[j, 2]
    a = np.zeros((12, 12))
    for i in range(3):
        for j in range(3):
            a[i, 6 + j] = rz[j, i]
        a[3 + i, 9 + i] = 1.0
    b = np.zeros((12, 16))
    inv_m = 1.0 / mass_kg
    for leg in range(4):
        dx, dy, dz = d_m[leg, 0], d_m[leg, 1], d_m[leg, 2]
        # inv_i @ [d]x, column by column: [d]x = [[0, -dz, dy], [dz, 0, -dx], [-dy, dx, 0]].
        for i in range(3):
            b[6 + i, 3 * leg + 0] = inv_i[i, 1] * dz - inv_i[i, 2] * dy
            b[6 + i, 3 * leg + 1] = -inv_i[i, 0] * dz + inv_i[i, 2] * dx
            b[6 + i, 3 * leg + 2] = inv_i[i, 0] * dy - inv_i[i, 1] * dx
            b[9 + i, 3 * leg + i] = inv_m
        # Thrust along e at r: torque r x e per unit thrust.
        rx, ry, rzz = r_m[leg, 0], r_m[leg, 1], r_m[leg, 2]
        ex, ey, ez = e[leg, 0], e[leg, 1], e[leg, 2]
        tx, ty, tz = ry * ez - rzz * ey, rzz * ex - rx * ez, rx * ey - ry * ex
        for i in range(3):
            b[6 + i, 12 + leg] = inv_i[i, 0] * tx + inv_i[i, 1] * ty + inv_i[i, 2] * tz
        b[9, 12 + leg] = ex / mass_kg
        b[10, 12 + leg] = ey / mass_kg
        b[11, 12 + leg] = ez / mass_kg
    h = np.zeros(12)
    h[11] = -gravity_m_s2
    if dt_s <= 0.0:
        return a, b, h
    for i in range(12):
        for j in range(12):
            a[i, j] = (1.0 if i == j else 0.0) + dt_s * a[i, j]
        for j in range(16):
            b[i, j] = dt_s * b[i, j]
        h[i] = dt_s * h[i]
    return a, b, h


@njit(cache=True)
def dense_condensed(a: np.ndarray, b: np.ndarray, c: np.ndarray, x0: np.ndarray, x_ref: np.ndarray,
                    state_w: np.ndarray, r_diag: np.ndarray, u_nom: np.ndarray, all_cols: np.ndarray,
                    var_step: np.ndarray, p_out: np.ndarray, q_out: np.ndarray) -> bool:
    """Fill P (nu, nu) and q (nu,) of the condensed QP; False (outputs undefined) when the
    dynamics lack the structure this kernel relies on (the caller then builds it generically).

    Shapes: ``a`` (12, 12), ``b`` (12, 16), ``c`` (12,), ``x0`` (12,), ``x_ref`` (N, 12),
    ``state_w`` (12 N,) Q's diagonal over the horizon, ``r_diag`` and ``u_nom`` (nu,),
    ``all_cols`` (nu,) each variable's input column (0..15), ``var_step`` (nu,) its horizon step.

    Relies on: A = I + N with N nonzero only in rows 0..5, columns 6..11 (so N^2 = 0 and
    A^m = I + m N exactly); B zero in rows 0..5; the same Q at every step. Then with C = N B,
    S_u's block (k, j) is [(k - j) C; B_lower] on step j's columns, and

        (S_u^T W S_u)_(i,j) = alpha_ij C^T W_top C + beta_ij B_lo^T W_lo B_lo,
        alpha_ij = sum_{k >= max(i,j)} (k - i)(k - j),  beta_ij = N - max(i, j),

    restricted to the steps' columns; q = 2 (S_u^T W (X_free - X_ref) - R u_nom) by the same
    blocks. P = 2 S_u^T W S_u + 2 R, exactly symmetric (the upper triangle is mirrored).
    """
    n = x_ref.shape[0]
    nu = all_cols.shape[0]
    for i in range(12):
        for j in range(12):
            if i >= 6 or j < 6:
                if a[i, j] != (1.0 if i == j else 0.0):
                    return False
    for i in range(6):
        for j in range(16):
            if b[i, j] != 0.0:
                return False
    for k in range(1, n):
        for i in range(12):
            if state_w[12 * k + i] != state_w[i]:
                return False
    # C = N_top B_lower (6, 16): the per-step change of A^m B's upper rows.
    cm = np.empty((6, 16))
    for i in range(6):
        for j in range(16):
            acc = 0.0
            for t in range(6):
                acc += a[i, 6 + t] * b[6 + t, j]
            cm[i, j] = acc
    # Gram matrices (16, 16), symmetric by construction.
    g_cc = np.empty((16, 16))
    g_bb = np.empty((16, 16))
    for p in range(16):
        for s in range(p, 16):
            acc_c = 0.0
            acc_b = 0.0
            for t in range(6):
                acc_c += cm[t, p] * state_w[t] * cm[t, s]
                acc_b += b[6 + t, p] * state_w[6 + t] * b[6 + t, s]
            g_cc[p, s] = acc_c
            g_cc[s, p] = acc_c
            g_bb[p, s] = acc_b
            g_bb[s, p] = acc_b
    alpha = np.zeros((n, n))
    beta = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            lo = max(i, j)
            acc_i = 0
            for k in range(lo, n):
                acc_i += (k - i) * (k - j)
            alpha[i, j] = acc_i
            beta[i, j] = n - lo
    for u in range(nu):
        cu, iu = all_cols[u], var_step[u]
        for v in range(u, nu):
            cv, iv = all_cols[v], var_step[v]
            val = 2.0 * (alpha[iu, iv] * g_cc[cu, cv] + beta[iu, iv] * g_bb[cu, cv])
            p_out[u, v] = val
            p_out[v, u] = val
        p_out[u, u] += 2.0 * r_diag[u]
    # Free response x_{k+1} = A x_k + c and its weighted error; then the backward sums
    # top_j = sum_{k >= j} (k - j) W_top e_k and low_j = sum_{k >= j} W_lo e_k.
    x = x0.copy()
    xn = np.empty(12)
    werr = np.empty((n, 12))
    for k in range(n):
        for i in range(12):
            acc = c[i]
            for t in range(12):
                acc += a[i, t] * x[t]
            xn[i] = acc
        for i in range(12):
            x[i] = xn[i]
            werr[k, i] = state_w[i] * (xn[i] - x_ref[k, i])
    top = np.zeros((n, 6))
    low = np.zeros((n, 6))
    for j in range(n):
        for k in range(j, n):
            for i in range(6):
                top[j, i] += (k - j) * werr[k, i]
                low[j, i] += werr[k, 6 + i]
    for u in range(nu):
        cu, j = all_cols[u], var_step[u]
        acc = 0.0
        for i in range(6):
            acc += cm[i, cu] * top[j, i] + b[6 + i, cu] * low[j, i]
        q_out[u] = 2.0 * (acc - r_diag[u] * u_nom[u])
    return True


@njit(cache=True)
def phase_schedule(t_s: float, horizon: int, dt_s: float, start_s: float, period_s: float, offsets: np.ndarray,
                   stance_below: float) -> np.ndarray:
    """Planned contacts (horizon, 4) bool at t_s + dt k: leg phase mod((t - start) / period +
    offset, 1) < ``stance_below``, or t < start. The same operations as the numpy form
    (``np.mod``'s rule for a positive divisor: fmod, then + 1 for a negative remainder)."""
    out = np.empty((horizon, 4), dtype=np.bool_)
    for k in range(horizon):
        t = t_s + dt_s * k
        before = t < start_s
        for leg in range(offsets.shape[0]):
            ph = np.fmod((t - start_s) / period_s + offsets[leg], 1.0)
            if ph < 0.0:
                ph += 1.0
            out[k, leg] = before or ph < stance_below
    return out


@njit(cache=True)
def mpc_state(rpy_rad: np.ndarray, origin_m: np.ndarray, base_pos_m: np.ndarray, base_vel_m_s: np.ndarray,
              base_ang_vel_rad_s: np.ndarray, carry: bool) -> np.ndarray:
    """x0 (12,) = [rpy, origin, omega, v] with, when ``carry``, the base velocity carried to the
    origin as a rigid body: v + omega x (origin - base). All inputs (3,), world frame, SI."""
    x0 = np.empty(12)
    w = base_ang_vel_rad_s
    for i in range(3):
        x0[i] = rpy_rad[i]
        x0[3 + i] = origin_m[i]
        x0[6 + i] = w[i]
        x0[9 + i] = base_vel_m_s[i]
    if carry:
        r0, r1, r2 = origin_m[0] - base_pos_m[0], origin_m[1] - base_pos_m[1], origin_m[2] - base_pos_m[2]
        x0[9] = base_vel_m_s[0] + (w[1] * r2 - w[2] * r1)
        x0[10] = base_vel_m_s[1] + (w[2] * r0 - w[0] * r2)
        x0[11] = base_vel_m_s[2] + (w[0] * r1 - w[1] * r0)
    return x0


@njit(cache=True)
def ramp_reference(x_start_m: float, t_s: float, horizon: int, dt_s: float, start_s: float, ramp_s: float,
                   v_des_m_s: float, path_y_m: float, height_m: float) -> np.ndarray:
    """x_ref (horizon, 12) for x_1..x_N: forward speed v_des ramped linearly from 0 at ``start_s``
    over ``ramp_s`` (a step when ramp_s <= 0), its running sum from ``x_start_m`` (x = x0 +
    cumsum(v) dt), the path's y, the height; every other entry 0. Times in s."""
    x_ref = np.zeros((horizon, 12))
    cum = 0.0
    for k in range(1, horizon + 1):
        t = t_s + dt_s * k
        if t < start_s:
            v = v_des_m_s * 0.0
        elif ramp_s > 0:
            v = v_des_m_s * min(max((t - start_s) / ramp_s, 0.0), 1.0)
        else:
            v = v_des_m_s * 1.0
        cum = v if k == 1 else cum + v
        x_ref[k - 1, 3] = x_start_m + cum * dt_s
        x_ref[k - 1, 4] = path_y_m
        x_ref[k - 1, 5] = height_m
        x_ref[k - 1, 9] = v
    return x_ref


@njit(cache=True)
def quat_rpy(quat_xyzw: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) (3,) in rad of a unit quaternion (x, y, z, w): the formula of
    :func:`qpbench_husky.state.roll_pitch_yaw_rad`, compiled (the same bits, tested), so that the
    dense re-plan needs no Python call for it."""
    x, y, z, w = quat_xyzw[0], quat_xyzw[1], quat_xyzw[2], quat_xyzw[3]
    out = np.empty(3)
    out[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out[1] = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    out[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


@njit(cache=True)
def dense_step(base_quat_xyzw: np.ndarray, origin_m: np.ndarray, base_pos_m: np.ndarray, base_vel_m_s: np.ndarray,
               base_ang_vel_rad_s: np.ndarray, carry: bool, d_m: np.ndarray, r_m: np.ndarray, e: np.ndarray,
               inv_inertia_body: np.ndarray, mass_kg: float, gravity_m_s2: float, t_s: float, horizon: int,
               dt_s: float, start_s: float, ramp_s: float, v_des_m_s: float, path_y_m: float, height_m: float,
               state_w: np.ndarray, r_diag: np.ndarray, fz_share: np.ndarray, u_nom_scale: float,
               all_cols: np.ndarray, var_step: np.ndarray, p_out: np.ndarray,
               q_out: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """One MPC step's dense build in one call: :func:`quat_rpy`, :func:`mpc_state`, :func:`ramp_reference`,
    :func:`centroidal_ab` (discrete, at x0's yaw) and :func:`dense_condensed` in sequence, with the
    arguments of each (u_nom = ``u_nom_scale`` * ``fz_share``: m g or 0). Returns (x0, x_ref, ok)
    and fills ``p_out``, ``q_out`` when ok; the same bits as the four calls made apart (A, B, c
    stay inside: returning arrays costs ~0.3 us each)."""
    x0 = mpc_state(quat_rpy(base_quat_xyzw), origin_m, base_pos_m, base_vel_m_s, base_ang_vel_rad_s, carry)
    x_ref = ramp_reference(x0[3], t_s, horizon, dt_s, start_s, ramp_s, v_des_m_s, path_y_m, height_m)
    a, b, c = centroidal_ab(x0[2], d_m, r_m, e, inv_inertia_body, mass_kg, gravity_m_s2, dt_s)
    u_nom = np.empty(fz_share.shape[0])
    for i in range(fz_share.shape[0]):
        u_nom[i] = u_nom_scale * fz_share[i]
    ok = dense_condensed(a, b, c, x0, x_ref, state_w, r_diag, u_nom, all_cols, var_step, p_out, q_out)
    return x0, x_ref, ok


@njit(cache=True)
def _worse(worst: float, r: float) -> float:
    """max(worst, r), NaN if either is NaN (a NaN residual must not read as satisfied)."""
    if r != r or worst != worst:
        return math.nan
    return r if r > worst else worst


@njit(cache=True)
def box_violation(x: np.ndarray, lb: np.ndarray, ub: np.ndarray, worst: float) -> float:
    """max(worst, max(lb - x), max(x - ub)); NaN when an entry of x is not finite or a bound is
    NaN. (n,) arrays; an empty ``lb``/``ub`` means no bound."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return math.nan
    for i in range(lb.shape[0]):
        worst = _worse(worst, lb[i] - x[i])
    for i in range(ub.shape[0]):
        worst = _worse(worst, x[i] - ub[i])
    return worst


@njit(cache=True)
def max_violation_dense(m: np.ndarray, x: np.ndarray, rhs: np.ndarray, equality: bool, worst: float) -> float:
    """max(worst, max(M x - rhs)) for inequalities, max(worst, max|M x - rhs|) for equalities;
    ``m`` (rows, n) dense, ``x`` (n,), ``rhs`` (rows,). NaN if a residual is NaN."""
    for i in range(m.shape[0]):
        acc = 0.0
        for j in range(m.shape[1]):
            acc += m[i, j] * x[j]
        r = acc - rhs[i]
        worst = _worse(worst, abs(r) if equality else r)
    return worst


@njit(cache=True)
def dense_primal_violation(x: np.ndarray, lb: np.ndarray, ub: np.ndarray, g: np.ndarray, h: np.ndarray,
                           a: np.ndarray, b: np.ndarray) -> float:
    """:func:`box_violation`, then :func:`max_violation_dense` of G x <= h and of A x = b, in one
    call (the in-loop check of a dense QP's answer). ``g`` (m, n) with ``h`` (m,), ``a`` (p, n) with
    ``b`` (p,); zero rows for an absent block, empty ``lb``/``ub`` for no bound."""
    worst = box_violation(x, lb, ub, 0.0)
    if worst != worst:
        return worst
    worst = max_violation_dense(g, x, h, False, worst)
    return max_violation_dense(a, x, b, True, worst)


@njit(cache=True)
def max_violation_csc(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, x: np.ndarray, rhs: np.ndarray,
                      equality: bool, worst: float) -> float:
    """The same as :func:`max_violation_dense` for a CSC matrix (data, indices, indptr) with
    rows = rhs.shape[0] (duplicate entries add up, as in M @ x)."""
    r = -rhs
    for j in range(indptr.shape[0] - 1):
        xj = x[j]
        for p in range(indptr[j], indptr[j + 1]):
            r[indices[p]] += data[p] * xj
    for i in range(r.shape[0]):
        worst = _worse(worst, abs(r[i]) if equality else r[i])
    return worst


def _read_only(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.setflags(write=False)
    return a


def warm_up() -> None:
    """Run every kernel once on small inputs of the argument types the controller passes (numba
    compiles one machine-code version per combination of dtypes, layouts and read-only flags):
    loads (or compiles) their machine code now, not in the first MPC step. Solver answers and the
    per-layout index arrays are read-only."""
    z43 = np.zeros((4, 3))
    a, b, c = centroidal_ab(0.0, z43, z43, z43, np.eye(3), 1.0, 9.81, 0.01)
    p, q = np.empty((1, 1)), np.empty(1)
    i1 = _read_only(np.zeros(1, np.int64))
    dense_condensed(a, b, c, np.zeros(12), np.zeros((1, 12)), np.ones(12), np.ones(1), np.zeros(1), i1, i1, p, q)
    v1 = np.ones(1)
    dense_step(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), True, z43, z43,
               z43, np.eye(3), 1.0, 9.81, 0.0, 1, 0.01, 0.0, 0.5, 0.25, 0.0, 0.3, np.ones(12), v1, v1, 1.0, i1, i1, p, q)
    phase_schedule(0.0, 1, 0.01, 0.0, 1.0, _read_only(np.zeros(4)), 0.5)
    v3 = np.zeros(3)
    mpc_state(v3, v3, v3, v3, v3, True)
    ramp_reference(0.0, 0.0, 1, 0.01, 0.0, 0.5, 0.25, 0.0, 0.3)
    quat_rpy(np.array([0.0, 0.0, 0.0, 1.0]))
    for x in (np.zeros(2), _read_only(np.zeros(2))):
        box_violation(x, np.zeros(2), np.zeros(2), 0.0)
        max_violation_dense(np.zeros((1, 2)), x, np.zeros(1), False, 0.0)
        dense_primal_violation(x, np.zeros(2), np.zeros(2), np.zeros((1, 2)), np.zeros(1), np.zeros((0, 2)),
                               np.zeros(0))
        max_violation_csc(np.zeros(1), np.zeros(1, np.int32), np.array([0, 1, 1], np.int32), x, np.zeros(1), True,
                          0.0)


# Importing this module loads (or, the first time on a machine, compiles and caches) every kernel.
warm_up()
