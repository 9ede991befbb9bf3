"""validate_problem reports each defect; `qpbench-husky validate` prints and exits as documented."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as spa

from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
from qpbench_husky.log.validate import validate_dataset, validate_problem
from qpbench_husky.log.writer import InstanceLogger


def base(formulation: str = "dense") -> qpsolvers.Problem:
    return mpc_shaped_problem(np.random.default_rng(0), formulation)


def with_(problem: qpsolvers.Problem, **changes: object) -> qpsolvers.Problem:
    fields = {k: getattr(problem, k) for k in ("P", "q", "G", "h", "A", "b", "lb", "ub")}
    fields.update(changes)
    return qpsolvers.Problem(**fields)


def test_valid_problems_have_no_findings() -> None:
    assert validate_problem(base("dense")) == []
    assert validate_problem(base("sparse")) == []


def _asym() -> np.ndarray:
    P = base().P.copy()
    P[0, 1] += 1e-3
    return P


def _indefinite() -> np.ndarray:
    P = base().P.copy()
    P[0, 0] = -1.0
    return P


def _h_neg_inf() -> np.ndarray:
    h = base().h.copy()
    h[3] = -np.inf
    return h


def _lb_pos_inf() -> np.ndarray:
    lb = base().lb.copy()
    lb[2] = np.inf
    return lb


def _ub_nan() -> np.ndarray:
    ub = base().ub.copy()
    ub[5] = np.nan
    return ub


def _crossed() -> tuple[np.ndarray, np.ndarray]:
    lb, ub = base().lb.copy(), base().ub.copy()
    lb[7], ub[7] = 1.0, 0.5
    return lb, ub


CASES = {
    "asymmetric P": (lambda p: with_(p, P=_asym()), "P is not symmetric"),
    "indefinite P": (lambda p: with_(p, P=_indefinite()), "P is not positive semi-definite"),
    "NaN in P": (lambda p: with_(p, P=np.where(np.eye(p.q.size) > 0, np.nan, p.P)), "P has 80 non-finite"),
    "P wrong shape": (lambda p: with_(p, P=p.P[:-1, :-1]), "P has shape (79, 79), expected (80, 80)"),
    "inf in q": (lambda p: with_(p, q=np.full(p.q.size, np.inf)), "q has 80 non-finite"),
    "-inf in h": (lambda p: with_(p, h=_h_neg_inf()), "h has 1 bad entries"),
    "h wrong length": (lambda p: with_(p, h=p.h[:-1]), "h has shape (139,), expected (140,)"),
    "G without h": (lambda p: with_(p, h=None), "G and h must be given together (h is missing)"),
    "G wrong width": (lambda p: with_(p, G=p.G[:, :-1]), "G has shape (140, 79), expected (m, 80)"),
    "+inf in lb": (lambda p: with_(p, lb=_lb_pos_inf()), "lb has 1 bad entries"),
    "NaN in ub": (lambda p: with_(p, ub=_ub_nan()), "ub has 1 bad entries"),
    "lb > ub": (lambda p: with_(p, lb=_crossed()[0], ub=_crossed()[1]), "lb > ub at 1 indices, first 7"),
    "integer q": (lambda p: with_(p, q=np.zeros(p.q.size, dtype=int)), "q has dtype int64, expected float64"),
    "inf in b": (lambda p: with_(p, A=np.ones((1, p.q.size)), b=np.array([np.inf])), "b has 1 bad entries"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_defect_is_reported(case: str) -> None:
    mutate, expected = CASES[case]
    findings = validate_problem(mutate(base()))
    assert any(expected in f for f in findings), findings


def test_sparse_defects() -> None:
    p = base("sparse")
    bad = p.P.copy().tolil()
    bad[0, 1] = 5.0
    assert any("not symmetric" in f for f in validate_problem(with_(p, P=bad.tocsc())))
    broken = spa.csc_matrix((p.A.data.copy(), p.A.indices.copy(), p.A.indptr.copy()), shape=p.A.shape)
    broken.indices[0] = 10_000  # row index out of range
    assert any("invalid sparse structure" in f for f in validate_problem(with_(p, A=broken)))


def test_tolerances() -> None:
    P = base().P.copy()
    P[0, 1] += 1e-12  # rounding-level asymmetry: accepted by default, refused at a tight tolerance
    assert validate_problem(with_(base(), P=P)) == []
    assert validate_problem(with_(base(), P=P), sym_rtol=1e-16)


# -- datasets and the CLI ------------------------------------------------------------------------

def make_dataset(out: Path, problems: list[qpsolvers.Problem]) -> None:
    rng = np.random.default_rng(1)
    with InstanceLogger(out, {"seed": 1}, chunk_instances=4) as logger:
        for k, problem in enumerate(problems):
            logger(problem, solved_outcome(problem, rng), mpc_step_meta(rng, k, run_id="v"))


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    # The console script next to this interpreter: exactly what a user runs.
    exe = Path(sys.executable).parent / "qpbench-husky"
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"))


@pytest.fixture(scope="module")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("validate")
    good = [base(), base("sparse")] * 3
    make_dataset(root / "good", good)
    bad = list(good)
    bad[2] = with_(bad[2], P=_indefinite())
    bad[4] = CASES["-inf in h"][0](base())
    make_dataset(root / "bad", bad)
    trunc = root / "truncated.parquet"
    chunk = (root / "good" / "chunk-000000.parquet").read_bytes()
    trunc.write_bytes(chunk[: len(chunk) // 2])
    (root / "empty.parquet").write_bytes(b"")
    (root / "foreign.parquet").write_bytes(b"PAR1 this is not really parquet PAR1")
    return {"root": root, "good": root / "good", "bad": root / "bad", "truncated": trunc,
            "empty": root / "empty.parquet", "foreign": root / "foreign.parquet"}


def test_validate_dataset_report(datasets: dict[str, Path]) -> None:
    report = validate_dataset(datasets["bad"])
    assert report.n_instances == 6 and report.n_checked == 6 and report.complete
    assert [i for i, _ in report.invalid] == ["v-000002", "v-000004"]
    assert "positive semi-definite" in report.invalid[0][1][0]
    assert validate_dataset(datasets["good"]).ok
    assert validate_dataset(datasets["truncated"]).error.startswith(str(datasets["truncated"]))


def test_cli_all_valid_exits_0(datasets: dict[str, Path]) -> None:
    result = run_cli("validate", str(datasets["good"]))
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"{datasets['good']}: schema v1, 6 instances, complete, 0 invalid"


def test_cli_invalid_exits_1_with_one_line_each(datasets: dict[str, Path]) -> None:
    result = run_cli("validate", str(datasets["good"]), str(datasets["bad"]))
    assert result.returncode == 1, result.stderr
    lines = result.stdout.strip().splitlines()
    assert lines[1] == f"{datasets['bad']}: schema v1, 6 instances, complete, 2 invalid"
    assert lines[2].startswith(f"{datasets['bad']}: v-000002: invalid: P is not positive semi-definite")
    assert lines[3].startswith(f"{datasets['bad']}: v-000004: invalid: h has 1 bad entries")
    assert len(lines) == 4


@pytest.mark.parametrize("kind", ["truncated", "empty", "foreign"])
def test_cli_unreadable_file_exits_2_and_others_still_checked(datasets: dict[str, Path], kind: str) -> None:
    result = run_cli("validate", str(datasets[kind]), str(datasets["bad"]))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    err_lines = result.stderr.strip().splitlines()
    assert len(err_lines) == 1 and err_lines[0].startswith(f"qpbench-husky: error: {datasets[kind]}: ")
    assert f"{datasets['bad']}: schema v1, 6 instances, complete, 2 invalid" in result.stdout


def test_cli_json(datasets: dict[str, Path]) -> None:
    result = run_cli("validate", "--json", str(datasets["bad"]), str(datasets["root"] / "missing"))
    assert result.returncode == 2
    report = json.loads(result.stdout)
    assert report["all_valid"] is False
    bad, missing = report["datasets"]
    assert bad["n_invalid"] == 2 and bad["invalid"][0]["instance_id"] == "v-000002"
    assert missing["error"].endswith("no such file or directory")


def test_inconsistent_stored_row_is_one_invalid_instance(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    make_dataset(tmp_path / "ds", [base(), base()])
    chunk = tmp_path / "ds" / "chunk-000000.parquet"
    table = pq.read_table(chunk)
    rows = table.column("P_rows").to_pylist()
    rows[1] = 79  # the 3240 stored values of P's upper triangle no longer fit the shape (79, 80)
    table = table.set_column(table.schema.get_field_index("P_rows"), "P_rows", pa.array(rows, pa.int32()))
    pq.write_table(table, chunk)  # keeps the schema metadata, so the file is still ours
    report = validate_dataset(tmp_path / "ds")
    assert report.error is None and report.n_checked == 2
    assert report.invalid == [("v-000001", ["P has 3240 values for a symmetric (79, 80) upper triangle"])]
    result = run_cli("validate", str(tmp_path / "ds"))
    assert result.returncode == 1
    assert f"{tmp_path / 'ds'}: v-000001: invalid: P has 3240 values for a symmetric (79, 80) upper triangle" in result.stdout
