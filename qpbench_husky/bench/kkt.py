"""Our own KKT check of a QP answer, on the symmetrised problem; a solver's ``found`` flag is never enough.

The problem is the qpsolvers one::

    minimise 0.5 x'Px + q'x   s.t.   Gx <= h,  Ax = b,  lb <= x <= ub

with multipliers in qpsolvers' sign convention: ``y`` (equalities, any sign), ``z >= 0`` (inequalities)
and ``z_box`` (bounds: negative where the lower bound is active, positive where the upper bound is).
Stationarity then reads ``Px + q + A'y + G'z + z_box = 0``.

Definitions (the same as qpsolvers/qpbenchmark, so figures can be set beside theirs):

* primal residual ``r_p = max(||Ax - b||_inf, max(Gx - h)^+, max(lb - x)^+, max(x - ub)^+)``;
* dual residual ``r_d = ||Px + q + A'y + G'z + z_box||_inf``;
* duality gap ``r_g = |x'Px + q'x + b'y + h'z + lb'z_box^- + ub'z_box^+|`` where the bound terms only
  run over finite bounds (``v^- = min(v, 0)``, ``v^+ = max(v, 0)``).

Two more figures catch answers that these three miss:

* dual infeasibility: how far the multipliers are from their sign constraints (``z < 0``, a negative
  ``z_box`` on an infinite lower bound, a positive one on an infinite upper bound). With wrong-sign
  multipliers an inactive constraint can be made to look active: all three residuals can be zero at a
  non-optimal point.
* scaled residuals: each residual divided by the largest infinity norm (absolute value for the gap) of
  the terms it is made of, like OSQP's relative criteria; e.g. ``r_p / max(||Ax||, ||b||, ||Gx||,
  ||h||, ||x||, ||finite bounds||)``. Dimensionless; useful when forces are in the hundreds of newtons.

When the solver gave no multipliers, :func:`estimate_duals` finds the best ones for ``x`` (bounded least
squares on stationarity over the active set) and the report says ``duals_estimated=True``.

A NaN or infinity anywhere in ``x`` (or a wrong shape) gives infinite residuals and ``x_finite=False``;
a NaN residual (e.g. a NaN row in the problem data) is reported as infinity: never as small.

Layer: bench.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as spa

__all__ = ["KKTReport", "kkt_residuals", "estimate_duals", "symmetrised_data", "ProblemData"]

_LOG = logging.getLogger(__name__)

#: Candidate activity thresholds (relative to max(1, |bound|)) tried when estimating missing duals.
_ACTIVE_THRESHOLDS: tuple[float, ...] = (1e-10, 1e-8, 1e-6, 1e-4, 1e-2)


@dataclass(frozen=True)
class KKTReport:
    """Residuals of one answer ``x`` (with multipliers) to one QP. Residuals are >= 0 or inf (never
    NaN); ``cost`` is NaN when there is no usable x.

    Units: residuals carry the units of the constraint rows / gradient entries (newtons, for force
    bounds); ``*_scaled`` ones are dimensionless. ``cost`` is ``0.5 x'Px + q'x`` with symmetrised P.
    """

    primal_residual: float
    dual_residual: float
    duality_gap: float
    dual_infeasibility: float
    primal_residual_scaled: float
    dual_residual_scaled: float
    duality_gap_scaled: float
    cost: float
    duals_estimated: bool
    x_finite: bool

    def max_residual(self) -> float:
        """Largest of the absolute primal, dual, dual-infeasibility and gap figures."""
        return max(self.primal_residual, self.dual_residual, self.duality_gap, self.dual_infeasibility)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (for Parquet rows / JSON)."""
        return asdict(self)


_FAILED_REPORT_FIELDS = dict(primal_residual=np.inf, dual_residual=np.inf, duality_gap=np.inf,
                             dual_infeasibility=np.inf, primal_residual_scaled=np.inf,
                             dual_residual_scaled=np.inf, duality_gap_scaled=np.inf, cost=np.nan)


