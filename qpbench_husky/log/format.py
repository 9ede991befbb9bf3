"""On-disk schema of a QP-instance dataset and the (de)serialisation of ``qpsolvers.Problem``.

One row per QP instance, one Parquet file per chunk of rows. Matrices keep their layout: a dense
matrix is stored row-major as ``<M>_data`` with its shape; a ``scipy.sparse.csc_matrix`` as its
``data``/``indices``/``indptr`` arrays unchanged, so a round trip is bit-exact in values *and*
structure. Vectors are ``list<float64>``; an absent matrix or vector is null. The human-readable
description of every column is ``problems/FORMAT.md``; this module is its executable form.

Layer: log.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any

import numpy as np
import pyarrow as pa
import qpsolvers
import scipy.sparse as spa

from ..controller.types import SolveOutcome, StepMeta
from ..errors import DatasetError

__all__ = [
    "FORMAT_NAME", "SCHEMA_VERSION", "PARQUET_METADATA_KEY", "DATASET_META_FILE", "MANIFEST_FILE",
    "CHUNK_PREFIX", "MATRIX_NAMES", "VECTOR_NAMES", "INSTANCE_SCHEMA", "FILTER_COLUMNS",
    "BINARY_DTYPES", "RowBuffer", "ListColumn", "BinaryColumn", "batch_columns", "decode_problem", "decode_meta", "to_jsonable",
    "chunk_file_name", "read_json_file",
]

#: Value of the ``format`` key that marks a file as ours.
FORMAT_NAME = "qpbench-husky/qp-instances"
#: Bumped on any change a version-1 reader could misread; readers refuse newer versions.
SCHEMA_VERSION = 1
#: Key of the Parquet key-value metadata entry holding ``{"format", "schema_version", "dataset"}``.
PARQUET_METADATA_KEY = b"qpbench_husky"
#: Dataset-level metadata (JSON), written at open. The leading underscore makes pyarrow's and
#: pandas' directory readers skip it, so ``pandas.read_parquet(dataset_dir)`` works.
DATASET_META_FILE = "_dataset.json"
#: Written by a clean ``close()`` only: its absence means the writer was killed or crashed.
MANIFEST_FILE = "_manifest.json"
CHUNK_PREFIX = "chunk-"

MATRIX_NAMES: tuple[str, ...] = ("P", "G", "A")
VECTOR_NAMES: tuple[str, ...] = ("q", "h", "b", "lb", "ub")

_F64_LIST = pa.list_(pa.float64())
_I32_LIST = pa.list_(pa.int32())
_BOOL_LIST = pa.list_(pa.bool_())

#: Column name -> Arrow type. Everything but ``instance_id`` is nullable: imported foreign problems
#: have no run metadata, and failed solves no solution.
_META_FIELDS: list[tuple[str, pa.DataType]] = [
    ("instance_id", pa.string()),
    ("source_name", pa.string()),
    ("run_id", pa.string()),
    ("scenario", pa.string()),
    ("formulation", pa.string()),
    ("horizon", pa.int32()),
    ("dt_s", pa.float64()),
    ("step_index", pa.int64()),
    ("t_s", pa.float64()),
    ("contact_mask", _BOOL_LIST),
    ("contact_schedule", _BOOL_LIST),
    ("gait_phase", pa.float64()),
    ("x0", _F64_LIST),
    ("x_ref", _F64_LIST),
    ("first_input_index", _I32_LIST),
    ("solver", pa.string()),
    ("solver_settings_json", pa.string()),
    ("status", pa.string()),
    ("solve_time_s", pa.float64()),
    ("used_fallback", pa.bool_()),
    ("error", pa.string()),
    ("sol_found", pa.bool_()),
    ("sol_obj", pa.float64()),
    ("sol_x", _F64_LIST),
    ("sol_y", _F64_LIST),
    ("sol_z", _F64_LIST),
    ("sol_z_box", _F64_LIST),
    ("n_vars", pa.int32()),
    ("n_ineq", pa.int32()),
    ("n_eq", pa.int32()),
]
# Matrix arrays are raw little-endian bytes (float64 data, int32 indices): Parquet writes a binary
# value with one memcpy, but a list<double> with repetition/definition levels per element, which
# made logging 2x slower (scripts/bench_logging.py). ``np.frombuffer(v, "<f8")`` reads them anywhere.
_MATRIX_FIELDS: list[tuple[str, pa.DataType]] = [
    field for m in MATRIX_NAMES for field in (
        (f"{m}_layout", pa.string()), (f"{m}_rows", pa.int32()), (f"{m}_cols", pa.int32()),
        (f"{m}_data", pa.binary()), (f"{m}_indices", pa.binary()), (f"{m}_indptr", pa.binary()))]
#: A dense G or A with at most 1/PACK of its entries non-zero is stored "packed": its non-zero
#: values plus their row-major positions (the MPC's condensed G is ~97 % zeros; packing cut the
#: logging cost by a third). The reader rebuilds the same dense array.
_PACK_DENSITY_DIVISOR = 3
#: dtype of each binary column's bytes.
BINARY_DTYPES: dict[str, np.dtype] = {
    f"{m}_{part}": np.dtype("<f8") if part == "data" else np.dtype("<i4")
    for m in MATRIX_NAMES for part in ("data", "indices", "indptr")}
_VECTOR_FIELDS: list[tuple[str, pa.DataType]] = [(v, _F64_LIST) for v in VECTOR_NAMES]

INSTANCE_SCHEMA: pa.Schema = pa.schema(
    [pa.field(name, typ, nullable=(name != "instance_id"))
     for name, typ in _META_FIELDS + _MATRIX_FIELDS + _VECTOR_FIELDS])

#: Scalar metadata columns a caller may set directly (``RowBuffer.append(labels=...)``).
_LABEL_COLUMNS = frozenset({"run_id", "scenario", "formulation", "solver"})

#: Columns the reader loads first to decide which rows of a row group it needs at all.
FILTER_COLUMNS: tuple[str, ...] = ("scenario", "step_index", "contact_mask")

_LIST_DTYPES: dict[pa.DataType, np.dtype] = {
    _F64_LIST: np.dtype(np.float64), _I32_LIST: np.dtype(np.int32), _BOOL_LIST: np.dtype(np.bool_)}


def chunk_file_name(chunk_index: int) -> str:
    """``chunk-000042.parquet``: zero-padded so lexical order is write order."""
    return f"{CHUNK_PREFIX}{chunk_index:06d}.parquet"


def to_jsonable(obj: Any) -> Any:
    """Turn dataclasses, numpy scalars/arrays, tuples and paths into plain JSON types.

    Non-finite floats become the strings ``"inf"``, ``"-inf"``, ``"nan"`` (JSON has no such
    numbers). Anything else that ``json`` cannot encode raises ``TypeError`` naming its type.
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else str(obj)
    if isinstance(obj, PurePath):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    raise TypeError(f"cannot store a {type(obj).__name__} in dataset metadata")


