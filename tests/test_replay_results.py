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


# -- resume and de-duplication, one rule at a time (mutation testing: scripts/mutation.py) -----------

def _rewrite_meta(path: Path, **changes: bytes) -> None:
    table = pq.read_table(path)
    meta = {**dict(table.schema.metadata), **{k.encode() if isinstance(k, str) else k: v for k, v in changes.items()}}
    pq.write_table(table.replace_schema_metadata(meta), path)


def test_the_last_row_of_each_key_wins_in_the_order_written(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    # (Two different rows of one key within one file are refused on reading: results_check.)
    store.append([_row("a", outcome="failed"), _row("b")], SESSION)
    store.append([_row("c"), _row("a", outcome="solved"), _row("b", outcome="timeout")], {"session_id": "s2"})
    table, sessions = store.load()
    rows = table.to_pylist()
    assert [(r["instance_id"], r["outcome"]) for r in rows] == [("c", "solved"), ("a", "solved"), ("b", "timeout")]
    assert [s["session_id"] for s in sessions] == ["abc123", "s2"]
    assert store.compact({"session_id": "abc123", "note": "a later copy"}) == 3
    _, sessions = store.load()
    assert [s["session_id"] for s in sessions] == ["abc123", "s2"] and "note" not in sessions[0]  # first copy kept
    # Another solver on the same instance is another cell.
    store.append([_row("a", solver="osqp")], SESSION)
    assert len(store.finished_keys()) == 4


def test_an_empty_store_and_an_empty_append(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    assert store.finished_keys() == set() and store.load()[0].num_rows == 0
    assert store.append([], SESSION) == 0 and not store.parts_dir.exists()
    with pytest.raises(DatasetError, match="no such results file"):
        read_results(tmp_path / "r.parquet")


def test_parts_are_numbered_and_only_part_files_are_read(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row("a")], SESSION)
    store.append([_row("b")], SESSION)
    assert sorted(p.name for p in store.parts_dir.iterdir()) == ["part-abc123-000001.parquet",
                                                                   "part-abc123-000002.parquet"]
    (store.parts_dir / "notes.txt").write_text("not results")
    (store.parts_dir / ".part-abc123-000003.parquet.tmp").write_bytes(b"half a file")  # a killed writer's
    df, _ = read_results(tmp_path / "r.parquet")  # parts only, no main file yet
    assert sorted(df["instance_id"]) == ["a", "b"]
    assert store.compact(SESSION) == 2
    # The stale temporary is removed; a foreign file stays, and so does the directory holding it.
    assert sorted(p.name for p in store.parts_dir.iterdir()) == ["notes.txt"]


def test_sessions_metadata_that_cannot_be_read_is_refused(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row("a")], SESSION)
    store.compact(SESSION)
    _rewrite_meta(tmp_path / "r.parquet", **{"qpbench_husky.sessions": b"{not json"})
    with pytest.raises(DatasetError, match="corrupt session metadata"):
        read_results(tmp_path / "r.parquet")
    _rewrite_meta(tmp_path / "r.parquet", **{"qpbench_husky.sessions": b'{"session_id": "x"}'})  # not a list
    with pytest.raises(DatasetError, match="corrupt session metadata"):
        read_results(tmp_path / "r.parquet")
    _rewrite_meta(tmp_path / "r.parquet", **{"qpbench_husky.sessions": b'[{"session_id": "x"}]'})
    assert read_results(tmp_path / "r.parquet")[1] == [{"session_id": "x"}]


