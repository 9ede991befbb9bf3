"""Native (set up once, update per step) backends: same answers as qpsolvers, updates, warm start."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as spa

from qpbench_husky.bench.classify import first_input_error_n
from qpbench_husky.bench.kkt import kkt_residuals
from qpbench_husky.bench.native import (
    NATIVE_BACKENDS,
    UnknownNativeBackendError,
    native_backend,
    replay_sequence,
    shift_by_one_stage,
    shift_from_metas,
)
from qpbench_husky.bench.native.layout import StackedCSC
from qpbench_husky.bench.profiles import UnknownProfileError
from qpbench_husky.bench.reference import reference_solution
from replay_support import FOREIGN_DIR, requires_foreign

DENSE_ONLY = ("daqp", "quadprog", "pyqpmad")
WARM_STARTING = ("daqp", "osqp", "proxqp", "qpalm")
#: qpOASES's warm start is its hot start from its own previous solution (the guess is not used).
HOT_STARTING = ("qpoases",)
#: HPIPM's OCP interface reads stages from the sparse formulation's order ``[x_1..x_N, u_0..u_{N-1}]``;
#: the synthetic QP below interleaves them, so it is tested on logged instances only
#: (here and in tests/test_added_solvers.py).
SYNTHETIC = tuple(name for name in sorted(NATIVE_BACKENDS) if name != "hpipm_ocp")
CASES = [(name, sparse) for name in SYNTHETIC for sparse in (False, True)
         if not (sparse and name in DENSE_ONLY)]


def mpc_like_qp(seed: int, horizon: int = 3, sparse: bool = False, a_scale: float = 0.1) -> qpsolvers.Problem:
    """A small MPC-shaped QP: decision ``[u_0, x_1, u_1, x_2, ...]`` (3 inputs, 4 states per step),
    dynamics ``x_{k+1} = A_d x_k + B_d u_k`` as equalities, friction-pyramid rows ``|u_t| <= 0.6 u_n``,
    normal force ``0 <= u_n <= 150`` N and every other variable unbounded (infinite bounds).
    ``seed`` draws the initial state and target (vectors only); ``a_scale`` changes A_d's values."""
    rng = np.random.default_rng(seed)
    dynamics_rng = np.random.default_rng(1000)  # same A_d pattern for every seed
    nx, nu, mu = 4, 3, 0.6
    Ad = np.eye(nx) + a_scale * dynamics_rng.standard_normal((nx, nx))
    Bd = 0.1 * dynamics_rng.standard_normal((nx, nu))
    x0, x_ref = rng.standard_normal(nx), rng.standard_normal(nx)
    block = nx + nu
    n = horizon * block
    P, q = np.zeros((n, n)), np.zeros(n)
    A, b = np.zeros((horizon * nx, n)), np.zeros(horizon * nx)
    G, h = np.zeros((4 * horizon, n)), np.zeros(4 * horizon)
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    for k in range(horizon):
        u, x = slice(k * block, k * block + nu), slice(k * block + nu, (k + 1) * block)
        rows = slice(k * nx, (k + 1) * nx)
        P[u, u], P[x, x], q[x] = 1e-3 * np.eye(nu), 10.0 * np.eye(nx), -10.0 * x_ref
        A[rows, x], A[rows, u] = np.eye(nx), -Bd
        if k == 0:
            b[rows] = Ad @ x0
        else:
            A[rows, (k - 1) * block + nu:k * block] = -Ad
        for r, (axis, sign) in enumerate([(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)]):
            G[4 * k + r, k * block + axis], G[4 * k + r, k * block + 2] = sign, -mu
        lb[k * block + 2], ub[k * block + 2] = 0.0, 150.0
    if sparse:
        P, A, G = spa.csc_matrix(P), spa.csc_matrix(A), spa.csc_matrix(G)
    return qpsolvers.Problem(P, q, G, h, A, b, lb, ub)


def assert_close_x(x: np.ndarray, x_ref: np.ndarray, rtol: float) -> None:
    scale = max(1.0, float(np.max(np.abs(x_ref))))
    assert float(np.max(np.abs(x - x_ref))) <= rtol * scale


def qpsolvers_solve(problem: qpsolvers.Problem, solver: str, options: dict) -> qpsolvers.Solution:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return qpsolvers.solve_problem(problem, solver=solver, **options)