# --------------------------------------------------------------------------------------------
# Encoding: rows accumulate as numpy arrays; a chunk becomes one Arrow table in one go.
# --------------------------------------------------------------------------------------------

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
            if name not in _LABEL_COLUMNS:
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
                row[f"{name}_data"] = dense[_triu_indices(dense.shape[0])].astype("<f8", copy=False)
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
            horizon=int(meta.horizon), dt_s=float(meta.dt_s), step_index=int(meta.step_index),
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
    if typ not in _LIST_DTYPES:
        return pa.array(values, type=typ)  # scalars and strings
    dtype = _LIST_DTYPES[typ]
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


# --------------------------------------------------------------------------------------------
# Decoding: one record batch at a time, every array a fresh writable copy (DAQP and others
# refuse read-only buffers).
# --------------------------------------------------------------------------------------------

class ListColumn:
    """Zero-copy view of a list column of one batch; ``row(i)`` copies one row out."""

    def __init__(self, column: pa.Array) -> None:
        self._valid = ~np.asarray(column.is_null().to_numpy(zero_copy_only=False), dtype=bool)
        self._offsets = column.offsets.to_numpy()
        self._values = column.values.to_numpy(zero_copy_only=False)

    def row(self, i: int) -> np.ndarray | None:
        if not self._valid[i]:
            return None
        return np.array(self._values[self._offsets[i]:self._offsets[i + 1]], copy=True)


class BinaryColumn:
    """Zero-copy view of a binary column holding arrays of ``dtype``; ``row(i)`` copies one out."""

    def __init__(self, column: pa.Array, dtype: np.dtype) -> None:
        self._dtype = dtype
        self._valid = ~np.asarray(column.is_null().to_numpy(zero_copy_only=False), dtype=bool)
        _, offsets, data = column.buffers()
        self._offsets = np.frombuffer(offsets, dtype=np.int32)[column.offset:column.offset + len(column) + 1]
        self._data = np.frombuffer(data, dtype=np.uint8) if data is not None else np.empty(0, np.uint8)

    def row(self, i: int) -> np.ndarray | None:
        if not self._valid[i]:
            return None
        raw = self._data[self._offsets[i]:self._offsets[i + 1]]
        if raw.size % self._dtype.itemsize:
            raise ValueError(f"binary value of {raw.size} bytes is not a whole number of {self._dtype} items")
        # astype to native order makes the writable copy (and byte-swaps on big-endian hosts).
        return raw.view(self._dtype).astype(self._dtype.newbyteorder("="), copy=True)


def batch_columns(batch: pa.RecordBatch) -> dict[str, Any]:
    """Column name -> ``ListColumn`` / ``BinaryColumn`` for array columns, a Python list for
    scalar columns."""
    out: dict[str, Any] = {}
    for name in batch.schema.names:
        column = batch.column(name)
        if pa.types.is_list(column.type):
            out[name] = ListColumn(column)
        elif name in BINARY_DTYPES:
            out[name] = BinaryColumn(column, BINARY_DTYPES[name])
        else:
            out[name] = column.to_pylist()
    return out


