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
from .layout import StackedCSC, split_two_sided_duals, two_sided_blocks, two_sided_bounds, two_sided_dual_guess

__all__ = ["OSQPBackend"]


class OSQPBackend(NativeBackend):
    """OSQP set up once, updated per instance (ADMM; warm start by primal and dual iterates)."""

    name = "osqp"
    supports_warm_start = True
    warm_start_note = "warm_start(x, y): ADMM restarts from the given primal and dual iterates"

    def _setup(self, data: QPData) -> float:
        self._P_layout = StackedCSC([data.P], data.n, symmetric="upper")
        blocks = two_sided_blocks(data)
        self._A_layout = StackedCSC(blocks, data.n)
        Px, Ax = self._P_layout.data([data.P]), self._A_layout.data(blocks)
        assert Px is not None and Ax is not None  # built from these very matrices
        lower, upper = two_sided_bounds(data)
        self._solver = osqp.OSQP()
        settings = {"verbose": False, "warm_starting": True, **self.options}
        P, A = self._P_layout.matrix(Px), self._A_layout.matrix(Ax)
        start = time.perf_counter()
        self._solver.setup(P, data.q, A, lower, upper, **settings)
        return time.perf_counter() - start

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        lower, upper = two_sided_bounds(data)
        kwargs: dict[str, Any] = {"q": data.q, "l": lower, "u": upper,
                                  **csc_value_updates(changes, data, self._P_layout, self._A_layout,
                                                      two_sided_blocks, "Px", "Ax")}
        start = time.perf_counter()
        self._solver.update(**kwargs)  # new Px/Ax make OSQP refactor its KKT matrix
        return ("matrices" if changes.any else "vectors"), time.perf_counter() - start

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        warm = x0 is not None
        x_start = np.zeros(data.n) if x0 is None else np.asarray(x0, dtype=float)
        guess = (y0, z0, z_box0) if warm else (None, None, None)  # a cold solve starts from zero duals too
        y_start = two_sided_dual_guess(data, *guess)
        start = time.perf_counter()
        self._solver.warm_start(x=x_start, y=y_start)
        res = self._solver.solve(raise_error=False)
        solve_s = time.perf_counter() - start
        found = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        y_all = None if res.y is None else np.asarray(res.y, dtype=float)
        y, z, z_box = (None, None, None) if y_all is None else split_two_sided_duals(data, y_all)
        x = None if res.x is None else np.asarray(res.x, dtype=float).copy()
        return self._answer(x=x, y=y, z=z, z_box=z_box, found=bool(found), status=str(res.info.status),
                         iterations=int(res.info.iter), solve_time_s=solve_s, warm_started=warm)