@pytest.mark.parametrize("name, sparse", CASES)
def test_native_agrees_with_qpsolvers_on_mpc_like_qp(name: str, sparse: bool) -> None:
    problem = mpc_like_qp(0, sparse=sparse)
    backend = native_backend(name)
    backend.setup(problem, "high_accuracy")
    result = backend.solve()
    expected = qpsolvers_solve(problem, name, backend.options)  # same native options through qpsolvers
    assert result.found == bool(expected.found) and result.found
    assert_close_x(result.x, expected.x, 1e-7)
    report = kkt_residuals(problem, result.x, result.y, result.z, result.z_box)
    assert not report.duals_estimated  # every backend maps its multipliers back
    assert report.max_residual() < 1e-7
    assert result.update_kind == "setup" and result.setup_time_s > 0.0 and result.solve_time_s > 0.0


@pytest.mark.parametrize("name, sparse", CASES)
def test_update_kinds_and_answers_along_a_sequence(name: str, sparse: bool) -> None:
    backend = native_backend(name)
    backend.setup(mpc_like_qp(0, sparse=sparse), "high_accuracy")
    backend.solve()
    steps = [(mpc_like_qp(1, sparse=sparse), "vectors"), (mpc_like_qp(2, sparse=sparse), "vectors"),
             (mpc_like_qp(3, sparse=sparse, a_scale=0.2), "matrices"),
             (mpc_like_qp(4, horizon=4, sparse=sparse), "resetup")]
    for problem, expected_kind in steps:
        assert backend.update(problem) == expected_kind
        result = backend.solve()
        assert result.update_kind == expected_kind
        # a cold qpOASES solve sets a new qpOASES object up, whatever the update
        assert (result.setup_time_s > 0.0) == (expected_kind == "resetup" or name in HOT_STARTING)
        reference = reference_solution(problem)
        assert reference.reliable
        assert result.found
        assert_close_x(result.x, reference.x, 1e-6)


@pytest.mark.parametrize("name", SYNTHETIC)
def test_warm_start_changes_iterations_not_the_answer(name: str) -> None:
    problem = mpc_like_qp(5)
    reference = reference_solution(problem)
    backend = native_backend(name)
    backend.setup(mpc_like_qp(4), "high_accuracy")
    backend.solve()
    backend.update(problem)
    cold = backend.solve()
    warm = backend.solve(reference.x, y=reference.y, z=reference.z, z_box=reference.z_box)
    assert cold.found and warm.found and not cold.warm_started
    assert_close_x(cold.x, reference.x, 1e-6)
    assert_close_x(warm.x, reference.x, 1e-6)
    if name in WARM_STARTING:
        assert warm.warm_started
        assert warm.iterations < cold.iterations
    elif name in HOT_STARTING:
        assert warm.warm_started and (cold.status, warm.status) == ("init", "hotstart")
    else:  # no warm start: the guess is ignored and the solve is the cold one
        assert not warm.warm_started and type(backend).supports_warm_start is False
        assert warm.iterations == cold.iterations
        np.testing.assert_array_equal(warm.x, cold.x)


@pytest.mark.parametrize("name", ["daqp", "proxqp"])
def test_cold_solve_does_not_reuse_the_previous_solution(name: str) -> None:
    """After an update, a cold solve must do the work a fresh solver does (no hidden warm start)."""
    updated = native_backend(name)
    updated.setup(mpc_like_qp(6), "high_accuracy")
    updated.solve()
    updated.update(mpc_like_qp(7))
    fresh = native_backend(name)
    fresh.setup(mpc_like_qp(7), "high_accuracy")
    a, b = updated.solve(), fresh.solve()
    assert a.iterations == b.iterations
    assert_close_x(a.x, b.x, 1e-9)
    # and solving the same data cold again takes the same work again
    assert updated.solve().iterations == a.iterations


def test_osqp_cold_solve_resets_iterates() -> None:
    """OSQP keeps its adapted rho across solves (documented), but a cold solve restarts from zero:
    it needs more iterations than a warm start from the exact solution."""
    backend = native_backend("osqp")
    problem = mpc_like_qp(8)
    reference = reference_solution(problem)
    backend.setup(problem, "high_accuracy")
    first = backend.solve()
    again = backend.solve()  # would stop at the first check if the previous solution were reused
    warm = backend.solve(reference.x, y=reference.y, z=reference.z, z_box=reference.z_box)
    assert warm.iterations < again.iterations <= first.iterations


