"""The MPC written in CVXPY gives the hand-built QP's first input (1e-6 relative) on logged
instances and on freshly built dense and sparse problems; its replay path produces checked rows."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from qpbench_husky.bench.reference import reference_solution
from qpbench_husky.bench.warmstart import layout_from_meta
from qpbench_husky.controller.centroidal import CentroidalModel
from qpbench_husky.controller.cvxpy_qp import CvxpyMPC, ModelData, model_data_from_sparse_problem
from qpbench_husky.controller.mpc_qp import MPCConfig, build_mpc_problem, decision_layout
from qpbench_husky.log.reader import open_dataset
from replay_support import run_cli

PROBLEMS = Path(__file__).resolve().parent.parent / "problems"
TIGHT = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11}


def _rel_u0_error(z: np.ndarray, z_ref: np.ndarray, first_index: np.ndarray) -> float:
    sel = first_index >= 0
    u, u_ref = z[first_index[sel]], z_ref[first_index[sel]]
    return float(np.max(np.abs(u - u_ref)) / max(1.0, float(np.max(np.abs(u_ref)))))


@pytest.mark.parametrize("scenario", ["beam", "trot"])
def test_cvxpy_first_input_matches_logged_instances(scenario: str) -> None:
    data = open_dataset(PROBLEMS / f"{scenario}-sparse")
    models: dict[int, CvxpyMPC] = {}
    for inst in itertools.islice(data.iter_instances(), 0, 100, 12):
        layout = layout_from_meta(inst.meta)
        config = MPCConfig(horizon=layout.horizon, use_thrust=bool(np.all(layout.first_input_index[12:] >= 0)))
        model = models.setdefault(id(layout), CvxpyMPC(layout, config))
        md = model_data_from_sparse_problem(inst.problem, layout, inst.meta["x0"], inst.meta["x_ref"])
        z = model.solve(md, "clarabel", **TIGHT)
        ref = reference_solution(inst.problem)
        assert ref.reliable
        assert _rel_u0_error(z, ref.x, layout.first_input_index) < 1e-6


def _random_model(rng: np.random.Generator) -> tuple[ModelData, object, np.ndarray, float]:
    model = CentroidalModel(mass_kg=5.0, inertia_body_kg_m2=np.diag([0.02, 0.05, 0.06]))
    d = np.array([[0.15, 0.07, -0.3], [0.15, -0.07, -0.3], [-0.15, 0.07, -0.3], [-0.15, -0.07, -0.3]])
    d += 0.01 * rng.standard_normal(d.shape)
    e = np.tile([0.0, 0.0, 1.0], (4, 1))
    dyn = model.discrete(0.1, d, d + [0, 0, 0.1], e, 0.01)
    x0 = np.zeros(12)
    x0[5] = 0.3
    x0 += 0.01 * rng.standard_normal(12)
    x_ref = np.tile(x0, (5, 1))
    x_ref[:, 9] = 0.2
    return dyn, x0, x_ref, model.mass_kg


@pytest.mark.parametrize("formulation", ["dense", "sparse"])
def test_cvxpy_first_input_matches_built_qp(formulation: str) -> None:
    rng = np.random.default_rng(3)
    dyn, x0, x_ref, mass = _random_model(rng)
    schedule = np.array([[1, 0, 0, 1]] * 3 + [[0, 1, 1, 0]] * 2, dtype=bool)
    config = MPCConfig()
    layout = decision_layout(schedule, config, formulation)
    problem = build_mpc_problem(dyn, x0, x_ref, schedule, config, mass, formulation, layout)
    sparse_layout = decision_layout(schedule, config, "sparse")
    u_nom = mass * 9.81 * sparse_layout.fz_share
    model = CvxpyMPC(sparse_layout, config)
    z = model.solve(ModelData(A=dyn.A, B=dyn.B, c=dyn.c, x0=x0, x_ref=x_ref, u_nom=u_nom), "clarabel", **TIGHT)
    ref = reference_solution(problem)
    assert ref.reliable
    u0 = z[sparse_layout.first_input_index[sparse_layout.first_input_index >= 0]]
    u0_ref = ref.x[layout.first_input_index[layout.first_input_index >= 0]]
    assert np.max(np.abs(u0 - u0_ref)) / max(1.0, np.max(np.abs(u0_ref))) < 1e-6


def test_model_data_refuses_dense_instances() -> None:
    inst = next(iter(open_dataset(PROBLEMS / "beam-dense").iter_instances()))
    with pytest.raises(ValueError, match="sparse-formulation"):
        model_data_from_sparse_problem(inst.problem, layout_from_meta(inst.meta), inst.meta["x0"], inst.meta["x_ref"])


def test_replay_cvxpy_path_rows(tmp_path: Path) -> None:
    out = tmp_path / "r.parquet"
    proc = run_cli("replay", str(PROBLEMS / "beam-sparse"), "--solvers", "clarabel", "--paths", "cvxpy",
                   "--limit", "2", "--repeats", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    from qpbench_husky.bench.results import read_results

    df, _ = read_results(out)
    assert list(df["path"]) == ["cvxpy", "cvxpy"]
    assert (df["outcome"] == "solved").all() and (df["runtime_median_s"] > 0).all()
    assert (df["first_input_error_n"] < 1e-2).all() and df["c_solve_time_s"].isna().all()