@dataclass(frozen=True)
class ProblemData:
    """A problem unpacked once: symmetrised P, and None replaced by empty arrays (shapes: P (n, n);
    G (m_in, n); A (m_eq, n); lb, ub (n,) with +-inf where absent)."""

    P: np.ndarray | spa.spmatrix
    q: np.ndarray
    G: np.ndarray | spa.spmatrix
    h: np.ndarray
    A: np.ndarray | spa.spmatrix
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    has_box: bool

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return int(self.q.shape[0])


def symmetrised_data(problem: qpsolvers.Problem) -> ProblemData:
    """Unpack ``problem`` with ``P`` replaced by ``(P + P')/2`` and absent parts made empty."""
    P, q, G, h, A, b, lb, ub = problem.unpack()
    q = np.asarray(q, dtype=float).reshape(-1)  # pragma: no mutate (docs/MUTATION.md)
    n = q.shape[0]
    if spa.issparse(P):
        P_sym = ((P + P.T) * 0.5).tocsr()
    else:
        P = np.asarray(P, dtype=float)  # pragma: no mutate (docs/MUTATION.md)
        P_sym = 0.5 * (P + P.T)
    empty = np.zeros((0, n))
    return ProblemData(
        P=P_sym, q=q,
        G=empty if G is None else G, h=np.zeros(0) if h is None else np.asarray(h, float).reshape(-1),
        A=empty if A is None else A, b=np.zeros(0) if b is None else np.asarray(b, float).reshape(-1),
        lb=np.full(n, -np.inf) if lb is None else np.asarray(lb, float).reshape(-1),
        ub=np.full(n, np.inf) if ub is None else np.asarray(ub, float).reshape(-1),
        has_box=lb is not None or ub is not None)


# These run ~25 times per answer checked: ndarray methods and Python floats, not np.max(), whose
# argument handling costs more than the reduction on vectors this small.
def _inf_norm(v: np.ndarray) -> float:
    """Infinity norm that propagates NaN (0 for an empty vector)."""
    return float(np.abs(v).max()) if v.size else 0.0


def _max_pos(v: np.ndarray) -> float:
    """max(v)^+ propagating NaN (0 for an empty vector); -inf entries count as 0."""
    return _max_of(float(v.max()), 0.0) if v.size else 0.0


def _max_of(*values: float) -> float:
    """Largest value, NaN if any is NaN (Python's max() alone would depend on the argument order)."""
    for value in values:
        if value != value:  # NaN
            return math.nan
    return float(max(values))


def _clean(value: float) -> float:
    """NaN -> inf: an undefined residual must never pass a tolerance test or sort as small."""
    return np.inf if np.isnan(value) else float(value) + 0.0  # + 0.0 turns -0.0 into 0.0


def _scaled(residual: float, *terms: float) -> float:
    scale = _max_of(*terms) if terms else 0.0
    if not np.isfinite(scale):
        return np.inf
    # residual <= (number of terms) * scale, so scale == 0 means residual == 0 as well.
    return _clean(residual / max(scale, np.finfo(float).tiny))


def _duals_usable(data: ProblemData, y: Any, z: Any, z_box: Any) -> bool:
    """True when every multiplier the problem needs was given with the right shape."""
    needs = ((data.A.shape[0], y), (data.G.shape[0], z), (data.n if data.has_box else 0, z_box))
    for size, value in needs:
        if size == 0:
            continue
        if value is None or np.asarray(value).reshape(-1).shape[0] != size:
            return False
    return True


def _as_vec(value: Any, size: int) -> np.ndarray:
    if value is None or size == 0:
        return np.zeros(size)
    return np.asarray(value, dtype=float).reshape(-1)  # pragma: no mutate (docs/MUTATION.md)


