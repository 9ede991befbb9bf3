"""The MPC's quadratic program, built as a ``qpsolvers.Problem`` (solving is a separate step).

    min  sum_{k=1..N} (x_k - x_ref,k)' Q (x_k - x_ref,k) + sum_{k=0..N-1} (u_k - u_nom,k)' R (u_k - u_nom,k)
    s.t. x_{k+1} = A x_k + B u_k + c
         |u_x|, |u_y| <= mu u_z                      (stance legs: linearised friction pyramid)
         0 <= u_z <= f_z,max                          (stance legs)
         0 <= u_t,i <= u_t,max                        (thrusters)

Inputs that must be zero are *eliminated* rather than bounded to zero: swing-leg forces, and all
thrusts when thrust is disabled. (A prototype found quadprog failing on ~13 % of solves with
0 <= u <= 0 bounds.) So the number of decision variables differs per horizon step; a
:class:`~.mpc_layout.DecisionLayout` says where each input sits (:mod:`.mpc_layout`, with the settings,
:class:`~.mpc_layout.MPCConfig`).

The cost penalises the deviation from a nominal input (m g / n_stance up per stance leg, zero thrust)
by default. The paper writes u' R u; with horizon 5 that drags the vertical forces toward zero and the
robot sags (prototype finding 1; here the standing base sinks 7.5 cm in 2 s, ``scripts/ablations.py``),
so ``input_cost="absolute"`` keeps the paper's form available but is not the default.

Three formulations, chosen by name (:func:`~qpbench_husky.vocabulary.check_formulation`):

- ``dense``: condensed, decision vector = the active inputs of u_0..u_{N-1}; P, G dense arrays.
- ``sparse``: decision vector = [x_1..x_N, active inputs]; dynamics as equalities; P, A, G as
  ``scipy.sparse.csc_matrix``. Same optimum as ``dense``.
- ``partial:B``: condensed in blocks of B steps, each block's end state kept
  (:mod:`.partial_qp`); CSC matrices. B = 1 is the sparse QP, B = N the dense one.

In qpsolvers' form: minimise 1/2 z'Pz + q'z s.t. Gz <= h, Az = b, lb <= z <= ub.

Layer: controller.
"""

from __future__ import annotations

import functools

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..vocabulary import FORMULATIONS
from .centroidal import A_PATTERN, GRAVITY_M_S2, DiscreteDynamics
from .lazy_kernels import build_kernels
from .mpc_layout import (
    DEFAULT_STATE_WEIGHTS,
    MAX_HORIZON,
    DecisionLayout,
    MPCConfig,
    decision_layout,
    friction_pyramid_rows,
)
from .partial_qp import build_partial

__all__ = ["MPCConfig", "DecisionLayout", "decision_layout", "build_mpc_problem", "nominal_inputs",
           "friction_pyramid_rows", "pyramid_friction_ratio", "FORMULATIONS", "DEFAULT_STATE_WEIGHTS", "MAX_HORIZON"]

_EYE12 = np.eye(12)


def nominal_inputs(contact_schedule: np.ndarray, mass_kg: float) -> np.ndarray:
    """u_nom (N, 16): each stance leg carries m g / n_stance vertically; zero thrust."""
    n = contact_schedule.shape[0]
    u = np.zeros((n, 16))
    counts = contact_schedule.sum(axis=1)
    for k in range(n):
        if counts[k]:
            u[k, 3 * np.flatnonzero(contact_schedule[k]) + 2] = mass_kg * GRAVITY_M_S2 / counts[k]
    return u


