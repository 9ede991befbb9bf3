"""OSQP (>= 1.0) through its stateful API: ``OSQP().setup`` once, ``update(q, l, u, Px, Ax)`` per step.

Layout, as qpsolvers builds it: constraint rows ``[G; A; I]`` with ``l = [-inf; b; lb]`` and
``u = [h; b; ub]``; OSQP's single multiplier vector splits into ``z``, ``y``, ``z_box`` in that order
(its sign convention is qpsolvers': positive on an active upper side). New matrix values are written
with ``Px``/``Ax`` when the sparsity pattern is unchanged (OSQP then refactors its KKT matrix);
a new pattern needs a new setup. Warm start: ``warm_start(x, y)``; a cold solve resets both to zero,
because OSQP would otherwise start from the previous instance's solution. The step size rho that
OSQP adapted during earlier solves (and the factorisation that goes with it) is kept, as in an
embedded loop, so a cold solve after an update can take a different number of iterations than a
solve on a freshly set-up solver.

Layer: bench.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import osqp

from ...answer import Answer
from .base import MatrixChanges, NativeBackend, QPData, csc_value_updates
from .layout import StackedCSC

__all__ = ["OSQPBackend"]


class OSQPBackend(NativeBackend):
    """OSQP set up once, updated per instance (ADMM; warm start by primal and dual iterates)."""

    name = "osqp"
    supports_warm_start = True
    warm_start_note = "warm_start(x, y): ADMM restarts from the given primal and dual iterates"

    def _layout_vectors(self, data: QPData) -> tuple[np.ndarray, np.ndarray]:
        lower: list[Any] = [np.full(data.m_in, -np.inf)] if data.m_in else []
        upper: list[Any] = [data.h] if data.m_in else []
        if data.m_eq:
            lower.append(data.b)
            upper.append(data.b)
        if data.has_box:
            lower.append(data.lb_or_inf())
            upper.append(data.ub_or_inf())
        if not lower:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(lower), np.concatenate(upper)

    def _constraint_blocks(self, data: QPData) -> list[Any]:
        blocks: list[Any] = []
        if data.m_in:
            blocks.append(data.G)
        if data.m_eq:
            blocks.append(data.A)
        if data.has_box:
            blocks.append(("select", np.arange(data.n)))
        return blocks

    def _setup(self, data: QPData) -> float:
        self._P_layout = StackedCSC([data.P], data.n, symmetric="upper")
        blocks = self._constraint_blocks(data)
        self._A_layout = StackedCSC(blocks, data.n)
        Px, Ax = self._P_layout.data([data.P]), self._A_layout.data(blocks)
        assert Px is not None and Ax is not None  # built from these very matrices
        lower, upper = self._layout_vectors(data)
        self._solver = osqp.OSQP()
        settings = {"verbose": False, "warm_starting": True, **self.options}
        P, A = self._P_layout.matrix(Px), self._A_layout.matrix(Ax)
        start = time.perf_counter()
        self._solver.setup(P, data.q, A, lower, upper, **settings)
        return time.perf_counter() - start

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        lower, upper = self._layout_vectors(data)
        kwargs: dict[str, Any] = {"q": data.q, "l": lower, "u": upper,
                                  **csc_value_updates(changes, data, self._P_layout, self._A_layout,
                                                      self._constraint_blocks, "Px", "Ax")}
        start = time.perf_counter()
        self._solver.update(**kwargs)  # new Px/Ax make OSQP refactor its KKT matrix
        return ("matrices" if changes.any else "vectors"), time.perf_counter() - start

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        m = data.m_in + data.m_eq + (data.n if data.has_box else 0)
        warm = x0 is not None
        x_start = np.zeros(data.n) if x0 is None else np.asarray(x0, dtype=float)
        y_start = np.zeros(m)
        if warm:
            parts = [(z0, data.m_in), (y0, data.m_eq), (z_box0, data.n if data.has_box else 0)]
            offset = 0
            for guess, size in parts:
                if guess is not None and size:
                    y_start[offset:offset + size] = guess
                offset += size
        start = time.perf_counter()
        self._solver.warm_start(x=x_start, y=y_start)
        res = self._solver.solve(raise_error=False)
        solve_s = time.perf_counter() - start
        found = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        y_all = None if res.y is None else np.asarray(res.y, dtype=float)
        z = y = z_box = None
        if y_all is not None:
            z = y_all[:data.m_in].copy()
            y = y_all[data.m_in:data.m_in + data.m_eq].copy()
            z_box = y_all[data.m_in + data.m_eq:].copy() if data.has_box else None
        x = None if res.x is None else np.asarray(res.x, dtype=float).copy()
        return self._answer(x=x, y=y, z=z, z_box=z_box, found=bool(found), status=str(res.info.status),
                         iterations=int(res.info.iter), solve_time_s=solve_s, warm_started=warm)
