"""The C path: generated/compiled solvers build with cmake + gcc, solve logged MPC instances to the
Python solver's answer, do not allocate after setup, and the CLI rejects bad input in one line.

The projects are built once per test session into a temporary folder (also used as the replay's
build cache). OSQP dense float64 runs by default; the rest of the solver matrix is marked slow.
"""

from __future__ import annotations

import itertools
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from qpbench_husky.bench.classify import first_input_error_n
from qpbench_husky.bench.kkt import kkt_residuals
from qpbench_husky.bench.warmstart import layout_from_meta
from qpbench_husky.codegen.footprint import footprint
from qpbench_husky.codegen.project import built_project
from qpbench_husky.codegen.runtime import FLOAT32_MIN_TOLERANCE, CSolver
from qpbench_husky.controller.mpc_qp import MPCConfig
from qpbench_husky.log.reader import open_dataset
from replay_support import run_cli

PROBLEMS = Path(__file__).resolve().parent.parent / "problems"


@pytest.fixture(scope="session")
def codegen_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cache = tmp_path_factory.mktemp("codegen-cache")
    os.environ["QPBENCH_HUSKY_CODEGEN_CACHE"] = str(cache)  # the replay's workers inherit it
    return cache


def _instances(formulation: str, n: int = 4, every: int = 23) -> list:
    data = open_dataset(PROBLEMS / f"beam-{formulation}")
    return list(itertools.islice(data.iter_instances(), 0, n * every, every))


def _python_osqp(problem: qpsolvers.Problem) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = qpsolvers.solve_problem(problem, "osqp", eps_abs=1e-9, eps_rel=0.0, max_iter=100000, polishing=True)
    assert sol.found
    return sol.x


def float32_input_error_bound_n(x_ref: np.ndarray) -> float:
    """Largest first-input error (N) a float32 answer may have against the float64 one.

    The float32 builds stop at residuals of :data:`FLOAT32_MIN_TOLERANCE` (their tightest: below it
    single precision ends in numerical errors). A stationarity residual r moves the answer by at most
    r / lambda along a direction of curvature lambda; along every input the cost has at least the
    input weight's curvature 2 R (the state cost only adds to it), so r / (2 R) bounds the error that
    the tolerance allows, plus float32's own rounding of forces up to max |x| (eps32 x max |x|).
    """
    curvature = 2.0 * min(MPCConfig().force_weight, MPCConfig().thrust_weight)
    return FLOAT32_MIN_TOLERANCE / curvature + float(np.finfo(np.float32).eps) * float(np.max(np.abs(x_ref)))


def _check_against_python(solver: str, formulation: str, precision: str, cache: Path) -> CSolver:
    project = built_project(solver, formulation, precision, cache_dir=cache)
    c_solver = CSolver(project, "high_accuracy")
    for inst in _instances(formulation):
        layout = layout_from_meta(inst.meta)
        res = c_solver.solve(inst.problem, layout)
        assert res.found, res.status
        assert res.c_solve_s > 0 and res.call_s >= res.c_solve_s
        x_py = _python_osqp(inst.problem)
        if precision == "float64":
            assert np.max(np.abs(res.x - x_py)) < 1e-4 * max(1.0, float(np.max(np.abs(x_py))))
        else:  # the first input, in newtons, within what float32 and the problem's curvature allow
            index = np.asarray(inst.meta["first_input_index"])
            du0 = first_input_error_n(res.x, x_py, index)
            assert du0 < float32_input_error_bound_n(x_py), (solver, formulation, du0)
        kkt = kkt_residuals(inst.problem, res.x, res.y, res.z, res.z_box)
        tol = 1e-5 if precision == "float64" else 1e-2
        scale = max(1.0, float(np.max(np.abs(inst.problem.q))))
        assert kkt.primal_residual < tol * scale and kkt.dual_residual < tol * scale
        if not res.setup:
            assert res.allocations == 0
    return c_solver


def test_osqp_generated_code_solves_logged_instances_like_python(codegen_cache: Path) -> None:
    c_solver = _check_against_python("osqp", "dense", "float64", codegen_cache)
    # Generated OSQP code is fully static: not one heap call, set-up included.
    assert c_solver.alloc_calls == 0
    fp = footprint(c_solver.project)
    assert fp.code_bytes > 10_000 and fp.data_bytes > 10_000


@pytest.mark.slow
@pytest.mark.parametrize("solver,formulation,precision", [
    ("osqp", "sparse", "float64"), ("osqp", "dense", "float32"), ("qoco", "dense", "float64"),
    ("qoco", "sparse", "float64"), ("qoco", "sparse", "float32")])
def test_solver_matrix_solves_logged_instances(codegen_cache: Path, solver: str, formulation: str,
                                               precision: str) -> None:
    c_solver = _check_against_python(solver, formulation, precision, codegen_cache)
    assert c_solver.float_bytes == (4 if precision == "float32" else 8)
    if solver == "qoco":
        # QOCO allocates at each schedule's setup (the shim sees it), never in update/solve.
        assert c_solver.alloc_calls > 0


