"""PIQP through ``piqp.DenseSolver`` / ``piqp.SparseSolver``: ``setup`` once, ``update`` per step.

Layout, as qpsolvers builds it: ``A x = b``, ``G x <= h`` (``h_l`` absent) and PIQP's native bounds
``x_l <= x <= x_u``; multipliers ``y``, ``z = z_u`` and ``z_box = z_bu - z_bl``. Dense problems use the
dense solver, scipy-sparse ones the sparse solver (matrices refreshed in place when the pattern is
unchanged), as qpsolvers chooses. No warm start: PIQP is an interior-point method and its API takes
no initial guess, so a "warm" solve is the same call as a cold one.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import piqp

from .base import NativeBackend, NeedsResetup, QPData, RawResult
from .layout import StackedCSC

__all__ = ["PIQPBackend"]


class PIQPBackend(NativeBackend):
    """PIQP set up once, updated per instance (proximal interior point; no warm start)."""

    name = "piqp"
    supports_warm_start = False
    warm_start_note = "none: interior-point method, the API takes no initial guess (initvals ignored)"

    @classmethod
    def tolerance_options(cls, eps_abs: float) -> dict[str, Any]:
        return {"eps_abs": eps_abs, "eps_rel": 0.0, "eps_duality_gap_abs": eps_abs,
                "eps_duality_gap_rel": 0.0, "check_duality_gap": True}

    def _matrices(self, data: QPData) -> tuple[Any, Any, Any]:
        """(P, A, G) in PIQP's format (Fortran-ordered dense, or CSC with the setup's patterns)."""
        if not self._sparse:
            def fortran(M: Any, rows: int) -> np.ndarray:
                return np.asfortranarray(data.dense(M)) if rows else np.zeros((0, data.n), order="F")

            return np.asfortranarray(data.P_sym), fortran(data.A, data.m_eq), fortran(data.G, data.m_in)
        out = []
        for layout, source, rows in ((self._P_layout, data.P, data.n), (self._A_layout, data.A, data.m_eq),
                                     (self._G_layout, data.G, data.m_in)):
            values = layout.data([source] if rows else [])
            if values is None:
                raise NeedsResetup("sparsity pattern changed")
            out.append(layout.matrix(values))
        return out[0], out[1], out[2]

    def _vectors(self, data: QPData) -> dict[str, Any]:
        return {"c": data.q, "b": data.b if data.m_eq else np.zeros(0),
                "h_u": data.h if data.m_in else np.zeros(0), "x_l": data.lb, "x_u": data.ub}

    def _setup(self, data: QPData) -> float:
        self._sparse = data.is_sparse
        if self._sparse:
            self._P_layout = StackedCSC([data.P], data.n, symmetric="full")
            self._A_layout = StackedCSC([data.A] if data.m_eq else [], data.n)
            self._G_layout = StackedCSC([data.G] if data.m_in else [], data.n)
        P, A, G = self._matrices(data)
        self._last = (P, A, G)
        vectors = self._vectors(data)
        start = time.perf_counter()
        self._solver = piqp.SparseSolver() if self._sparse else piqp.DenseSolver()
        self._solver.settings.verbose = False
        for key, value in self.options.items():
            setattr(self._solver.settings, key, value)
        self._solver.setup(P, vectors["c"], A, vectors["b"], G, None, vectors["h_u"], vectors["x_l"], vectors["x_u"])
        return time.perf_counter() - start

    def _update(self, data: QPData, matrices_unchanged: bool) -> tuple[str, float]:
        kwargs = {key: value for key, value in self._vectors(data).items() if value is not None}
        changed = [False, False, False]
        if not matrices_unchanged:
            P, A, G = self._matrices(data)
            changed = [not np.array_equal(getattr(new, "data", new), getattr(old, "data", old))
                       for new, old in zip((P, A, G), self._last)]
            self._last = (P, A, G)
            for key, matrix, flag in (("P", P, changed[0]), ("A", A, changed[1]), ("G", G, changed[2])):
                if flag:
                    kwargs[key] = matrix
        start = time.perf_counter()
        self._solver.update(**kwargs)
        return ("matrices" if any(changed) else "vectors"), time.perf_counter() - start

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> RawResult:
        data = self.data
        assert data is not None
        start = time.perf_counter()
        status = self._solver.solve()
        solve_s = time.perf_counter() - start
        res = self._solver.result
        return RawResult(x=np.array(res.x, dtype=float), y=np.array(res.y, dtype=float),
                    z=np.array(res.z_u, dtype=float),
                    z_box=np.array(res.z_bu, dtype=float) - np.array(res.z_bl, dtype=float) if data.has_box else None,
                    found=status == piqp.PIQP_SOLVED, status=str(status).rsplit(".", 1)[-1],
                    iterations=int(res.info.iter), solve_time_s=solve_s, warm_started=False)
