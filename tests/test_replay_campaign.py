"""Replay campaigns end to end: outcomes, residuals, validation first, warm vs cold, resume, scale-out."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from qpbench_husky.bench.plan import CampaignConfig, cell_order
from qpbench_husky.bench.profiles import PROFILES
from qpbench_husky.bench.replay import replay
from qpbench_husky.bench.results import KEY_COLUMNS, read_results
from qpbench_husky.bench.timing import RepeatPolicy
from replay_support import FOREIGN_DIR, box_qp, env_with_fakes, fake, run_cli, write_npz_run

FAST = RepeatPolicy(min_repeats=3, min_total_s=0.0, max_repeats=3)
C_VECTORS = [np.array([0.5, 2.0, -1.0]), np.array([3.0, 0.2, 0.9]), np.array([-0.4, 1.5, 1.5])]


@pytest.fixture(autouse=True)
def _fakes_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONPATH", env_with_fakes()["PYTHONPATH"])


@pytest.fixture
def box_run(tmp_path: Path) -> Path:
    return write_npz_run(tmp_path / "box", [box_qp(c)[0] for c in C_VECTORS])


def _config(solvers: tuple[str, ...], **kw: object) -> CampaignConfig:
    return CampaignConfig(solvers=solvers, policy=FAST, **kw)  # type: ignore[arg-type]


def test_outcomes_and_residuals_on_qps_with_known_solutions(box_run: Path, tmp_path: Path) -> None:
    solvers = ("quadprog", fake("wrong_but_found"), fake("nan_but_found"), fake("segfault"), fake("hang"))
    # low_accuracy (tolerance 1e-3): at the default profile's tolerance of 1 an error of 0.1 passes
    report = replay([box_run], _config(solvers, timeout_s=0.5, profiles=("low_accuracy",)), tmp_path / "r.parquet")
    df, sessions = read_results(tmp_path / "r.parquet")
    assert len(df) == 3 * len(solvers) and report.n_rows_written == len(df)
    by = {(r.instance_id, r.solver): r for r in df.itertuples()}
    for k, c in enumerate(C_VECTORS):
        _, x_star, _ = box_qp(c)
        exact = by[(f"STEP{k}", "quadprog")]
        assert exact.outcome == "solved" and exact.found
        np.testing.assert_allclose(exact.x, x_star, atol=1e-12)
        assert exact.primal_residual < 1e-12 and exact.dual_residual < 1e-12 and exact.duality_gap < 1e-12
        assert exact.cost == pytest.approx(0.5 * x_star @ x_star - c @ x_star, abs=1e-12)
        assert exact.reference_cost == pytest.approx(exact.cost, abs=1e-7)
        assert abs(exact.cost_error) < 1e-7
        assert exact.repeats == 3 and exact.runtime_min_s <= exact.runtime_median_s
        wrong = by[(f"STEP{k}", fake("wrong_but_found"))]
        assert wrong.found and wrong.outcome == "inaccurate" and wrong.primal_residual > 0.05
        nan = by[(f"STEP{k}", fake("nan_but_found"))]
        assert nan.found and nan.outcome == "failed"  # found but NaN: invalid output
        crash = by[(f"STEP{k}", fake("segfault"))]
        assert crash.outcome == "crashed" and "SIGSEGV" in crash.error
        hang = by[(f"STEP{k}", fake("hang"))]
        assert hang.outcome == "timeout"
    # environment and execution are recorded
    (session,) = sessions
    assert session["environment"]["packages"]["qpsolvers"] == qpsolvers.__version__
    assert session["execution"] == {"backend": "local", "n_workers": 1, "scheduler": None, "timing": True}
    assert session["worker_thread_env"]["OPENBLAS_NUM_THREADS"] == "1"
    assert session["environment"]["cpu_count"] >= 1 and "git_commit" in session["environment"]
    assert session["timer"]["min_step_s"] > 0 and session["timer"]["harness_overhead_s"] >= 0
    assert set(df["backend"]) == {"local"}
    # cells of one instance ran in the seeded random order drawn for that instance. The dataset label
    # is the run's path, so the draw differs between test runs: compare with the draw, not with a
    # fixed expectation (three draws of 5! orders can coincide, 1 run in 14 400)
    for k in range(3):
        rows = df[df.instance_id == f"STEP{k}"].sort_values("order_in_instance")
        drawn = cell_order(str(rows["dataset"].iloc[0]), f"STEP{k}", 0, len(solvers))
        assert tuple(rows["solver"]) == tuple(solvers[i] for i in drawn)
        assert list(rows["order_in_instance"]) == list(range(len(solvers)))


def test_cell_orders_differ_between_instances_of_one_dataset() -> None:
    orders = {tuple(cell_order("box", f"STEP{k}", 0, 5)) for k in range(20)}
    assert len(orders) > 10  # 20 draws of 5! = 120 orders: a fixed order would give 1
    assert tuple(cell_order("box", "STEP3", 0, 5)) == tuple(cell_order("box", "STEP3", 0, 5))
    assert sorted(cell_order("box", "STEP3", 7, 5)) == list(range(5))


def test_invalid_instances_are_recorded_and_never_sent_to_a_solver(tmp_path: Path) -> None:
    good, _, _ = box_qp(C_VECTORS[0])
    bad = qpsolvers.Problem(np.array([[1.0, 2.0], [0.0, 1.0]]), np.array([1.0, np.nan]))  # asymmetric, NaN
    run = write_npz_run(tmp_path / "mixed", [good, bad])
    replay([run], _config((fake("segfault"),), reference=False), tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    rows = df.set_index("instance_id")
    assert rows.loc["STEP0", "outcome"] == "crashed"  # valid: it reached the (crashing) solver
    assert rows.loc["STEP1", "outcome"] == "invalid-input"  # invalid: the solver never ran
    assert "symmetric" in rows.loc["STEP1", "validation_errors"]
    assert "q has 1 non-finite" in rows.loc["STEP1", "validation_errors"]


def test_warm_start_is_the_previous_solution_and_changes_nothing_else(tmp_path: Path) -> None:
    run = write_npz_run(tmp_path / "box", [box_qp(c)[0] for c in C_VECTORS])
    replay([run], _config(("quadprog", fake("echo_initvals")), modes=("cold", "warm"), reference=False),
           tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    rows = {(r.instance_id, r.solver, r.mode): r for r in df.itertuples()}
    for k in range(3):
        cold, warm = rows[(f"STEP{k}", "quadprog", "cold")], rows[(f"STEP{k}", "quadprog", "warm")]
        assert cold.warm_start == "none"
        assert warm.warm_start == ("cold-no-previous" if k == 0 else "unshifted-layout-unknown")
        # quadprog ignores initvals: the answers must be bit-identical
        np.testing.assert_array_equal(cold.x, warm.x)
        echo_cold = rows[(f"STEP{k}", fake("echo_initvals"), "cold")]
        echo_warm = rows[(f"STEP{k}", fake("echo_initvals"), "warm")]
        assert echo_cold.status_text == "none"
        if k == 0:
            assert echo_warm.status_text == "none"
        else:
            prev = rows[(f"STEP{k - 1}", fake("echo_initvals"), "warm")].x
            assert echo_warm.status_text == ",".join(f"{v:.6g}" for v in prev)
            assert echo_warm.warm_from_instance == f"STEP{k - 1}"


def test_resumed_sequence_warm_starts_from_the_recorded_previous_solution(tmp_path: Path) -> None:
    run = write_npz_run(tmp_path / "box", [box_qp(c)[0] for c in C_VECTORS])
    cfg = _config((fake("echo_initvals"),), modes=("warm",), reference=False)
    replay([run], cfg, tmp_path / "r.parquet", limit=2)  # an interrupted sequence: steps 0 and 1 only
    report = replay([run], cfg, tmp_path / "r.parquet")
    assert report.n_rows_written == 1
    df, _ = read_results(tmp_path / "r.parquet")
    rows = df.set_index("instance_id")
    assert rows.loc["STEP2", "warm_from_instance"] == "STEP1"
    assert rows.loc["STEP2", "status_text"] == ",".join(f"{v:.6g}" for v in rows.loc["STEP1", "x"])
    assert rows.loc["STEP2", "session_id"] != rows.loc["STEP1", "session_id"]


def test_shifted_warm_start_on_a_logged_dataset(tmp_path: Path) -> None:
    from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
    from qpbench_husky.log.writer import InstanceLogger

    rng = np.random.default_rng(5)
    with InstanceLogger(tmp_path / "ds", {"seed": 5}, fsync=False) as logger:
        for k in range(4):
            problem = mpc_shaped_problem(rng, "dense")
            # all legs in stance, thrust on: u_k occupies entries 16k..16k+15 (n = 80), as the
            # controller's layout says for this schedule
            meta = dataclasses.replace(mpc_step_meta(rng, k, run_id="r1"), contact_schedule=np.ones((5, 4), bool),
                                       first_input_index=np.arange(16))
            logger(problem, solved_outcome(problem, rng), meta)
    replay([tmp_path / "ds"], _config(("quadprog", "osqp"), modes=("cold", "warm")), tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    assert set(df["outcome"]) == {"solved"}
    warm = df[(df["mode"] == "warm")].sort_values("step_index")
    assert list(warm[warm.solver == "osqp"]["warm_start"]) == ["cold-no-previous"] + ["shifted"] * 3
    assert set(df["run_id"]) == {"r1"} and set(df["contact_mask"]) == {"1111"}
    # |delta u_0| against the reference is in newtons and tiny for an exact solver
    assert (df[df.solver == "quadprog"]["first_input_error_n"] < 1e-5).all()
    cold = df[df["mode"] == "cold"].set_index(["instance_id", "solver"])
    for r in warm.itertuples():
        np.testing.assert_allclose(r.x, cold.loc[(r.instance_id, r.solver), "x"], atol=1e-2)


def test_rerun_resumes_and_skips_finished_cells(box_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.parquet"
    first = replay([box_run], _config(("quadprog",), reference=False), out)
    assert first.n_rows_written == 3
    again = replay([box_run], _config(("quadprog",), reference=False), out)
    assert again.n_rows_written == 0 and again.n_cells_skipped == 3
    more = replay([box_run], _config(("quadprog", "daqp"), reference=False), out)
    assert more.n_rows_written == 3  # only daqp's cells are new
    df, sessions = read_results(out)
    assert len(df) == 6 and len(sessions) == 3
    assert not df.duplicated(list(KEY_COLUMNS)).any()


def test_resume_after_sigkill_of_the_replay_process(tmp_path: Path) -> None:
    n = 250  # 20 ms each: ~5 s of work, the first part file is written after 2 s
    run = write_npz_run(tmp_path / "many", [box_qp(np.array([0.1 * k, 2.0]))[0] for k in range(n)])
    out = tmp_path / "r.parquet"
    args = ["replay", str(run), "--solvers", fake("slow_quadprog"), "--out", str(out), "--no-timing", "--no-reference",
            "--no-progress"]
    code = "from qpbench_husky.cli.main import console_main; console_main()"
    proc = subprocess.Popen([sys.executable, "-c", code, *args], env=env_with_fakes(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    parts = out.with_name(out.name + ".parts")
    deadline = time.monotonic() + 60
    while not (parts.is_dir() and any(parts.glob("part-*.parquet"))):
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        assert time.monotonic() < deadline, "no part file written within 60 s"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    df_partial, _ = read_results(out)
    assert 0 < len(df_partial) < n  # killed mid-way, with some rows safely on disk
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    df, sessions = read_results(out)
    assert len(df) == n and not df.duplicated(list(KEY_COLUMNS)).any()
    assert set(df["outcome"]) == {"solved"}
    assert len(set(df["session_id"])) == 2 and len(sessions) == 2
    assert not list(tmp_path.glob(".*.tmp")) and not parts.exists()


@pytest.mark.parametrize(("args", "message"), [
    (["--solvers", "nosuch"], "unknown solver 'nosuch'"),
    (["--solvers", "no_such_module:solve"], "cannot import module 'no_such_module'"),
    (["--solvers", "replay_fake_solvers:no_such_function"], "has no function 'no_such_function'"),
    (["--settings", "fast"], "unknown profile 'fast'"),
    (["--modes", "lukewarm"], "unknown mode 'lukewarm'"),
    (["--paths", "cuda"], "unknown path 'cuda'"),
    (["--timeout", "-1"], "--timeout must be a positive"),
    (["--workers", "0"], "--workers must be >= 1"),
])
def test_bad_input_is_one_line_exit_2(box_run: Path, tmp_path: Path, args: list[str], message: str) -> None:
    res = run_cli("replay", str(box_run), "--out", str(tmp_path / "r.parquet"), *args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in res.stderr


def test_missing_dataset_is_one_line_exit_2(tmp_path: Path) -> None:
    res = run_cli("replay", str(tmp_path / "nope"), "--out", str(tmp_path / "r.parquet"))
    assert res.returncode == 2 and "no such file or directory" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_unreadable_dataset_is_reported_after_the_readable_ones_are_replayed(box_run: Path, tmp_path: Path) -> None:
    res = run_cli("replay", str(box_run), str(tmp_path / "nope"), "--solvers", "quadprog", "--out",
                  str(tmp_path / "r.parquet"), "--no-progress", "--no-reference")
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "1 of 2 datasets not replayed" in lines[0] and "nope" in lines[0]
    df, _ = read_results(tmp_path / "r.parquet")
    assert len(df) == 3 and set(df["outcome"]) == {"solved"}


def test_report_option_writes_the_report_of_the_results_in_the_same_run(box_run: Path, tmp_path: Path) -> None:
    out, report_dir = tmp_path / "r.parquet", tmp_path / "rep"
    res = run_cli("replay", str(box_run), "--solvers", "quadprog,daqp", "--out", str(out), "--report", str(report_dir),
                  "--no-progress", "--no-reference")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert lines[-2] == f"report: {report_dir / 'report.md'}, {report_dir / 'report.html'}"
    assert lines[-1].startswith("pick: ")  # the lines `qpbench-husky report` prints, after the replay's table
    md = (report_dir / "report.md").read_text()
    df, _ = read_results(out)
    assert len(df) == 6 and "From `r.parquet` (replay-results): 6 replay cells on 3 MPC QP instances" in md
    assert "daqp" in md and "quadprog" in md and (report_dir / "report.html").stat().st_size > 0
    # --json: the replay's summary carries the report's
    res = run_cli("replay", str(box_run), "--solvers", "quadprog,daqp", "--out", str(out), "--report", str(report_dir),
                  "--no-progress", "--no-reference", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["n_rows_written"] == 0 and doc["report"]["report_md"] == str(report_dir / "report.md")


@pytest.mark.parametrize("name", ["report.md", "page.html", "a_file"])
def test_bad_report_dir_is_refused_before_any_cell_runs(box_run: Path, tmp_path: Path, name: str) -> None:
    target = tmp_path / name
    if name == "a_file":
        target.write_text("not a directory")
    res = run_cli("replay", str(box_run), "--solvers", "quadprog", "--out", str(tmp_path / "r.parquet"),
                  "--report", str(target), "--no-progress")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"qpbench-husky: error: --report {target}:")
    assert not (tmp_path / "r.parquet").exists()  # refused before the replay, not after it


def test_report_option_reports_the_readable_datasets_when_one_is_unreadable(box_run: Path, tmp_path: Path) -> None:
    res = run_cli("replay", str(box_run), str(tmp_path / "nope"), "--solvers", "quadprog", "--out",
                  str(tmp_path / "r.parquet"), "--report", str(tmp_path / "rep"), "--no-progress", "--no-reference")
    assert res.returncode == 2 and "1 of 2 datasets not replayed" in res.stderr
    assert (tmp_path / "rep" / "report.md").exists() and "report: " in res.stdout


def test_cli_json_summary(box_run: Path, tmp_path: Path) -> None:
    res = run_cli("replay", str(box_run), "--solvers", "quadprog,daqp", "--settings", "default,high_accuracy",
                  "--out", str(tmp_path / "r.parquet"), "--json", "--no-progress")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["n_rows_written"] == 12 and doc["sgm_shift_s"] == 1e-5
    entries = {(e["solver"], e["profile"]): e for e in doc["solvers"]}
    assert set(entries) == {(s, p) for s in ("quadprog", "daqp") for p in ("default", "high_accuracy")}
    for e in entries.values():
        assert e["outcomes"]["solved"] == 3 and e["success_rate"] == 1.0
        rt = e["runtime_s"]
        assert 0 < rt["median"] <= rt["p90"] <= rt["p99"] <= rt["max"] < 0.1


def test_parallel_workers_give_the_same_answers(tmp_path: Path) -> None:
    run = write_npz_run(tmp_path / "box", [box_qp(np.array([0.3 * k, 2.0, -0.5]))[0] for k in range(12)])
    cfg = CampaignConfig(solvers=("quadprog", "osqp"), timing=False, chunk_size=3, reference=False)
    replay([run], cfg, tmp_path / "serial.parquet")
    report = replay([run], cfg, tmp_path / "parallel.parquet", n_workers=2)
    assert report.session["execution"]["n_workers"] == 2
    a, _ = read_results(tmp_path / "serial.parquet")
    b, _ = read_results(tmp_path / "parallel.parquet")
    a = a.set_index(["instance_id", "solver"]).sort_index()
    b = b.set_index(["instance_id", "solver"]).sort_index()
    assert list(a.index) == list(b.index) and list(a["outcome"]) == list(b["outcome"])
    for x_a, x_b in zip(a["x"], b["x"]):
        np.testing.assert_array_equal(x_a, x_b)
    assert b["worker_pid"].nunique() == 2 and set(b["timed"]) == {False}


def test_dask_scheduler_runs_the_same_work(box_run: Path, tmp_path: Path) -> None:
    import distributed  # a required dependency: missing, it fails the test
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        report = replay([box_run], _config(("quadprog", fake("segfault")), timing=False), tmp_path / "r.parquet",
                        scheduler=cl.scheduler_address)
    df, sessions = read_results(tmp_path / "r.parquet")
    assert len(df) == 6 and set(df["backend"]) == {"dask"}
    assert set(df[df.solver == "quadprog"]["outcome"]) == {"solved"}
    assert set(df[df.solver != "quadprog"]["outcome"]) == {"crashed"}  # contained on the Dask worker too
    assert sessions[0]["execution"]["scheduler"] == cl.scheduler_address
    assert report.session["execution"]["n_dask_workers"] == 1


def test_unreachable_scheduler_is_one_line_exit_2(box_run: Path, tmp_path: Path) -> None:
    res = run_cli("replay", str(box_run), "--solvers", "quadprog", "--out", str(tmp_path / "r.parquet"),
                  "--scheduler", "tcp://127.0.0.1:9", "--no-progress")
    assert res.returncode == 2 and "cannot connect" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(not FOREIGN_DIR.is_dir(), reason="../shared/foreign/ not present")
def test_foreign_problems_replay(tmp_path: Path) -> None:
    solvers = tuple(qpsolvers.available_solvers)
    report = replay([FOREIGN_DIR], CampaignConfig(solvers=solvers, timing=False), tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    assert len(df) == 30 * len(solvers) and report.n_cells_planned == len(df)
    assert df["reference_cost"].notna().all()
    assert df["first_input_error_n"].isna().all()  # no input layout in foreign files
    assert set(df["reference_status"]) == {"agreed"}
    # Three solvers cannot take this set, each for a reason its rows record (findings, not part of the
    # bound): ECOS (installed with cvxpygen, the source of QOCO's C code) reports most of them as not
    # solved through qpsolvers' SOCP reformulation; HPIPM's OCP interface finds no stages (no equality
    # rows: no dynamics to read them from); qpSWIFT stops at its iteration limit on every one, as each
    # has two all-zero rows in G (it solves all 30 with those rows removed).
    unfit = {"ecos", "hpipm_ocp", "qpswift"}
    assert (df[~df.solver.isin(unfit)]["outcome"] == "solved").mean() > 0.9
    if "hpipm_ocp" in solvers:
        assert df[df.solver == "hpipm_ocp"]["error"].str.contains("NotAnOcpError").all()
    if "qpswift" in solvers:
        assert (df[df.solver == "qpswift"]["status_text"] == "maximum iterations reached").all()
    # active-set and interior-point solvers at their defaults reach the reference cost; ADMM ones
    # (OSQP, SCS) and ProxQP stop at looser default tolerances, which the default profile accepts
    for solver in ("quadprog", "daqp", "clarabel", "piqp"):
        rows = df[df.solver == solver]
        assert (rows["outcome"] == "solved").all(), rows[["instance_id", "outcome"]]
        assert (rows["cost_error"].abs() < 1e-6).all()


def test_native_path_sets_up_once_per_run_and_agrees_with_qpsolvers(tmp_path: Path) -> None:
    from qpbench_husky.log.synthetic import mpc_shaped_problem

    rng = np.random.default_rng(2)
    base = mpc_shaped_problem(rng, "dense")
    # same matrices, new q and h each step: what an MPC with a fixed contact phase logs
    steps = [qpsolvers.Problem(base.P, rng.standard_normal(base.q.size), base.G, base.h + rng.random(base.h.size),
                               None, None, base.lb, base.ub) for _ in range(5)]
    run = write_npz_run(tmp_path / "fixed", steps)
    replay([run], _config(("osqp", "quadprog"), paths=("qpsolvers", "native"), profiles=("high_accuracy",)),
           tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    assert set(df["outcome"]) == {"solved"}
    native = df[df.path == "native"].sort_values("step_index")
    for solver in ("osqp", "quadprog"):
        rows = native[native.solver == solver]
        assert list(rows["native_setup"]) == [True, False, False, False, False]  # set up once, then updated
        assert rows["setup_time_s"].iloc[0] > 0 and rows["setup_time_s"].iloc[1:].isna().all()
        assert set(rows["native_update_kind"].iloc[1:]) == {"vectors"}
    ref = df[df.path == "qpsolvers"].set_index(["instance_id", "solver"])
    for r in native.itertuples():
        np.testing.assert_allclose(r.x, ref.loc[(r.instance_id, r.solver), "x"], atol=1e-5)


def test_infeasible_problem_is_reported_infeasible_not_solved(tmp_path: Path) -> None:
    # x_0 <= -1 and x_0 >= 1: no feasible point (valid data, so it reaches the solvers)
    problem = qpsolvers.Problem(np.eye(2), np.zeros(2), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]))
    run = write_npz_run(tmp_path / "inf", [problem])
    replay([run], _config(("osqp", "proxqp", "quadprog")), tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    rows = df.set_index("solver")
    assert rows.loc["osqp", "outcome"] == "infeasible-reported" and rows.loc["osqp", "reported_infeasible"]
    assert rows.loc["proxqp", "outcome"] == "infeasible-reported"
    assert rows.loc["quadprog", "outcome"] in ("failed", "infeasible-reported")
    assert set(df["reference_status"]) == {"infeasible"}


def test_profile_independent_solver_is_timed_once_and_rows_say_so(box_run: Path, tmp_path: Path) -> None:
    """quadprog takes no tolerance parameter: one timed run per instance serves all four profiles,
    each row classified at its own tolerance; osqp's settings differ by profile, so every row is its
    own measurement. Adaptive repeats record the confidence interval reached."""
    config = CampaignConfig(solvers=("quadprog", "osqp"), profiles=("default", "low_accuracy", "mid_accuracy",
                                                                      "high_accuracy"),
                            policy=RepeatPolicy(min_repeats=5, max_repeats=50, ci_rel=0.02, max_total_s=1.0),
                            reference=False)
    replay([box_run], config, tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    assert len(df) == 3 * 2 * 4
    for instance_id, rows in df[df.solver == "quadprog"].groupby("instance_id"):
        own = rows[rows.timing_shared_with.isna()]
        assert len(own) == 1, instance_id
        shared = rows[rows.timing_shared_with.notna()]
        assert set(shared.timing_shared_with) == set(own.profile)
        assert (shared.runtime_median_s == own.runtime_median_s.iloc[0]).all()
        assert sorted(rows.tolerance) == sorted(PROFILES[p].tolerance for p in rows.profile)
        assert set(rows.outcome) == {"solved"}
    assert df[df.solver == "osqp"].timing_shared_with.isna().all()
    timed = df[df.timing_shared_with.isna()]
    assert (timed.repeats >= 5).all() and (timed.repeats <= 50).all()
    assert ((timed.runtime_ci_rel <= 0.02) | (timed.repeats == 50)).all()


def test_solver_ignoring_warm_starts_is_timed_once_for_both_modes(box_run: Path, tmp_path: Path) -> None:
    """quadprog ignores initvals on both paths: per instance one timed run serves its cold and warm
    rows (native: one backend object, updated once per instance); DAQP uses the warm start, so each
    of its rows is its own measurement. Shared rows name the profile and mode measured."""
    config = CampaignConfig(solvers=("quadprog", "daqp"), modes=("cold", "warm"), paths=("qpsolvers", "native"),
                            policy=FAST, reference=False)
    replay([box_run], config, tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    assert len(df) == 3 * 2 * 2 * 2 and set(df.outcome) == {"solved"}
    for (_, path), rows in df[df.solver == "quadprog"].groupby(["instance_id", "path"]):
        own = rows[rows.timing_shared_with.isna()]
        shared = rows[rows.timing_shared_with.notna()]
        assert len(own) == 1 and len(shared) == 1, (path, rows)
        assert shared.timing_shared_mode.iloc[0] == own["mode"].iloc[0] != shared["mode"].iloc[0]
        assert shared.timing_shared_with.iloc[0] == own.profile.iloc[0]
        assert shared.runtime_median_s.iloc[0] == own.runtime_median_s.iloc[0]
        assert np.array_equal(shared.x.iloc[0], own.x.iloc[0])
    native = df[(df.solver == "quadprog") & (df.path == "native") & df.timing_shared_with.isna()]
    # one object for both modes: set up on the first instance, updated on each later one
    assert (native.sort_values("instance_id").native_setup.tolist()) == [True, False, False]
    assert df[df.solver == "daqp"].timing_shared_with.isna().all()
    warm = df[(df["mode"] == "warm") & (df.instance_id != df.instance_id.min())]
    assert set(warm.warm_start) == {"unshifted-layout-unknown"}  # warm rows still say what was offered


def test_accuracy_lane_gives_the_rows_of_the_inline_path(box_run: Path) -> None:
    """References solved on the second worker and answers checked on the lane's thread: the same
    outcomes, residuals, references and solutions as doing it all in line, in the same order."""
    from qpbench_husky.bench.cells import AccuracyLane, run_chunk
    from qpbench_husky.bench.plan import plan_chunks
    from qpbench_husky.bench.sources import load_source
    from qpbench_husky.bench.worker import SolverWorker

    config = CampaignConfig(solvers=("quadprog", "daqp"), profiles=("default", "high_accuracy"), policy=FAST,
                            modes=("cold", "warm"))
    source = load_source(box_run)
    chunks = plan_chunks([(source.label, source.instances)], config, set(), {})
    columns = ("instance_id", "solver", "profile", "mode", "outcome", "primal_residual", "reference_cost",
               "cost_error", "warm_start", "timing_shared_with")
    with SolverWorker(timeout_s=1.0) as worker:
        inline = [[tuple(r.get(c) for c in columns) + (tuple(r["x"]),) for r in rows]
                  for chunk in chunks for rows in run_chunk(chunk, config, worker, {})]
        with AccuracyLane(1.0) as lane:
            laned = [[tuple(r.get(c) for c in columns) + (tuple(r["x"]),) for r in rows]
                     for chunk in chunks for rows in run_chunk(chunk, config, worker, {}, lane)]
    assert len(inline) == len(C_VECTORS) and laned == inline
