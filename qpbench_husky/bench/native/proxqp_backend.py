"""ProxQP (proxsuite) through ``proxqp.dense.QP`` / ``proxqp.sparse.QP``: ``init`` once, ``update`` per step.

Layout, as qpsolvers builds it: equalities ``A x = b``; inequality rows ``C = [G; I]`` with
``l = [-inf; lb]``, ``u = [h; ub]`` (bounds stacked as rows rather than ProxQP's native box option,
so that the native path solves the very formulation qpsolvers hands to ProxQP). The dense backend is
used for dense problems and the sparse one for scipy-sparse problems, as qpsolvers chooses; only the
matrices that changed are passed to ``update``. Updates keep the preconditioner computed at setup
(``update_preconditioner=False``, the embedded choice). Warm start: ``initial_guess=WARM_START`` and
``solve(x, y, z)``; a cold solve uses ProxQP's default guess (equality-constrained initial guess), as
``qpsolvers`` does.

Layer: bench.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from proxsuite import proxqp

from ...answer import Answer
from .base import MatrixChanges, NativeBackend, NeedsResetup, QPData
from .layout import StackedCSC, two_sided_blocks, two_sided_bounds

__all__ = ["ProxQPBackend"]


class ProxQPBackend(NativeBackend):
    """ProxQP set up once, updated per instance (proximal ALM; warm start by x, y, z)."""

    name = "proxqp"
    supports_warm_start = True
    warm_start_note = "initial_guess=WARM_START with solve(x, y, z): iterates start from the guess"

    # ProxQP takes Ax = b apart: its two-sided rows are [G; I] (l <= C x <= u).
    def _bounds(self, data: QPData) -> tuple[np.ndarray, np.ndarray]:
        return two_sided_bounds(data, equalities=False)

    def _C_blocks(self, data: QPData) -> list[Any]:
        return two_sided_blocks(data, equalities=False)

    def _H(self, data: QPData) -> Any:
        if not self._sparse:
            return data.P_sym
        values = self._H_layout.data([data.P])
        if values is None:
            raise NeedsResetup("sparsity pattern of P changed")
        return self._H_layout.fill(values)

    def _A(self, data: QPData) -> Any:
        if not data.m_eq:
            return None if self._sparse else np.zeros((0, data.n))
        if not self._sparse:
            return data.dense(data.A)
        values = self._A_layout.data([data.A])
        if values is None:
            raise NeedsResetup("sparsity pattern of A changed")
        return self._A_layout.fill(values)

    def _C(self, data: QPData) -> Any:
        if not self._sparse:
            parts: list[Any] = ([data.dense(data.G)] if data.m_in else []) + ([np.eye(data.n)] if data.has_box else [])
            return np.vstack(parts) if parts else np.zeros((0, data.n))
        values = self._C_layout.data(self._C_blocks(data))
        if values is None:
            raise NeedsResetup("sparsity pattern of G changed")
        return self._C_layout.fill(values)

    def _setup(self, data: QPData) -> float:
        self._sparse = data.is_sparse
        n_in = data.m_in + (data.n if data.has_box else 0)
        if self._sparse:
            # Full symmetric H (ProxQP reads both triangles), fixed patterns for cheap updates.
            self._H_layout = StackedCSC([data.P], data.n, symmetric="full")
            self._A_layout = StackedCSC([data.A] if data.m_eq else [], data.n)
            self._C_layout = StackedCSC(self._C_blocks(data), data.n)
        H, A, C = self._H(data), self._A(data), self._C(data)
        lower, upper = self._bounds(data)
        module = proxqp.sparse if self._sparse else proxqp.dense
        start = time.perf_counter()
        self._qp = module.QP(data.n, data.m_eq, n_in)
        self._qp.settings.verbose = False
        for key, value in self.options.items():
            setattr(self._qp.settings, key, value)
        self._qp.init(H, data.q, A, data.b if data.m_eq else None, C, lower, upper)
        return time.perf_counter() - start

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        lower, upper = self._bounds(data)
        H = self._H(data) if changes.P else None
        A = self._A(data) if changes.A and data.m_eq else None
        C = self._C(data) if changes.G and data.m_in else None
        start = time.perf_counter()
        self._qp.update(H=H, g=data.q, A=A, b=data.b if data.m_eq else None, C=C, l=lower, u=upper,
                        update_preconditioner=False)
        return ("matrices" if changes.any else "vectors"), time.perf_counter() - start

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        warm = x0 is not None
        start = time.perf_counter()
        if warm:
            self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
            z_start = None
            if z0 is not None or z_box0 is not None:
                z_start = np.concatenate([np.zeros(data.m_in) if z0 is None else z0,
                                          (np.zeros(data.n) if z_box0 is None else z_box0)
                                          if data.has_box else np.zeros(0)])
            self._qp.solve(np.asarray(x0, dtype=float), y0, z_start)
        else:
            self._qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            self._qp.solve()
        solve_s = time.perf_counter() - start
        res = self._qp.results
        z_all = np.array(res.z, dtype=float)
        return self._answer(x=np.array(res.x, dtype=float), y=np.array(res.y, dtype=float),
                         z=z_all[:data.m_in], z_box=z_all[data.m_in:] if data.has_box else None,
                         found=res.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED,
                         status=str(res.info.status).rsplit(".", 1)[-1], iterations=int(res.info.iter),
                         solve_time_s=solve_s, warm_started=warm)