def test_files_that_are_not_these_results_are_refused_by_name(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row("a")], SESSION)
    store.compact(SESSION)
    _rewrite_meta(tmp_path / "r.parquet", **{"qpbench_husky.schema_version": b"one"})
    with pytest.raises(SchemaVersionError, match="unreadable schema version b'one'"):
        read_results(tmp_path / "r.parquet")
    _rewrite_meta(tmp_path / "r.parquet", **{"qpbench_husky.schema_version": b"1", "qpbench_husky.kind": b"other"})
    with pytest.raises(DatasetError, match="not a replay-results file \\('other'\\)"):
        read_results(tmp_path / "r.parquet")
    (tmp_path / "junk.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(DatasetError, match="junk.parquet: unreadable results file"):
        read_results(tmp_path / "junk.parquet")
    table = pq.read_table(tmp_path / "r.parquet")
    pq.write_table(table.drop_columns(["outcome"]).replace_schema_metadata(
        {**dict(table.schema.metadata), b"qpbench_husky.kind": b"replay-results"}), tmp_path / "r.parquet")
    with pytest.raises(DatasetError, match="lacks column 'outcome'"):
        read_results(tmp_path / "r.parquet")


def test_a_store_checks_its_own_definition(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="key column 'nosuch' is not in the schema"):
        ResultsStore(tmp_path / "r.parquet", key_columns=("dataset", "nosuch"))
    reader = ResultsStore(tmp_path / "missing" / "r.parquet", writable=False)  # reading needs no writable dir
    assert reader.load()[0].num_rows == 0 and not (tmp_path / "missing").exists()


def test_a_second_campaign_on_the_same_file_waits_for_the_first(tmp_path: Path) -> None:
    import threading
    import time

    first, second = ResultsStore(tmp_path / "r.parquet"), ResultsStore(tmp_path / "r.parquet")
    order: list[str] = []
    def run_second() -> None:
        with second.exclusive():
            order.append("second")

    with first.exclusive():
        waiter = threading.Thread(target=run_second)
        waiter.start()
        time.sleep(0.2)
        order.append("first done")
    waiter.join(timeout=5)
    assert order == ["first done", "second"]


def test_older_files_without_kind_or_sessions_still_read(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row("a")], SESSION)
    store.compact(SESSION)
    table = pq.read_table(tmp_path / "r.parquet")
    meta = {k: v for k, v in table.schema.metadata.items() if k not in (b"qpbench_husky.kind", META_SESSIONS_KEY)}
    pq.write_table(table.replace_schema_metadata(meta), tmp_path / "r.parquet")
    df, sessions = read_results(tmp_path / "r.parquet")  # written before the kind key: replay results
    assert list(df["instance_id"]) == ["a"] and sessions == []


def test_the_store_s_files_are_named_beside_the_results(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    assert store.parts_dir == tmp_path / "r.parquet.parts"
    store.append([_row("a")], {"session_id": "s1", "where": tmp_path})  # a Path in a session is kept as text
    assert (tmp_path / ".r.parquet.lock").exists()
    with store.exclusive():
        assert (tmp_path / ".r.parquet.campaign.lock").exists()
    store.compact({"session_id": "s2"})  # the compacting session is recorded too
    _, sessions = read_results(tmp_path / "r.parquet")
    assert [s["session_id"] for s in sessions] == ["s1", "s2"] and sessions[0]["where"] == str(tmp_path)
    # Committed results are compressed (zstd).
    assert pq.ParquetFile(tmp_path / "r.parquet").metadata.row_group(0).column(0).compression == "ZSTD"
    # Reading creates no lock file and needs no writable directory.
    other = tmp_path / "copy"
    other.mkdir()
    (other / "r.parquet").write_bytes((tmp_path / "r.parquet").read_bytes())
    read_results(other / "r.parquet")
    assert sorted(p.name for p in other.iterdir()) == ["r.parquet"]


def test_write_failures_name_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from qpbench_husky.bench import results
    from qpbench_husky.errors import OutputError

    with pytest.raises(InputError, match=f"--out {tmp_path / 'missing' / 'r.parquet'}: directory"):
        ResultsStore(tmp_path / "missing" / "r.parquet")
    store = ResultsStore(tmp_path / "r.parquet")
    store.parts_dir.write_text("a file where the parts directory goes")
    with pytest.raises(OutputError, match=r"r\.parquet\.parts: cannot write results \(File exists\)"):
        store.append([_row("a")], SESSION)
    store.parts_dir.unlink()

    def refuse(path: Path, write, fsync: bool = True) -> None:  # noqa: ANN001
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results, "atomic_write", refuse)
    with pytest.raises(OutputError, match=r"part-abc123-000001\.parquet: cannot write results \(No space left"):
        store.append([_row("a")], SESSION)


def test_an_unreadable_file_says_what_the_reader_said(tmp_path: Path) -> None:
    (tmp_path / "junk.parquet").write_bytes(b"not parquet at all")
    with pytest.raises(DatasetError) as err:
        read_results(tmp_path / "junk.parquet")
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'junk.parquet'}: unreadable results file (") and "(None)" not in message
    assert len(message) > len(f"{tmp_path / 'junk.parquet'}: unreadable results file ()") + 5


def test_a_file_whose_metadata_reads_but_whose_data_does_not_is_refused_by_name(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([_row(f"i{k}", x=[1.0] * 50) for k in range(200)], SESSION)
    store.compact(SESSION)
    data = bytearray((tmp_path / "r.parquet").read_bytes())
    data[8:len(data) // 8] = b"\x55" * (len(data) // 8 - 8)  # the first column chunks, not the footer
    (tmp_path / "r.parquet").write_bytes(bytes(data))
    assert pq.read_metadata(tmp_path / "r.parquet").num_rows == 200  # the footer is intact
    with pytest.raises(DatasetError) as err:
        read_results(tmp_path / "r.parquet")
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'r.parquet'}: unreadable results file (") and "(None)" not in message
    assert message.count("\n") == 0 and len(message) > len(str(tmp_path / "r.parquet")) + 30
