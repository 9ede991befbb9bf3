"""ECOS, CVXOPT, KVXOPT and QPALM in every path: logged beam instances through the harness, profile
rows, not-applicable profiles, warm start as each path really does it, the overhead split, and the
solver listing with the backends qpsolvers knows but cannot import here."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from qpbench_husky.bench.kkt import kkt_residuals
from qpbench_husky.bench.native import NATIVE_BACKENDS, native_backend, replay_sequence, shift_from_metas
from qpbench_husky.bench.plan import CampaignConfig, all_cells
from qpbench_husky.bench.profiles import NOT_APPLICABLE, not_applicable_reason, solver_kwargs
from qpbench_husky.bench.results import read_results
from qpbench_husky.bench.split import split_meaning
from qpbench_husky.cli import main as cli_main
from qpbench_husky.envinfo import TRACKED_PACKAGES
from qpbench_husky.errors import InputError
from qpbench_husky.log.reader import open_dataset
from qpbench_husky.report.replay_report import replay_report
from replay_support import replay_logged_beam

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
NEW_SOLVERS = ("cvxopt", "ecos", "kvxopt", "qpalm")


def _instances(dataset: str, n: int) -> list:
    return [inst for _, inst in zip(range(n), open_dataset(PROBLEMS / dataset).iter_instances())]


@pytest.fixture(scope="module")
def harness_results(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    """The first 3 instances of both logged beam datasets through the replay harness: the new solvers at
    the default and mid-accuracy profiles, cold and warm, qpsolvers and native paths."""
    out = tmp_path_factory.mktemp("coverage") / "r.parquet"
    return replay_logged_beam(out, NEW_SOLVERS), out


@pytest.mark.parametrize("dataset", ["beam-dense", "beam-sparse"])
@pytest.mark.parametrize("solver", NEW_SOLVERS)
def test_new_solver_solves_logged_beam_instances_to_the_reference(harness_results: tuple, solver: str,
                                                                  dataset: str) -> None:
    df, _ = harness_results
    rows = df[(df["solver"] == solver) & (df["ds"] == dataset)]
    if solver == "ecos" and dataset == "beam-sparse":
        # qpsolvers' cone reformulation needs a Cholesky factor of P; the sparse formulation's P is
        # only positive semi-definite (no cost on the states of the last stage's inputs' rows).
        assert set(rows["outcome"]) == {"failed"}
        assert rows["error"].str.contains("not positive definite").all()
        return
    # ECOS runs at the default profile only (the eps profiles do not apply); the others at 1e-6, but
    # QPALM has no duality-gap criterion and its sparse-formulation answers miss the 1e-6 gap
    # ("inaccurate"): there the default profile, with cost and u_0 still checked tightly.
    profile = "default" if solver == "ecos" or (solver == "qpalm" and dataset == "beam-sparse") else "mid_accuracy"
    assert set(rows["profile"]) == ({"default"} if solver == "ecos" else {"default", "mid_accuracy"})
    checked = rows[(rows["profile"] == profile) & (rows["mode"] == "cold")]
    assert len(checked) == 3 * (2 if solver in NATIVE_BACKENDS else 1)
    for row in checked.itertuples():
        assert row.outcome == "solved", (row.instance_id, row.path, row.status_text)
        assert row.reference_status == "agreed"
        assert abs(row.cost_error) <= 1e-5 * max(1.0, abs(row.reference_cost)), row.instance_id
        # 1 N is the pick's u_0 bound at the loose default profile; 0.05 N at 1e-6
        assert row.first_input_error_n < (1.0 if profile == "default" else 0.05), (row.instance_id, row.path)
        assert row.timed and row.runtime_median_s > 0
        if row.path == "qpsolvers":
            # qpsolvers' conversion (CSC, cone program, CVXOPT matrices) is the "build" part of the split
            assert row.build_time_s > 0 and row.solve_time_s > 0
    warm = rows[(rows["mode"] == "warm") & (rows["profile"] == profile)]
    assert len(warm) == len(checked) and (warm["warm_start"].iloc[1:] != "none").all()
    if solver in ("cvxopt", "kvxopt") and dataset == "beam-sparse":
        # A primal start alone (no slacks or duals) makes CVXOPT stop with "unknown" on the sparse
        # formulation: warm start hurts it (see the solver table of docs/solvers.md).
        assert (warm["status_text"] == "unknown").any()
    elif solver == "qpalm":
        # no gap criterion: a warm start moves where QPALM stops, within its residual tolerances
        assert (warm["primal_residual"] <= warm["tolerance"]).all()
        assert (warm["dual_residual"] <= warm["tolerance"]).all()
    else:
        assert set(warm["outcome"]) == {"solved"}, warm[["path", "outcome", "status_text", "duality_gap"]]


def test_profile_rows_give_primal_dual_and_gap_tolerances() -> None:
    assert solver_kwargs("cvxopt", "high_accuracy") == {"feastol": 1e-9, "abstol": 1e-9, "reltol": 0.0}
    assert solver_kwargs("kvxopt", "low_accuracy") == {"feastol": 1e-3, "abstol": 1e-3, "reltol": 0.0}
    assert solver_kwargs("qpalm", "mid_accuracy") == {"eps_abs": 1e-6, "eps_rel": 0.0}
    assert solver_kwargs("ecos", "default") == {} and solver_kwargs("cvxopt", "default") == {}
    # CVXOPT reaches the high-accuracy profile's 1e-9 on primal, dual residual and gap with these rows
    for dataset in ("beam-dense", "beam-sparse"):
        inst = _instances(dataset, 1)[0]
        sol = qpsolvers.solve_problem(inst.problem, "cvxopt", **solver_kwargs("cvxopt", "high_accuracy"))
        report = kkt_residuals(inst.problem, sol.x, sol.y, sol.z, sol.z_box)
        assert report.primal_residual <= 1e-9 and report.dual_residual <= 1e-9 and report.duality_gap <= 1e-9


def test_eps_profiles_do_not_apply_to_ecos_and_reports_say_so(harness_results: tuple) -> None:
    df, out = harness_results
    assert set(NOT_APPLICABLE) == {"ecos"}
    for profile in ("low_accuracy", "mid_accuracy", "high_accuracy"):
        assert not_applicable_reason("ecos", profile) is not None
        with pytest.raises(InputError, match=f"profile '{profile}' does not apply to ecos"):
            solver_kwargs("ecos", profile)
    assert not_applicable_reason("ecos", "default") is None and not_applicable_reason("qpalm", "high_accuracy") is None
    cells = all_cells(CampaignConfig(solvers=("ecos", "cvxopt"), profiles=("default", "mid_accuracy")))
    assert {(c.solver, c.profile) for c in cells} == {("ecos", "default"), ("cvxopt", "default"),
                                                      ("cvxopt", "mid_accuracy")}
    assert df[(df["solver"] == "ecos") & (df["profile"] != "default")].empty
    text, summary = replay_report(out)
    assert "Profile `mid_accuracy` does not apply to ecos (not run)" in text
    assert {(e["solver"], e["profile"]) for e in summary["not_applicable"]} == {("ecos", "mid_accuracy")}


def test_warm_start_as_each_path_does_it() -> None:
    """qpsolvers drops initvals for QPALM and ECOS; CVXOPT/KVXOPT use them as the primal start; QPALM's
    native path takes x and y."""
    inst = _instances("beam-dense", 1)[0]
    cold = qpsolvers.solve_problem(inst.problem, "qpalm")
    warm = qpsolvers.solve_problem(inst.problem, "qpalm", initvals=cold.x)
    # qpsolvers forwards initvals as a setting "x" that QPALM's settings lack: identical runs
    assert warm.extras["info"].iter == cold.extras["info"].iter
    np.testing.assert_array_equal(warm.x, cold.x)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        qpsolvers.solve_problem(inst.problem, "ecos", initvals=cold.x)
    assert any("warm-start values are ignored" in str(w.message) for w in caught)
    for solver in ("cvxopt", "kvxopt"):
        c = qpsolvers.solve_problem(inst.problem, solver)
        w = qpsolvers.solve_problem(inst.problem, solver, initvals=c.x)
        assert w.found and w.extras["iterations"] != c.extras["iterations"]  # the guess is used
    backend = native_backend("qpalm")
    backend.setup(inst.problem, "mid_accuracy")
    first = backend.solve()
    again = backend.solve(first.x, y=first.y, z=first.z, z_box=first.z_box)
    assert again.warm_started and again.iterations < first.iterations
    np.testing.assert_allclose(again.x, first.x, atol=1e-5)
    cold_again = backend.solve()  # no guess: QPALM's cold start, not the previous answer
    assert not cold_again.warm_started and cold_again.iterations == first.iterations


def test_qpalm_native_warm_sequence_on_logged_sparse_run() -> None:
    instances = _instances("beam-sparse", 8)
    problems = [inst.problem for inst in instances]
    shift = shift_from_metas([inst.meta for inst in instances], [p.q.shape[0] for p in problems])
    cold = list(replay_sequence("qpalm", problems, "mid_accuracy", warm=False))
    warm = list(replay_sequence("qpalm", problems, "mid_accuracy", warm=True, shift=shift))
    assert [s.warm for s in warm] == [False] + [True] * (len(problems) - 1)
    assert {s.update_kind for s in cold[1:]} <= {"vectors", "matrices", "resetup"}
    for c, w, problem in zip(cold, warm, problems):
        assert c.result.found and w.result.found
        cost_cold = kkt_residuals(problem, c.result.x, c.result.y, c.result.z, c.result.z_box).cost
        cost_warm = kkt_residuals(problem, w.result.x, w.result.y, w.result.z, w.result.z_box).cost
        assert cost_warm == pytest.approx(cost_cold, rel=1e-5, abs=1e-6)


def test_split_meaning_and_tracked_versions_for_new_solvers() -> None:
    for solver in NEW_SOLVERS:
        meaning = split_meaning(solver)
        assert meaning is not None and meaning["build"] and meaning["solve"]
        assert solver in TRACKED_PACKAGES
    assert "second-order cone" in split_meaning("ecos")["build"]
    assert "no cone reformulation" in split_meaning("cvxopt")["build"]


def test_solvers_json_lists_new_solvers_and_marks_known_but_absent_ones(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as code:
        cli_main.main(["solvers", "--json"])
    assert code.value.code == 0
    by_name = {s["name"]: s for s in json.loads(capsys.readouterr().out)}
    for solver in NEW_SOLVERS:
        assert by_name[solver]["installed"] and by_name[solver]["version"]
    assert by_name["qpalm"]["matrix_format"] == "sparse" and by_name["ecos"]["dense"]
    for absent in ("copt", "gurobi", "mosek"):  # commercial: never installed by this package
        assert by_name[absent]["installed"] is False and by_name[absent]["version"] is None
    assert not set(qpsolvers.available_solvers) & {n for n, s in by_name.items() if not s["installed"]}


def test_replay_cli_names_the_pairs_it_leaves_out(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "r.parquet"
    with pytest.raises(SystemExit) as code:
        cli_main.main(["replay", str(PROBLEMS / "beam-dense"), "--solvers", "ecos,qpalm", "--settings",
                       "default,high_accuracy", "--limit", "1", "--no-timing", "--no-reference", "--no-progress",
                       "--out", str(out)])
    assert code.value.code == 0
    printed = capsys.readouterr().out
    assert "profile 'high_accuracy' does not apply to ecos (not run)" in printed
    assert "does not apply to qpalm" not in printed and "profile 'default' does not apply" not in printed
    df, _ = read_results(out)
    assert sorted(zip(df["solver"], df["profile"])) == [("ecos", "default"), ("qpalm", "default"),
                                                        ("qpalm", "high_accuracy")]