@pytest.mark.parametrize("name", SYNTHETIC)
def test_infeasible_instance_is_not_found_and_does_not_crash(name: str) -> None:
    backend = native_backend(name)
    backend.setup(mpc_like_qp(0), "mid_accuracy")
    backend.solve()
    infeasible = mpc_like_qp(0)
    infeasible.h = infeasible.h.copy()
    infeasible.h[:2] = -100.0  # |u_t| <= 0.6 u_n - 100 needs u_n >= 166 N, but u_n <= 150 N
    assert backend.update(infeasible) == "vectors"
    result = backend.solve()
    assert not result.found, result.status
    report = kkt_residuals(infeasible, result.x, result.y, result.z, result.z_box)
    assert report.primal_residual > 1.0 or not report.x_finite  # whatever x came back is infeasible


@pytest.mark.parametrize("name", SYNTHETIC)
def test_crossed_bounds_are_rejected_not_solved_as_the_previous_instance(name: str) -> None:
    """OSQP and DAQP refuse lb > ub inside update() without raising and would then solve the
    previous instance again; the backend must report the instance instead."""
    backend = native_backend(name)
    backend.setup(mpc_like_qp(0), "mid_accuracy")
    backend.solve()
    crossed = mpc_like_qp(0)
    crossed.lb = crossed.lb.copy()
    crossed.lb[2] = 200.0  # normal force >= 200 N but <= 150 N
    assert backend.update(crossed) == "rejected"
    result = backend.solve()
    assert not result.found and result.x is None and "lower bound above upper bound at x[2]" in result.status
    assert backend.update(mpc_like_qp(1)) in ("vectors", "matrices")  # next valid instance is solved
    assert backend.solve().found


@pytest.mark.parametrize("name", SYNTHETIC)
def test_every_profile_maps_to_native_options(name: str) -> None:
    problem = mpc_like_qp(9)
    reference = reference_solution(problem)
    for profile, rtol in (("default", 1e-1), ("low_accuracy", 1e-1), ("mid_accuracy", 1e-3),
                          ("high_accuracy", 1e-6)):
        backend = native_backend(name)
        backend.setup(problem, profile)
        result = backend.solve()
        if name == "hpipm" and profile == "high_accuracy":
            # HPIPM's balance mode with every tolerance at 1e-9 (the gap's too) ends in NaN on this QP,
            # and says so (bench/profiles.py); through qpsolvers it does the same
            assert not result.found and result.status == "nan_sol"
            assert not qpsolvers_solve(problem, name, backend.options).found
            continue
        assert result.found, (profile, result.status)
        assert_close_x(result.x, reference.x, rtol)
    with pytest.raises(UnknownProfileError, match="unknown settings profile 'fast'"):
        native_backend(name).setup(problem, "fast")
    with pytest.raises(UnknownNativeBackendError, match="no native backend for solver 'gurobi'"):
        native_backend("gurobi")


@requires_foreign
@pytest.mark.parametrize("name", SYNTHETIC)
def test_native_agrees_with_qpsolvers_on_foreign_problems(name: str) -> None:
    paths = sorted(FOREIGN_DIR.glob("LIPMWALK*.npz"), key=lambda p: int(p.stem.removeprefix("LIPMWALK")))
    backend = native_backend(name)
    for i, path in enumerate(paths):
        problem = qpsolvers.Problem.load(str(path))
        if i == 0:
            backend.setup(problem, "high_accuracy")
        else:
            assert backend.update(problem) in ("vectors", "matrices")
        result = backend.solve()
        expected = qpsolvers_solve(problem, name, backend.options)
        assert result.found == bool(expected.found), (path.name, result.status)
        if result.found:
            assert_close_x(result.x, expected.x, 1e-6)
            report = kkt_residuals(problem, result.x, result.y, result.z, result.z_box)
            assert report.max_residual() < 1e-6, (path.name, report)


def test_stacked_csc_matches_scipy_and_detects_new_patterns() -> None:
    rng = np.random.default_rng(11)
    P = rng.standard_normal((5, 5)) * (rng.random((5, 5)) < 0.5) + np.diag(np.arange(1.0, 6.0))
    G = spa.csc_matrix(rng.standard_normal((3, 5)) * (rng.random((3, 5)) < 0.5))
    upper = StackedCSC([P], 5, symmetric="upper")
    expected_upper = spa.triu(0.5 * (P + P.T)).toarray()
    np.testing.assert_allclose(upper.matrix(upper.data([P])).toarray(), expected_upper)
    full = StackedCSC([P], 5, symmetric="full")
    np.testing.assert_allclose(full.matrix(full.data([P])).toarray(), 0.5 * (P + P.T))
    stack = StackedCSC([G, ("select", np.array([4, 0]), -1.0)], 5)
    expected = np.vstack([G.toarray(), -np.eye(5)[[4, 0]]])
    np.testing.assert_allclose(stack.matrix(stack.data([G, None])).toarray(), expected)
    # New values in the same pattern are accepted; an entry outside the pattern is not.
    G2 = G.copy()
    G2.data = G2.data * 3.0
    np.testing.assert_allclose(stack.matrix(stack.data([G2, None])).toarray()[:3], 3.0 * G.toarray())
    dense_new = P.copy()
    dense_new[P == 0.0] = 1.0
    assert upper.data([dense_new]) is None
    assert stack.data([spa.csc_matrix(np.ones((3, 5))), None]) is None


