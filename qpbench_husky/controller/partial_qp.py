"""Partial condensing of the MPC's QP: the horizon in blocks of B steps (formulation ``partial:B``).

The horizon's N steps are cut into blocks j = 0..nb-1 of B steps (the last one shorter when B does
not divide N). Block j covers the inputs u_s..u_{e-1} and the states x_{s+1}..x_e, s = jB,
e = min(s + B, N). The states inside a block are eliminated, as in the dense formulation; the state
that ends each block is kept as a variable and tied to the previous block's by one equality block,

    x_e - A^L x_s - sum_{i=s}^{e-1} A^(e-1-i) B u_i = sum_{m<L} A^m c      (L = e - s),

where x_s is the previous block's end state, or the measured x_0 (moved to the right-hand side) for
block 0. A horizon of one block keeps no state: that is the dense QP (nothing follows the block, so
its end state is condensed too). Blocks of one step eliminate nothing: that is the sparse QP. The
decision vector is [x_e0, ..., x_e(nb-1), u_0, ..., u_{N-1}], states first as in ``sparse``, with the
inputs the layout keeps (:class:`~qpbench_husky.controller.mpc_qp.DecisionLayout`).

Cost. An eliminated state of block j at local step m is x = Phi_m x_s + Gamma_m U_j + d_m (Phi_m =
A^m; Gamma_m's column block i is A^(m-1-i) B for i < m; d_m = sum_{t<m} A^t c), so its tracking term
is a quadratic in the block's variables [x_s, U_j]. A and B are the same at every step of the horizon
and so is Q, so that quadratic's Hessian is the same for every block of one length: it is computed
once per MPC step and length, over all 16 inputs per step, and each block takes the entries of its
kept inputs. The kept end states carry their own Q; the inputs their R.

Every matrix is CSC with a sparsity pattern fixed per decision layout (so per contact schedule,
explicit zeros kept), as in the sparse formulation: native solvers update values in place. The
pattern relies on the centroidal model's structure (A = I + N with N^2 = 0, so A^m has A's pattern;
B zero in the attitude and position rows); dynamics without it are refused, not silently truncated.

Layer: controller.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..vocabulary import PARTIAL_PREFIX, block_size
from .centroidal import A_PATTERN, DiscreteDynamics

__all__ = ["kept_state_steps", "horizon_blocks", "build_partial", "shift_states"]

_NX, _NU = 12, 16


def horizon_blocks(horizon: int, block: int) -> tuple[tuple[int, int], ...]:
    """(start, end) steps of each block: inputs u_start..u_{end-1}, states x_{start+1}..x_end."""
    return tuple((s, min(s + block, horizon)) for s in range(0, horizon, block))


def kept_state_steps(formulation: str, horizon: int) -> tuple[int, ...]:
    """Steps k (1..N) whose state x_k is a decision variable, in decision-vector order: none for
    ``dense``, every step for ``sparse``, the block ends for ``partial:B`` (none for one block)."""
    if formulation == "dense":
        return ()
    if formulation == "sparse":
        return tuple(range(1, horizon + 1))
    blocks = horizon_blocks(horizon, block_size(formulation, horizon))
    return tuple(e for _, e in blocks) if len(blocks) > 1 else ()


def shift_states(states: np.ndarray, steps: tuple[int, ...]) -> np.ndarray:
    """Warm start of the state variables, (len(steps), 12), from the previous plan's (same shape,
    at the same ``steps``): each kept x_k takes the previous plan's prediction of x_{k+1}, read
    between the neighbouring kept steps by linear interpolation (beyond the last: the last). With
    every step kept (sparse) that is the previous states moved one step, the last repeated."""
    states = np.asarray(states, dtype=float)
    if steps == tuple(range(1, len(steps) + 1)):
        return np.concatenate([states[1:], states[-1:]])
    where = np.asarray(steps, dtype=float)
    return np.stack([np.interp(where + 1.0, where, states[:, i]) for i in range(states.shape[1])], axis=1)


@dataclass(frozen=True)
class _Kind:
    """Blocks of one length whose eliminated states sit at the same local steps (all but the last
    of a block that keeps its end; all of a lone block): they share one Hessian per MPC step."""

    length: int
    steps: np.ndarray      # (K,) local steps m of the eliminated states
    gather: np.ndarray     # (12 K, 12 + 16 L) indices into the source stack [Phi_0..; AB_0..; 0]
    blocks: np.ndarray     # (n,) block numbers
    xr_rows: np.ndarray    # (n, K) rows of x_ref (x_k is row k - 1)
    first: int             # position of block 0 among ``blocks``, -1 if absent

    @property
    def width(self) -> int:
        """Local variables of a block: x_s and all 16 inputs of each of its steps."""
        return _NX + _NU * self.length


@dataclass(frozen=True)
class _Structure:
    """Everything fixed per decision layout: index arrays that turn one step's numbers into the
    CSC arrays of P and A and the vector q, and the constant G, h and bounds."""

    lmax: int
    kinds: tuple[_Kind, ...]
    lengths: np.ndarray                    # (nb,) block lengths
    n_var: int
    p_sel: np.ndarray
    p_pos: np.ndarray
    p_indices: np.ndarray
    p_indptr: np.ndarray
    p_const: np.ndarray                    # Q of the kept states, then R (the constant P entries / 2)
    q_sel: np.ndarray
    q_pos: np.ndarray
    kept_xr_rows: np.ndarray               # rows of x_ref of the kept states
    a_sel: np.ndarray | None
    a_indices: np.ndarray | None
    a_indptr: np.ndarray | None
    g: sp.csc_matrix
    lb: np.ndarray
    ub: np.ndarray


def _source_offsets(lmax: int) -> tuple[int, int]:
    """Where A^m B and the trailing zero start in the stack [A^0..A^lmax; A^0 B..A^(lmax-1) B; 0]."""
    ab = (lmax + 1) * _NX * _NX
    return ab, ab + lmax * _NX * _NU


def _kind_gather(length: int, steps: np.ndarray, lmax: int) -> np.ndarray:
    ab, zero = _source_offsets(lmax)
    gather = np.full((_NX * steps.size, _NX + _NU * length), zero, dtype=np.intp)
    rows, cols = np.arange(_NX)[:, None], np.arange(_NU)[None, :]
    for r, m in enumerate(steps):
        block = gather[_NX * r:_NX * (r + 1)]
        block[:, :_NX] = m * _NX * _NX + rows * _NX + np.arange(_NX)[None, :]
        for i in range(m):  # input of local step i enters through A^(m-1-i) B
            block[:, _NX + _NU * i:_NX + _NU * (i + 1)] = ab + (m - 1 - i) * _NX * _NU + rows * _NU + cols
    return gather


def _csc_pattern(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """(position of each entry in CSC order, indices, indptr) of the entries (rows, cols); entries at
    one position share it (their values add up)."""
    keys = cols.astype(np.int64) * shape[0] + rows
    unique, position = np.unique(keys, return_inverse=True)
    indices = (unique % shape[0]).astype(np.int32)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(unique // shape[0], minlength=shape[1]))]).astype(np.int32)
    return position, indices, indptr


@functools.lru_cache(maxsize=256)
def _structure(layout: Any) -> _Structure:
    n = layout.horizon
    blocks = horizon_blocks(n, block_size(layout.formulation, n))
    nb, keep = len(blocks), len(blocks) > 1
    lengths = np.array([e - s for s, e in blocks])
    lmax = int(lengths.max())
    n_kept = nb if keep else 0  # kept states (12 variables each)
    n_var = layout.n_var
    # Blocks by kind (length, and whether the end state is eliminated too).
    by_kind: dict[int, list[int]] = {}
    for j, length in enumerate(lengths):
        by_kind.setdefault(int(length), []).append(j)
    kinds = []
    for length, members in sorted(by_kind.items()):
        steps = np.arange(1, length if keep else length + 1)
        if steps.size == 0:
            continue  # one-step blocks that keep their end: nothing eliminated
        js = np.array(members)
        kinds.append(_Kind(length, steps, _kind_gather(length, steps, lmax), js,
                           (np.array([blocks[j][0] for j in js])[:, None] + steps[None, :] - 1),
                           int(np.flatnonzero(js == 0)[0]) if 0 in members else -1))

    def local(j: int, s: int, e: int) -> tuple[np.ndarray, np.ndarray]:
        """(local index into [x_s, 16 inputs per step], decision index) of block j's variables."""
        loc = [np.arange(_NX)] if j > 0 else []
        glob = [_NX * (j - 1) + np.arange(_NX)] if j > 0 else []
        for i in range(s, e):
            cols = layout.active_cols[i]
            loc.append(_NX + _NU * (i - s) + cols)
            glob.append(layout.input_index[i, cols])
        return np.concatenate(loc).astype(np.int64), np.concatenate(glob).astype(np.int64)

    # P and q: sources [H of each kind, flattened] + [Q of kept states, R]; g of each kind, block-major.
    p_sel, p_rows, p_cols, q_sel, q_pos = [], [], [], [], []
    h_offset = g_offset = 0
    for kind in kinds:
        w = kind.width
        for b, j in enumerate(kind.blocks):
            loc, glob = local(int(j), *blocks[j])
            p_sel.append((h_offset + loc[:, None] * w + loc[None, :]).ravel())
            p_rows.append(np.repeat(glob, glob.size))
            p_cols.append(np.tile(glob, glob.size))
            q_sel.append(g_offset + b * w + loc)
            q_pos.append(glob)
        h_offset += w * w
        g_offset += w * kind.blocks.size
    diag = np.arange(n_var)  # Q on the kept states, R on the inputs
    p_sel.append(h_offset + np.arange(diag.size))
    p_rows.append(diag)
    p_cols.append(diag)
    q_sel.append(g_offset + np.arange(diag.size))
    q_pos.append(diag)
    kept_steps = [e for _, e in blocks] if keep else []
    kept_w = [layout.state_w[_NX * (e - 1):_NX * e] for e in kept_steps]
    p_const = np.concatenate([*kept_w, layout.r_diag]) if kept_w else layout.r_diag.copy()
    position, p_indices, p_indptr = _csc_pattern(np.concatenate(p_rows), np.concatenate(p_cols), (n_var, n_var))

    a_sel = a_indices = a_indptr = None
    if keep:  # equality rows: +I on x_e, -A^L on x_s, -A^(L-1-i) B on the inputs
        phi0 = 1
        ab = 1 + (lmax + 1) * _NX * _NX
        pattern_r, pattern_c = np.nonzero(A_PATTERN)
        rows, cols, sel = [], [], []
        for j, (s, e) in enumerate(blocks):
            length = e - s
            rows.append(_NX * j + np.arange(_NX))
            cols.append(_NX * j + np.arange(_NX))
            sel.append(np.zeros(_NX, dtype=np.int64))
            if j > 0:
                rows.append(_NX * j + pattern_r)
                cols.append(_NX * (j - 1) + pattern_c)
                sel.append(phi0 + length * _NX * _NX + pattern_r * _NX + pattern_c)
            for i in range(s, e):
                m = e - 1 - i
                active = layout.active_cols[i]
                r = np.arange(6, _NX) if m == 0 else np.arange(_NX)  # B is zero in rows 0..5
                rr, cc = np.meshgrid(r, active, indexing="ij")
                rows.append(_NX * j + rr.ravel())
                cols.append(layout.input_index[i, cc.ravel()])
                sel.append(ab + m * _NX * _NU + rr.ravel() * _NU + cc.ravel())
        a_pos, a_indices, a_indptr = _csc_pattern(np.concatenate(rows), np.concatenate(cols), (n_kept * _NX, n_var))
        order = np.empty_like(a_pos)
        order[a_pos] = np.arange(a_pos.size)  # each position holds one entry
        a_sel = np.concatenate(sel)[order]
    fr, fc, fv, n_fric = layout.friction_coo
    g = sp.csc_matrix((fv, (fr, fc)), shape=(n_fric, n_var))
    out = _Structure(
        lmax=lmax, kinds=tuple(kinds), lengths=lengths, n_var=n_var, p_sel=np.concatenate(p_sel), p_pos=position,
        p_indices=p_indices, p_indptr=p_indptr, p_const=p_const, q_sel=np.concatenate(q_sel),
        q_pos=np.concatenate(q_pos), kept_xr_rows=np.array(kept_steps, dtype=np.int64) - 1, a_sel=a_sel,
        a_indices=a_indices, a_indptr=a_indptr, g=g,
        lb=np.concatenate([np.full(n_kept * _NX, -np.inf), layout.lb_u]),
        ub=np.concatenate([np.full(n_kept * _NX, np.inf), layout.ub_u]))
    for arr in (out.p_sel, out.p_pos, out.p_indices, out.p_indptr, out.p_const, out.q_sel, out.q_pos, out.lb, out.ub):
        arr.setflags(write=False)
    return out


