"""Second reliability pass, bad input: every case is one line, exit 2, before any work, and leaves no
file behind (classes 1 "tracebacks", 2 "wrong results with exit 0" and 5 "accepted silently" of the
issue). Each case failed on the code before the fix (a traceback, a 0-row file, exit 0)."""

from __future__ import annotations

import json
import os
import time
import zipfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from qpbench_husky.bench.results import META_SESSIONS_KEY, ResultsStore
from qpbench_husky.closedloop.results import ClosedLoopStore
from reliability_support import cli, errors, one_error, results_row
from replay_support import box_qp, fake, run_cli, write_dataset, write_npz_run

SESSION = {"session_id": "s1", "environment": {}}


def _nothing_written(folder: Path, before: set[str]) -> None:
    assert {p.name for p in folder.iterdir()} == before, sorted(p.name for p in folder.iterdir())


# -- class 1: tracebacks -----------------------------------------------------------------------------

def test_a_recording_too_long_to_hold_in_memory_is_refused(capsys: pytest.CaptureFixture[str],
                                                            tmp_path: Path) -> None:
    code, _, err = cli(capsys, "simulate", "beam", "--duration", "3600", "--record", str(tmp_path / "run.gif"))
    one_error(code, err, 2, "3600 s at 30 fps is 108001 frames, above the 3000")
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("args, needle", [
    (["--latency", "recorded:"], "--latency recorded needs a results file"),
    (["--latency", "recorded: "], "--latency recorded needs a results file"),
    (["--duration", "1e9"], "duration must be a positive number of seconds, at most 3600, got 1000000000.0"),
    (["--duration", "nan"], "duration must be"),
    (["--timeout", "1e300"], "--timeout must be a positive number of seconds, at most 604800"),
    (["--seeds", "1000000000"], "seeds must be an integer >= 1 and <= 1000"),
    (["--period-ms", "1e300"], "period must be a positive number of milliseconds, at most 1000"),
    (["--workers", "100000"], "--workers must be >= 1 and <= 64"),
])
def test_closed_loop_option_values_are_refused_before_any_run(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                              args: list[str], needle: str) -> None:
    code, _, err = cli(capsys, "closed-loop", "--solvers", "quadprog", "--out", str(tmp_path / "r.parquet"),
                       "--no-progress", *args)
    one_error(code, err, 2, needle)
    _nothing_written(tmp_path, set())  # no 0-row results file, no lock


def _results_with(folder: Path, **bad: object) -> Path:
    """A replay results file in ``folder`` whose second row carries ``bad`` (written as a buggy or
    hostile tool would)."""
    folder.mkdir(exist_ok=True)
    return _written(ResultsStore(folder / "r.parquet"), [results_row("i0"), results_row("i1", **bad)])


def _written(store: ResultsStore, rows: list[dict]) -> Path:
    """``rows`` as the store's results file, unchecked (appending does not read; its part file is a
    whole results file, moved into place as a compaction would)."""
    store.append(rows, SESSION)
    (part,) = store.parts_dir.glob("part-*.parquet")
    part.rename(store.path)
    store.parts_dir.rmdir()
    return store.path


@pytest.mark.parametrize("command", ["report", "pick"])
@pytest.mark.parametrize("bad, column", [
    ({"runtime_median_s": -2e-4}, "runtime_median_s"), ({"first_call_s": float("inf")}, "first_call_s"),
    ({"primal_residual": -1.0}, "primal_residual"), ({"outcome": "great"}, "outcome"),
    ({"repeats": -3}, "repeats"), ({"mode": "lukewarm"}, "mode"),
])
def test_impossible_values_in_results_are_refused_naming_file_and_column(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, command: str, bad: dict, column: str) -> None:
    path = _results_with(tmp_path, **bad)
    extra = ["--out", str(tmp_path / "report")] if command == "report" else []
    code, out, err = cli(capsys, command, str(path), *extra)
    one_error(code, err, 2, str(path), f"column {column!r}", "at row 1")
    assert out == "" and not (tmp_path / "report").exists()


def _rewrite(path: Path, table: pa.Table, **meta: bytes) -> None:
    kv = dict(pq.read_metadata(path).metadata)
    kv.update({k.encode() if isinstance(k, str) else k: v for k, v in meta.items()})
    pq.write_table(table.replace_schema_metadata(kv), path)


