"""Read any mix of results files for a report or a pick (layer: report).

The kind of a file is read from its Parquet key-value metadata ``qpbench_husky.kind``:
``replay-results`` (written by ``qpbench-husky replay``, read through
:func:`qpbench_husky.bench.results.read_results`) or ``closed-loop-results`` (one row per closed-loop
run, the column contract of ``docs/CONTRACTS.md``). Anything else, a file of another schema version,
or no file at all is an :class:`~qpbench_husky.errors.InputError` naming the file.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..bench.results import META_KIND_KEY, META_VERSION_KEY, _file_metadata, _sessions_of, read_results
from ..errors import DatasetError, InputError

__all__ = ["ResultsSet", "load_results", "results_kind", "REPLAY_KIND", "CLOSED_LOOP_KIND",
           "CLOSED_LOOP_SCHEMA_VERSION", "CLOSED_LOOP_KEY_COLUMNS"]

REPLAY_KIND = "replay-results"
CLOSED_LOOP_KIND = "closed-loop-results"
#: The closed-loop results schema version this code reads.
CLOSED_LOOP_SCHEMA_VERSION = 1
#: Columns that identify a closed-loop run (the contract's key).
CLOSED_LOOP_KEY_COLUMNS: tuple[str, ...] = (
    "experiment", "solver", "profile", "formulation", "mode", "scenario", "thrust", "seed", "push_force_n",
    "latency", "slowdown", "period_ms", "on_miss")
#: Columns a closed-loop file must have for the report and the pick to read it.
_CLOSED_LOOP_REQUIRED: tuple[str, ...] = CLOSED_LOOP_KEY_COLUMNS + ("status", "survived")


@dataclass
class ResultsSet:
    """Every row of the files given, by kind. ``replay``: replay cells (the replay results' columns,
    plus ``source``); ``closed_loop``: closed-loop runs (plus ``source``); ``sessions``: (file, session
    dict) pairs, for the environment section."""

    replay: pd.DataFrame
    closed_loop: pd.DataFrame
    sessions: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    sources: list[tuple[str, str]] = field(default_factory=list)  # (path, kind)


def _metadata(path: Path) -> dict[bytes, bytes]:
    try:
        return pq.read_metadata(path).metadata or {}
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: unreadable results file ({str(exc).splitlines()[0]})") from None


def results_kind(path: str | Path) -> str:
    """``replay-results`` or ``closed-loop-results``; :class:`InputError` for anything else."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a results .parquet file")
    if not path.exists():
        raise InputError(f"{path}: no such results file")
    kv = _metadata(path)
    if META_VERSION_KEY not in kv:
        raise DatasetError(f"{path}: not a qpbench-husky results file (no schema version)")
    # Replay files written before the kind key existed are replay results.
    kind = kv.get(META_KIND_KEY, REPLAY_KIND.encode()).decode(errors="replace")
    if kind not in (REPLAY_KIND, CLOSED_LOOP_KIND):
        raise DatasetError(f"{path}: results of kind {kind!r}; a report reads {REPLAY_KIND} and {CLOSED_LOOP_KIND}")
    return kind


def _read_closed_loop(path: Path) -> tuple[pd.DataFrame, list[dict[str, Any]]]:
    """The contract's columns, read from the main file and any part files (later rows win)."""
    # The results store's own checks of version and kind, so both kinds fail with the same words.
    kv = _file_metadata(path, CLOSED_LOOP_KIND, CLOSED_LOOP_SCHEMA_VERSION)
    sessions = _sessions_of(kv)
    tables = [path]
    # Rows written since the last compaction live beside the file, as for replay results.
    parts = path.with_name(path.name + ".parts")
    if parts.is_dir():
        tables += sorted(parts.glob("part-*.parquet"))
    try:
        frames = [pq.read_table(p).to_pandas() for p in tables]
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: unreadable results file ({str(exc).splitlines()[0]})") from None
    df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    missing = [c for c in _CLOSED_LOOP_REQUIRED if c not in df.columns]
    if missing:
        raise DatasetError(f"{path}: closed-loop results file lacks column {missing[0]!r}")
    if len(frames) > 1:  # the later row of a run wins, as in the replay store
        df = df.drop_duplicates(subset=list(CLOSED_LOOP_KEY_COLUMNS), keep="last", ignore_index=True)
    return df, sessions


def _closed_loop_reader() -> Callable[[Path], tuple[pd.DataFrame, list[dict[str, Any]]]]:
    """The closed-loop layer's own reader where this build has it, else this module's reader of the
    same column contract."""
    try:
        from ..closedloop.results import read_closed_loop_results
    except ImportError:
        return _read_closed_loop
    return read_closed_loop_results


def load_results(paths: Sequence[str | Path]) -> ResultsSet:
    """Read every file in ``paths`` (any mix of kinds); :class:`InputError` if none is given or one
    is not a results file. Every file is checked before any is read, so a typo fails fast."""
    if not paths:
        raise InputError("no results files given")
    kinds = [(Path(p), results_kind(p)) for p in paths]
    replay, closed, sessions = [], [], []
    for path, kind in kinds:
        if kind == REPLAY_KIND:
            df, sess = read_results(path)
            replay.append(df.assign(source=str(path)))
        else:
            df, sess = _closed_loop_reader()(path)
            closed.append(df.assign(source=str(path)))
        sessions += [(str(path), s) for s in sess if isinstance(s, dict)]
    return ResultsSet(
        replay=pd.concat(replay, ignore_index=True) if replay else pd.DataFrame(),
        closed_loop=pd.concat(closed, ignore_index=True) if closed else pd.DataFrame(),
        sessions=sessions, sources=[(str(p), k) for p, k in kinds])