def kkt_residuals(problem: qpsolvers.Problem, x: Any, y: Any = None, z: Any = None,
                  z_box: Any = None) -> KKTReport:
    """KKT residuals of an answer on the symmetrised problem (definitions in the module docstring).

    Parameters
    ----------
    problem : qpsolvers.Problem
        The QP; P is symmetrised, (P + P') / 2, before any figure is computed.
    x : array_like or None
        Primal answer, (n,).
    y, z, z_box : array_like or None
        Multipliers of the equalities (m_eq,), inequalities (m_in,) and bounds (n,), in qpsolvers'
        sign convention. When one that the problem needs is missing, all are estimated from the
        active set of ``x`` (the report's ``duals_estimated`` is then True).

    Returns
    -------
    KKTReport
        Absolute and scaled primal residual, dual residual and duality gap, dual infeasibility
        (multipliers of the wrong sign), cost; infinite residuals and ``x_finite`` False when ``x`` is
        missing, has the wrong size or is not finite.
    """
    data = symmetrised_data(problem)
    if x is None:
        return KKTReport(**_FAILED_REPORT_FIELDS, duals_estimated=False, x_finite=False)
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape[0] != data.n or not np.all(np.isfinite(x)):
        return KKTReport(**_FAILED_REPORT_FIELDS, duals_estimated=False, x_finite=False)
    estimated = not _duals_usable(data, y, z, z_box)
    if estimated:
        y, z, z_box = estimate_duals(problem, x, data=data)
    return _report(data, x, _as_vec(y, data.A.shape[0]), _as_vec(z, data.G.shape[0]),
                   _as_vec(z_box, data.n) if data.has_box else np.zeros(data.n), estimated)


def _report(data: ProblemData, x: np.ndarray, y: np.ndarray, z: np.ndarray, z_box: np.ndarray,
            estimated: bool) -> KKTReport:
    Px = data.P @ x
    Ax = data.A @ x
    Gx = data.G @ x
    finite_lb = np.isfinite(data.lb)
    finite_ub = np.isfinite(data.ub)

    primal = _max_of(_inf_norm(Ax - data.b), _max_pos(Gx - data.h),
                 _max_pos(data.lb[finite_lb] - x[finite_lb]), _max_pos(x[finite_ub] - data.ub[finite_ub]))
    bounds_norm = _max_of(_inf_norm(data.lb[finite_lb]), _inf_norm(data.ub[finite_ub]))
    primal_scale = (_inf_norm(Ax), _inf_norm(data.b), _inf_norm(Gx), _inf_norm(data.h[np.isfinite(data.h)]),
                    _inf_norm(x) if data.has_box else 0.0, bounds_norm)

    ATy = data.A.T @ y
    GTz = data.G.T @ z
    dual = _inf_norm(Px + data.q + ATy + GTz + z_box)
    dual_scale = (_inf_norm(Px), _inf_norm(data.q), _inf_norm(ATy), _inf_norm(GTz), _inf_norm(z_box))

    z_box_neg = np.minimum(z_box, 0.0)
    z_box_pos = np.maximum(z_box, 0.0)
    # Multipliers on constraints that do not exist (infinite bounds, infinite h) must be zero.
    dual_infeasibility = _max_of(_max_pos(-z), _inf_norm(z_box_neg[~finite_lb]), _inf_norm(z_box_pos[~finite_ub]),
                             _inf_norm(z[~np.isfinite(data.h)]) if z.size else 0.0)

    finite_h = np.isfinite(data.h)
    gap_terms = (float(x @ Px), float(data.q @ x), float(data.b @ y), float(data.h[finite_h] @ z[finite_h]),
                 float(data.lb[finite_lb] @ z_box_neg[finite_lb]),
                 float(data.ub[finite_ub] @ z_box_pos[finite_ub]))
    gap = abs(sum(gap_terms))

    return KKTReport(
        primal_residual=_clean(primal), dual_residual=_clean(dual), duality_gap=_clean(gap),
        dual_infeasibility=_clean(dual_infeasibility),
        primal_residual_scaled=_scaled(primal, *primal_scale),
        dual_residual_scaled=_scaled(dual, *dual_scale),
        duality_gap_scaled=_scaled(gap, *(abs(t) for t in gap_terms)),
        cost=0.5 * float(x @ Px) + float(data.q @ x),
        duals_estimated=estimated, x_finite=True)


