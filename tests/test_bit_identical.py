"""A short beam walk gives the same trajectory and the same logged QPs, bit for bit, as the code the
stored fingerprint was made with (``tests/data/bit_identical_fingerprint.json``, produced by the code
of main without the performance work, last for the compiled MPC build (controller/build_kernels.py),
whose condensed P, q and model B differ from the numpy forms by rounding (<= 1e-12 relative, tested
in tests/test_build_kernels.py); regenerate it with ``python tests/bit_identical_support.py`` only for an intended change,
and say so in the commit)."""

from __future__ import annotations

import json

import pytest

from bit_identical_support import CASES, FINGERPRINT_PATH, fingerprint


@pytest.mark.parametrize("scenario,formulation,duration_s", CASES)
def test_beam_walk_bit_identical(scenario: str, formulation: str, duration_s: float) -> None:
    stored = json.loads(FINGERPRINT_PATH.read_text())["cases"][f"{scenario}/{formulation}/{duration_s}"]
    now = fingerprint(scenario, formulation, duration_s)
    assert now["n_qps"] == stored["n_qps"]
    first_diff = next((i for i, (a, b) in enumerate(zip(now["qps"], stored["qps"])) if a != b), None)
    assert first_diff is None, f"logged QP of MPC step {first_diff} differs from the stored fingerprint"
    changed = sorted(k for k in stored["trace"] if now["trace"].get(k) != stored["trace"][k])
    assert not changed, f"trace arrays differ from the stored fingerprint: {changed}"
    assert now["final_base_pos_m"] == stored["final_base_pos_m"]
    assert now["survived"] == stored["survived"]


def test_sparse_build_matrices_are_valid_csc() -> None:
    """The sparse build skips scipy's validation for arrays made canonical once per layout: the
    matrices it returns must pass scipy's full check and equal the validating construction."""
    import numpy as np
    import scipy.sparse as sp

    from qpbench_husky.controller import mpc_qp
    from qpbench_husky.controller.centroidal import CentroidalModel

    cfg = mpc_qp.MPCConfig()
    model = CentroidalModel(6.6, np.diag([0.02, 0.05, 0.05]))
    rng = np.random.default_rng(0)
    dyn = model.discrete(0.1, rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), cfg.dt_s)
    schedule = np.array([[1, 0, 0, 1]] * 3 + [[0, 1, 1, 0]] * 2, dtype=bool)
    x_ref = np.zeros((cfg.horizon, 12))
    problem = mpc_qp.build_mpc_problem(dyn, np.zeros(12), x_ref, schedule, cfg, model.mass_kg, "sparse")
    for m in (problem.P, problem.A, problem.G):
        assert isinstance(m, sp.csc_matrix)
        m.check_format(full_check=True)
        again = mpc_qp._csc_checked(m.data, m.indices, m.indptr, m.shape)
        assert (again != m).nnz == 0 and again.indices.dtype == m.indices.dtype
    dense = mpc_qp.build_mpc_problem(dyn, np.zeros(12), x_ref, schedule, cfg, model.mass_kg, "dense")
    assert dense.G.flags.writeable and problem.lb.flags.writeable  # callers own their arrays


def test_discrete_is_forward_euler_bit_for_bit() -> None:
    """CentroidalModel.discrete builds A, B, c block by block: the same bits as I + dt A_c, dt B_c,
    dt h_g from continuous()."""
    import numpy as np

    from qpbench_husky.controller.centroidal import CentroidalModel

    model = CentroidalModel(6.6, np.array([[0.02, 0.001, 0.0], [0.001, 0.05, 0.0], [0.0, 0.0, 0.05]]))
    rng = np.random.default_rng(1)
    for yaw in (0.0, -0.0, 0.3, -2.0):
        d, r, e = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
        a_c, b_c, h_g = model.continuous(yaw, d, r, e)
        dyn = model.discrete(yaw, d, r, e, 0.01)
        for got, want in ((dyn.A, np.eye(12) + 0.01 * a_c), (dyn.B, 0.01 * b_c), (dyn.c, 0.01 * h_g)):
            assert got.tobytes() == want.tobytes()
