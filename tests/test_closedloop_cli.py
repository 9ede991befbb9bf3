"""Points 2, 6, 7, 11 through the command line: rows, resume, logs, crash and timeout containment,
Dask, the results file's metadata, and one-line errors (exit 2) for bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from qpbench_husky.closedloop.benchmark import Grid, expand, run_closed_loop
from qpbench_husky.closedloop.results import read_closed_loop_results

TESTS_DIR = Path(__file__).resolve().parent
FAST = ("--scenarios", "trot", "--duration", "0.3", "--no-progress")


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join(p for p in (str(TESTS_DIR), os.environ.get("PYTHONPATH")) if p)}
    entry = "from qpbench_husky.cli.main import console_main; console_main()"
    return subprocess.run([sys.executable, "-c", entry, "closed-loop", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args, message", [
    (("--solvers", "nosuchsolver"), "unknown solver 'nosuchsolver'"),
    (("--scenarios", "moon"), "unknown scenario 'moon'"),
    (("--settings", "best"), "unknown profile 'best'"),
    (("--slowdown", "0"), "slowdown must be a positive number"),
    (("--latency", "fixed:-1"), "fixed:MS needs a non-negative number"),
    (("--latency", "sometimes"), "unknown latency 'sometimes'"),
    (("--seeds", "0"), "seeds must be an integer >= 1"),
    (("--formulations", "diagonal"), "unknown formulation 'diagonal'"),
    (("--thrust", "maybe"), "--thrust: 'maybe' is not on or off"),
    (("--workers", "0"), "--workers must be >= 1"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    proc = _cli("--solvers", "quadprog", *FAST, *args, "--out", str(tmp_path / "r.parquet"))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "r.parquet").exists()


def test_an_unwritable_out_is_one_line_and_exit_2(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = _cli("--solvers", "quadprog", *FAST, "--out", str(blocker / "r.parquet"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "--out" in proc.stderr and "not a directory" in proc.stderr
    readonly = tmp_path / "ro"
    readonly.mkdir()
    readonly.chmod(0o500)
    try:
        if os.access(readonly, os.W_OK) and os.geteuid() == 0:
            pytest.skip("root writes anywhere")
        proc = _cli("--solvers", "quadprog", *FAST, "--out", str(readonly / "r.parquet"))
        assert proc.returncode == 2 and "not writable" in proc.stderr
    finally:
        readonly.chmod(0o700)


def test_a_run_writes_rows_resumes_and_logs_each_run(tmp_path: Path) -> None:
    out, logs = tmp_path / "r.parquet", tmp_path / "logs"
    proc = _cli("--solvers", "quadprog,daqp", "--thrust", "on,off", *FAST, "--out", str(out), "--log", str(logs),
                "--json", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["summary"]["planned"] == 4 and doc["summary"]["ok"] == 4 and len(doc["rows"]) == 4
    assert {(r["solver"], r["thrust"]) for r in doc["rows"]} == {(s, t) for s in ("quadprog", "daqp")
                                                                  for t in (True, False)}
    assert all(r["backend"] == "process" and r["n_workers"] == 2 for r in doc["rows"])
    # one instance-log dataset per run, named by its configuration, with every MPC step
    from qpbench_husky.log.reader import open_dataset

    names = sorted(p.name for p in logs.iterdir())
    assert len(names) == 4 and "run_trot_quadprog_default_dense_cold_nothrust_seed0" in names
    assert len(open_dataset(logs / names[0])) == 30
    # the file: kind, schema version, sessions with environment metadata
    meta = pq.read_metadata(out).metadata
    assert meta[b"qpbench_husky.kind"] == b"closed-loop-results"
    assert meta[b"qpbench_husky.schema_version"] == b"1"
    session = json.loads(meta[b"qpbench_husky.sessions"])[0]
    assert "environment" in session and session["options"]["solvers"] == "quadprog,daqp"
    # the same command again resumes: nothing left to run
    again = json.loads(_cli("--solvers", "quadprog,daqp", "--thrust", "on,off", *FAST, "--out", str(out),
                            "--json").stdout)
    assert again["summary"]["planned"] == 0 and again["summary"]["skipped"] == 4 and len(again["rows"]) == 4


def test_a_segfault_and_a_hang_in_the_loop_are_contained(tmp_path: Path) -> None:
    out = tmp_path / "r.parquet"
    proc = _cli("--solvers", "replay_fake_solvers:segfault,replay_fake_solvers:hang,quadprog", *FAST,
                "--timeout", "3", "--workers", "1", "--no-reference", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    rows = {r["solver"]: r for r in json.loads(proc.stdout)["rows"]}
    assert rows["replay_fake_solvers:segfault"]["status"] == "crashed"
    assert "SIGSEGV" in rows["replay_fake_solvers:segfault"]["error"]
    assert rows["replay_fake_solvers:hang"]["status"] == "timeout"
    assert rows["quadprog"]["status"] == "ok" and rows["quadprog"]["survived"] is True


def test_recorded_latency_resimulates_the_measured_run(tmp_path: Path) -> None:
    first = tmp_path / "measured.parquet"
    proc = _cli("--solvers", "quadprog", *FAST, "--latency", "measured", "--slowdown", "20", "--out", str(first))
    assert proc.returncode == 0, proc.stderr
    second = tmp_path / "recorded.parquet"
    proc = _cli("--solvers", "quadprog", *FAST, "--latency", f"recorded:{first}", "--out", str(second))
    assert proc.returncode == 0, proc.stderr
    a, b = read_closed_loop_results(first)[0].iloc[0], read_closed_loop_results(second)[0].iloc[0]
    assert b["latency"] == "recorded" and list(a["latency_s"]) == list(b["latency_s"])
    assert list(a["trace_y_m"]) == list(b["trace_y_m"]) and list(a["trace_roll_rad"]) == list(b["trace_roll_rad"])
    assert a["n_workers"] == 1  # measured latency runs on one worker by default


def test_a_dask_local_cluster_runs_the_grid(tmp_path: Path) -> None:
    import distributed  # a required dependency: missing, it fails the test
    configs = expand(Grid(solvers=("quadprog", "daqp"), scenarios=("trot",), duration_s=0.2, reference=False))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        summary = run_closed_loop(configs, tmp_path / "r.parquet", scheduler=cluster.scheduler_address)
    assert summary["ok"] == 2 and summary["backend"] == "dask"
    df, _ = read_closed_loop_results(tmp_path / "r.parquet")
    assert set(df["backend"]) == {"dask"} and df["survived"].all() and (df["worker_pid"] != os.getpid()).all()
    # The in-process cluster's threads are gone and their run children with them; closing the kept
    # workers (atexit does it) reaps those children instead of leaving them to interpreter exit.
    from qpbench_husky.closedloop import execute

    procs = [w._proc for w in execute._DASK_WORKERS.workers() if w._proc is not None]
    assert procs and {p.pid for p in procs} <= set(df["worker_pid"])
    execute._DASK_WORKERS.close()
    assert not execute._DASK_WORKERS.workers() and all(p.returncode is not None for p in procs)
