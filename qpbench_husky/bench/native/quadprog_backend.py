"""quadprog with a factorised P: ``R^{-1}`` from the Cholesky factor of P computed once per distinct P.

quadprog (Goldfarb-Idnani dual active set) keeps no state between calls: the "setup" an embedded
deployment can do once is the factorisation ``P = R'R`` (R upper triangular) and passing ``R^{-1}``
with ``factorized=True``, which skips quadprog's own factorisation on every call. The factor is
recomputed only when P's values change ("matrices"). Layout: ``C' x >= b`` with
``C = -[A; G; -I_L; I_U]'`` and ``b = -[b; h; -lb_L; ub_U]`` (first ``m_eq`` rows equalities), finite
bounds only. quadprog has no warm start: ``initvals`` are ignored and warm == cold. P must be
positive definite; otherwise the Cholesky factorisation fails and the solve reports it (not found).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import quadprog
import scipy.linalg

from .base import NativeBackend, QPData, _Raw

__all__ = ["QuadprogBackend"]


class QuadprogBackend(NativeBackend):
    """quadprog fed R^{-1} (factorised once per distinct P); stateless otherwise, no warm start."""

    name = "quadprog"
    supports_warm_start = False
    warm_start_note = "none: quadprog takes no initial guess (initvals ignored)"

    def _tolerance_options(self, eps_abs: float) -> dict[str, Any]:
        return {}  # exact active-set method: no tolerance options

    def _factorise(self, P_sym: np.ndarray) -> float:
        self._P = P_sym
        start = time.perf_counter()
        try:
            L = np.linalg.cholesky(P_sym)
            self._R_inv = scipy.linalg.solve_triangular(L.T, np.eye(P_sym.shape[0]), lower=False)
            self._factor_error = None
        except np.linalg.LinAlgError as exc:
            self._R_inv = None
            self._factor_error = f"P is not positive definite ({exc})"
        return time.perf_counter() - start

    def _constraints(self, data: QPData) -> None:
        lb, ub = data.lb_or_inf(), data.ub_or_inf()
        lower, upper = np.flatnonzero(np.isfinite(lb)), np.flatnonzero(np.isfinite(ub))
        eye = np.eye(data.n)
        rows = [data.dense(data.A) if data.m_eq else np.zeros((0, data.n)),
                data.dense(data.G) if data.m_in else np.zeros((0, data.n)), -eye[lower], eye[upper]]
        rhs = [data.b if data.m_eq else np.zeros(0), data.h if data.m_in else np.zeros(0), -lb[lower], ub[upper]]
        self._C = -np.vstack(rows).T
        self._b = -np.concatenate(rhs)
        self._lower_idx, self._upper_idx = lower, upper

    def _setup(self, data: QPData) -> float:
        self._constraints(data)
        return self._factorise(data.P_sym_dense())

    def _update(self, data: QPData) -> tuple[str, float]:
        old_C = self._C
        self._constraints(data)
        P_sym = data.P_sym_dense()
        if not np.array_equal(P_sym, self._P):
            return "matrices", self._factorise(P_sym)
        # New constraint matrix values need no solver work (quadprog keeps no state) but are "matrices".
        return ("vectors" if np.array_equal(old_C, self._C) else "matrices"), 0.0

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> _Raw:
        data = self.data
        assert data is not None
        if self._R_inv is None:
            return _Raw(None, None, None, None, False, str(self._factor_error), None, 0.0, False)
        start = time.perf_counter()
        try:
            x, _f, _xu, iterations, lagrangian, _iact = quadprog.solve_qp(
                self._R_inv, -data.q, self._C, self._b, data.m_eq, factorized=True)
        except ValueError as exc:  # "constraints are inconsistent, no solution"
            return _Raw(None, None, None, None, False, str(exc), None, time.perf_counter() - start, False)
        solve_s = time.perf_counter() - start
        m_eq, m_in, n_lower = data.m_eq, data.m_in, self._lower_idx.shape[0]
        z_box = None
        if data.has_box:
            z_box = np.zeros(data.n)
            z_box[self._lower_idx] -= lagrangian[m_eq + m_in:m_eq + m_in + n_lower]
            z_box[self._upper_idx] += lagrangian[m_eq + m_in + n_lower:]
        return _Raw(x=np.asarray(x, dtype=float), y=lagrangian[:m_eq].copy(), z=lagrangian[m_eq:m_eq + m_in].copy(),
                    z_box=z_box, found=True, status="solved", iterations=int(iterations[0]),
                    solve_time_s=solve_s, warm_started=False)