def test_conflicting_duplicates_and_corrupt_sessions_are_refused(capsys: pytest.CaptureFixture[str],
                                                                 tmp_path: Path) -> None:
    path = _results_with(tmp_path)
    table = pq.read_table(path)
    twin = table.slice(0, 1).set_column(table.schema.get_field_index("outcome"), "outcome", pa.array(["failed"]))
    _rewrite(path, pa.concat_tables([table, twin]))  # two answers to one cell in one file
    code, _, err = cli(capsys, "pick", str(path))
    one_error(code, err, 2, str(path), "column 'outcome'", "row 2", "row 0 has the same key")
    path = _results_with(tmp_path / "sessions")
    _rewrite(path, pq.read_table(path), **{META_SESSIONS_KEY.decode(): b"{not json"})
    code, _, err = cli(capsys, "report", str(path), "--out", str(tmp_path / "rep"))
    one_error(code, err, 2, str(path), "corrupt session metadata")
    identical = _results_with(tmp_path / "same")
    table = pq.read_table(identical)
    _rewrite(identical, pa.concat_tables([table, table.slice(0, 1)]))  # a rewritten duplicate: harmless
    code, out, err = cli(capsys, "pick", str(identical), "--json")
    assert code == 0, err
    assert json.loads(out)["configurations"][0]["n_instances"] == 2


def test_closed_loop_results_with_a_negative_p99_are_refused(capsys: pytest.CaptureFixture[str],
                                                            tmp_path: Path) -> None:
    replay = _results_with(tmp_path)
    key = {"experiment": "run", "solver": "quadprog", "profile": "default", "formulation": "dense", "horizon": 5, "mode": "cold",
           "scenario": "beam", "thrust": True, "seed": 0, "latency": "off", "slowdown": 1.0, "period_ms": 10.0,
           "on_miss": "hold", "status": "ok", "survived": True}
    loop = _written(ClosedLoopStore(tmp_path / "cl.parquet"), [{**key, "solve_time_p99_s": -1e-4}])
    code, _, err = cli(capsys, "pick", str(replay), str(loop))
    one_error(code, err, 2, str(loop), "column 'solve_time_p99_s'")


def test_results_with_no_rows_are_named_not_reported_as_closed_loop_only(capsys: pytest.CaptureFixture[str],
                                                                        tmp_path: Path) -> None:
    empty = tmp_path / "r.parquet"
    ResultsStore(empty).compact(SESSION)
    code, _, err = cli(capsys, "report", str(empty), "--out", str(tmp_path / "rep"))
    one_error(code, err, 2, str(empty), "holds no rows")
    assert not (tmp_path / "rep").exists()


def test_campaign_files_that_are_not_utf8_or_hold_wrong_types(capsys: pytest.CaptureFixture[str],
                                                               tmp_path: Path) -> None:
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "d\xe9mo"\n[replay]\nout = "r.parquet"\n'.encode("latin-1"))
    code, _, err = cli(capsys, "campaign", str(bad))
    one_error(code, err, 2, str(bad), "not a UTF-8 text file (byte 0xe9")
    cases = {
        '[[closed_loop]]\nsolvers = ["quadprog"]\nduration_s = "abc"\nout = "cl.parquet"': "duration_s must be a number",
        '[[closed_loop]]\nsolvers = ["quadprog"]\nmax_push = "yes"\nout = "cl.parquet"': "max_push must be true or false",
        '[[closed_loop]]\nsolvers = ["quadprog"]\nseeds = 2.5\nout = "cl.parquet"': "seeds must be an integer",
        '[replay]\nout = "r.parquet"\n[[simulate]]\nscenario = "beam"\nlog = "l"\nhorizon = "5"': "horizon must be an integer",
        '[replay]\nout = "r.parquet"\nsolvers = 3': "solvers must be a string or a list of strings",
        '[replay]\nout = "r.parquet"\n[report]\nout = 7': "out must be a string",
        'descripton = "typo"\n[replay]\nout = "r.parquet"': "unknown keys ['descripton']",
    }
    for i, (body, needle) in enumerate(cases.items()):
        path = tmp_path / f"c{i}.toml"
        path.write_text(f'name = "x"\n{body}\n')
        code, _, err = cli(capsys, "campaign", str(path))
        one_error(code, err, 2, str(path), needle)


