"""Clarabel through ``clarabel.DefaultSolver``: built once, ``update(q, b, P, A)`` per step.

Layout: cone rows ``[A; G; -I_L; I_U]`` with ``b = [b; h; -lb_L; ub_U]``, a zero cone for the
equalities and a nonnegative cone for the rest, where ``L``/``U`` are the variables with a finite lower /
upper bound (qpsolvers stacks every bound and lets Clarabel's presolve drop the infinite ones; rows
only for finite bounds give the same problem without presolve work). ``P`` is passed as its upper
triangle. Data updates (``q``, ``b`` and the values of ``P`` and ``A``, same pattern) are supported by
this Clarabel version when ``is_data_update_allowed()`` (no presolve reduction, no chordal
decomposition); otherwise, or when the pattern or the set of finite bounds changes, the solver is
rebuilt. No warm start: Clarabel is an interior-point method without an initial-guess API.

Layer: bench.
"""

from __future__ import annotations

import time
from typing import Any

import clarabel
import numpy as np

from ...answer import Answer
from .base import MatrixChanges, NativeBackend, NeedsResetup, QPData, csc_value_updates
from .layout import StackedCSC

__all__ = ["ClarabelBackend"]


class ClarabelBackend(NativeBackend):
    """Clarabel built once, data updated per instance (interior point; no warm start)."""

    name = "clarabel"
    supports_warm_start = False
    warm_start_note = "none: interior-point method, no initial-guess API (initvals ignored)"

    def _finite_bounds(self, data: QPData) -> tuple[np.ndarray, np.ndarray]:
        return data.finite_bound_indices

    def _blocks(self, data: QPData) -> list[Any]:
        blocks: list[Any] = [M for M, m in ((data.A, data.m_eq), (data.G, data.m_in)) if m]
        return blocks + [("select", self._lower_idx, -1.0), ("select", self._upper_idx, 1.0)]

    def _rhs(self, data: QPData) -> np.ndarray:
        parts = [data.b if data.m_eq else np.zeros(0), data.h if data.m_in else np.zeros(0),
                 -data.lb_or_inf()[self._lower_idx], data.ub_or_inf()[self._upper_idx]]
        return np.concatenate(parts)

    def _setup(self, data: QPData) -> float:
        self._lower_idx, self._upper_idx = self._finite_bounds(data)
        self._P_layout = StackedCSC([data.P], data.n, symmetric="upper")
        blocks = self._blocks(data)
        self._A_layout = StackedCSC(blocks, data.n)
        Pdata, Adata = self._P_layout.data([data.P]), self._A_layout.data(blocks)
        assert Pdata is not None and Adata is not None  # built from these very matrices
        cones = []
        if data.m_eq:
            cones.append(clarabel.ZeroConeT(data.m_eq))
        n_ineq = data.m_in + self._lower_idx.shape[0] + self._upper_idx.shape[0]
        if n_ineq:
            cones.append(clarabel.NonnegativeConeT(n_ineq))
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for key, value in self.options.items():
            setattr(settings, key, value)
        P, A, rhs = self._P_layout.matrix(Pdata), self._A_layout.matrix(Adata), self._rhs(data)
        start = time.perf_counter()
        self._solver = clarabel.DefaultSolver(P, data.q, A, rhs, cones, settings)
        return time.perf_counter() - start

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        lower, upper = self._finite_bounds(data)
        if not (np.array_equal(lower, self._lower_idx) and np.array_equal(upper, self._upper_idx)):
            raise NeedsResetup("set of finite bounds changed")
        if not self._solver.is_data_update_allowed():
            raise NeedsResetup("Clarabel does not allow data updates with these settings")
        kwargs: dict[str, Any] = {"q": data.q, "b": self._rhs(data),
                                  **csc_value_updates(changes, data, self._P_layout, self._A_layout,
                                                      self._blocks, "P", "A")}
        start = time.perf_counter()
        self._solver.update(**kwargs)
        return ("matrices" if changes.any else "vectors"), time.perf_counter() - start

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        start = time.perf_counter()
        res = self._solver.solve()
        solve_s = time.perf_counter() - start
        duals = np.asarray(res.z, dtype=float)
        m_eq, m_in, n_lower = data.m_eq, data.m_in, self._lower_idx.shape[0]
        z_box = None
        if data.has_box:
            z_box = np.zeros(data.n)
            z_box[self._lower_idx] -= duals[m_eq + m_in:m_eq + m_in + n_lower]
            z_box[self._upper_idx] += duals[m_eq + m_in + n_lower:]
        return self._answer(x=np.asarray(res.x, dtype=float), y=duals[:m_eq].copy(),
                         z=duals[m_eq:m_eq + m_in].copy(), z_box=z_box,
                         found=res.status == clarabel.SolverStatus.Solved, status=str(res.status),
                         iterations=int(res.iterations), solve_time_s=solve_s, warm_started=False)