def pyramid_friction_ratio(u: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Per-leg friction ratio max(|f_x|, |f_y|) / f_z of inputs u (n, 16), the quantity the
    linearised pyramid bounds by mu; NaN for legs not in ``contact`` (n, 4) or with f_z <= 1 N.
    Returns (n, 4)."""
    f = np.asarray(u)[:, :12].reshape(-1, 4, 3)
    fz = f[..., 2]
    loaded = np.asarray(contact, dtype=bool) & (fz > 1.0)
    ratio = np.maximum(np.abs(f[..., 0]), np.abs(f[..., 1])) / np.where(loaded, fz, 1.0)
    return np.where(loaded, ratio, np.nan)


def build_mpc_problem(dyn: DiscreteDynamics, x0: np.ndarray, x_ref: np.ndarray, contact_schedule: np.ndarray,
                      config: MPCConfig, mass_kg: float, formulation: str = "dense",
                      layout: DecisionLayout | None = None) -> qpsolvers.Problem:
    """Build the MPC QP for one step.

    ``dyn`` is the discrete model (A, B for all 16 inputs, c), ``x0`` (12,) the measured state,
    ``x_ref`` (N, 12) the reference for x_1..x_N, ``contact_schedule`` (N, 4) bool the stance legs
    of steps 0..N-1. Every array of the returned Problem is float64.
    """
    layout = layout or decision_layout(contact_schedule, config, formulation)
    n = config.horizon
    x0, x_ref = np.asarray(x0, dtype=float), np.asarray(x_ref, dtype=float)
    if x_ref.shape != (n, 12) or contact_schedule.shape != (n, 4):
        raise ValueError(f"x_ref must be ({n}, 12) and contact_schedule ({n}, 4)")
    w = layout.state_w
    r_diag = layout.r_diag
    if config.input_cost == "nominal":
        u_nom = (mass_kg * GRAVITY_M_S2) * layout.fz_share
    else:
        u_nom = np.zeros(layout.n_input_var)
    if formulation == "dense":
        return _build_dense(dyn, x0, x_ref, w, r_diag, u_nom, layout, layout.lb_u, layout.ub_u)
    if formulation == "sparse":
        return _build_sparse(dyn, x0, x_ref, w, r_diag, u_nom, layout)
    return build_partial(dyn, x0, x_ref, u_nom, layout)


_A_ROWS, _A_COLS = np.nonzero(A_PATTERN)


@functools.lru_cache(maxsize=256)
def _sparse_structure(layout: DecisionLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CSC structure of the dynamics equality matrix for a layout, fixed whatever the numbers (so
    native solvers can update values in place): (order, indices, indptr, b_rows, b_cols), where the
    COO entries are [+I on x_{k+1}; -A on x_k, k >= 1; -B_k (rows 6..11) on u_k] and ``order``
    permutes them into CSC order."""
    n, nx = layout.horizon, 12 * layout.horizon
    rows = [np.arange(nx)]
    cols = [np.arange(nx)]
    for k in range(1, n):
        rows.append(12 * k + _A_ROWS)
        cols.append(12 * (k - 1) + _A_COLS)
    b_rows, b_cols = [], []
    for k in range(n):
        active = layout.active_cols[k]
        rr, cc = np.meshgrid(np.arange(6, 12), np.arange(active.size), indexing="ij")
        rows.append(12 * k + rr.ravel())
        cols.append(layout.input_index[k, active][cc.ravel()])
        b_rows.append(rr.ravel())
        b_cols.append(np.concatenate(layout.active_cols)[layout.step_slices[k]][cc.ravel()])
    r, c = np.concatenate(rows), np.concatenate(cols)
    order = np.lexsort((r, c))
    indptr = np.searchsorted(c[order], np.arange(nx + layout.n_input_var + 1))
    return order, r[order], indptr, np.concatenate(b_rows), np.concatenate(b_cols)


def _csc_checked(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
                 shape: tuple[int, int]) -> sp.csc_matrix:
    """CSC matrix from arrays already in canonical CSC form, through scipy's constructor (which
    validates them: ~30 us per matrix)."""
    return sp.csc_matrix((data, indices, indptr), shape=shape)


def _csc_trusted(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
                 shape: tuple[int, int]) -> sp.csc_matrix:
    """The same matrix as :func:`_csc_checked` without the validation (~2 us): only for arrays this
    module made canonical once per layout (the three matrices of a sparse build cost ~90 us
    through the constructor, more than the rest of the build)."""
    m = sp.csc_matrix.__new__(sp.csc_matrix)
    m.data, m.indices, m.indptr, m._shape = data, indices, indptr, shape
    return m


def _trusted_construction_works() -> bool:
    """Whether this scipy's csc_matrix accepts the trusted construction (checked once at import:
    a scipy whose internals differ falls back to the validating constructor)."""
    try:
        data, indices, indptr = np.array([1.0, 2.0, 3.0]), np.array([0, 1, 0]), np.array([0, 2, 3])
        fast = _csc_trusted(data, indices, indptr, (2, 2))
        ref = _csc_checked(data, indices, indptr, (2, 2))
        return bool(fast.nnz == ref.nnz and np.array_equal(fast.toarray(), ref.toarray())
                    and np.array_equal((fast @ np.ones(2)), ref @ np.ones(2)) and fast.format == "csc")
    except (AttributeError, TypeError, ValueError):
        return False


_csc = _csc_trusted if _trusted_construction_works() else _csc_checked


@functools.lru_cache(maxsize=256)
def _sparse_constants(layout: DecisionLayout) -> dict[str, np.ndarray]:
    """The parts of a sparse build fixed per layout: P's diagonal, G in CSC form, the bounds."""
    nx, nu = 12 * layout.horizon, layout.n_input_var
    fr, fc, fv, n_fric = layout.friction_coo
    g = sp.csc_matrix((fv, (fr, fc)), shape=(n_fric, nx + nu))
    # Index arrays as scipy's constructor makes them (it picks their integer type).
    p = _csc_checked(2.0 * np.concatenate([layout.state_w, layout.r_diag]), np.arange(nx + nu),
                     np.arange(nx + nu + 1), (nx + nu, nx + nu))
    order, indices, indptr, _, _ = _sparse_structure(layout)
    a = _csc_checked(np.ones(order.size), indices, indptr, (nx, nx + nu))
    out = {"p_diag": p.data, "p_index": p.indices, "p_indptr": p.indptr,
           "a_indices": a.indices, "a_indptr": a.indptr,
           "g_data": g.data, "g_indices": g.indices, "g_indptr": g.indptr,
           "lb": np.concatenate([np.full(nx, -np.inf), layout.lb_u]),
           "ub": np.concatenate([np.full(nx, np.inf), layout.ub_u])}
    for arr in out.values():
        arr.setflags(write=False)
    return out


def _build_sparse(dyn: DiscreteDynamics, x0: np.ndarray, x_ref: np.ndarray, w: np.ndarray, r_diag: np.ndarray,
                  u_nom: np.ndarray, layout: DecisionLayout) -> qpsolvers.Problem:
    """z = [x_1..x_N, u]: separable cost, dynamics x_{k+1} - A x_k - B_k u_k = c as equalities
    (x_0 known: A x_0 moves to the right-hand side). Matrices are CSC with a pattern fixed per layout;
    every array of the Problem is its own copy (callers may keep or modify them)."""
    n, nx, nu = layout.horizon, 12 * layout.horizon, layout.n_input_var
    k = _sparse_constants(layout)
    P = _csc(k["p_diag"].copy(), k["p_index"].copy(), k["p_indptr"].copy(), (nx + nu, nx + nu))
    q = np.concatenate([-2.0 * w * x_ref.reshape(-1), -2.0 * r_diag * u_nom])
    order, _, _, b_rows, b_cols = _sparse_structure(layout)
    values = np.concatenate([np.ones(nx), np.tile(-dyn.A[_A_ROWS, _A_COLS], n - 1), -dyn.B[b_rows, b_cols]])
    A_eq = _csc(values[order], k["a_indices"].copy(), k["a_indptr"].copy(), (nx, nx + nu))
    b_eq = np.tile(dyn.c, n)
    b_eq[:12] += dyn.A @ x0
    G = _csc(k["g_data"].copy(), k["g_indices"].copy(), k["g_indptr"].copy(), (layout.friction_coo[3], nx + nu))
    h = np.zeros(layout.friction_coo[3])
    return qpsolvers.Problem(P, q, G, h, A_eq, b_eq, k["lb"].copy(), k["ub"].copy())


@functools.lru_cache(maxsize=256)
def _dense_structure(layout: DecisionLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per layout: (gather, all_cols, G). ``gather`` (12 N, nu) indexes the flattened stack
    [A^0 B; ...; A^(N-1) B; 0] (12 N + 1 rows of 16) so that it gives S_u (block (k, j) =
    A^(k-j) B_j for j <= k, else the zero row); ``all_cols`` (nu,) are the active input columns;
    ``G`` the dense friction rows (read-only)."""
    n, nu = layout.horizon, layout.n_input_var
    all_cols = np.concatenate(layout.active_cols)
    zero = 12 * n * 16  # the appended zero entry
    gather = np.full((12 * n, nu), zero, dtype=np.intp)
    rows = np.arange(12)
    for j, sl in enumerate(layout.step_slices):
        cols = all_cols[sl]
        for k in range(j, n):
            gather[12 * k:12 * k + 12, sl] = (12 * (k - j) + rows)[:, None] * 16 + cols[None, :]
    fr, fc, fv, n_fric = layout.friction_coo
    g = np.zeros((n_fric, nu))
    g[fr, fc] = fv
    for arr in (gather, all_cols, g):
        arr.setflags(write=False)
    return gather, all_cols, g


@functools.lru_cache(maxsize=256)
def dense_kernel_inputs(layout: DecisionLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per layout, for the compiled build: (all_cols, var_step, G). ``all_cols`` (nu,) each
    variable's input column, ``var_step`` (nu,) its horizon step, ``G`` the dense friction rows
    (read-only; each Problem gets a copy)."""
    _, all_cols, g = _dense_structure(layout)
    var_step = np.concatenate([np.full(sl.stop - sl.start, k, dtype=np.int64)
                               for k, sl in enumerate(layout.step_slices)])
    all_cols = np.ascontiguousarray(all_cols, dtype=np.int64)
    for arr in (all_cols, var_step):
        arr.setflags(write=False)
    return all_cols, var_step, g


def _build_dense(dyn: DiscreteDynamics, x0: np.ndarray, x_ref: np.ndarray, w: np.ndarray, r_diag: np.ndarray,
                 u_nom: np.ndarray, layout: DecisionLayout, lb: np.ndarray,
                 ub: np.ndarray) -> qpsolvers.Problem:
    """Condensed QP: X = S_x x0 + S_c + S_u U, with S_u's block (k, j) = A^(k-j) B_j for j <= k.

    Built by the compiled ``build_kernels.dense_condensed`` (closed-form powers of the centroidal
    model's A, two Gram matrices instead of S_u^T W S_u); dynamics without the structure it relies
    on take :func:`_build_dense_numpy`, the same QP to rounding."""
    all_cols, var_step, g_template = dense_kernel_inputs(layout)
    nu = all_cols.shape[0]
    P, q = np.empty((nu, nu)), np.empty(nu)
    if not build_kernels().dense_condensed(dyn.A, dyn.B, dyn.c, x0, x_ref, w, r_diag, u_nom, all_cols, var_step,
                                           P, q):
        return _build_dense_numpy(dyn, x0, x_ref, w, r_diag, u_nom, layout, lb, ub)
    return dense_problem(P, q, layout, g_template)


def dense_problem(P: np.ndarray, q: np.ndarray, layout: DecisionLayout,
                  g_template: np.ndarray | None = None) -> qpsolvers.Problem:
    """The dense-formulation Problem of cost P (nu, nu), q (nu,) on ``layout``: the friction rows
    (a copy of the layout's, ``dense_kernel_inputs(layout)[2]``, passed by callers that hold it),
    h = 0 and the layout's input bounds."""
    if g_template is None:
        g_template = dense_kernel_inputs(layout)[2]
    return qpsolvers.Problem(P, q, g_template.copy(), np.zeros(g_template.shape[0]), None, None,
                             layout.lb_u, layout.ub_u)


def _build_dense_numpy(dyn: DiscreteDynamics, x0: np.ndarray, x_ref: np.ndarray, w: np.ndarray,
                       r_diag: np.ndarray, u_nom: np.ndarray, layout: DecisionLayout, lb: np.ndarray,
                       ub: np.ndarray) -> qpsolvers.Problem:
    """The condensed QP for any (A, B, c), in numpy: S_u is a gather (fixed per layout) from the
    one product [A^0; ...; A^(N-1)] B: a single matrix product per MPC step instead of one per step
    of the horizon."""
    n = layout.horizon
    a = dyn.A
    gather, _, g_template = _dense_structure(layout)
    # Stacked powers [A^0; A^1; ...; A^(N-1)] (12 N, 12).
    powers = np.empty((n, 12, 12))
    powers[0] = _EYE12
    for m in range(1, n):
        np.matmul(a, powers[m - 1], out=powers[m])
    powers_b = np.empty(12 * n * 16 + 1)
    powers_b[-1] = 0.0
    np.matmul(powers.reshape(12 * n, 12), dyn.B, out=powers_b[:-1].reshape(12 * n, 16))
    s_u = powers_b[gather]
    # Free response x_{k+1} = A x_k + c from x0, each row written in place (same products and
    # sums as ``x = a @ x + c``, without two temporaries per horizon step).
    x_free = np.empty((n, 12))
    c = dyn.c
    x = x0
    for k in range(n):
        row = x_free[k]
        np.matmul(a, x, out=row)
        row += c
        x = row
    err = x_free.reshape(-1)
    err -= x_ref.reshape(-1)
    wsu = w[:, None] * s_u
    nu = layout.n_input_var
    # P = 0.5 (H + H^T) with H = 2 S_u^T W S_u + diag(2 r): the same operations in the same order,
    # in two preallocated buffers (basic-slice diagonal view instead of ``.flat``).
    h_mat = np.matmul(s_u.T, wsu)
    h_mat *= 2.0
    h_mat.reshape(-1)[::nu + 1] += 2.0 * r_diag
    P = np.add(h_mat, h_mat.T)
    P *= 0.5  # exact symmetry: the product above is symmetric only up to rounding
    q = wsu.T @ err
    q -= r_diag * u_nom
    q *= 2.0
    return qpsolvers.Problem(P, q, g_template.copy(), np.zeros(g_template.shape[0]), None, None, lb, ub)
