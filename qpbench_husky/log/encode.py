"""Encoding of ``qpsolvers.Problem`` instances into rows of :data:`~.format.INSTANCE_SCHEMA`.

Layer: log. Rows accumulate as numpy arrays in a :class:`RowBuffer`; a chunk becomes one Arrow table
in one go (list and binary columns from one concatenated buffer plus offsets, no Python loop over
elements). The layouts are described in ``problems/FORMAT.md``.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa
import qpsolvers
import scipy.sparse as spa

from ..controller.types import SolveOutcome, StepMeta
from ..vocabulary import block_size, is_formulation
from .format import INSTANCE_SCHEMA, LABEL_COLUMNS, LIST_DTYPES, MATRIX_NAMES, to_jsonable, triu_indices

__all__ = ["RowBuffer"]

#: A dense G or A with at most 1/PACK of its entries non-zero is stored "packed": its non-zero
#: values plus their row-major positions (the MPC's condensed G is ~97 % zeros; packing cut the
#: logging cost by a third). The reader rebuilds the same dense array.
_PACK_DENSITY_DIVISOR = 3


def _as_float64(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype != np.float64:
        if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
            raise TypeError(f"{name} has non-numeric dtype {arr.dtype}")
        arr = arr.astype(np.float64)  # exact for the ints and float32 a caller may pass
    return arr


class RowBuffer:
    """Rows of one chunk, column by column, until :meth:`to_table` builds the Arrow table.

    Values are copied on append (the controller may reuse its buffers for the next step).
    """

    def __init__(self) -> None:
        self._columns: dict[str, list[Any]] = {name: [] for name in INSTANCE_SCHEMA.names}
        self._settings_cache: tuple[dict[str, Any], str] | None = None

    def _settings_json(self, settings: dict[str, Any]) -> str:
        """JSON of the solver settings. A run uses the same settings every step, so the last
        encoding is reused while the settings compare equal (saves ~10 us per instance)."""
        if self._settings_cache is not None and self._settings_cache[0] == settings:
            return self._settings_cache[1]
        text = json.dumps(to_jsonable(settings), sort_keys=True)
        self._settings_cache = (copy.deepcopy(settings), text)
        return text

    def __len__(self) -> int:
        return len(self._columns["instance_id"])

    def clear(self) -> None:
        for values in self._columns.values():
            values.clear()

    def append(self, instance_id: str, problem: qpsolvers.Problem, outcome: SolveOutcome | None = None,
               meta: StepMeta | None = None, source_name: str | None = None,
               labels: Mapping[str, Any] | None = None) -> None:
        """Add one instance. ``labels`` overrides metadata columns by name (after ``meta``).
        Raises ``TypeError``/``ValueError`` for a problem or label it cannot store."""
        row: dict[str, Any] = dict.fromkeys(INSTANCE_SCHEMA.names)
        row["instance_id"] = instance_id
        row["source_name"] = source_name
        q = _as_float64("q", problem.q).ravel().copy()
        n = q.size
        row["q"] = q
        for name in ("h", "b", "lb", "ub"):
            value = getattr(problem, name)
            row[name] = None if value is None else _as_float64(name, value).ravel().copy()
        for name in MATRIX_NAMES:
            self._encode_matrix(row, name, getattr(problem, name))
        row["n_vars"] = n
        row["n_ineq"] = row["G_rows"] or 0
        row["n_eq"] = row["A_rows"] or 0
        if meta is not None:
            self._encode_meta(row, meta)
        if outcome is not None:
            self._encode_outcome(row, outcome)
        for name, value in (labels or {}).items():
            if name not in LABEL_COLUMNS:
                raise ValueError(f"{name!r} is not a metadata column that can be set directly")
            row[name] = value
        for name, values in self._columns.items():
            values.append(row[name])

    @staticmethod
    def _encode_matrix(row: dict[str, Any], name: str, matrix: Any) -> None:
        if matrix is None:
            return
        if spa.issparse(matrix):
            csc = matrix if matrix.format == "csc" else spa.csc_matrix(matrix)
            if csc.nnz >= 2**31:
                raise ValueError(f"{name} has {csc.nnz} non-zeros, more than int32 indices hold")
            row[f"{name}_layout"] = "csc"
            # astype copies: the controller may reuse its buffers for the next step.
            row[f"{name}_data"] = _as_float64(name, csc.data).astype("<f8")
            row[f"{name}_indices"] = csc.indices.astype("<i4")
            row[f"{name}_indptr"] = csc.indptr.astype("<i4")
            rows, cols = csc.shape
        else:
            dense = _as_float64(name, matrix)
            if dense.ndim == 1:  # qpsolvers accepts a single constraint row as a vector
                dense = dense.reshape(1, -1)
            if dense.ndim != 2:
                raise ValueError(f"{name} must be 2-D, got shape {dense.shape}")
            if name == "P" and dense.shape[0] == dense.shape[1] and _bitwise_symmetric(dense):
                # P is most of a chunk's bytes (84 % for the condensed MPC); when it is exactly
                # symmetric its upper triangle says everything, at half the copying and writing.
                row[f"{name}_layout"] = "dense_sym"
                row[f"{name}_data"] = dense[triu_indices(dense.shape[0])].astype("<f8", copy=False)
                row[f"{name}_rows"] = row[f"{name}_cols"] = int(dense.shape[0])
                return
            row[f"{name}_layout"] = "dense"
            flat = np.ascontiguousarray(dense).reshape(-1)
            # Bit pattern 0 is exactly +0.0 (-0.0 and NaNs have bits set), so dropping those
            # entries and restoring them as +0.0 is lossless.
            bits = flat.view(np.uint64)
            # P of the condensed MPC is full: do not spend a count on it.
            if (name != "P" and flat.size < 2**31
                    and np.count_nonzero(bits) <= flat.size // _PACK_DENSITY_DIVISOR):
                positions = np.flatnonzero(bits)
                row[f"{name}_data"] = flat[positions].astype("<f8", copy=False)  # fancy indexing copies
                row[f"{name}_indices"] = positions.astype("<i4")
            else:
                row[f"{name}_data"] = flat.astype("<f8", copy=True)
            rows, cols = dense.shape
        row[f"{name}_rows"] = int(rows)
        row[f"{name}_cols"] = int(cols)

    def _encode_meta(self, row: dict[str, Any], meta: StepMeta) -> None:
        schedule = np.asarray(meta.contact_schedule, dtype=bool)
        row.update(
            run_id=meta.run_id, scenario=meta.scenario, formulation=meta.formulation,
            horizon=int(meta.horizon),
            block_size=block_size(meta.formulation, meta.horizon) if is_formulation(meta.formulation) else None,
            dt_s=float(meta.dt_s), step_index=int(meta.step_index),
            t_s=float(meta.t_s), contact_schedule=schedule.ravel().copy(),
            contact_mask=schedule.reshape(-1, 4)[0].copy() if schedule.size else None,
            gait_phase=float(meta.gait_phase),
            x0=_as_float64("x0", meta.x0).ravel().copy(),
            x_ref=_as_float64("x_ref", meta.x_ref).ravel().copy(),
            first_input_index=np.asarray(meta.first_input_index).astype(np.int32).ravel(),
            solver=meta.solver,
            solver_settings_json=self._settings_json(meta.solver_settings))

    @staticmethod
    def _encode_outcome(row: dict[str, Any], outcome: SolveOutcome) -> None:
        row.update(status=outcome.status, solve_time_s=float(outcome.solve_time_s),
                   used_fallback=bool(outcome.used_fallback), error=outcome.error)
        solution = outcome.solution
        if solution is None:
            return
        row["sol_found"] = None if solution.found is None else bool(solution.found)
        row["sol_obj"] = None if solution.obj is None else float(solution.obj)
        for name in ("x", "y", "z", "z_box"):
            value = getattr(solution, name)
            # qpsolvers gives empty duals for absent constraints; keep them as they are.
            row[f"sol_{name}"] = None if value is None else _as_float64(name, value).ravel().copy()

    def to_table(self) -> pa.Table:
        """The buffered rows as a table of :data:`INSTANCE_SCHEMA`."""
        arrays = [_to_arrow(self._columns[f.name], f.type) for f in INSTANCE_SCHEMA]
        return pa.Table.from_arrays(arrays, schema=INSTANCE_SCHEMA)


def _null_bitmap(values: list[Any]) -> pa.Buffer | None:
    valid = np.fromiter((v is not None for v in values), dtype=bool, count=len(values))
    return None if valid.all() else pa.py_buffer(np.packbits(valid, bitorder="little"))


def _to_binary(values: list[np.ndarray | None]) -> pa.Array:
    """Binary column of the arrays' raw bytes: one concatenation, no per-row bytes objects."""
    raw = [v.reshape(-1).view(np.uint8) for v in values if v is not None]
    lengths = np.fromiter((0 if v is None else v.nbytes for v in values), dtype=np.int64, count=len(values))
    if lengths.sum() >= 2**31:
        raise ValueError("a chunk holds more than 2 GiB of one matrix; use a smaller chunk size")
    offsets = np.zeros(len(values) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    data = np.concatenate(raw) if raw else np.empty(0, dtype=np.uint8)
    return pa.BinaryArray.from_buffers(pa.binary(), len(values),
                                       [_null_bitmap(values), pa.py_buffer(offsets), pa.py_buffer(data)])


def _to_arrow(values: list[Any], typ: pa.DataType) -> pa.Array:
    """Build a column; list and binary columns from one concatenated buffer plus offsets (fast, no
    Python loop over elements)."""
    if typ == pa.binary():
        return _to_binary(values)
    if typ not in LIST_DTYPES:
        return pa.array(values, type=typ)  # scalars and strings
    dtype = LIST_DTYPES[typ]
    lengths = np.fromiter((0 if v is None else len(v) for v in values), dtype=np.int64, count=len(values))
    offsets = np.zeros(len(values) + 1, dtype=np.int32)
    if lengths.sum() >= 2**31:
        raise ValueError("a chunk holds more than 2**31 list elements; use a smaller chunk size")
    np.cumsum(lengths, out=offsets[1:])
    present = [np.asarray(v, dtype=dtype) for v in values if v is not None]
    flat = np.concatenate(present) if present else np.empty(0, dtype=dtype)
    null_mask = np.fromiter((v is None for v in values), dtype=bool, count=len(values))
    return pa.ListArray.from_arrays(pa.array(offsets, type=pa.int32()), pa.array(flat),
                                    type=typ, mask=pa.array(null_mask) if null_mask.any() else None)


def _bitwise_symmetric(m: np.ndarray) -> bool:
    """True if m equals its transpose bit for bit (so -0.0 vs +0.0 or NaN payloads count)."""
    bits = np.ascontiguousarray(m).view(np.uint64)
    return bool(np.array_equal(bits, bits.T))