def _dense(M: Any) -> np.ndarray:
    return M.toarray() if spa.issparse(M) else np.asarray(M, dtype=float)


def estimate_duals(problem: qpsolvers.Problem, x: np.ndarray, data: ProblemData | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Best multipliers ``(y, z, z_box)`` for a primal point ``x`` (shape (n,)) that came without them.

    Solves ``min ||Px + q + A'y + G_S'z_S + sum_{i in L} -w_i e_i + sum_{i in U} w_i e_i||_2`` over free
    ``y`` and ``z_S, w >= 0`` (bounded least squares), where ``S``, ``L``, ``U`` are the inequality rows,
    lower and upper bounds whose slack is below ``t * max(1, |bound|)``; multipliers of the other
    constraints are zero. The threshold ``t`` is chosen among a few values (1e-10 .. 1e-2) to minimise
    the larger of the dual residual and the duality gap: a wider active set can lower the stationarity
    residual but charges ``slack * multiplier`` to the gap. ``z_box`` is None when the problem has no
    bounds.
    """
    data = data or symmetrised_data(problem)
    x = np.asarray(x, dtype=float).reshape(-1)
    grad = data.P @ x + data.q
    G = _dense(data.G)
    A = _dense(data.A)
    n, m_eq, m_in = data.n, A.shape[0], G.shape[0]
    slack_in = data.h - G @ x
    slack_lb = x - data.lb
    slack_ub = data.ub - x
    eye = np.eye(n)
    best: tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
    for threshold in _ACTIVE_THRESHOLDS:
        # Infinite bounds are never active (inf <= t * inf would say they are).
        act_in = np.flatnonzero(np.isfinite(data.h) & (slack_in <= threshold * np.maximum(1.0, np.abs(data.h))))
        act_lb = np.flatnonzero(np.isfinite(data.lb)
                                & (slack_lb <= threshold * np.maximum(1.0, np.abs(data.lb))))
        act_ub = np.flatnonzero(np.isfinite(data.ub)
                                & (slack_ub <= threshold * np.maximum(1.0, np.abs(data.ub))))
        columns = np.hstack([A.T, G[act_in].T, -eye[:, act_lb], eye[:, act_ub]])
        lower = np.concatenate([np.full(m_eq, -np.inf), np.zeros(act_in.size + act_lb.size + act_ub.size)])
        if columns.shape[1] == 0:
            sol = np.zeros(0)
        else:
            from scipy.optimize import lsq_linear  # ~0.5 s to import, needed only here

            sol = lsq_linear(columns, -grad, bounds=(lower, np.full(columns.shape[1], np.inf)),
                             method="bvls").x
        y = sol[:m_eq]
        z = np.zeros(m_in)
        z[act_in] = sol[m_eq:m_eq + act_in.size]
        z_box = np.zeros(n)
        z_box[act_lb] = -sol[m_eq + act_in.size:m_eq + act_in.size + act_lb.size]
        z_box[act_ub] += sol[m_eq + act_in.size + act_lb.size:]
        report = _report(data, x, y, z, z_box, True)
        score = max(report.dual_residual, report.duality_gap, report.dual_infeasibility)
        if best is None or score < best[0]:
            best = (score, (y, z, z_box))
    assert best is not None
    y, z, z_box = best[1]
    _LOG.debug("estimated duals: best max(dual residual, gap) = %.3g", best[0])  # pragma: no mutate (docs/MUTATION.md)
    return y, z, (z_box if data.has_box else None)
