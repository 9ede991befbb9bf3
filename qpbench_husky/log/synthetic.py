"""Random QPs with the centroidal MPC's shapes and sparsity, for testing and timing the log.

Not a model of the robot: the values are random, only the structure is the MPC's (horizon N,
16 inputs per step = 4 ground forces of 3 components + 4 thrusts, 12 states):

- ``dense`` (condensed): n = 16 N variables; P (n, n) dense PSD; G stacks 4 friction-pyramid
  rows per leg and step plus 8 further rows per step (4 N 5 + 8 N rows in all, as in the issue's
  sizing); box bounds on every variable.
- ``sparse``: n = 12 N + 16 N variables; P diagonal, A (12 N, n) dynamics-like banded
  equalities, G the friction rows (on inputs only); all three ``scipy.sparse.csc_matrix``.

Every problem is feasible (zero inputs satisfy all inequalities) and strictly convex.

Layer: log.
"""

from __future__ import annotations

import numpy as np
import qpsolvers
import scipy.sparse as spa

from ..controller.types import N_INPUT, N_STATE, SolveOutcome, StepMeta

__all__ = ["mpc_shaped_problem", "mpc_step_meta", "solved_outcome"]


def mpc_shaped_problem(rng: np.random.Generator, formulation: str = "dense", horizon: int = 5) -> qpsolvers.Problem:
    """A random feasible QP of the MPC's shapes (see module docstring); every array float64."""
    n_u = N_INPUT * horizon
    n_fric = 4 * 5 * horizon  # 4 legs x 5 rows (4 pyramid faces + f_z <= max) per step
    if formulation == "dense":
        n = n_u
        factor = rng.standard_normal((n, n)) * 0.1
        P = factor.T @ factor + 1e-4 * np.eye(n)
        P = 0.5 * (P + P.T)  # exactly symmetric, as the validator requires
        G = np.zeros((n_fric + 8 * horizon, n))
        G[:n_fric, :] = rng.standard_normal((n_fric, n)) * (rng.random((n_fric, n)) < 0.1)
        G[n_fric:, :] = rng.standard_normal((8 * horizon, n))
        h = rng.random(G.shape[0]) + 1.0  # x = 0 is strictly feasible
        h[-1] = np.inf  # an inactive row, as the MPC writes for disabled limits
        return qpsolvers.Problem(P, rng.standard_normal(n), G, h, None, None,
                                 np.full(n, -150.0), np.full(n, 150.0))
    if formulation == "sparse":
        n_x = N_STATE * horizon
        n = n_x + n_u
        P = spa.diags(rng.random(n) + 1e-3, format="csc")
        rows, cols, vals = [np.arange(n_x)], [np.arange(n_x)], [np.ones(n_x)]
        for k in range(1, horizon):  # -A x_{k-1} blocks, 30 non-zeros each
            r = rng.integers(0, N_STATE, 30)
            c = rng.integers(0, N_STATE, 30)
            rows.append(N_STATE * k + r)
            cols.append(N_STATE * (k - 1) + c)
            vals.append(rng.standard_normal(30))
        for k in range(horizon):  # -B u_k blocks
            r = rng.integers(0, N_STATE, 40)
            c = rng.integers(0, N_INPUT, 40)
            rows.append(N_STATE * k + r)
            cols.append(n_x + N_INPUT * k + c)
            vals.append(rng.standard_normal(40))
        A = spa.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_x, n))
        # Friction rows act on the inputs only (as the MPC's do), so u = 0 is feasible.
        G = spa.hstack([spa.csc_matrix((n_fric, n_x)),
                        spa.random(n_fric, n_u, density=0.05, format="csc", random_state=rng)], format="csc")
        lb = np.concatenate([np.full(n_x, -np.inf), np.zeros(n_u)])
        ub = np.concatenate([np.full(n_x, np.inf), np.full(n_u, 150.0)])
        return qpsolvers.Problem(P, rng.standard_normal(n), G, np.ones(n_fric), A,
                                 rng.standard_normal(n_x), lb, ub)
    raise ValueError(f"unknown formulation {formulation!r} (expected 'dense' or 'sparse')")


def mpc_step_meta(rng: np.random.Generator, step_index: int, *, run_id: str = "synthetic", scenario: str = "trot",
                  formulation: str = "dense", horizon: int = 5, dt_s: float = 0.01) -> StepMeta:
    """Metadata of MPC step ``step_index`` of a trot-like gait: diagonal pairs alternate every
    15 steps (0.3 s period at 100 Hz)."""
    pair_a = np.array([True, False, False, True])
    schedule = np.array([pair_a if ((step_index + k) // 15) % 2 == 0 else ~pair_a for k in range(horizon)])
    return StepMeta(run_id=run_id, scenario=scenario, formulation=formulation, horizon=horizon, dt_s=dt_s,
                    step_index=step_index, t_s=step_index * dt_s, contact_schedule=schedule,
                    gait_phase=(step_index % 30) / 30.0, x0=rng.standard_normal(N_STATE),
                    x_ref=rng.standard_normal((horizon, N_STATE)), solver="quadprog",
                    solver_settings={"eps_abs": 1e-8}, first_input_index=np.arange(N_INPUT))


def solved_outcome(problem: qpsolvers.Problem, rng: np.random.Generator, solve_time_s: float = 2e-4) -> SolveOutcome:
    """An outcome carrying a solution-shaped vector and duals (random values, not a solve)."""
    n = problem.q.size
    m = 0 if problem.G is None else problem.G.shape[0]
    p = 0 if problem.A is None else problem.A.shape[0]
    solution = qpsolvers.Solution(problem=problem, found=True, obj=float(rng.standard_normal()),
                                  x=rng.standard_normal(n), y=rng.standard_normal(p), z=rng.random(m),
                                  z_box=rng.standard_normal(n))
    return SolveOutcome(solution=solution, status="solved", solve_time_s=solve_time_s, used_fallback=False)