def test_shift_by_one_stage() -> None:
    v = np.arange(6.0)
    np.testing.assert_array_equal(shift_by_one_stage(v, 3), [2.0, 3.0, 4.0, 5.0, 4.0, 5.0])
    np.testing.assert_array_equal(shift_by_one_stage(v, 4), v)  # 4 does not divide 6: unshifted


@pytest.mark.parametrize("name", SYNTHETIC)
def test_warm_and_cold_sequences_differ_only_in_work(name: str) -> None:
    """Replaying an MPC-like sequence warm (shifted previous answer) and cold gives the same answers;
    warm-starting solvers take a different path (not always shorter: a shifted guess can be a worse
    start than the solver's own), the others do exactly the same work, bit for bit."""
    problems = [mpc_like_qp(seed) for seed in range(20, 32)]
    def shift(k: int, x_prev: np.ndarray) -> np.ndarray:
        return shift_by_one_stage(x_prev, 3)  # [u_0, x_1, u_1, x_2, u_2, x_3]: equal stages

    cold = list(replay_sequence(name, problems, "high_accuracy", warm=False, shift=shift))
    warm = list(replay_sequence(name, problems, "high_accuracy", warm=True, shift=shift))
    assert [s.warm for s in cold] == [False] * len(problems)
    assert [s.warm for s in warm] == [False] + [True] * (len(problems) - 1)
    assert [s.update_kind for s in warm] == ["setup"] + ["vectors"] * (len(problems) - 1)
    for c, w, problem in zip(cold, warm, problems):
        assert c.result.found and w.result.found
        assert_close_x(w.result.x, c.result.x, 1e-6)
        report = kkt_residuals(problem, w.result.x, w.result.y, w.result.z, w.result.z_box)
        assert report.max_residual() < 1e-6
    cold_iterations = [s.result.iterations for s in cold]
    warm_iterations = [s.result.iterations for s in warm]
    assert warm_iterations[0] == cold_iterations[0]  # first step: both cold
    if name in HOT_STARTING:
        assert all(s.result.warm_started and s.result.status == "hotstart" for s in warm[1:])
        assert all(s.result.status == "init" for s in cold)
    elif name in WARM_STARTING:
        assert all(s.result.warm_started for s in warm[1:])
        # The guess had an effect: other iteration counts or (OSQP counts in steps of 25) other iterates.
        assert warm_iterations != cold_iterations or any(
            not np.array_equal(w.result.x, c.result.x) for c, w in zip(cold[1:], warm[1:]))
    else:
        assert not any(s.result.warm_started for s in warm)
        assert warm_iterations == cold_iterations
        for c, w in zip(cold, warm):
            np.testing.assert_array_equal(w.result.x, c.result.x)


@requires_foreign
@pytest.mark.parametrize("name", sorted(WARM_STARTING))
def test_warm_sequence_on_foreign_problems_keeps_the_answers(name: str) -> None:
    """Same answers warm and cold wherever both are found; a step after a not-found step starts cold
    (OSQP warm-started from the previous step falsely reports infeasibility at some contact switches
    of this walking sequence; its placeholder x must not become the next guess)."""
    paths = sorted(FOREIGN_DIR.glob("LIPMWALK*.npz"), key=lambda p: int(p.stem.removeprefix("LIPMWALK")))
    problems = [qpsolvers.Problem.load(str(p)) for p in paths]
    cold = list(replay_sequence(name, problems, "mid_accuracy", warm=False))
    warm = list(replay_sequence(name, problems, "mid_accuracy", warm=True))
    assert all(s.result.found for s in cold)
    for i, (c, w) in enumerate(zip(cold, warm)):
        assert w.warm == (i > 0 and warm[i - 1].result.found)
        if w.result.found:
            assert_close_x(w.result.x, c.result.x, 1e-3)
    assert sum(s.result.found for s in warm) >= len(problems) - 5
    assert [s.result.iterations for s in warm] != [s.result.iterations for s in cold]


