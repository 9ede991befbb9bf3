"""Partial condensing (``partial:B``): B = 1 is the sparse QP, B = H the dense one, every B gives the
same first input, the kept states follow the dynamics, the pattern is fixed per contact schedule (native
solvers update values in place), and the name is checked in one place."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from qpbench_husky.controller.centroidal import CentroidalModel
from qpbench_husky.controller.gait import TrotGait
from qpbench_husky.controller.mpc_qp import MPCConfig, build_mpc_problem, decision_layout
from qpbench_husky.controller.partial_qp import horizon_blocks, kept_state_steps, shift_states
from qpbench_husky.controller.solve import shift_plan
from qpbench_husky.errors import InputError
from qpbench_husky.robot import DEFAULT_PARAMS, Kinematics
from qpbench_husky.vocabulary import block_size, check_formulation, is_formulation

BASE = np.array([0.0, 0.0, 0.28])
FIELDS = ("P", "q", "G", "h", "A", "b", "lb", "ub")


@pytest.fixture(scope="module")
def model():
    kin = Kinematics()
    kin.update(BASE, np.array([0.0, 0.0, 0.0, 1.0]), DEFAULT_PARAMS.nominal_joint_angles_rad())
    centroidal = CentroidalModel(kin.mass_kg, kin.trunk_inertia(BASE))
    return centroidal, kin.lever_arms(BASE)


def _qp(model, formulation: str, horizon: int, t_s: float = 0.47, use_thrust: bool = True, yaw: float = 0.1):
    centroidal, (d, r, e) = model
    cfg = MPCConfig(horizon=horizon, use_thrust=use_thrust)
    schedule = TrotGait().contact_schedule(t_s, horizon, cfg.dt_s)
    dyn = centroidal.discrete(yaw, d, r, e, cfg.dt_s)
    x0 = np.zeros(12)
    x0[0], x0[5], x0[10] = 0.02, 0.27, 0.05
    x_ref = np.zeros((horizon, 12))
    x_ref[:, 5], x_ref[:, 9] = 0.28, 0.2
    layout = decision_layout(schedule, cfg, formulation)
    problem = build_mpc_problem(dyn, x0, x_ref, schedule, cfg, centroidal.mass_kg, formulation, layout)
    return problem, layout, dyn, x0


def _dense(m):
    return None if m is None else (m.toarray() if sp.issparse(m) else np.asarray(m))


def _assert_same_qp(a, b, rtol: float = 1e-12) -> None:
    for name in FIELDS:
        x, y = _dense(getattr(a, name)), _dense(getattr(b, name))
        if x is None or y is None:
            assert x is None and y is None, name
            continue
        assert x.shape == y.shape, name
        finite = np.isfinite(y)
        assert np.array_equal(finite, np.isfinite(x)) and np.array_equal(x[~finite], y[~finite]), name
        scale = max(1.0, float(np.abs(y[finite]).max())) if finite.any() else 1.0
        assert np.abs(x[finite] - y[finite]).max(initial=0.0) <= rtol * scale, name


@pytest.mark.parametrize("horizon", [2, 5, 10])
@pytest.mark.parametrize("use_thrust", [True, False])
def test_block_size_one_is_the_sparse_qp(model, horizon: int, use_thrust: bool) -> None:
    partial, layout, _, _ = _qp(model, "partial:1", horizon, use_thrust=use_thrust)
    sparse, sparse_layout, _, _ = _qp(model, "sparse", horizon, use_thrust=use_thrust)
    _assert_same_qp(partial, sparse)
    assert layout.state_steps == sparse_layout.state_steps == tuple(range(1, horizon + 1))
    # The same pattern too: B = 1 condenses nothing.
    for name in ("P", "A", "G"):
        assert (getattr(partial, name) != getattr(sparse, name)).nnz == 0


@pytest.mark.parametrize("horizon", [1, 5, 10, 20])
def test_block_size_horizon_is_the_dense_qp(model, horizon: int) -> None:
    """(At horizon 1, partial:1 is one block: the dense QP, not the sparse one.)"""
    partial, layout, _, _ = _qp(model, f"partial:{horizon}", horizon)
    dense, _, _, _ = _qp(model, "dense", horizon)
    _assert_same_qp(partial, dense)
    assert layout.state_steps == () and partial.A is None and sp.issparse(partial.P)


@pytest.mark.parametrize("horizon,blocks", [(5, (2, 3, 4)), (10, (2, 3, 4, 7)), (20, (4, 6)), (40, (4,))])
@pytest.mark.parametrize("t_s", [0.2, 0.47])
def test_every_block_size_gives_the_first_input_of_dense_and_sparse(model, horizon: int, blocks: tuple[int, ...],
                                                                      t_s: float) -> None:
    u0 = {}
    for formulation in ("dense", "sparse", *(f"partial:{b}" for b in blocks)):
        problem, layout, dyn, x0 = _qp(model, formulation, horizon, t_s=t_s)
        sol = qpsolvers.solve_problem(problem, "proxqp", eps_abs=1e-11, eps_rel=0.0)
        assert sol.found, formulation
        u0[formulation] = layout.inputs(sol.x)[0]
        if layout.state_steps:  # the kept states are where the inputs take the model
            x, states = x0, {}
            for k, u in enumerate(layout.inputs(sol.x)):
                x = dyn.A @ x + dyn.B @ u + dyn.c
                states[k + 1] = x
            np.testing.assert_allclose(layout.states(sol.x), [states[k] for k in layout.state_steps], atol=1e-7)
    scale = np.abs(u0["dense"]).max()
    for formulation, u in u0.items():
        assert np.abs(u - u0["dense"]).max() <= 1e-6 * scale, formulation


def test_blocks_and_kept_states() -> None:
    assert horizon_blocks(10, 4) == ((0, 4), (4, 8), (8, 10))
    assert kept_state_steps("partial:4", 10) == (4, 8, 10)
    assert kept_state_steps("partial:10", 10) == () == kept_state_steps("dense", 10)
    assert kept_state_steps("sparse", 3) == (1, 2, 3) == kept_state_steps("partial:1", 3)
    assert [block_size(f, 10) for f in ("dense", "sparse", "partial:4")] == [10, 1, 4]


def test_the_pattern_is_fixed_per_contact_schedule(model) -> None:
    """Another state, yaw and lever arms on the same schedule: new values, the same CSC structure, so
    a native solver updates its matrices in place instead of a new setup."""
    from qpbench_husky.bench.native import NATIVE_BACKENDS

    a, layout, _, _ = _qp(model, "partial:3", 10, yaw=0.1)
    centroidal, (d, r, e) = model
    b, _, _, _ = _qp((centroidal, (d * 1.05, r * 0.95, e)), "partial:3", 10, yaw=-0.3)
    for name in ("P", "A", "G"):
        ma, mb = getattr(a, name), getattr(b, name)
        assert np.array_equal(ma.indices, mb.indices) and np.array_equal(ma.indptr, mb.indptr), name
        ma.check_format(full_check=True)
    assert not np.allclose(a.P.data, b.P.data)
    for solver in ("osqp", "piqp"):
        backend = NATIVE_BACKENDS[solver]()
        backend.setup(b, "high_accuracy" if solver == "piqp" else "default")
        assert backend.solve().found
        assert backend.update(a) == "matrices"
        answer = backend.solve()
        assert answer.found and answer.update_kind == "matrices"


def test_hpipm_ocp_reads_the_blocks_as_stages(model) -> None:
    """The block-end states are stages: HPIPM's Riccati solver takes the partially condensed QP
    (its x_s-input cross terms are the stage's S) and lands on the dense optimum."""
    if "hpipm_ocp" not in qpsolvers.available_solvers:
        pytest.skip("hpipm_ocp needs qpbench-husky[casadi]")
    from qpbench_husky.adapters.ocp_structure import ocp_structure

    problem, layout, _, _ = _qp(model, "partial:4", 10)
    structure = ocp_structure(layout.n_var, problem.A, problem.G, problem.P)
    assert structure.N == 3 and structure.nx_state == 12
    dense, dense_layout, _, _ = _qp(model, "dense", 10)
    ref = qpsolvers.solve_problem(dense, "proxqp", eps_abs=1e-11, eps_rel=0.0)
    sol = qpsolvers.solve_problem(problem, "hpipm_ocp", tol_stat=1e-10, tol_eq=1e-10, tol_ineq=1e-10,
                                  tol_comp=1e-10, tol_dual_gap=1e-10)
    assert sol.found
    u_ref = dense_layout.inputs(ref.x)[0]
    assert np.abs(layout.inputs(sol.x)[0] - u_ref).max() <= 1e-5 * np.abs(u_ref).max()


def test_warm_start_shift_of_kept_states() -> None:
    steps = (1, 2, 3)
    states = np.arange(36, dtype=float).reshape(3, 12)
    np.testing.assert_array_equal(shift_states(states, steps), np.concatenate([states[1:], states[-1:]]))
    # Block ends 4, 8, 10: x_5 and x_9 lie between kept states, x_11 beyond the last.
    states = np.array([[4.0] * 12, [8.0] * 12, [10.0] * 12])
    np.testing.assert_allclose(shift_states(states, (4, 8, 10))[:, 0], [5.0, 9.0, 10.0])
    layout = decision_layout(np.ones((10, 4), dtype=bool), MPCConfig(horizon=10), "partial:4")
    z = shift_plan(np.ones((10, 16)), states, layout)
    np.testing.assert_allclose(layout.states(z)[:, 0], [5.0, 9.0, 10.0])
    assert np.all(layout.inputs(z) == 1.0)


@pytest.mark.parametrize("value,horizon,message", [
    ("partial:0", 5, "integer from 1 to the horizon 5"),
    ("partial:6", 5, "integer from 1 to the horizon 5"),
    ("partial:2.5", 5, "integer from 1"),
    ("partial:x", 5, "integer from 1"),
    ("partial:04", 5, "integer from 1"),
    ("partial:", 5, "integer from 1"),
    ("partial:-1", 5, "integer from 1"),
    ("banded", 5, "unknown formulation 'banded'"),
])
def test_formulation_names_are_checked_in_one_line(value: str, horizon: int, message: str) -> None:
    with pytest.raises(InputError, match=message) as info:
        check_formulation(value, horizon)
    assert "\n" not in str(info.value)
    assert not is_formulation(value) or value == "partial:6"


def test_accepted_formulation_names() -> None:
    for value in ("dense", "sparse", "partial:1", "partial:5", "partial:40"):
        assert check_formulation(value, 40) == value and is_formulation(value)
    assert check_formulation("partial:99") == "partial:99"  # no horizon: any B >= 1
    with pytest.raises(ValueError, match="unknown formulation"):
        decision_layout(np.ones((5, 4), dtype=bool), MPCConfig(), "partial:6")
