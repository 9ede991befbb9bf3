"""A fixed-size MPC QP with masks, for generated solvers whose structure is frozen at generation.

Layer: codegen (just above bench). The controller eliminates swing-leg forces and disabled thrusts, so the
logged QP's size changes with the contact schedule (see
:class:`~qpbench_husky.controller.mpc_qp.DecisionLayout`). Code generated once (OSQP's ``codegen``)
needs one structure for every step, so this module embeds any logged instance into the QP over
*all* 16 inputs of every horizon step, in OSQP's form

    min 1/2 z'Pz + q'z  s.t.  l <= C z <= u

with the eliminated inputs bounded by 0 <= u <= 0 (OSQP treats l = u rows as equalities) and a small
positive Hessian diagonal on them (the optimum is unchanged: they are fixed at 0). Rows of C, in
order: the dynamics (sparse formulation only, 12 N rows, l = u = b), one friction-pyramid slot of 4
rows per (step, leg) (rows of swing legs are zero rows with u = 0), and one bound row per input
(identity). The sparsity pattern of P and C is fixed per (formulation, horizon); values are scattered
into it per instance, and the solution maps back to the logged problem (x, and multipliers in
qpsolvers' sign convention so our KKT check can judge it).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..controller.centroidal import A_PATTERN
from ..controller.mpc_qp import DecisionLayout

__all__ = ["FixedStructure", "FixedValues", "fixed_structure", "MASKED_HESSIAN", "OSQP_INFINITY"]

#: Hessian diagonal given to eliminated (masked) inputs: 2 x the default force weight R.
MASKED_HESSIAN = 2e-4
#: OSQP's infinity (its C code clips larger bounds to this).
OSQP_INFINITY = 1e30
_N_INPUT = 16


@dataclass(frozen=True)
class FixedValues:
    """One instance in the fixed structure: ``P_x`` (nnz_P,) upper-triangle CSC values, ``q`` (n,),
    ``C_x`` (nnz_C,) CSC values, ``l``, ``u`` (m,). All float64."""

    P_x: np.ndarray
    q: np.ndarray
    C_x: np.ndarray
    l: np.ndarray
    u: np.ndarray


@dataclass(frozen=True, eq=False)
class FixedStructure:
    """The frozen pattern for one (formulation, horizon). ``P`` upper-triangular CSC (n, n) and ``C``
    CSC (m, n) carry the pattern (their values are only a well-posed placeholder for generation)."""

    formulation: str
    horizon: int
    P: sp.csc_matrix
    C: sp.csc_matrix
    n_state_var: int       # 12 N in the sparse formulation, 0 in the dense one
    n_dyn_rows: int
    fric_offset: int
    bound_offset: int
    #: (n, n) position of entry (r, c), r <= c, in P's data; -1 outside the pattern.
    p_pos: np.ndarray
    #: (m, n) position of entry (r, c) in C's data; -1 outside the pattern.
    c_pos: np.ndarray

    @property
    def n(self) -> int:
        """Number of variables of the fixed QP."""
        return int(self.P.shape[0])

    @property
    def m(self) -> int:
        """Number of constraint rows of the fixed QP."""
        return int(self.C.shape[0])

    def input_position(self, k: int, j: int) -> int:
        """Variable index of input j (0..15) of horizon step k."""
        return self.n_state_var + _N_INPUT * k + j

    # ------------------------------------------------------------------------------- embedding
    def embed(self, problem: qpsolvers.Problem, layout: DecisionLayout) -> FixedValues:
        """Values of ``problem`` (logged with ``layout``) in this structure. Raises ValueError if the
        problem does not fit (an entry outside the frozen pattern, wrong sizes)."""
        emb, slot_rows = _maps(self, layout)
        n_log = layout.n_var
        if np.asarray(problem.q).size != n_log:
            raise ValueError(f"problem has {np.asarray(problem.q).size} variables, layout says {n_log}")
        p_x = np.zeros(self.P.nnz)
        masked = np.setdiff1d(np.arange(self.n_state_var, self.n), emb)
        p_x[self.p_pos[masked, masked]] = MASKED_HESSIAN
        rows, cols, vals = _coo(problem.P)
        rr, cc = emb[rows], emb[cols]
        upper = rr <= cc
        _scatter(p_x, self.p_pos, rr[upper], cc[upper], vals[upper], "P")
        q = np.zeros(self.n)
        q[emb] = problem.q
        c_x = np.zeros(self.C.nnz)
        l = np.full(self.m, -OSQP_INFINITY)
        u = np.full(self.m, OSQP_INFINITY)
        if self.n_dyn_rows:
            if problem.A is None or problem.A.shape[0] != self.n_dyn_rows:
                raise ValueError(f"expected {self.n_dyn_rows} dynamics equality rows")
            ar, ac, av = _coo(problem.A)
            _scatter(c_x, self.c_pos, ar, emb[ac], av, "A")
            l[:self.n_dyn_rows] = u[:self.n_dyn_rows] = problem.b
        n_fric = 0 if problem.G is None else problem.G.shape[0]
        if n_fric != slot_rows.size:
            raise ValueError(f"expected {slot_rows.size} friction rows, got {n_fric}")
        if n_fric:
            gr, gc, gv = _coo(problem.G)
            _scatter(c_x, self.c_pos, slot_rows[gr], emb[gc], gv, "G")
        u[self.fric_offset:self.bound_offset] = 0.0
        if n_fric:
            u[slot_rows] = np.minimum(problem.h, OSQP_INFINITY)
        n_bound = self.n - self.n_state_var
        c_x[self.c_pos[self.bound_offset + np.arange(n_bound), self.n_state_var + np.arange(n_bound)]] = 1.0
        l[self.bound_offset:] = 0.0
        u[self.bound_offset:] = 0.0
        lb = np.full(n_log, -np.inf) if problem.lb is None else np.asarray(problem.lb, dtype=float)
        ub = np.full(n_log, np.inf) if problem.ub is None else np.asarray(problem.ub, dtype=float)
        inputs = emb >= self.n_state_var
        brow = self.bound_offset + emb[inputs] - self.n_state_var
        l[brow] = np.maximum(lb[inputs], -OSQP_INFINITY)
        u[brow] = np.minimum(ub[inputs], OSQP_INFINITY)
        return FixedValues(P_x=p_x, q=q, C_x=c_x, l=l, u=u)

    def solution_back(self, layout: DecisionLayout, z: np.ndarray,
                      y: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray]:
        """(x, y_eq, z_ineq, z_box) of the logged problem from the fixed QP's primal ``z`` (n,) and
        OSQP multipliers ``y`` (m,) (same sign convention as qpsolvers': P x + q + C' y = 0)."""
        emb, slot_rows = _maps(self, layout)
        x = np.asarray(z, dtype=float)[emb]
        y = np.asarray(y, dtype=float)
        y_eq = y[:self.n_dyn_rows].copy() if self.n_dyn_rows else None
        z_in = y[slot_rows].copy() if slot_rows.size else None
        z_box = np.zeros(layout.n_var)
        inputs = emb >= self.n_state_var
        z_box[inputs] = y[self.bound_offset + emb[inputs] - self.n_state_var]
        return x, y_eq, z_in, z_box


def _coo(matrix: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if sp.issparse(matrix):
        coo = sp.coo_matrix(matrix)
        keep = coo.data != 0.0
        return coo.row[keep].astype(np.int64), coo.col[keep].astype(np.int64), coo.data[keep].astype(float)
    dense = np.asarray(matrix, dtype=float)
    r, c = np.nonzero(dense)
    return r.astype(np.int64), c.astype(np.int64), dense[r, c]


def _scatter(out: np.ndarray, pos: np.ndarray, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray,
             what: str) -> None:
    where = pos[rows, cols]
    if np.any(where < 0):
        i = int(np.flatnonzero(where < 0)[0])
        raise ValueError(f"{what} entry ({rows[i]}, {cols[i]}) lies outside the fixed pattern")
    np.add.at(out, where, vals)


@functools.lru_cache(maxsize=256)
def _maps(structure: FixedStructure, layout: DecisionLayout) -> tuple[np.ndarray, np.ndarray]:
    """(emb (n_log,): fixed-QP variable of each logged variable; slot_rows (m_fric,): fixed-QP row of
    each logged friction row). Logged friction rows come 4 per (step, stance leg) in that order."""
    if layout.formulation != structure.formulation or layout.horizon != structure.horizon:
        raise ValueError(f"layout ({layout.formulation}, N={layout.horizon}) does not match the fixed "
                         f"structure ({structure.formulation}, N={structure.horizon})")
    emb = np.empty(layout.n_var, dtype=np.int64)
    emb[:layout.input_offset] = np.arange(layout.input_offset)
    for k in range(layout.horizon):
        for j in np.flatnonzero(layout.input_index[k] >= 0):
            emb[layout.input_index[k, j]] = structure.input_position(k, int(j))
    slots = [4 * (4 * k + int(leg)) + np.arange(4) for k in range(layout.horizon) for leg in layout.stance_ids[k]]
    slot_rows = structure.fric_offset + (np.concatenate(slots) if slots else np.zeros(0, np.int64))
    emb.setflags(write=False)
    return emb, slot_rows.astype(np.int64)


@functools.lru_cache(maxsize=8)
def fixed_structure(formulation: str, horizon: int) -> FixedStructure:
    """The fixed pattern for ``formulation`` ("dense" or "sparse") and ``horizon`` N."""
    if formulation not in ("dense", "sparse"):
        raise ValueError(f"unknown formulation {formulation!r}")
    nx = 12 * horizon if formulation == "sparse" else 0
    nu = _N_INPUT * horizon
    n = nx + nu
    # P: dense upper triangle over the inputs (condensed), diagonal (sparse formulation).
    if formulation == "dense":
        pr, pc = np.triu_indices(n)
        p_vals = np.where(pr == pc, 1.0, 1e-3)  # PSD placeholder: I + 1e-3 * ones, upper part
    else:
        pr = pc = np.arange(n)
        p_vals = np.ones(n)
    P = sp.csc_matrix((p_vals, (pr, pc)), shape=(n, n))
    rows, cols = [], []
    n_dyn = nx
    if nx:
        a_r, a_c = np.nonzero(A_PATTERN)
        for k in range(horizon):
            rows.append(12 * k + np.arange(12))
            cols.append(12 * k + np.arange(12))          # +I on x_{k+1}
            if k:
                rows.append(12 * k + a_r)
                cols.append(12 * (k - 1) + a_c)          # -A on x_k
            rr, cc = np.meshgrid(np.arange(6, 12), np.arange(_N_INPUT), indexing="ij")
            rows.append(12 * k + rr.ravel())
            cols.append(nx + _N_INPUT * k + cc.ravel())  # -B on u_k (rows 6..11, all 16 inputs)
    fric_offset = n_dyn
    for k in range(horizon):
        for leg in range(4):
            base = fric_offset + 4 * (4 * k + leg)
            fx, fy, fz = (nx + _N_INPUT * k + 3 * leg + a for a in range(3))
            # +-f_x - mu f_z <= 0, +-f_y - mu f_z <= 0 (the controller's row order)
            rows.append(base + np.array([0, 0, 1, 1, 2, 2, 3, 3]))
            cols.append(np.array([fx, fz, fx, fz, fy, fz, fy, fz]))
    bound_offset = fric_offset + 16 * horizon
    rows.append(bound_offset + np.arange(nu))
    cols.append(nx + np.arange(nu))
    r, c = np.concatenate(rows), np.concatenate(cols)
    m = bound_offset + nu
    C = sp.csc_matrix((np.ones(r.size), (r, c)), shape=(m, n))
    C.sort_indices()
    p_pos = _positions(P)
    c_pos = _positions(C)
    return FixedStructure(formulation=formulation, horizon=horizon, P=P, C=C, n_state_var=nx, n_dyn_rows=n_dyn,
                          fric_offset=fric_offset, bound_offset=bound_offset, p_pos=p_pos, c_pos=c_pos)


def _positions(matrix: sp.csc_matrix) -> np.ndarray:
    pos = np.full(matrix.shape, -1, dtype=np.int64)
    cols = np.repeat(np.arange(matrix.shape[1]), np.diff(matrix.indptr))
    pos[matrix.indices, cols] = np.arange(matrix.nnz)
    return pos
