"""QPALM through its stateful API: ``qpalm.Solver(data, settings)`` once, then per step ``update_q``,
``update_bounds`` and, when matrix values change, ``update_Q_A`` (layer: bench).

QPALM's Python API allows the embedded loop: the solver object is built once (data copy and QPALM's
setup), vectors are overwritten in place, and new values of Q and A are accepted as long as their sparsity pattern is unchanged (``update_Q_A`` takes
the CSC ``data`` vectors; QPALM then refactors). A changed pattern or dimension needs a new solver.

Layout, as for OSQP (:func:`~.layout.two_sided_blocks`): constraint rows ``[G; A; I]`` with
``bmin = [-inf; b; lb]`` and ``bmax = [h; b; ub]``; QPALM's single multiplier vector splits into ``z``,
``y``, ``z_box`` in that order, in qpsolvers' sign convention. Q is passed as the upper triangle of
``(P + P')/2`` (QPALM reads the upper triangle).

Warm start: ``warm_start(x, y)`` sets the primal and dual starting point of the next solve. A solve
without a guess starts from zero (QPALM's cold start), never from the previous instance's answer.
Through qpsolvers, by contrast, ``initvals`` never reaches QPALM (qpsolvers 4.x forwards it as a
setting named ``x``, which QPALM's settings do not have, and drops it silently); this path is the only
one on which QPALM is actually warm-started.
"""

from __future__ import annotations

import time

import numpy as np
import qpalm

from ...answer import Answer
from .base import MatrixChanges, NativeBackend, NeedsResetup, QPData
from .layout import StackedCSC, split_two_sided_duals, two_sided_blocks, two_sided_bounds, two_sided_dual_guess

__all__ = ["QPALMBackend"]


class QPALMBackend(NativeBackend):
    """QPALM set up once, updated per instance (proximal augmented Lagrangian; warm start by x and y)."""

    name = "qpalm"
    supports_warm_start = True
    warm_start_note = "warm_start(x, y): the next solve starts from the given primal and dual point"

    def _setup(self, data: QPData) -> float:
        self._Q_layout = StackedCSC([data.P], data.n, symmetric="upper")
        blocks = two_sided_blocks(data)
        self._A_layout = StackedCSC(blocks, data.n)
        Qx, Ax = self._Q_layout.data([data.P]), self._A_layout.data(blocks)
        assert Qx is not None and Ax is not None  # built from these very matrices
        self._Qx, self._Ax = Qx, Ax
        self._m = self._A_layout.n_rows
        bmin, bmax = two_sided_bounds(data)
        settings = qpalm.Settings()
        settings.verbose = False
        for key, value in self.options.items():
            setattr(settings, key, value)  # an unknown name raises AttributeError: nothing is dropped
        start = time.perf_counter()
        qp_data = qpalm.Data(data.n, self._m)
        qp_data.Q = self._Q_layout.matrix(Qx)
        qp_data.q = data.q
        if self._m:
            qp_data.A = self._A_layout.matrix(Ax)
            qp_data.bmin = bmin
            qp_data.bmax = bmax
        self._solver = qpalm.Solver(qp_data, settings)
        return time.perf_counter() - start

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        bmin, bmax = two_sided_bounds(data)
        Qx, Ax = self._Qx, self._Ax
        if changes.P:
            values = self._Q_layout.data([data.P])
            if values is None:
                raise NeedsResetup("sparsity pattern of P changed")
            Qx = values
        if changes.G or changes.A:
            values = self._A_layout.data(two_sided_blocks(data))
            if values is None:
                raise NeedsResetup("sparsity pattern of G or A changed")
            Ax = values
        start = time.perf_counter()
        self._solver.update_q(data.q)
        if self._m:
            self._solver.update_bounds(bmin, bmax)
        if changes.any:
            # QPALM takes both value vectors at once and refactors its KKT matrix.
            self._solver.update_Q_A(Qx, Ax)
        elapsed = time.perf_counter() - start
        self._Qx, self._Ax = Qx, Ax
        return ("matrices" if changes.any else "vectors"), elapsed

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        warm = x0 is not None
        x_start = np.zeros(data.n) if x0 is None else np.asarray(x0, dtype=float)
        guess = (y0, z0, z_box0) if warm else (None, None, None)
        y_start = two_sided_dual_guess(data, *guess)
        start = time.perf_counter()
        # Always set the starting point: zeros is QPALM's own cold start, and it keeps a guess given to
        # an earlier solve from carrying over.
        self._solver.warm_start(x_start, y_start)
        self._solver.solve()
        solve_s = time.perf_counter() - start
        info = self._solver.info
        sol = self._solver.solution
        y, z, z_box = split_two_sided_duals(data, np.array(sol.y, dtype=float))
        return self._answer(x=np.array(sol.x, dtype=float), y=y, z=z, z_box=z_box,
                            found=info.status_val == qpalm.Info.SOLVED, status=str(info.status),
                            iterations=int(info.iter), solve_time_s=solve_s, warm_started=warm)
