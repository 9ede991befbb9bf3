"""DAQP through ``daqp.Model``: ``setup`` once (workspace allocated, LDP form of the QP built),
``update`` per step, ``solve``.

"Stateful" means here: the workspace is allocated once and no heap allocation happens in ``solve``;
the factorisation of ``H`` and the transformed constraints are kept and only refreshed by ``update``;
and the working (active) set of the last solve is kept as well. DAQP therefore warm-starts
*implicitly* from the previous instance's active set unless told otherwise, so this backend passes
an explicit ``sense`` on every solve: a cold solve resets the working set to empty (equalities stay
equalities), a warm one marks active the constraints the guess makes active (multiplier guesses with
the right sign when given, else constraints with slack <= 1e-9 * max(1, |bound|) at ``initvals``).

Layout, as qpsolvers builds it: simple bounds first (``blower``/``bupper`` entries not backed by rows
of ``A``), then rows ``[G; A]`` with ``sense = 5`` (equality) on the ``A`` rows; ``lam`` splits into
``z_box``, ``z``, ``y``. Infinite bounds are passed as +-1e30, DAQP's "no bound".

Layer: bench.
"""

from __future__ import annotations

import time
from typing import Any

import daqp
import numpy as np

from ...answer import Answer
from .base import MatrixChanges, NativeBackend, NeedsResetup, QPData

__all__ = ["DAQPBackend"]

#: DAQP's value for an absent bound.
DAQP_INF = 1e30
#: DAQP sense bits: the constraint is in the working set / it is active at its lower side / equality.
_ACTIVE, _LOWER, _EQUALITY = 1, 2, 5
#: Slack below which a constraint counts as active at a primal guess (relative to max(1, |bound|)).
_ACTIVE_SLACK = 1e-9


class DAQPBackend(NativeBackend):
    """DAQP workspace set up once, updated per instance (dual active set; warm start by working set)."""

    name = "daqp"
    supports_warm_start = True
    warm_start_note = "working set: constraints active at the guess start in the working set (sense flags)"

    def _bounds(self, data: QPData) -> tuple[np.ndarray, np.ndarray]:
        """(bupper, blower): simple bounds first, then G rows, then A rows (equalities)."""
        ms = data.n if data.has_box else 0
        upper = np.concatenate([data.ub_or_inf()[:ms], data.h if data.m_in else [], data.b if data.m_eq else []])
        lower = np.concatenate([data.lb_or_inf()[:ms], np.full(data.m_in, -DAQP_INF), data.b if data.m_eq else []])
        return np.minimum(upper, DAQP_INF), np.maximum(lower, -DAQP_INF)

    def _constraint_matrix(self, data: QPData) -> np.ndarray:
        rows: list[Any] = [data.dense(M) for M, m in ((data.G, data.m_in), (data.A, data.m_eq)) if m]
        return np.vstack(rows) if rows else np.zeros((0, data.n))

    def _setup(self, data: QPData) -> float:
        self._A = self._constraint_matrix(data)
        self._upper, self._lower = self._bounds(data)
        self._base_sense = np.zeros(self._upper.shape[0], dtype=np.int32)
        self._base_sense[self._upper.shape[0] - data.m_eq:] = _EQUALITY
        self._model = daqp.Model()
        for key, value in self.options.items():
            self._model.settings[key] = value
        start = time.perf_counter()
        exitflag = self._model.setup(data.P_sym, data.q, self._A, self._upper, self._lower,
                                     self._base_sense.copy())
        elapsed = time.perf_counter() - start
        flag = int(exitflag[0] if isinstance(exitflag, tuple) else exitflag)
        # A rejected setup/update (e.g. lb > ub) leaves no model or the previous one: never solve it.
        self._data_error = None if flag >= 0 else f"setup rejected the data (exitflag {flag})"
        return elapsed

    def _update(self, data: QPData, changes: MatrixChanges) -> tuple[str, float]:
        self._upper, self._lower = self._bounds(data)
        kwargs: dict[str, Any] = {"f": data.q, "bupper": self._upper, "blower": self._lower}
        if changes.P:
            kwargs["H"] = data.P_sym
        if changes.G or changes.A:
            self._A = kwargs["A"] = self._constraint_matrix(data)
        start = time.perf_counter()
        flag = self._model.update(**kwargs)
        elapsed = time.perf_counter() - start
        if self._data_error is not None and flag >= 0:
            raise NeedsResetup("previous setup was rejected")
        self._data_error = None if flag >= 0 else f"update rejected the data (exitflag {flag})"
        return ("matrices" if changes.any else "vectors"), elapsed

    def _warm_sense(self, x0: np.ndarray, z0: np.ndarray | None, z_box0: np.ndarray | None) -> np.ndarray:
        """Working set implied by a guess, as DAQP sense flags."""
        data = self.data
        assert data is not None
        sense = self._base_sense.copy()
        ms = data.n if data.has_box else 0
        upper, lower = self._upper, self._lower
        if z_box0 is not None and ms:
            sense[:ms][z_box0 > 0] |= _ACTIVE
            sense[:ms][z_box0 < 0] |= _ACTIVE | _LOWER
        elif ms:
            sense[:ms][upper[:ms] - x0 <= _ACTIVE_SLACK * np.maximum(1.0, np.abs(upper[:ms]))] |= _ACTIVE
            at_lower = x0 - lower[:ms] <= _ACTIVE_SLACK * np.maximum(1.0, np.abs(lower[:ms]))
            sense[:ms][at_lower] |= _ACTIVE | _LOWER
        if data.m_in:
            rows = slice(ms, ms + data.m_in)
            if z0 is not None:
                active = np.asarray(z0) > 0
            else:
                slack = upper[rows] - self._A[:data.m_in] @ x0
                active = slack <= _ACTIVE_SLACK * np.maximum(1.0, np.abs(upper[rows]))
            sense[rows][active] |= _ACTIVE
        return sense

    def _solve(self, x0: np.ndarray | None, y0: np.ndarray | None, z0: np.ndarray | None,
               z_box0: np.ndarray | None) -> Answer:
        data = self.data
        assert data is not None
        warm = x0 is not None
        if self._data_error is not None:
            return self._answer(None, None, None, None, False, self._data_error, None, 0.0, warm)
        sense = self._warm_sense(np.asarray(x0, dtype=float), z0, z_box0) if warm else self._base_sense.copy()
        start = time.perf_counter()
        # Setting the working set is part of solving: without it DAQP reuses the previous one.
        self._model.update(sense=sense)
        x, _fval, exitflag, info = self._model.solve()
        solve_s = time.perf_counter() - start
        found = exitflag > 0
        ms = data.n if data.has_box else 0
        lam = np.asarray(info["lam"], dtype=float)
        return self._answer(x=np.array(x, dtype=float), y=lam[ms + data.m_in:].copy(),
                         z=lam[ms:ms + data.m_in].copy(), z_box=lam[:ms].copy() if data.has_box else None,
                         found=bool(found), status=f"exitflag {exitflag}", iterations=int(info["iterations"]),
                         solve_time_s=solve_s, warm_started=warm)
