"""Decoding of rows of :data:`~.format.INSTANCE_SCHEMA` back into ``qpsolvers.Problem`` and metadata.

Layer: log. One record batch at a time, every array a fresh writable copy (DAQP and others refuse
read-only buffers). Inconsistent rows raise ``ValueError`` saying what does not fit.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pyarrow as pa
import qpsolvers
import scipy.sparse as spa

from ..vocabulary import block_size, is_formulation
from .format import BINARY_DTYPES, LIST_DTYPES, MATRIX_FIELDS, MATRIX_NAMES, VECTOR_NAMES, triu_indices

__all__ = ["ListColumn", "BinaryColumn", "batch_columns", "decode_problem", "decode_meta"]


def _bitmap(buffer: pa.Buffer, offset: int, n: int) -> np.ndarray:
    """(n,) bool of an Arrow bitmap (least significant bit first) from bit ``offset`` on."""
    bits = np.unpackbits(np.frombuffer(buffer, dtype=np.uint8), bitorder="little")
    return bits[offset:offset + n].astype(bool)


def _valid_mask(column: pa.Array) -> np.ndarray:
    """(len(column),) bool, True where the column holds a value; read from the validity bitmap (a
    boolean array's ``to_numpy`` would go through pandas, ~0.3 s to import in a replay's parent)."""
    n = len(column)
    if column.null_count == 0:
        return np.ones(n, dtype=bool)
    return _bitmap(column.buffers()[0], column.offset, n)


#: Element type of a list column -> its numpy dtype.
_VALUE_DTYPES: dict[pa.DataType, np.dtype] = {typ.value_type: dtype for typ, dtype in LIST_DTYPES.items()}


def _fixed_width(array: pa.Array, dtype: np.dtype) -> np.ndarray:
    """Numpy view of a null-free fixed-width array (``to_numpy`` imports pandas); booleans, stored
    as a bitmap, are unpacked (a copy)."""
    if dtype == np.bool_:
        return _bitmap(array.buffers()[1], array.offset, len(array))
    return np.frombuffer(array.buffers()[1], dtype=dtype)[array.offset:array.offset + len(array)]


class ListColumn:
    """Zero-copy view of a list column of one batch; ``row(i)`` copies one row out."""

    def __init__(self, column: pa.Array) -> None:
        self._valid = _valid_mask(column)
        self._offsets = _fixed_width(column.offsets, np.dtype(np.int32))
        values = column.values
        dtype = _VALUE_DTYPES.get(column.type.value_type)  # list<item: ...> or list<element: ...>
        self._values = (_fixed_width(values, dtype) if dtype is not None and values.null_count == 0
                        else values.to_numpy(zero_copy_only=False))

    def row(self, i: int) -> np.ndarray | None:
        if not self._valid[i]:
            return None
        return np.array(self._values[self._offsets[i]:self._offsets[i + 1]], copy=True)


class BinaryColumn:
    """Zero-copy view of a binary column holding arrays of ``dtype``; ``row(i)`` copies one out."""

    def __init__(self, column: pa.Array, dtype: np.dtype) -> None:
        self._dtype = dtype
        self._valid = _valid_mask(column)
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
        iu = triu_indices(rows)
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
    skip = {name for name, _ in MATRIX_FIELDS} | set(VECTOR_NAMES) | {"instance_id"}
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
    if meta.get("block_size") is None and horizon and is_formulation(meta.get("formulation")):
        meta["block_size"] = block_size(str(meta["formulation"]), int(horizon))  # a log from before the column
    if horizon:
        for key, width in (("contact_schedule", 4), ("x_ref", 12)):
            value = meta.get(key)
            if value is not None and value.size == horizon * width:
                meta[key] = value.reshape(horizon, width)
    return meta