@functools.lru_cache(maxsize=16)
def _triu_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-major indices of the upper triangle (diagonal included) of an n x n matrix (cached)."""
    return np.triu_indices(n)


def _bitwise_symmetric(m: np.ndarray) -> bool:
    """True if m equals its transpose bit for bit (so -0.0 vs +0.0 or NaN payloads count)."""
    bits = np.ascontiguousarray(m).view(np.uint64)
    return bool(np.array_equal(bits, bits.T))


def _decode_matrix(cols: dict[str, Any], name: str, i: int) -> np.ndarray | spa.csc_matrix | None:
    layout = cols[f"{name}_layout"][i]
    if layout is None:
        return None
    rows, ncols = cols[f"{name}_rows"][i], cols[f"{name}_cols"][i]
    data = cols[f"{name}_data"].row(i)
    if rows is None or ncols is None or data is None:
        raise ValueError(f"{name} has layout {layout!r} but no shape or data")
    if layout == "dense_sym":
        if rows != ncols or data.size != rows * (rows + 1) // 2:
            raise ValueError(f"{name} has {data.size} values for a symmetric ({rows}, {ncols}) upper triangle")
        full = np.empty((rows, rows))
        iu = _triu_indices(rows)
        full[iu] = data
        full[iu[1], iu[0]] = data  # the lower triangle is the upper one mirrored
        return full
    if layout == "dense":
        positions = cols[f"{name}_indices"].row(i)
        if positions is None:
            if data.size != rows * ncols:
                raise ValueError(f"{name} has {data.size} values for shape ({rows}, {ncols})")
            return data.reshape(rows, ncols)
        # Packed: the stored values sit at these row-major positions, every other entry is +0.0.
        if positions.size != data.size or (positions.size and (positions.min() < 0 or positions.max() >= rows * ncols)):
            raise ValueError(f"{name} packed positions do not fit {data.size} values in shape ({rows}, {ncols})")
        full = np.zeros(rows * ncols)
        full[positions] = data
        return full.reshape(rows, ncols)
    if layout == "csc":
        indices, indptr = cols[f"{name}_indices"].row(i), cols[f"{name}_indptr"].row(i)
        if indices is None or indptr is None:
            raise ValueError(f"{name} is csc but lacks indices or indptr")
        if indptr.size != ncols + 1 or indices.size != data.size or (indptr.size and indptr[-1] != data.size):
            raise ValueError(f"{name} csc arrays are inconsistent with shape ({rows}, {ncols})")
        # No index sorting or duplicate summing: the structure comes back exactly as stored.
        return spa.csc_matrix((data, indices, indptr), shape=(rows, ncols))
    raise ValueError(f"{name} has unknown layout {layout!r}")


def decode_problem(cols: dict[str, Any], i: int) -> qpsolvers.Problem:
    """Row ``i`` of a decoded batch as a ``qpsolvers.Problem``; ``ValueError`` saying what is
    inconsistent if its arrays do not fit together."""
    matrices = {name: _decode_matrix(cols, name, i) for name in MATRIX_NAMES}
    vectors = {name: cols[name].row(i) for name in VECTOR_NAMES}
    if matrices["P"] is None or vectors["q"] is None:
        raise ValueError("P or q is missing")
    return qpsolvers.Problem(P=matrices["P"], q=vectors["q"], G=matrices["G"], h=vectors["h"],
                             A=matrices["A"], b=vectors["b"], lb=vectors["lb"], ub=vectors["ub"])


def decode_meta(cols: dict[str, Any], i: int) -> dict[str, Any]:
    """Row ``i``'s metadata: scalars as Python values, arrays as numpy; ``contact_schedule``
    reshaped to (horizon, 4) and ``x_ref`` to (horizon, 12) when the horizon is known; the stored
    solution under ``x``, ``y``, ``z``, ``z_box``, ``found``, ``obj``."""
    skip = {name for name, _ in _MATRIX_FIELDS} | set(VECTOR_NAMES) | {"instance_id"}
    meta: dict[str, Any] = {}
    for name, col in cols.items():
        if name in skip:
            continue
        value = col.row(i) if isinstance(col, ListColumn) else col[i]
        key = name[4:] if name.startswith("sol_") else name
        meta[key] = value
    settings = meta.pop("solver_settings_json", None)
    meta["solver_settings"] = json.loads(settings) if settings else {}
    horizon = meta.get("horizon")
    if horizon:
        for key, width in (("contact_schedule", 4), ("x_ref", 12)):
            value = meta.get(key)
            if value is not None and value.size == horizon * width:
                meta[key] = value.reshape(horizon, width)
    return meta


def read_json_file(path: Path) -> dict[str, Any]:
    """A JSON object from ``path``; ``DatasetError`` naming the file if unreadable or not an object."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(value, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    return value
