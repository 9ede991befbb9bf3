"""The MPC QP written once more in CVXPY, from the model, as a parametrised (DPP) problem.

Layer: controller. Same model and cost as :mod:`~qpbench_husky.controller.mpc_qp`:

    min  sum_k (x_k - x_ref,k)' Q (x_k - x_ref,k) + sum_k (u_k - u_nom,k)' R (u_k - u_nom,k)
    s.t. x_{k+1} = A x_k + B u_k + c,  friction pyramid on stance legs,  input bounds

Parameters (change every step): the initial state ``x0`` (12,), the reference ``x_ref`` (N, 12), the
discrete dynamics ``A`` (12, 12), ``B`` (12, 16), ``c`` (12,) and the nominal inputs ``u_nom``. The
contact schedule changes the problem's structure (eliminated swing-leg forces and thrusts, as in
the hand-built QP), so there is one CVXPY problem per schedule, cached by its
:class:`~qpbench_husky.controller.mpc_qp.DecisionLayout`; CVXPY canonicalises each once and then
only re-applies the parameters. The decision vector returned is the hand-built sparse formulation's
(``[x_1..x_N, active inputs]``), so answers can be compared and checked on the same QP.

:func:`model_data_from_sparse_problem` recovers (A, B, c, u_nom) from a logged sparse-formulation
instance (its equality rows are the dynamics), so logged runs can be replayed through CVXPY. A dense
(condensed) instance does not determine B uniquely and cannot be replayed this way.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import qpsolvers
import scipy.sparse as sp

from .mpc_qp import DecisionLayout, MPCConfig

__all__ = ["ModelData", "CvxpyMPC", "model_data_from_sparse_problem", "CVXPY_SOLVER_NAMES"]

#: qpsolvers name -> CVXPY solver name, for the solvers both know.
CVXPY_SOLVER_NAMES: dict[str, str] = {"osqp": "OSQP", "clarabel": "CLARABEL", "piqp": "PIQP", "scs": "SCS",
                                      "proxqp": "PROXQP", "daqp": "DAQP", "highs": "HIGHS", "cvxopt": "CVXOPT",
                                      "ecos": "ECOS", "qoco": "QOCO"}


@dataclass(frozen=True)
class ModelData:
    """What changes per MPC step: ``A`` (12, 12), ``B`` (12, 16), ``c`` (12,), ``x0`` (12,),
    ``x_ref`` (N, 12), ``u_nom`` (n_input_var,) in the layout's input order (N)."""

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    x0: np.ndarray
    x_ref: np.ndarray
    u_nom: np.ndarray


class CvxpyMPC:
    """The CVXPY problem of one contact schedule (``layout``), parametrised by :class:`ModelData`."""

    def __init__(self, layout: DecisionLayout, config: MPCConfig) -> None:
        n = layout.horizon
        self.layout = layout
        self.A = cp.Parameter((12, 12), name="A")
        self.B = cp.Parameter((12, 16), name="B")
        self.c = cp.Parameter(12, name="c")
        self.x0 = cp.Parameter(12, name="x0")
        self.x_ref = cp.Parameter((n, 12), name="x_ref")
        self.u_nom = cp.Parameter(layout.n_input_var, name="u_nom")
        self.x = cp.Variable((n, 12), name="x")
        self.u = cp.Variable(layout.n_input_var, name="u")
        sqrt_q = np.sqrt(np.asarray(config.state_weights, dtype=float))
        cost = cp.sum_squares((self.x - self.x_ref) @ np.diag(sqrt_q))
        cost += cp.sum_squares(cp.multiply(np.sqrt(layout.r_diag), self.u - self.u_nom))
        # x_0 is a variable pinned to the parameter: A @ x0 would be parameter x parameter (not DPP).
        x_init = cp.Variable(12, name="x_init")
        cons = [x_init == self.x0]
        x_prev: cp.Expression = x_init
        for k in range(n):
            sl = layout.step_slices[k]
            cols = layout.active_cols[k]
            drive = self.B[:, cols] @ self.u[sl] if cols.size else 0
            cons.append(self.x[k] == self.A @ x_prev + drive + self.c)
            x_prev = self.x[k]
        fr, fc, fv, n_fric = layout.friction_coo
        if n_fric:
            off = layout.input_offset
            G = sp.csr_matrix((fv, (fr, fc - off)), shape=(n_fric, layout.n_input_var))
            cons.append(G @ self.u <= 0)
        cons += [self.u >= layout.lb_u, self.u <= layout.ub_u]
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        if not self.problem.is_dpp():
            raise AssertionError("MPC problem must be DPP")  # a modelling bug, not user input

    def solve(self, data: ModelData, solver: str = "clarabel", **kwargs: object) -> np.ndarray | None:
        """Set the parameters and solve; returns the sparse-formulation decision vector (12 N + nu,)
        or None when the solver gave no solution."""
        self.A.value, self.B.value, self.c.value = data.A, data.B, data.c
        self.x0.value, self.x_ref.value, self.u_nom.value = data.x0, data.x_ref, data.u_nom
        name = CVXPY_SOLVER_NAMES.get(solver, solver.upper())
        self.problem.solve(solver=name, **kwargs)
        if self.x.value is None or self.u.value is None:
            return None
        return np.concatenate([np.asarray(self.x.value).reshape(-1), np.asarray(self.u.value)])


def model_data_from_sparse_problem(problem: qpsolvers.Problem, layout: DecisionLayout, x0: np.ndarray,
                                   x_ref: np.ndarray) -> ModelData:
    """(A, B, c, u_nom) of a sparse-formulation instance built by ``build_mpc_problem``: its
    equalities are x_1 - B u_0 = A x0 + c and x_{k+1} - A x_k - B u_k = c, its input cost
    diagonal 2 R and linear term -2 R u_nom. Needs horizon >= 2 (A and c are read from step 1).
    Raises ValueError when the problem does not have that structure."""
    if layout.formulation != "sparse" or layout.horizon < 2:
        raise ValueError("model data are recoverable from sparse-formulation instances with horizon >= 2 only")
    if problem.A is None or problem.b is None:
        raise ValueError("sparse instance without dynamics equalities")
    aeq = sp.csr_matrix(problem.A)
    nx = 12 * layout.horizon
    a = -aeq[12:24, 0:12].toarray()
    c = np.asarray(problem.b[12:24], dtype=float)
    b = np.zeros((12, 16))
    for k in range(layout.horizon):
        cols = layout.active_cols[k]
        if cols.size:
            b[:, cols] = -aeq[12 * k:12 * k + 12, layout.input_index[k, cols]].toarray()
    p_diag = sp.csr_matrix(problem.P).diagonal() if sp.issparse(problem.P) else np.diag(problem.P)
    u_nom = -np.asarray(problem.q[nx:], dtype=float) / p_diag[nx:]
    x0 = np.asarray(x0, dtype=float)
    if not np.allclose(problem.b[:12], a @ x0 + c, rtol=1e-9, atol=1e-9):
        raise ValueError("first dynamics rows do not match A x0 + c: not an MPC instance of this model")
    return ModelData(A=a, B=b, c=c, x0=x0, x_ref=np.asarray(x_ref, dtype=float), u_nom=u_nom)
