"""On-disk schema of a QP-instance dataset: column names and types, file names, metadata keys.

Layer: log. One row per QP instance, one Parquet file per chunk of rows. Matrices keep their layout: a
dense matrix is stored row-major as ``<M>_data`` with its shape; a ``scipy.sparse.csc_matrix`` as its
``data``/``indices``/``indptr`` arrays unchanged, so a round trip is bit-exact in values *and*
structure. Vectors are ``list<float64>``; an absent matrix or vector is null. The human-readable
description of every column is ``problems/FORMAT.md``; this module, :mod:`.encode` (problem to row)
and :mod:`.decode` (row to problem) are its executable form.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path, PurePath
from typing import Any

import numpy as np
import pyarrow as pa

from ..errors import DatasetError
from ..output import DATASET_MARKER, file_sha256, special_file

__all__ = [
    "FORMAT_NAME", "SCHEMA_VERSION", "PARQUET_METADATA_KEY", "DATASET_META_FILE", "MANIFEST_FILE",
    "CHUNK_PREFIX", "MATRIX_NAMES", "VECTOR_NAMES", "MATRIX_FIELDS", "INSTANCE_SCHEMA", "FILTER_COLUMNS",
    "LABEL_COLUMNS", "LIST_DTYPES", "BINARY_DTYPES", "to_jsonable", "chunk_file_name", "read_json_file",
    "triu_indices", "CHECKSUM_KEY", "chunk_checksum", "OPTIONAL_COLUMNS",
]

#: Value of the ``format`` key that marks a file as ours.
FORMAT_NAME = "qpbench-husky/qp-instances"
#: Bumped on any change a version-1 reader could misread; readers refuse newer versions.
SCHEMA_VERSION = 1
#: Key of the Parquet key-value metadata entry holding ``{"format", "schema_version", "dataset"}``.
PARQUET_METADATA_KEY = b"qpbench_husky"
#: Dataset-level metadata (JSON), written at open. The leading underscore makes pyarrow's and
#: pandas' directory readers skip it, so ``pandas.read_parquet(dataset_dir)`` works.
DATASET_META_FILE = DATASET_MARKER  # also how the output policy recognises a dataset
#: Written by a clean ``close()`` only: its absence means the writer was killed or crashed.
MANIFEST_FILE = "_manifest.json"
CHUNK_PREFIX = "chunk-"
#: Key of a manifest chunk entry holding the SHA-256 of the chunk file's bytes (hex). Parquet's own
#: page checksums are optional and pyarrow does not verify them, so a flipped bit in a matrix would
#: otherwise read back as a slightly different, valid-looking problem.
CHECKSUM_KEY = "sha256"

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
    ("block_size", pa.int32()),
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
MATRIX_FIELDS: list[tuple[str, pa.DataType]] = [
    field for m in MATRIX_NAMES for field in (
        (f"{m}_layout", pa.string()), (f"{m}_rows", pa.int32()), (f"{m}_cols", pa.int32()),
        (f"{m}_data", pa.binary()), (f"{m}_indices", pa.binary()), (f"{m}_indptr", pa.binary()))]
#: dtype of each binary column's bytes.
BINARY_DTYPES: dict[str, np.dtype] = {
    f"{m}_{part}": np.dtype("<f8") if part == "data" else np.dtype("<i4")
    for m in MATRIX_NAMES for part in ("data", "indices", "indptr")}
_VECTOR_FIELDS: list[tuple[str, pa.DataType]] = [(v, _F64_LIST) for v in VECTOR_NAMES]

INSTANCE_SCHEMA: pa.Schema = pa.schema(
    [pa.field(name, typ, nullable=(name != "instance_id"))
     for name, typ in _META_FIELDS + MATRIX_FIELDS + _VECTOR_FIELDS])

#: Nullable columns added after schema version 1 was first written: a version-1 reader that predates
#: them ignores them, and chunks written before them lack them (read as null). Adding one does not
#: change the schema version (problems/FORMAT.md, "Versioning").
OPTIONAL_COLUMNS = frozenset({"block_size"})

#: Scalar metadata columns a caller may set directly (``RowBuffer.append(labels=...)``).
LABEL_COLUMNS = frozenset({"run_id", "scenario", "formulation", "solver"})

#: Columns the reader loads first to decide which rows of a row group it needs at all.
FILTER_COLUMNS: tuple[str, ...] = ("scenario", "step_index", "contact_mask")

LIST_DTYPES: dict[pa.DataType, np.dtype] = {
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


@functools.lru_cache(maxsize=16)
def triu_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-major indices of the upper triangle (diagonal included) of an n x n matrix (cached)."""
    return np.triu_indices(n)


def chunk_checksum(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes (:func:`qpbench_husky.output.file_sha256`)."""
    return file_sha256(path)


def read_json_file(path: Path) -> dict[str, Any]:
    """A JSON object from ``path``; ``DatasetError`` naming the file if unreadable or not an object."""
    kind = special_file(path)
    if kind is not None:
        raise DatasetError(f"{path}: unreadable ({kind}, not a file)")
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(value, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    return value