def _npz_of_zeros(path: Path, n: int) -> Path:
    """A qpsolvers .npz whose P is an n x n block of zeros, streamed (deflate shrinks it to ~0.1 %)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        with archive.open("P.npy", "w", force_zip64=True) as member:
            np.lib.format.write_array_header_1_0(member, {"descr": "<f8", "fortran_order": False, "shape": (n, n)})
            row = bytes(8 * n)
            for _ in range(n):
                member.write(row)
        with archive.open("q.npy", "w") as member:
            np.lib.format.write_array(member, np.ones(n))
    return path


def test_imported_problems_are_bounded_and_a_zero_p_is_convex(capsys: pytest.CaptureFixture[str],
                                                               tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    bomb = _npz_of_zeros(src / "BIG.npz", 3500)  # 100 kB on disk, 98 MB once expanded
    assert bomb.stat().st_size < 1_000_000
    started = time.perf_counter()
    code, out, err = cli(capsys, "import", str(src), "--out", str(tmp_path / "ds"))
    one_error(code, err, 2, str(bomb), "its arrays expand to 98 MB, above the 80 MB")
    assert time.perf_counter() - started < 10 and not (tmp_path / "ds").exists()  # nothing partial left
    assert "not created" in out
    bomb.unlink()
    np.savez(src / "WIDE.npz", P=np.zeros((2001, 2001)), q=np.zeros(2001))  # 32 MB: within bytes, not within n
    _npz_of_zeros(src / "LP.npz", 1500)  # a linear program: convex, checked without an eigensolver
    code, out, err = cli(capsys, "import", str(src), "--out", str(tmp_path / "ds"))
    one_error(code, err, 2, "WIDE.npz: 2001 variables, above the 2000")
    assert "1 problems imported" in out and "0 of them invalid" in out


# -- class 2: wrong results with exit 0 ----------------------------------------------------------------

@pytest.mark.parametrize("name, needle", [("nosuchmodule:solve", "cannot import module 'nosuchmodule'"),
                                          ("math:pi", "module 'math' has no function 'pi'"),
                                          ("nosuchsolver", "unknown solver 'nosuchsolver'")])
def test_closed_loop_and_replay_refuse_the_same_solver_names(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                             name: str, needle: str) -> None:
    code, _, err = cli(capsys, "closed-loop", "--solvers", name, "--duration", "0.5", "--out",
                       str(tmp_path / "cl.parquet"), "--no-progress")
    one_error(code, err, 2, needle)
    dataset = write_dataset(tmp_path / "ds", 1)
    code, _, err = cli(capsys, "replay", str(dataset), "--solvers", name, "--out", str(tmp_path / "r.parquet"))
    one_error(code, err, 2, needle)
    assert not list(tmp_path.glob("*.parquet")) and not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("args, needle", [
    (["--scenarios", "push", "--max-push", "--duration", "0.9"], "a 0.9 s run ends before the push does"),
    (["--scenarios", "push", "--max-push", "--duration", "1.3"], "ends before the push does (it acts from 1 s"),
    (["--scenarios", "beam", "--max-push"], "none of the scenarios beam has"),
    (["--scenarios", "beam,trot", "--push-force", "10"], "push force 10 N: none of the scenarios beam, trot"),
])
def test_searches_and_forces_must_act_in_the_runs(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                  args: list[str], needle: str) -> None:
    code, _, err = cli(capsys, "closed-loop", "--solvers", "quadprog", "--out", str(tmp_path / "cl.parquet"),
                       "--no-progress", *args)
    one_error(code, err, 2, needle)
    assert not any(tmp_path.iterdir())


def test_a_campaign_whose_runs_share_a_log_is_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('name = "x"\n[[simulate]]\nscenario = "beam"\nlog = "logs/a"\n[[simulate]]\nscenario = "push"\n'
                    'log = "logs/../logs/a"\n[replay]\nout = "r.parquet"\n')
    code, _, err = cli(capsys, "campaign", str(path))
    one_error(code, err, 2, "[[simulate]] entries 1 and 2 both log to logs/../logs/a")


# -- class 5: accepted silently -------------------------------------------------------------------------

def test_a_campaign_checks_every_output_before_its_first_step(capsys: pytest.CaptureFixture[str],
                                                              tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f'name = "x"\n[[simulate]]\nscenario = "beam"\nduration_s = 5.0\nlog = "{tmp_path}/log"\n'
                    '[replay]\nout = "/proc/r.parquet"\n')
    started = time.perf_counter()
    code, _, err = cli(capsys, "campaign", str(path), "--no-progress")
    one_error(code, err, 2, "--out /proc/r.parquet", "not writable")
    assert time.perf_counter() - started < 30  # refused at once, not after a 5 s walk
    assert not (tmp_path / "log").exists()
    path.write_text(f'name = "x"\n[[simulate]]\nscenario = "beam"\nlog = "{tmp_path}/log"\n'
                    f'[replay]\nout = "{tmp_path}/log/r.parquet"\n')
    code, _, err = cli(capsys, "campaign", str(path))
    one_error(code, err, 2, "[replay] out", "is inside the log")
    write_dataset(tmp_path / "log", 1)  # a complete log, but not of this step: never reused silently
    path.write_text(f'name = "x"\n[[simulate]]\nscenario = "beam"\nlog = "{tmp_path}/log"\n[replay]\nout = "r.parquet"\n')
    code, _, err = cli(capsys, "campaign", str(path))
    one_error(code, err, 2, "holds a complete log, but it was not logged by a simulate step")


def test_import_names_every_entry_it_cannot_read_and_never_blocks_on_a_fifo(tmp_path: Path) -> None:
    src = write_npz_run(tmp_path / "src", [box_qp(np.array([0.5, 2.0]))[0]])  # STEP0.npz, the good one
    (src / "LOOP1.npz").symlink_to(src / "LOOP2.npz")
    (src / "LOOP2.npz").symlink_to(src / "LOOP1.npz")
    os.mkfifo(src / "FIFO.npz")
    (src / "NULL.npz").symlink_to("/dev/null")
    (src / "DIR.npz").mkdir()
    proc = run_cli("import", str(src), "--out", str(tmp_path / "ds"), timeout_s=60)
    lines = errors(proc.stderr)
    assert proc.returncode == 2 and len(lines) == 5, proc.stderr
    said = "\n".join(lines)
    for needle in ("DIR.npz: not a problem file: it is a directory", "FIFO.npz: not a problem file: it is a FIFO",
                   "NULL.npz: not a problem file: it is a device", "LOOP1.npz: unreadable (a symbolic link loop)",
                   "LOOP2.npz: unreadable (a symbolic link loop)"):
        assert needle in said, said
    assert "1 problems imported" in proc.stdout
    out = tmp_path / "r.parquet"  # the replay reads a folder of .npz files with the same loader
    proc = run_cli("replay", str(src), "--solvers", "quadprog", "--out", str(out), "--no-reference", "--no-progress",
                   timeout_s=120)
    assert proc.returncode == 0, proc.stderr
    from qpbench_husky.bench.results import read_results

    outcomes = read_results(out)[0].set_index("instance_id")["outcome"].to_dict()
    assert outcomes == {"STEP0": "solved", **{k: "invalid-input" for k in ("DIR", "FIFO", "NULL", "LOOP1", "LOOP2")}}


def test_recorded_latency_from_a_dataset_names_the_latency_option(capsys: pytest.CaptureFixture[str],
                                                                  tmp_path: Path) -> None:
    dataset = write_dataset(tmp_path / "ds", 1)
    for source, needle in ((dataset, "is a directory, not a results file"),
                           (dataset / "chunk-000000.parquet", "not a qpbench-husky results file")):
        code, _, err = cli(capsys, "closed-loop", "--solvers", "quadprog", "--latency", f"recorded:{source}",
                           "--out", str(tmp_path / "cl.parquet"), "--no-progress")
        line = one_error(code, err, 2, f"--latency recorded:{source}", needle)
        assert "--out" not in line


def test_export_of_a_filter_that_matches_nothing(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    dataset = write_dataset(tmp_path / "ds", 2)
    code, _, err = cli(capsys, "export", str(dataset), str(tmp_path / "npz"), "--scenario", "nosuch")
    one_error(code, err, 2, f"no instance of {dataset} matches --scenario nosuch", "nothing exported")
    assert not (tmp_path / "npz").exists()


def test_replay_of_a_solver_returning_a_non_array_is_failed_not_crashed(tmp_path: Path) -> None:
    from qpbench_husky.bench.results import read_results

    dataset = write_dataset(tmp_path / "ds", 2)
    out = tmp_path / "r.parquet"
    proc = run_cli("replay", str(dataset), "--solvers", f"{fake('text_x')},{fake('not_a_solution')}", "--out",
                   str(out), "--no-reference", "--repeats", "1", "--max-repeats", "1", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    df = read_results(out)[0].set_index("solver")
    assert set(df["outcome"]) == {"failed"}
    assert df.loc[fake("text_x"), "error"].iloc[0] == "the solver's x is not a vector of numbers (str)"
    assert df.loc[fake("not_a_solution"), "error"].iloc[0] == "the solver returned a list, not a qpsolvers.Solution"


def test_the_controller_fails_a_solve_that_returns_no_answer() -> None:
    from qpbench_husky.controller.solve import solve_checked
    from replay_support import box_qp

    problem = box_qp(np.array([0.5, 2.0]))[0]
    for name, why in ((fake("text_x"), "not a vector of numbers"), (fake("not_a_solution"), "not a qpsolvers.Solution")):
        outcome = solve_checked(problem, name)
        assert outcome.status == "failed" and why in outcome.error
