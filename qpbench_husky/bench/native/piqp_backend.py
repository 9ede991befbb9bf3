"""PIQP through ``piqp.DenseSolver`` / ``piqp.SparseSolver``: ``setup`` once, ``update`` per step.

Layout, as qpsolvers builds it: ``A x = b``, ``G x <= h`` (``h_l`` absent) and PIQP's native bounds
``x_l <= x <= x_u``; multipliers ``y``, ``z = z_u`` and ``z_box = z_bu - z_bl``. Dense problems use the
dense solver, scipy-sparse ones the sparse solver (matrices refreshed in place when the pattern is
unchanged), as qpsolvers chooses; only the matrices that changed are passed to ``update``. No warm
start: PIQP is an interior-point method and its API takes no initial guess, so a "warm" solve is the
same call as a cold one.

Layer: bench.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import piqp

from ...answer import Answer
from .base import MatrixChanges, NativeBackend, NeedsResetup, QPData
from .layout import StackedCSC

__all__ = ["PIQPBackend"]


class PIQPBackend(NativeBackend):
    """PIQP set up once, updated per instance (proximal interior point; no warm start)."""

    name = "piqp"
    supports_warm_start = False
    warm_start_note = "none: interior-point method, the API takes no initial guess (initvals ignored)"

    def _matrix(self, which: str, data: QPData) -> Any:
        """P, A or G in PIQP's format: Fortran-ordered dense, or CSC with the setup's pattern."""
        source, rows = {"P": (data.P, data.n), "A": (data.A, data.m_eq), "G": (data.G, data.m_in)}[which]
        if not self._sparse:
            if which == "P":
                return np.asfortranarray(data.P_sym)
            return np.asfortranarray(data.dense(source)) if rows else np.zeros((0, data.n), order="F")
        layout = self._layouts[which]
        values = layout.data([source] if rows else [])
        if values is None:
            raise NeedsResetup(f"sparsity pattern of {which} changed")
        return layout.fill(values)

    def _vectors(self, data: QPData) -> dict[str, Any]:
        return {"c": data.q, "b": data.b if data.m_eq else np.zeros(0),
                "h_u": data.h if data.m_in else np.zeros(0), "x_l": data.lb, "x_u": data.ub}

    def _setup(self, data: QPData) -> float:
        self._sparse = data.is_sparse
        if self._sparse:
            self._layouts = {"P": StackedCSC([data.P], data.n, symmetric="full"),
                             "A": StackedCSC([data.A] if data.m_eq else [], data.n),
                             "G": StackedCSC([data.G] if data.m_in else [], data.n)}
        P, A, G = (self._matrix(which, data) for which in ("P", "A", "G"))
        vectors = self._vectors(data)
        start = time.perf_counter()
        self._solver = piqp.SparseSolver() if self._sparse else piqp.DenseSolver()
        self._solver.settings.verbose = False
        for key, value in self.options.items():
            setattr(self._solver.settings, key, value)
        self._solver.setup(P, vectors["c"], A, vectors["b"], G, None, vectors["h_u"], vectors["x_l"],
                           vectors["x_u"])
        return time.perf_counter() - start

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        kwargs = {key: value for key, value in self._vectors(data).items() if value is not None}
        for which, changed in (("P", changes.P), ("A", changes.A and data.m_eq), ("G", changes.G and data.m_in)):
            if changed:
                kwargs[which] = self._matrix(which, data)
        start = time.perf_counter()
        self._solver.update(**kwargs)
        return ("matrices" if changes.any else "vectors"), time.perf_counter() - start

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        start = time.perf_counter()
        status = self._solver.solve()
        solve_s = time.perf_counter() - start
        res = self._solver.result
        z_box = np.array(res.z_bu, dtype=float) - np.array(res.z_bl, dtype=float) if data.has_box else None
        return self._answer(x=np.array(res.x, dtype=float), y=np.array(res.y, dtype=float),
                         z=np.array(res.z_u, dtype=float), z_box=z_box, found=status == piqp.PIQP_SOLVED,
                         status=str(status).rsplit(".", 1)[-1], iterations=int(res.info.iter),
                         solve_time_s=solve_s, warm_started=False)