def _check_structure(dyn: DiscreteDynamics) -> None:
    """The pattern of the equality rows assumes A = I + N (A_PATTERN) and B zero in rows 0..5."""
    if np.any(dyn.A[~A_PATTERN]) or np.any(dyn.B[:6]):
        raise ValueError("partial condensing needs the centroidal model's structure: A nonzero only on "
                         "centroidal.A_PATTERN, B zero in the attitude and position rows")


def build_partial(dyn: DiscreteDynamics, x0: np.ndarray, x_ref: np.ndarray, u_nom: np.ndarray,
                  layout: Any) -> qpsolvers.Problem:
    """The partially condensed QP of one MPC step (module docstring) on ``layout`` (a
    :class:`~qpbench_husky.controller.mpc_qp.DecisionLayout` of formulation ``partial:B``, whose Q
    (``state_w``, the same at every step) and R (``r_diag``) it uses): ``x0`` (12,), ``x_ref`` (N, 12),
    ``u_nom`` (nu,) in N. Every array of the Problem is its own; P, A and G are CSC with a pattern
    fixed per layout."""
    if not layout.formulation.startswith(PARTIAL_PREFIX):
        raise ValueError(f"not a partial-condensing layout: {layout.formulation!r}")
    _check_structure(dyn)
    st = _structure(layout)
    a, lmax = dyn.A, st.lmax
    phi = np.empty((lmax + 1, _NX, _NX))
    phi[0] = np.eye(_NX)
    d = np.empty((lmax + 1, _NX))  # d_m = sum_{t<m} A^t c
    d[0] = 0.0
    for m in range(1, lmax + 1):
        np.matmul(a, phi[m - 1], out=phi[m])
        d[m] = a @ d[m - 1] + dyn.c
    ab = phi[:lmax].reshape(-1, _NX) @ dyn.B
    source = np.concatenate([phi.ravel(), ab.ravel(), [0.0]])
    w_step = layout.state_w[:_NX]
    hessians, gradients = [], []
    for kind in st.kinds:
        t = source[kind.gather]                                   # (12 K, width)
        wt = np.tile(w_step, kind.steps.size)[:, None] * t
        h = t.T @ wt
        hessians.append((0.5 * (h + h.T)).ravel())                # exactly symmetric
        err = d[kind.steps][None, :, :] - x_ref[kind.xr_rows]     # (n, K, 12)
        if kind.first >= 0:                                       # block 0 starts from the measured x0
            err[kind.first] += phi[kind.steps] @ x0
        gradients.append((wt.T @ err.reshape(err.shape[0], -1).T).T.ravel())
    p_source = np.concatenate([*hessians, st.p_const])
    p_data = 2.0 * np.bincount(st.p_pos, weights=p_source[st.p_sel], minlength=st.p_indices.size)
    P = sp.csc_matrix((p_data, st.p_indices.copy(), st.p_indptr.copy()), shape=(st.n_var, st.n_var))
    n_rows = _NX * st.kept_xr_rows.size  # 12 per kept state: its variables, and its equality rows
    kept_w = st.p_const[:n_rows]
    q_source = np.concatenate([*gradients, -kept_w * x_ref[st.kept_xr_rows].reshape(-1), -layout.r_diag * u_nom])
    q = 2.0 * np.bincount(st.q_pos, weights=q_source[st.q_sel], minlength=st.n_var)
    A_eq = b_eq = None
    if st.a_sel is not None and st.a_indices is not None and st.a_indptr is not None:
        eq_source = np.concatenate([[1.0], -phi.ravel(), -ab.ravel()])
        A_eq = sp.csc_matrix((eq_source[st.a_sel], st.a_indices.copy(), st.a_indptr.copy()),
                             shape=(n_rows, st.n_var))
        b_eq = d[st.lengths].reshape(-1)
        b_eq[:_NX] += phi[st.lengths[0]] @ x0
    return qpsolvers.Problem(P, q, st.g.copy(), np.zeros(st.g.shape[0]), A_eq, b_eq, st.lb.copy(), st.ub.copy())
