"""Read any mix of results files for a report or a pick (layer: report).

The kind of a file is read from its Parquet key-value metadata ``qpbench_husky.kind``:
``replay-results`` (written by ``qpbench-husky replay``, read through
:func:`qpbench_husky.bench.results.read_results`) or ``closed-loop-results`` (one row per closed-loop
run, read through :func:`qpbench_husky.closedloop.results.read_closed_loop_results`). Anything else, a file of another schema version,
or no file at all is an :class:`~qpbench_husky.errors.InputError` naming the file.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..bench.results import META_KIND_KEY, META_VERSION_KEY, read_results
from ..closedloop.results import read_closed_loop_results
from ..errors import DatasetError, InputError
from ..output import special_file

__all__ = ["ResultsSet", "load_results", "results_kind", "REPLAY_KIND", "CLOSED_LOOP_KIND"]

REPLAY_KIND = "replay-results"
CLOSED_LOOP_KIND = "closed-loop-results"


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
    special = special_file(path)
    if special is not None:
        raise InputError(f"{path}: not a results file: it is {special}")
    kv = _metadata(path)
    if META_VERSION_KEY not in kv:
        raise DatasetError(f"{path}: not a qpbench-husky results file (no schema version)")
    # Replay files written before the kind key existed are replay results.
    kind = kv.get(META_KIND_KEY, REPLAY_KIND.encode()).decode(errors="replace")
    if kind not in (REPLAY_KIND, CLOSED_LOOP_KIND):
        raise DatasetError(f"{path}: results of kind {kind!r}; a report reads {REPLAY_KIND} and {CLOSED_LOOP_KIND}")
    return kind


def load_results(paths: Sequence[str | Path]) -> ResultsSet:
    """Read every file in ``paths`` (any mix of kinds); :class:`InputError` if none is given or one
    is not a results file, holds no rows or holds a value no run writes. Every file's kind is checked
    before any is read, so a typo fails fast."""
    if not paths:
        raise InputError("no results files given")
    kinds = [(Path(p), results_kind(p)) for p in paths]
    replay: list[pd.DataFrame] = []
    closed: list[pd.DataFrame] = []
    sessions: list[tuple[str, dict[str, Any]]] = []
    for path, kind in kinds:
        # Both readers check every value (qpbench_husky.bench.results_check) before a row is used.
        df, sess = (read_results if kind == REPLAY_KIND else read_closed_loop_results)(path)
        if df.empty:
            raise DatasetError(f"{path}: the results file holds no rows (nothing to report or pick from)")
        (replay if kind == REPLAY_KIND else closed).append(df.assign(source=str(path)))
        sessions += [(str(path), s) for s in sess if isinstance(s, dict)]
    return ResultsSet(
        replay=pd.concat(replay, ignore_index=True) if replay else pd.DataFrame(),
        closed_loop=pd.concat(closed, ignore_index=True) if closed else pd.DataFrame(),
        sessions=sessions, sources=[(str(p), k) for p, k in kinds])
