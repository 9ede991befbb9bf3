"""The results store shared by two writers: appends and compactions interleaved lose nothing."""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from qpbench_husky.bench.results import ResultsStore, read_results


def _rows(prefix: str, n: int) -> list[dict[str, Any]]:
    return [{"dataset": "d", "instance_id": f"{prefix}{k}", "solver": "quadprog", "profile": "default",
             "mode": "cold", "path": "qpsolvers", "outcome": "solved"} for k in range(n)]


def _interleave(first: ResultsStore, during_compaction: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run ``during_compaction()`` right after ``first.compact`` has read the files it merges."""
    real = first._load_files

    def load_then_interleave(files: list[Path]) -> Any:
        loaded = real(files)
        during_compaction()
        return loaded

    monkeypatch.setattr(first, "_load_files", load_then_interleave)


def test_a_part_flushed_while_another_store_compacts_is_not_lost(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "r.parquet"
    a, b = ResultsStore(path), ResultsStore(path)
    a.append(_rows("a", 5), {"session_id": "a"})
    done = threading.Event()

    def second_replay_flushes() -> None:
        thread = threading.Thread(target=lambda: (b.append(_rows("b", 5), {"session_id": "b"}), done.set()))
        thread.start()
        time.sleep(0.3)
        assert not done.is_set()  # the append waits for the compaction's lock

    _interleave(a, second_replay_flushes, monkeypatch)
    assert a.compact({"session_id": "a"}) == 5
    assert done.wait(10)
    assert len(read_results(path)[0]) == 10  # main file plus b's part
    b.compact({"session_id": "b"})
    table = pq.read_table(path)
    assert table.num_rows == 10 and not b.parts_dir.exists()


def test_compaction_deletes_only_the_parts_it_merged(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Without the lock (as with the old code, or a writer that ignores it): b's part lands between
    # a's read and a's deletion. a must delete only what it read.
    path = tmp_path / "r.parquet"
    a, b = ResultsStore(path), ResultsStore(path)
    monkeypatch.setattr(b, "_lock", contextlib.nullcontext())
    a.append(_rows("a", 5), {"session_id": "a"})
    _interleave(a, lambda: b.append(_rows("b", 5), {"session_id": "b"}), monkeypatch)
    a.compact()
    assert pq.read_table(path).num_rows == 5
    assert len(list(b.parts_dir.glob("part-b-*.parquet"))) == 1
    df, _ = read_results(path)
    assert sorted(df["instance_id"]) == sorted(f"{p}{k}" for p in "ab" for k in range(5))


def test_a_read_only_store_reads_without_creating_a_lock(tmp_path: Path) -> None:
    path = tmp_path / "r.parquet"
    store = ResultsStore(path)
    store.append(_rows("a", 3), {"session_id": "a"})
    store.compact()
    reader = ResultsStore(path, writable=False)
    for lock in tmp_path.glob(".*.lock"):
        lock.unlink()
    assert reader.load()[0].num_rows == 3 and not list(tmp_path.glob(".*.lock"))
