"""Instance log: bit-exact round trip, metadata, chunking, filters, and the errors of bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import qpsolvers
import scipy.sparse as spa

from qpbench_husky.controller.types import SolveOutcome
from qpbench_husky.errors import DatasetError, InputError, SchemaVersionError
from qpbench_husky.log.format import DATASET_META_FILE, MANIFEST_FILE, SCHEMA_VERSION
from qpbench_husky.log.reader import open_dataset
from qpbench_husky.log.run_logger import logger_for_run
from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
from qpbench_husky.log.writer import InstanceLogger

KEYS = ("P", "q", "G", "h", "A", "b", "lb", "ub")


def assert_bit_exact(got: qpsolvers.Problem, want: qpsolvers.Problem) -> None:
    """Same layout (dense/csc), same shapes, same bytes; for csc the same structure arrays."""
    for key in KEYS:
        a, b = getattr(got, key), getattr(want, key)
        if b is None:
            assert a is None, key
        elif spa.issparse(b):
            assert isinstance(a, spa.csc_matrix), key
            assert a.shape == b.shape
            for part in ("data", "indices", "indptr"):
                assert np.asarray(getattr(a, part)).tobytes() == np.asarray(getattr(b, part)).tobytes(), (key, part)
        else:
            assert isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == b.shape, key
            assert a.tobytes() == b.tobytes(), key
            assert a.flags.writeable, key  # DAQP and others refuse read-only arrays


def write_run(out: Path, problems: list[qpsolvers.Problem], formulation: str = "dense", chunk: int = 100,
              seed: int = 0, scenario: str = "trot") -> list:
    rng = np.random.default_rng(seed)
    metas = []
    with InstanceLogger(out, {"seed": seed, "scenario": scenario}, chunk_instances=chunk) as logger:
        for k, problem in enumerate(problems):
            meta = mpc_step_meta(rng, k, run_id="run1", scenario=scenario, formulation=formulation)
            logger(problem, solved_outcome(problem, rng), meta)
            metas.append(meta)
    return metas


@pytest.mark.parametrize("formulation", ["dense", "sparse"])
def test_round_trip_is_bit_exact(tmp_path: Path, formulation: str) -> None:
    rng = np.random.default_rng(1)
    problems = [mpc_shaped_problem(rng, formulation) for _ in range(23)]
    # Values that a lossy path would change: -0.0, subnormals, extremes, +inf in h / ub.
    special = problems[0]
    special.q[:4] = [-0.0, 5e-324, np.finfo(float).max, -np.finfo(float).tiny]
    special.ub[0] = np.inf
    metas = write_run(tmp_path / "ds", problems, formulation, chunk=10)
    dataset = open_dataset(tmp_path / "ds")
    assert len(dataset) == 23 and dataset.complete
    assert len(dataset.files) == 3  # 10 + 10 + 3
    read = list(dataset.iter_instances())
    assert [inst.instance_id for inst in read] == [f"run1-{k:06d}" for k in range(23)]
    for inst, problem, meta in zip(read, problems, metas):
        assert_bit_exact(inst.problem, problem)
        assert inst.meta["step_index"] == meta.step_index and inst.meta["t_s"] == meta.t_s
        assert inst.meta["x0"].tobytes() == meta.x0.tobytes()
        assert np.array_equal(inst.meta["x_ref"], meta.x_ref) and inst.meta["x_ref"].shape == (5, 12)
        assert np.array_equal(inst.meta["contact_schedule"], meta.contact_schedule)
        assert np.array_equal(inst.meta["contact_mask"], meta.contact_mask)
        assert np.array_equal(inst.meta["first_input_index"], meta.first_input_index)
        assert inst.meta["solver_settings"] == {"eps_abs": 1e-8}
        assert inst.meta["formulation"] == formulation and inst.meta["status"] == "solved"
    assert np.signbit(read[0].problem.q[0])  # -0.0 survived


def test_stored_solution_matches_a_real_solve(tmp_path: Path) -> None:
    problem = mpc_shaped_problem(np.random.default_rng(2), "dense")
    solution = qpsolvers.solve_problem(problem, solver="quadprog")
    assert solution.found
    meta = mpc_step_meta(np.random.default_rng(3), 7)
    with InstanceLogger(tmp_path / "ds", {}) as logger:
        logger(problem, SolveOutcome(solution, "solved", 1.5e-4, False), meta)
    inst = next(iter(open_dataset(tmp_path / "ds")))
    stored = inst.solution
    assert stored is not None and stored.found
    assert stored.x.tobytes() == solution.x.tobytes() and stored.z.tobytes() == solution.z.tobytes()
    # The stored solution is checked, not trusted: it satisfies the stored problem.
    assert stored.primal_residual() < 1e-9 and stored.dual_residual() < 1e-9
    assert inst.meta["solve_time_s"] == 1.5e-4


def test_failed_solve_is_logged_without_solution(tmp_path: Path) -> None:
    problem = mpc_shaped_problem(np.random.default_rng(4), "dense")
    with InstanceLogger(tmp_path / "ds", {}) as logger:
        logger(problem, SolveOutcome(None, "failed", 0.01, True, error="ValueError: boom"),
               mpc_step_meta(np.random.default_rng(5), 0))
    inst = next(iter(open_dataset(tmp_path / "ds")))
    assert inst.solution is None and inst.meta["status"] == "failed"
    assert inst.meta["error"] == "ValueError: boom" and inst.meta["used_fallback"] is True


def test_dataset_metadata_and_plain_pandas_read(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    write_run(tmp_path / "ds", [mpc_shaped_problem(rng) for _ in range(12)], chunk=5, seed=42)
    dataset = open_dataset(tmp_path / "ds")
    meta = dataset.metadata
    assert meta["schema_version"] == SCHEMA_VERSION and meta["dataset"] == {"seed": 42, "scenario": "trot"}
    assert meta["environment"]["packages"]["qpsolvers"] == qpsolvers.__version__
    assert "git_commit" in meta["environment"]
    manifest = json.loads((tmp_path / "ds" / MANIFEST_FILE).read_text())
    assert manifest["n_instances"] == 12 and [c["n_instances"] for c in manifest["chunks"]] == [5, 5, 2]
    # The directory is a plain Parquet dataset for pandas / pyarrow: metadata files are skipped.
    frame = pd.read_parquet(tmp_path / "ds")
    assert len(frame) == 12 and list(frame["step_index"]) == list(range(12))
    assert frame["n_vars"].eq(80).all()


def test_filters(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    write_run(tmp_path / "ds", [mpc_shaped_problem(rng) for _ in range(60)], chunk=20)
    dataset = open_dataset(tmp_path / "ds")
    steps = [i.meta["step_index"] for i in dataset.iter_instances(step_range=(25, 45))]
    assert steps == list(range(25, 45))
    assert [i.meta["step_index"] for i in dataset.iter_instances(step_range=(None, 3))] == [0, 1, 2]
    # Diagonal pair FL+RR stands on steps 0-14 and 30-44 of mpc_step_meta's trot.
    masked = [i.meta["step_index"] for i in dataset.iter_instances(contact_mask="1001")]
    assert masked == list(range(0, 15)) + list(range(30, 45))
    both = [i.meta["step_index"] for i in dataset.iter_instances(contact_mask=[False, True, True, False],
                                                                  step_range=(10, 40))]
    assert both == list(range(15, 30))
    assert len(list(dataset.iter_instances(scenario="trot"))) == 60
    assert list(dataset.iter_instances(scenario=["beam", "push"])) == []
    with pytest.raises(InputError, match="4 characters"):
        list(dataset.iter_instances(contact_mask="10"))


def test_single_chunk_file_is_a_dataset(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    problems = [mpc_shaped_problem(rng, "sparse") for _ in range(4)]
    write_run(tmp_path / "ds", problems)
    dataset = open_dataset(tmp_path / "ds" / "chunk-000000.parquet")
    assert len(dataset) == 4 and dataset.metadata["dataset"]["seed"] == 0
    for inst, problem in zip(dataset, problems):
        assert_bit_exact(inst.problem, problem)


def test_logger_refuses_non_empty_directory_and_closed_use(tmp_path: Path) -> None:
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "other.txt").write_text("x")
    with pytest.raises(InputError, match="not empty"):
        InstanceLogger(tmp_path / "ds", {})
    logger = InstanceLogger(tmp_path / "ds2", {})
    logger.close()
    problem = mpc_shaped_problem(np.random.default_rng(9))
    with pytest.raises(Exception, match="closed"):
        logger(problem, solved_outcome(problem, np.random.default_rng(9)), mpc_step_meta(np.random.default_rng(9), 0))
    with pytest.raises(InputError, match="cannot store"):
        InstanceLogger(tmp_path / "ds3", {"bad": object()})


def test_chunk_closes_after_one_second_of_sim_time(tmp_path: Path) -> None:
    # At 50 Hz, 100 instances would be 2 s of sim time: the 1 s limit closes the chunk first.
    rng = np.random.default_rng(10)
    with InstanceLogger(tmp_path / "ds", {}, chunk_instances=100) as logger:
        for k in range(120):
            problem = mpc_shaped_problem(rng)
            logger(problem, solved_outcome(problem, rng), mpc_step_meta(rng, k, dt_s=0.02))
    sizes = [c["n_instances"] for c in json.loads((tmp_path / "ds" / MANIFEST_FILE).read_text())["chunks"]]
    assert sizes == [50, 50, 20]


def test_logger_for_run_uses_log_dir(tmp_path: Path) -> None:
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Options:  # the fields of RunOptions that matter here
        scenario: str = "trot"
        seed: int = 3
        log_dir: Path | None = None

    with pytest.raises(InputError, match="no log directory"):
        logger_for_run(Options(), {})
    with logger_for_run(Options(log_dir=tmp_path / "run"), {"robot": {"mass_kg": 6.6}}):
        pass
    meta = open_dataset(tmp_path / "run").metadata["dataset"]
    assert meta["run_options"] == {"scenario": "trot", "seed": 3, "log_dir": str(tmp_path / "run")}
    assert meta["robot"] == {"mass_kg": 6.6}


# -- files that are not (whole) datasets: one DatasetError naming the file --------------------

@pytest.fixture()
def small_dataset(tmp_path: Path) -> Path:
    rng = np.random.default_rng(11)
    write_run(tmp_path / "ds", [mpc_shaped_problem(rng) for _ in range(6)], chunk=3)
    return tmp_path / "ds"


def test_truncated_chunk_is_named(small_dataset: Path) -> None:
    chunk = small_dataset / "chunk-000001.parquet"
    chunk.write_bytes(chunk.read_bytes()[:-100])
    dataset = open_dataset(small_dataset)  # the other chunks stay readable
    assert dataset.unreadable_chunks == [chunk]
    errors = [item for item in dataset.iter_checked() if isinstance(item, DatasetError)]
    assert len(errors) == 1 and str(errors[0]).startswith(f"{chunk}: unreadable chunk")
    with pytest.raises(DatasetError, match="chunk-000001.parquet"):
        list(dataset.iter_instances())


def test_empty_and_foreign_files_are_named(tmp_path: Path, small_dataset: Path) -> None:
    empty = tmp_path / "empty.parquet"
    empty.write_bytes(b"")
    with pytest.raises(DatasetError, match="empty.parquet"):
        open_dataset(empty)
    foreign = tmp_path / "foreign.parquet"
    pq.write_table(pa.table({"a": [1, 2]}), foreign)
    with pytest.raises(DatasetError, match="foreign.parquet: not a qpbench-husky"):
        open_dataset(foreign)
    with pytest.raises(DatasetError, match="no _dataset.json"):
        open_dataset(tmp_path)
    (small_dataset / DATASET_META_FILE).write_text("{not json")
    with pytest.raises(DatasetError, match="_dataset.json"):
        open_dataset(small_dataset)


def test_newer_schema_version_is_refused(small_dataset: Path) -> None:
    path = small_dataset / DATASET_META_FILE
    meta = json.loads(path.read_text())
    meta["schema_version"] = SCHEMA_VERSION + 1
    path.write_text(json.dumps(meta))
    with pytest.raises(SchemaVersionError, match=f"schema version {SCHEMA_VERSION + 1}"):
        open_dataset(small_dataset)


def test_missing_chunk_listed_in_manifest(small_dataset: Path) -> None:
    (small_dataset / "chunk-000000.parquet").unlink()
    with pytest.raises(DatasetError, match="chunk-000000.parquet: listed in _manifest.json but missing"):
        open_dataset(small_dataset)


def test_a_manifest_entry_without_a_file_name_is_refused_in_one_line(small_dataset: Path) -> None:
    path = small_dataset / MANIFEST_FILE
    manifest = json.loads(path.read_text())
    manifest["chunks"][0].pop("file")
    manifest["chunks"].append({"file": None})
    path.write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"_manifest.json: a chunk entry names no file$"):
        open_dataset(small_dataset)


def test_compact_keeps_every_kth_row_bit_exact(tmp_path: Path) -> None:
    from qpbench_husky.log.compact import compact_dataset

    rng = np.random.default_rng(12)
    problems = [mpc_shaped_problem(rng, "sparse" if k % 3 else "dense") for k in range(47)]
    write_run(tmp_path / "full", problems, chunk=10)
    kept = compact_dataset(tmp_path / "full", tmp_path / "small", every=4, chunk_instances=5)
    assert kept == 12  # steps 0, 4, ..., 44
    small = open_dataset(tmp_path / "small")
    assert small.complete and len(small.files) == 3  # 5 + 5 + 2, across the source's chunk boundaries
    assert small.metadata["compacted"]["every"] == 4 and small.metadata["dataset"]["seed"] == 0
    steps = []
    for inst in small:
        steps.append(inst.meta["step_index"])
        assert_bit_exact(inst.problem, problems[inst.meta["step_index"]])
    assert steps == list(range(0, 47, 4))
    with pytest.raises(InputError, match="already exists"):
        compact_dataset(tmp_path / "full", tmp_path / "small")
    assert compact_dataset(tmp_path / "full", tmp_path / "small", every=50, overwrite=True) == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_mostly_zero_dense_matrix_is_packed_bit_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(13)
    problem = mpc_shaped_problem(rng, "dense")
    G = np.zeros_like(problem.G)
    G[np.arange(0, 140, 3), np.arange(0, 140, 3) % 80] = rng.standard_normal(47)
    G[5, 7] = -0.0  # a zero with the sign bit set must come back as -0.0, not +0.0
    G[9, 1] = np.nan  # kept in the array (the validator is what rejects it)
    packed_problem = qpsolvers.Problem(problem.P, problem.q, G, problem.h, None, None, problem.lb, problem.ub)
    write_run(tmp_path / "ds", [packed_problem, problem])
    frame = pd.read_parquet(tmp_path / "ds", columns=["G_layout", "G_indices", "P_indices"])
    assert list(frame["G_layout"]) == ["dense", "dense"]
    assert frame["G_indices"][0] is not None and len(frame["G_indices"][0]) == 4 * 49  # 49 stored, int32 each
    assert frame["G_indices"][1] is None and frame["P_indices"][0] is None  # 36 % non-zero: full
    read = list(open_dataset(tmp_path / "ds"))
    assert_bit_exact(read[0].problem, packed_problem)
    assert_bit_exact(read[1].problem, problem)
    assert np.signbit(read[0].problem.G[5, 7]) and np.isnan(read[0].problem.G[9, 1])