def test_replay_codegen_path_rows(codegen_cache: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.parquet"
    proc = run_cli("replay", str(PROBLEMS / "beam-dense"), "--solvers", "osqp,quadprog", "--paths", "codegen,qpsolvers",
                   "--limit", "3", "--repeats", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    from qpbench_husky.bench.results import read_results
    from qpbench_husky.codegen.facts import codegen_facts

    df, _ = read_results(out)
    c = df[df["path"] == "codegen"]
    assert list(c["solver"].unique()) == ["osqp"]  # quadprog has no C path: no codegen cells
    assert len(c) == 3 and (c["outcome"] == "solved").all()
    assert (c["c_solve_time_s"] > 0).all() and (c["runtime_median_s"] >= c["c_solve_time_s"]).all()
    assert not c["allocates_after_setup"].any()
    assert (c["first_input_error_n"] < 1.0).all()
    assert df[df["path"] == "qpsolvers"]["c_solve_time_s"].isna().all()
    facts = codegen_facts(df)
    assert len(facts) == 1 and facts.loc[0, "precision"] == "float64" and not facts.loc[0, "allocates_after_setup"]


def test_cli_codegen_writes_a_project(tmp_path: Path) -> None:
    proc = run_cli("codegen", "--solver", "qoco", "--formulation", "sparse", "--out", str(tmp_path / "p"), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    root = Path(summary["out"])
    assert (root / "CMakeLists.txt").exists() and (root / "qpb_qoco.c").exists()
    readme = (root / "README.md").read_text()
    assert "qpb_qoco_setup" in readme and "qpb_qoco_update" in readme and "qpb_qoco_solve" in readme
    assert (root / "solver" / "qoco" / "src" / "qoco_api.c").exists()


@pytest.mark.parametrize("args,needle", [
    (["--solver", "quadprog"], "'quadprog' has no C path"),
    (["--solver", "osqp", "--formulation", "banded"], "unknown formulation"),
])
def test_cli_codegen_bad_input(tmp_path: Path, args: list[str], needle: str) -> None:
    proc = run_cli("codegen", *args, "--out", str(tmp_path / "p"))
    assert proc.returncode == 2
    assert needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_cli_codegen_unwritable_folder(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = run_cli("codegen", "--solver", "osqp", "--out", str(blocker / "sub"))
    assert proc.returncode == 2
    assert "cannot be created" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("formulation", ["dense", "sparse"])
def test_layout_read_back_from_the_qp(formulation: str) -> None:
    from qpbench_husky.codegen.inloop import layout_of_problem

    for inst in _instances(formulation, n=6, every=17):
        true = layout_from_meta(inst.meta)
        read = layout_of_problem(inst.problem, formulation, true.horizon)
        assert read.n_var == true.n_var
        assert [s.stop - s.start for s in read.step_slices] == [s.stop - s.start for s in true.step_slices]
        assert [ids.size for ids in read.stance_ids] == [ids.size for ids in true.stance_ids]


@pytest.mark.slow
def test_closed_loop_with_float32_c_solver_in_the_loop(codegen_cache: Path) -> None:
    from qpbench_husky.closedloop.runner import run_scenario
    from qpbench_husky.closedloop.scenarios import RunOptions
    from qpbench_husky.codegen.inloop import register_c_solver, unregister_c_solver

    name = register_c_solver("osqp", "float32", "dense")
    try:
        result = run_scenario(RunOptions(scenario="beam", duration_s=2.0, solver=name, formulation="dense"))
    finally:
        unregister_c_solver(name)  # other tests list qpsolvers.available_solvers
    assert name not in qpsolvers.available_solvers
    assert result.summary["survived"], result.summary["fail_reason"]
    assert result.summary["solver"] == "c-osqp-float32"


def test_results_written_before_the_c_columns_still_read(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from qpbench_husky.bench.results import META_KIND_KEY, META_VERSION_KEY, RESULTS_SCHEMA, read_results

    later = ("c_solve_time_s", "code_size_bytes", "data_size_bytes", "allocates_after_setup")
    old = pa.schema([f for f in RESULTS_SCHEMA if f.name not in later])
    row = {name: None for name in old.names} | {"dataset": "d", "instance_id": "i", "solver": "osqp",
                                                 "profile": "default", "mode": "cold", "path": "qpsolvers",
                                                 "outcome": "solved"}
    table = pa.Table.from_pylist([row], schema=old).replace_schema_metadata(
        {META_VERSION_KEY: b"1", META_KIND_KEY: b"replay-results"})
    path = tmp_path / "old.parquet"
    pq.write_table(table, path)
    df, _ = read_results(path)
    assert len(df) == 1 and all(name in df for name in later)
    assert df["c_solve_time_s"].isna().all()