def test_rejected_first_instance_sets_up_on_the_next_valid_one() -> None:
    crossed = mpc_like_qp(0)
    crossed.ub = crossed.ub.copy()
    crossed.ub[2] = -1.0  # normal force <= -1 N but >= 0 N
    backend = native_backend("osqp")
    assert backend.setup(crossed, "default") == 0.0
    rejected = backend.solve()
    assert not rejected.found and rejected.update_kind == "rejected"
    assert backend.update(mpc_like_qp(1)) == "setup"
    result = backend.solve()
    assert result.found and result.update_kind == "setup" and result.setup_time_s > 0.0


LOGGED_DIR = Path(__file__).resolve().parents[1] / "problems"


def shape(problem: qpsolvers.Problem) -> tuple[int, ...]:
    """(n, rows of G, rows of A)."""
    return (problem.P.shape[0],) + tuple(0 if M is None else M.shape[0] for M in (problem.G, problem.A))


@pytest.mark.parametrize("dataset", ["beam-dense", "beam-sparse"])
def test_native_backends_on_logged_mpc_instances(dataset: str) -> None:
    """The project's own MPC QPs (dense: condensed, P changes per step; sparse: dynamics as equalities),
    replayed in step order through every backend that takes the format, checked against references."""
    from qpbench_husky.log.reader import open_dataset

    instances = []
    for instance in open_dataset(LOGGED_DIR / dataset).iter_instances():
        instances.append(instance)
        if len(instances) == 12:
            break
    references = [reference_solution(inst.problem) for inst in instances]
    # QPALM hits its iteration limit on beam-sparse step 11 at 1e-9 through qpsolvers as well;
    # tests/test_solver_coverage.py checks its native path on these instances at mid accuracy.
    # HPIPM's OCP interface needs the sparse formulation's stages; qpmad and quadprog a P > 0.
    sparse_only, dense_only = ("hpipm_ocp",), (*DENSE_ONLY, "qpalm")
    names = [n for n in sorted(NATIVE_BACKENDS)
             if not (n in dense_only if dataset.endswith("sparse") else n in sparse_only)]
    for name in names:
        steps = list(replay_sequence(name, [inst.problem for inst in instances], "high_accuracy", warm=False))
        for step, inst, ref in zip(steps, instances, references):
            assert ref.reliable, ref.note
            result = step.result
            assert result.found, (name, step.index, result.status)
            report = kkt_residuals(inst.problem, result.x, result.y, result.z, result.z_box)
            assert report.max_residual() < 1e-5, (name, step.index, report)
            assert abs(report.cost - ref.cost) <= 1e-6 * max(1.0, abs(ref.cost)), (name, step.index)
            # |delta u_0| in newtons: ground forces of hundreds of N, agreement to a millinewton
            index = np.asarray(inst.meta["first_input_index"])
            if not ref.same_cost_other_x:
                assert first_input_error_n(result.x, ref.x, index) < 1e-3, (name, step.index)
        # New dimensions (a leg's forces eliminated at a contact change) force a new setup; with the
        # same dimensions a dense instance is an update, a sparse one may change its pattern.
        for step, previous, inst in zip(steps[1:], instances, instances[1:]):
            dims_changed = shape(inst.problem) != shape(previous.problem)
            if dims_changed:
                assert step.update_kind == "resetup"
            elif not inst.problem.has_sparse:
                assert step.update_kind in ("vectors", "matrices")


@pytest.mark.parametrize("name", sorted(set(WARM_STARTING) - {"qpalm"}))  # qpalm: test_solver_coverage.py
def test_warm_replay_of_logged_run_with_layout_shift(name: str) -> None:
    """Warm replay with the controller's layout (inputs and states one step forward, legs entering or
    leaving contact handled by the shift): every step warm, same answers as cold."""
    from qpbench_husky.log.reader import open_dataset

    dataset = "beam-dense" if name in DENSE_ONLY else "beam-sparse"
    instances = [inst for _, inst in zip(range(12), open_dataset(LOGGED_DIR / dataset).iter_instances())]
    problems = [inst.problem for inst in instances]
    shift = shift_from_metas([inst.meta for inst in instances], [p.q.shape[0] for p in problems])
    cold = list(replay_sequence(name, problems, "high_accuracy", warm=False))
    warm = list(replay_sequence(name, problems, "high_accuracy", warm=True, shift=shift))
    assert [s.warm for s in warm] == [False] + [True] * (len(problems) - 1)
    for c, w in zip(cold, warm):
        assert c.result.found and w.result.found, (w.index, w.result.status)
        assert_close_x(w.result.x, c.result.x, 1e-5)
