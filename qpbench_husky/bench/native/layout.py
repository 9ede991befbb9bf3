"""Sparse matrices in a solver's layout, built once and refreshed per instance by a single gather.

An embedded deployment writes new matrix values straight into the solver's arrays; rebuilding scipy
matrices (vstack, triu, tocsc) per instance would cost more than some of the solves we time. A
:class:`StackedCSC` fixes the sparsity pattern at construction and afterwards turns the blocks of a new
instance into the solver's CSC ``data`` vector with one ``np.bincount``, or says the pattern changed
(then the caller re-runs the solver's setup).

Layer: bench.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
import scipy.sparse as spa

from .base import QPData

__all__ = ["BlockPattern", "StackedCSC", "Matrix", "two_sided_blocks", "two_sided_bounds", "two_sided_dual_guess",
           "split_two_sided_duals"]

#: A dense ``np.ndarray`` or a scipy sparse matrix (scipy has no type stubs, and a union with
#: ndarray could not be narrowed by ``spa.issparse``).
Matrix: TypeAlias = Any


class BlockPattern:
    """Fixed nonzero pattern of one source matrix (dense or sparse), with its entries' coordinates.

    For a dense source the pattern is its nonzero positions at construction; a later matrix fits if it
    has no nonzero outside them. For a sparse source it is the CSC structure (indptr, indices).
    """

    def __init__(self, matrix: Matrix) -> None:
        self.shape: tuple[int, int] = (int(matrix.shape[0]), int(matrix.shape[1]))
        self.sparse = spa.issparse(matrix)
        if self.sparse:
            csc = spa.csc_matrix(matrix)
            csc.sum_duplicates()
            self._indptr = csc.indptr.copy()
            self._indices = csc.indices.copy()
            self.rows = csc.indices.astype(np.int64)
            self.cols = np.repeat(np.arange(self.shape[1]), np.diff(csc.indptr)).astype(np.int64)
        else:
            self.rows, self.cols = np.nonzero(np.asarray(matrix))

    @property
    def nnz(self) -> int:
        """Number of stored entries."""
        return int(self.rows.shape[0])

    def values(self, matrix: Matrix) -> np.ndarray | None:
        """Entries of ``matrix`` in pattern order, or None if it does not fit the pattern."""
        if (int(matrix.shape[0]), int(matrix.shape[1])) != self.shape or spa.issparse(matrix) != self.sparse:
            return None
        if self.sparse:
            csc = matrix if matrix.format == "csc" else spa.csc_matrix(matrix)
            if not csc.has_canonical_format:
                csc = csc.copy()
                csc.sum_duplicates()
            if not (np.array_equal(csc.indptr, self._indptr) and np.array_equal(csc.indices, self._indices)):
                return None
            return np.asarray(csc.data, dtype=float)
        dense = np.asarray(matrix, dtype=float)
        vals = dense[self.rows, self.cols]
        # Same count of nonzeros inside the pattern as in the whole matrix: nothing outside it.
        if np.count_nonzero(dense) != np.count_nonzero(vals):
            return None
        return vals


@dataclass(frozen=True)
class _Block:
    pattern: BlockPattern | None  # None: a constant block (identity rows for bounds)
    rows: np.ndarray
    cols: np.ndarray
    const_values: np.ndarray | None


class StackedCSC:
    """A CSC matrix made of vertically stacked blocks. With ``symmetric="upper"`` (one square block)
    it is the upper triangle of ``(M + M')/2`` (the form OSQP and Clarabel take); with
    ``symmetric="full"`` the whole of ``(M + M')/2`` (ProxQP, PIQP read both triangles).

    ``blocks`` are source matrices (dense or sparse) or ``("select", columns[, value])`` tuples meaning rows
    of a scaled identity (row ``k`` has ``value``, default 1, in column ``columns[k]``), used for bounds.
    """

    def __init__(self, blocks: Sequence[Any], n_cols: int,
                 symmetric: str | None = None) -> None:
        if symmetric not in (None, "upper", "full"):
            raise ValueError(f"symmetric must be None, 'upper' or 'full', not {symmetric!r}")
        self.n_cols = n_cols
        self._template: spa.csc_matrix | None = None
        self._blocks: list[_Block] = []
        rows_all, cols_all = [], []
        row_offset = 0
        for block in blocks:
            if isinstance(block, tuple):
                columns = np.asarray(block[1], dtype=np.int64)
                rows = np.arange(columns.shape[0], dtype=np.int64)
                value = float(block[2]) if len(block) > 2 else 1.0
                self._blocks.append(_Block(None, rows, columns, np.full(columns.shape[0], value)))
                n_rows = columns.shape[0]
            else:
                pattern = BlockPattern(block)
                self._blocks.append(_Block(pattern, pattern.rows, pattern.cols, None))
                rows, columns = pattern.rows, pattern.cols
                n_rows = pattern.shape[0]
            rows_all.append(rows + row_offset)
            cols_all.append(columns)
            row_offset += n_rows
        self.n_rows = row_offset
        rows = np.concatenate(rows_all).astype(np.int64) if rows_all else np.zeros(0, np.int64)
        cols = np.concatenate(cols_all).astype(np.int64) if cols_all else np.zeros(0, np.int64)
        source = np.arange(rows.shape[0])
        coef = np.ones(rows.shape[0])
        if symmetric == "upper":
            # Entry (r, c) gives half its value to (min, max); a diagonal entry gives all of it.
            coef = np.where(rows == cols, 1.0, 0.5)
            rows, cols = np.minimum(rows, cols), np.maximum(rows, cols)
        elif symmetric == "full":
            # Entry (r, c) gives half its value to (r, c) and half to (c, r).
            rows, cols = np.concatenate([rows, cols]), np.concatenate([cols, rows])
            source = np.concatenate([source, source])
            coef = np.full(rows.shape[0], 0.5)
        height = max(self.n_rows, 1)
        # Unique target positions in CSC order (column-major, rows ascending).
        unique_keys, self._target = np.unique(cols * height + rows, return_inverse=True)
        self._source = source
        self._coef = coef
        self._n_targets = unique_keys.shape[0]
        self.indices = (unique_keys % height).astype(np.int32)
        target_cols = unique_keys // height
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(target_cols, minlength=n_cols))]).astype(np.int32)

    def data(self, sources: Sequence[Matrix | None]) -> np.ndarray | None:
        """CSC data vector for new source matrices (one per non-constant block, in order; entries for
        constant blocks are ignored and may be None), or None if one does not fit its pattern."""
        parts: list[Any] = []
        for block, source in zip(self._blocks, sources, strict=True):
            if block.pattern is None:
                parts.append(block.const_values)
                continue
            values = block.pattern.values(source)
            if values is None:
                return None
            parts.append(values)
        values = np.concatenate(parts) if parts else np.zeros(0)
        return np.bincount(self._target, weights=self._coef * values[self._source], minlength=self._n_targets)

    def matrix(self, data: np.ndarray) -> spa.csc_matrix:
        """A new scipy CSC matrix with this pattern and ``data``."""
        return spa.csc_matrix((data, self.indices, self.indptr), shape=(self.n_rows, self.n_cols))

    def fill(self, data: np.ndarray) -> spa.csc_matrix:
        """One CSC matrix object kept by this layout, its values overwritten with ``data``: no scipy
        constructor per instance. Solvers copy what they are given, so reuse is safe for them."""
        if self._template is None:
            self._template = self.matrix(np.array(data, dtype=float))
        else:
            self._template.data[:] = data
        return self._template


# -- Two-sided constraint rows l <= [G; A; I] x <= u (OSQP, QPALM; ProxQP without A) -------------
def two_sided_blocks(data: QPData, equalities: bool = True) -> list[Any]:
    """The blocks of the stacked constraint matrix ``[G; A; I]`` (only those the problem has), in the
    form :class:`StackedCSC` takes; ``equalities=False`` leaves A out (solvers that take Ax = b apart)."""
    blocks: list[Any] = []
    if data.m_in:
        blocks.append(data.G)
    if data.m_eq and equalities:
        blocks.append(data.A)
    if data.has_box:
        blocks.append(("select", np.arange(data.n)))
    return blocks


def two_sided_bounds(data: QPData, equalities: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(l, u)`` of the rows ``[G; A; I]``: ``l = [-inf; b; lb]``, ``u = [h; b; ub]``, each (m,);
    ``equalities=False`` leaves the A rows out, as :func:`two_sided_blocks` does."""
    lower: list[np.ndarray] = []
    upper: list[np.ndarray] = []
    if data.m_in:
        assert data.h is not None
        lower.append(np.full(data.m_in, -np.inf))
        upper.append(data.h)
    if data.m_eq and equalities:
        assert data.b is not None
        lower.append(data.b)
        upper.append(data.b)
    if data.has_box:
        lower.append(data.lb_or_inf())
        upper.append(data.ub_or_inf())
    if not lower:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(lower), np.concatenate(upper)


def two_sided_dual_guess(data: QPData, y: np.ndarray | None, z: np.ndarray | None,
                         z_box: np.ndarray | None) -> np.ndarray:
    """One multiplier vector (m,) for the rows ``[G; A; I]`` from qpsolvers-convention guesses (zeros
    where a guess is absent)."""
    out = np.zeros(data.m_in + data.m_eq + (data.n if data.has_box else 0))
    offset = 0
    for guess, size in ((z, data.m_in), (y, data.m_eq), (z_box, data.n if data.has_box else 0)):
        if guess is not None and size:
            out[offset:offset + size] = guess
        offset += size
    return out


def split_two_sided_duals(data: QPData, y_all: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(y, z, z_box)`` (copies) of the multiplier vector of the rows ``[G; A; I]``; the solvers using
    this layout share qpsolvers' sign convention (positive on an active upper side)."""
    z = y_all[:data.m_in].copy()
    y = y_all[data.m_in:data.m_in + data.m_eq].copy()
    z_box = y_all[data.m_in + data.m_eq:].copy() if data.has_box else None
    return y, z, z_box
