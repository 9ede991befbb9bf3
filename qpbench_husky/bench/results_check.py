"""Impossible values in a results file are refused on reading (layer: bench).

Every results file, replay or closed-loop, is read by :class:`~qpbench_husky.bench.results.ResultsStore`,
which calls :func:`check_values` on each file and :func:`sessions_of` on its metadata. A value no run
of ours can write (a negative time, an outcome outside the vocabulary, two different rows under one
key in one file, session metadata that is not a JSON list of objects) means the file was altered or
written by something else: the reader raises :class:`~qpbench_husky.errors.DatasetError` naming the
file, the column and the row, and nothing downstream (report, pick, resume) sees the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from ..errors import DatasetError
from ..outcomes import OUTCOMES
from ..vocabulary import MODES, PATHS, TARGET_PATH_PREFIX
from .profiles import PROFILES

__all__ = ["ValueRules", "REPLAY_RULES", "check_values", "sessions_of"]


@dataclass(frozen=True)
class ValueRules:
    """What a results file's columns may hold. ``required``: never null; ``choices``: column ->
    the strings allowed (null allowed unless required); ``times``: seconds, finite and >= 0;
    ``prefixed``: column -> prefixes whose names the column also accepts (``target:NAME`` paths: the
    target may come from a user's table, not loaded when the file is read);
    ``nonnegative``: >= 0 (+inf allowed, e.g. the residuals of an answer with NaN entries);
    ``positive``: finite and > 0; ``counts``: integers >= 0; ``nonnegative_lists``: list columns
    whose every entry is finite and >= 0. ``when_ok``: (column, value) -> columns never null in the
    rows where ``column == value``. Null and NaN mean "not measured" and pass every numeric rule."""

    required: tuple[str, ...] = ()
    choices: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    prefixed: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    times: tuple[str, ...] = ()
    nonnegative: tuple[str, ...] = ()
    positive: tuple[str, ...] = ()
    counts: tuple[str, ...] = ()
    nonnegative_lists: tuple[str, ...] = ()
    when_ok: Mapping[tuple[str, str], tuple[str, ...]] = field(default_factory=dict)


#: The replay results' rules (:data:`~qpbench_husky.bench.results.RESULTS_SCHEMA`).
REPLAY_RULES = ValueRules(
    required=("dataset", "instance_id", "solver", "profile", "mode", "path", "outcome"),
    choices={"outcome": OUTCOMES, "mode": MODES, "path": PATHS, "profile": tuple(PROFILES)},
    prefixed={"path": (TARGET_PATH_PREFIX,)},
    times=("runtime_min_s", "runtime_median_s", "first_call_s", "build_time_s", "solve_time_s", "setup_time_s",
           "c_solve_time_s", "target_time_low_s", "target_time_high_s"),
    nonnegative=("primal_residual", "dual_residual", "duality_gap", "dual_infeasibility", "primal_residual_scaled",
                 "dual_residual_scaled", "duality_gap_scaled", "first_input_error_n", "tolerance", "runtime_ci_rel"),
    positive=("target_clock_hz",),
    counts=("repeats", "n_var", "n_eq", "n_ineq", "horizon", "block_size", "code_size_bytes", "data_size_bytes",
            "target_instructions", "target_cycles_low", "target_cycles_high", "target_iterations",
            "target_systick_instructions", "target_code_bytes", "target_const_bytes", "target_static_ram_bytes",
            "target_heap_peak_bytes", "target_stack_peak_bytes", "target_qp_data_bytes", "target_setup_instructions",
            "target_setup_cycles_low", "target_setup_cycles_high", "target_flash_bytes"),
)


def _refuse(path: Path, column: str, row: int, value: Any, why: str) -> DatasetError:
    return DatasetError(f"{path}: column {column!r} holds {value!r} at row {row}: {why}")


def _first(mask: pa.ChunkedArray | pa.Array) -> int | None:
    """Index of the first True of a boolean array (nulls count as False), or None."""
    hits = pc.indices_nonzero(pc.fill_null(mask, False))
    return int(hits[0].as_py()) if len(hits) else None


def _check_numbers(table: pa.Table, path: Path, column: str, finite: bool, low: float, strict: bool,
                   why: str) -> None:
    col = table.column(column)
    if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
        return
    low_bad = pc.less_equal(col, low) if strict else pc.less(col, low)
    bad = pc.or_(low_bad, pc.is_inf(col)) if finite and pa.types.is_floating(col.type) else low_bad
    row = _first(bad)
    if row is not None:
        raise _refuse(path, column, row, col[row].as_py(), why)


def check_values(table: pa.Table, path: str | Path, rules: ValueRules, key_columns: tuple[str, ...]) -> None:
    """Raise :class:`DatasetError` (file, column, row) at the first value of ``table`` (one file as
    read) that ``rules`` forbid, or at two rows with the same ``key_columns`` that differ."""
    path = Path(path)
    names = set(table.column_names)
    for column in rules.required:
        if column in names and table.column(column).null_count:
            row = _first(pc.is_null(table.column(column)))
            raise _refuse(path, column, row or 0, None, "a required value is missing")
    for column, allowed in rules.choices.items():
        if column not in names:
            continue
        col = table.column(column)
        bad = pc.invert(pc.is_in(col, value_set=pa.array(list(allowed), type=pa.string())))
        for prefix in rules.prefixed.get(column, ()):
            bad = pc.and_(bad, pc.invert(pc.starts_with(col, prefix)))
        row = _first(pc.and_(bad, pc.is_valid(col)))
        if row is not None:
            accepted = ", ".join((*allowed, *(f"{prefix}NAME" for prefix in rules.prefixed.get(column, ()))))
            raise _refuse(path, column, row, col[row].as_py(), f"not one of {accepted}")
    for columns, finite, low, strict, why in (
            (rules.times, True, 0.0, False, "a time is finite and never negative"),
            (rules.nonnegative, False, 0.0, False, "this value is never negative"),
            (rules.positive, True, 0.0, True, "this value is finite and positive"),
            (rules.counts, False, 0.0, False, "a count is never negative")):
        for column in columns:
            if column in names:
                _check_numbers(table, path, column, finite, low, strict, why)
    for column in rules.nonnegative_lists:
        if column not in names or not pa.types.is_list(table.column(column).type):
            continue
        col = table.column(column)
        for row, values in enumerate(col.to_pylist()):
            for value in values or ():
                if value is not None and not (math.isfinite(value) and value >= 0):
                    raise _refuse(path, column, row, value, "every entry is finite and never negative")
    for (column, value), needed in rules.when_ok.items():
        if column not in names:
            continue
        selected = pc.equal(table.column(column), value)
        for other in needed:
            if other in names:
                row = _first(pc.and_(selected, pc.is_null(table.column(other))))
                if row is not None:
                    raise _refuse(path, other, row, None, f"missing in a row whose {column} is {value!r}")
    _check_duplicates(table, path, key_columns)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def _check_duplicates(table: pa.Table, path: Path, key_columns: tuple[str, ...]) -> None:
    """Two rows of one key in one file must be the same row (a rewritten duplicate); rows that differ
    are two answers to one question, and neither can be trusted."""
    if table.num_rows < 2 or not all(k in table.column_names for k in key_columns):
        return
    first: dict[tuple[Any, ...], int] = {}
    for row, key in enumerate(zip(*(table.column(k).to_pylist() for k in key_columns))):
        if key not in first:
            first[key] = row
            continue
        a, b = table.slice(first[key], 1).to_pylist()[0], table.slice(row, 1).to_pylist()[0]
        for column in table.column_names:
            if not _same(a[column], b[column]):
                raise _refuse(path, column, row, b[column],
                              f"row {first[key]} has the same key ({', '.join(map(str, key))}) with {a[column]!r}")


def sessions_of(kv: Mapping[bytes, bytes], key: bytes, path: str | Path) -> list[dict[str, Any]]:
    """The session records stored under ``key`` in a file's key-value metadata (none: an empty
    list); :class:`DatasetError` naming the file if they are not a JSON list of objects."""
    raw = kv.get(key)
    if raw is None:
        return []
    try:
        sessions = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        raise DatasetError(f"{path}: corrupt session metadata ({key.decode()} is not JSON)") from None
    if not isinstance(sessions, list) or not all(isinstance(s, dict) for s in sessions):
        raise DatasetError(f"{path}: corrupt session metadata ({key.decode()} is not a list of objects)")
    return sessions
