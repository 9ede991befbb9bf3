"""Replay results file: schema version, atomic parts, compaction, resume keys, refusal of foreign files."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from qpbench_husky.bench.results import META_SESSIONS_KEY, META_VERSION_KEY, RESULTS_SCHEMA, ResultsStore, read_results
from qpbench_husky.errors import DatasetError, InputError, SchemaVersionError


def _row(instance: str, solver: str = "quadprog", outcome: str = "solved", **extra: object) -> dict:
    return {"dataset": "/d", "instance_id": instance, "solver": solver, "profile": "default", "mode": "cold",
            "path": "qpsolvers", "outcome": outcome, "x": [1.0, 2.0], **extra}


SESSION = {"session_id": "abc123", "environment": {"cpu_model": "test"}}


def test_parts_then_compaction_keep_every_row_once(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    assert store.append([_row("i0"), _row("i1")], SESSION) == 2
    assert store.append([_row("i2"), _row("i1", outcome="inaccurate")], SESSION) == 2
    assert not (tmp_path / "r.parquet").exists()  # nothing compacted yet, parts only
    assert store.finished_keys() == {("/d", f"i{k}", "quadprog", "default", "cold", "qpsolvers") for k in range(3)}
    assert store.compact(SESSION) == 3
    assert not store.parts_dir.exists()
    df, sessions = read_results(tmp_path / "r.parquet")
    assert sorted(df["instance_id"]) == ["i0", "i1", "i2"]
    # the later row of a duplicated key wins
    assert df.set_index("instance_id").loc["i1", "outcome"] == "inaccurate"
    assert list(df.set_index("instance_id").loc["i0", "x"]) == [1.0, 2.0]
    assert [s["session_id"] for s in sessions] == ["abc123"]
    kv = pq.read_metadata(tmp_path / "r.parquet").metadata
    assert kv[META_VERSION_KEY] == b"1"
    assert json.loads(kv[META_SESSIONS_KEY])[0]["environment"]["cpu_model"] == "test"
    assert not list(tmp_path.glob(".*.tmp"))  # temp files were renamed into place


def test_unknown_schema_version_is_refused(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row("i0")], SESSION)
    store.compact(SESSION)
    table = pq.read_table(tmp_path / "r.parquet")
    meta = dict(table.schema.metadata)
    meta[META_VERSION_KEY] = b"99"
    pq.write_table(table.replace_schema_metadata(meta), tmp_path / "r.parquet")
    with pytest.raises(SchemaVersionError, match="schema version 99"):
        ResultsStore(tmp_path / "r.parquet").load()


def test_foreign_parquet_is_refused(tmp_path: Path) -> None:
    pq.write_table(pa.table({"a": [1, 2]}), tmp_path / "other.parquet")
    with pytest.raises(DatasetError, match="not a qpbench-husky results file"):
        ResultsStore(tmp_path / "other.parquet").load()


def test_bad_out_paths(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        ResultsStore(tmp_path / "missing" / "r.parquet")
    with pytest.raises(InputError, match="is a directory"):
        ResultsStore(tmp_path)


def test_unknown_column_is_a_bug_not_silently_dropped(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown results column"):
        ResultsStore(tmp_path / "r.parquet").append([_row("i0", bogus=1)], SESSION)


def test_schema_has_the_key_and_timing_columns() -> None:
    for name in ("dataset", "instance_id", "solver", "profile", "mode", "path", "outcome", "runtime_median_s",
                 "runtime_min_s", "build_time_s", "solve_time_s", "primal_residual", "first_input_error_n",
                 "warm_start", "backend", "n_workers"):
        assert name in RESULTS_SCHEMA.names


def test_file_without_the_later_columns_reads_them_as_null(tmp_path: Path) -> None:
    """A results file written before runtime_ci_rel / timing_shared_with existed still loads (the
    columns null) and resumes; a file lacking an original column is still refused."""
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row("i0", runtime_ci_rel=0.01, timing_shared_with="default")], SESSION)
    store.compact(SESSION)
    table = pq.read_table(tmp_path / "r.parquet")
    meta = table.schema.metadata
    old = table.drop_columns(["runtime_ci_rel", "timing_shared_with"]).replace_schema_metadata(meta)
    pq.write_table(old, tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    assert df["runtime_ci_rel"].isna().all() and df["timing_shared_with"].isna().all()
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row("i1", runtime_ci_rel=0.02)], SESSION)
    store.compact(SESSION)
    df, _ = read_results(tmp_path / "r.parquet")
    assert sorted(df["instance_id"]) == ["i0", "i1"]
    assert df.set_index("instance_id").loc["i1", "runtime_ci_rel"] == 0.02
    pq.write_table(old.drop_columns(["repeats"]).replace_schema_metadata(meta), tmp_path / "r.parquet")
    with pytest.raises(DatasetError, match="lacks column 'repeats'"):
        ResultsStore(tmp_path / "r.parquet").load()
