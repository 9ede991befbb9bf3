"""quadprog with a factorised P: ``R^{-1}`` from the Cholesky factor of P computed once per distinct P.

quadprog (Goldfarb-Idnani dual active set) keeps no state between calls: the "setup" an embedded
deployment can do once is the factorisation ``P = R'R`` (R upper triangular) and passing ``R^{-1}``
with ``factorized=True``, which skips quadprog's own factorisation on every call. The factor is
recomputed only when P's values change ("matrices"). Layout: ``C' x >= b`` with
``C = -[A; G; -I_L; I_U]'`` and ``b = -[b; h; -lb_L; ub_U]`` (first ``m_eq`` rows equalities), finite
bounds only. quadprog has no warm start: ``initvals`` are ignored and warm == cold. P must be
positive definite; otherwise the Cholesky factorisation fails and the solve reports it (not found).

Layer: bench.
"""

from __future__ import annotations

import time

import numpy as np
import quadprog
import scipy.linalg
import scipy.linalg.lapack

from ...answer import Answer
from .base import MatrixChanges, NativeBackend, QPData

__all__ = ["QuadprogBackend"]


class QuadprogBackend(NativeBackend):
    """quadprog fed R^{-1} (factorised once per distinct P); stateless otherwise, no warm start."""

    name = "quadprog"
    supports_warm_start = False
    warm_start_note = "none: quadprog takes no initial guess (initvals ignored)"
    _R_inv: np.ndarray | None = None
    _factor_error: str | None = None

    def _factorise(self, P_sym: np.ndarray) -> float:
        start = time.perf_counter()
        try:
            R = np.linalg.cholesky(P_sym).T  # P = R'R, R upper triangular
        except np.linalg.LinAlgError as exc:
            self._R_inv, self._factor_error = None, f"P is not positive definite ({exc})"
            return time.perf_counter() - start
        # LAPACK's triangular inverse: 2-3x faster than solving R X = I for an 80x80 P.
        R_inv, info = scipy.linalg.lapack.dtrtri(R, lower=0)
        if info != 0:
            self._R_inv, self._factor_error = None, f"Cholesky factor of P is singular (dtrtri info {info})"
        else:
            self._R_inv, self._factor_error = R_inv, None
        return time.perf_counter() - start

    def _finite_bounds(self, data: QPData) -> tuple[np.ndarray, np.ndarray]:
        return data.finite_bound_indices

    def _rhs(self, data: QPData) -> np.ndarray:
        rhs = [data.b if data.m_eq else np.zeros(0), data.h if data.m_in else np.zeros(0),
               -data.lb_or_inf()[self._lower_idx], data.ub_or_inf()[self._upper_idx]]
        return -np.concatenate(rhs)

    def _constraints(self, data: QPData) -> None:
        self._lower_idx, self._upper_idx = self._finite_bounds(data)
        eye = np.eye(data.n)
        rows = [data.dense(data.A) if data.m_eq else np.zeros((0, data.n)),
                data.dense(data.G) if data.m_in else np.zeros((0, data.n)), -eye[self._lower_idx],
                eye[self._upper_idx]]
        self._C = -np.vstack(rows).T
        self._b = self._rhs(data)

    def _setup(self, data: QPData) -> float:
        self._constraints(data)
        return self._factorise(data.P_sym)

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        lower, upper = self._finite_bounds(data)
        same_bounds = np.array_equal(lower, self._lower_idx) and np.array_equal(upper, self._upper_idx)
        if changes.G or changes.A or not same_bounds:
            self._constraints(data)  # quadprog keeps no state: new rows cost no solver work
        else:
            self._b = self._rhs(data)
        factor_s = self._factorise(data.P_sym) if changes.P else 0.0
        return ("matrices" if changes.any else "vectors"), factor_s

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        if self._R_inv is None:
            return self._answer(None, None, None, None, False, str(self._factor_error), None, 0.0, False)
        start = time.perf_counter()
        try:
            x, _f, _xu, iterations, lagrangian, _iact = quadprog.solve_qp(
                self._R_inv, -data.q, self._C, self._b, data.m_eq, factorized=True)
        except ValueError as exc:  # "constraints are inconsistent, no solution"
            return self._answer(None, None, None, None, False, str(exc), None, time.perf_counter() - start, False)
        solve_s = time.perf_counter() - start
        m_eq, m_in, n_lower = data.m_eq, data.m_in, self._lower_idx.shape[0]
        z_box = None
        if data.has_box:
            z_box = np.zeros(data.n)
            z_box[self._lower_idx] -= lagrangian[m_eq + m_in:m_eq + m_in + n_lower]
            z_box[self._upper_idx] += lagrangian[m_eq + m_in + n_lower:]
        return self._answer(x=np.asarray(x, dtype=float), y=lagrangian[:m_eq].copy(),
                         z=lagrangian[m_eq:m_eq + m_in].copy(), z_box=z_box, found=True, status="solved",
                         iterations=int(iterations[0]), solve_time_s=solve_s, warm_started=False)
