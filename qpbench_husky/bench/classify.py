"""Outcome of one solve, judged by our own KKT check and a reference solution, never by ``found`` alone.

Outcome taxonomy (the harness adds the last three; this module decides the first four):

* ``solved``: the solver said found, ``x`` is finite, the absolute primal residual, dual residual,
  duality gap and dual infeasibility are all strictly below the profile's validation tolerance (the
  rule qpbenchmark uses for its success rate: ``found and r_p < tol and r_d < tol and r_g < tol``,
  plus our sign check of the multipliers), and the cost is within the tolerance of the reference
  (``|cost - cost_ref| <= tol * max(1, |cost_ref|)``; skipped when the reference is unreliable);
* ``inaccurate``: the solver said found but one of those checks fails, including a found answer to a
  problem that has none (infeasible, unbounded, non-convex);
* ``infeasible-reported``: the solver reported (primal or dual) infeasibility;
* ``failed``: the solver raised, returned without claiming a solution, or claimed one but gave no x
  or an x with NaN/inf entries (invalid output: there is nothing a controller could apply);
* ``crashed``, ``timeout``, ``invalid-input``: decided by the harness (worker died, ran past its time
  limit, instance rejected by the validator before any solver saw it).

Validation tolerances per settings profile come from :data:`~qpbench_husky.bench.profiles.PROFILES`
(qpbenchmark's: the same number for primal, dual and gap).

Layer: bench.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DatasetError
from .kkt import KKTReport
from .profiles import get_profile

if TYPE_CHECKING:
    from .reference import ReferenceSolution

__all__ = ["Tolerance", "classify", "cost_error",
           "first_input_error_n"]

#: Reference statuses meaning the problem has no optimal solution to find.
_NO_OPTIMUM = ("infeasible", "unbounded", "nonconvex")


@dataclass(frozen=True)
class Tolerance:
    """Validation tolerances: absolute on residuals (units of the constraint rows), relative (with a
    floor of 1) on the cost error against the reference."""

    primal: float
    dual: float
    gap: float
    cost: float

    @classmethod
    def uniform(cls, value: float) -> Tolerance:
        """The same tolerance on every figure (qpbenchmark's profiles)."""
        return cls(primal=value, dual=value, gap=value, cost=value)

    @classmethod
    def for_profile(cls, profile: str) -> Tolerance:
        """Tolerance of a settings profile; raises UnknownProfileError naming the known ones."""
        return cls.uniform(get_profile(profile).tolerance)


def _as_tolerance(tolerance: Tolerance | float | str) -> Tolerance:
    if isinstance(tolerance, Tolerance):
        return tolerance
    if isinstance(tolerance, str):
        return Tolerance.for_profile(tolerance)
    return Tolerance.uniform(float(tolerance))


def classify(found: bool | None, x: Any, kkt: KKTReport | None, reference: ReferenceSolution | None,
             tolerance: Tolerance | float | str, exception: BaseException | str | None = None,
             reported_infeasible: bool = False) -> str:
    """Outcome of one solve, by the rule of the module docstring.

    Parameters
    ----------
    found : bool or None
        The solver's claim.
    x : array_like or None
        Primal answer, (n,).
    kkt : KKTReport or None
        :func:`~qpbench_husky.bench.kkt.kkt_residuals` of the answer (None when there is no x).
    reference : ReferenceSolution or None
        The problem's reference; None skips the cost check.
    tolerance : Tolerance, float or str
        Validation tolerances, one number for all, or a settings profile name.
    exception : BaseException, str or None
        What the solver raised, if it did.
    reported_infeasible : bool
        The solver reported (primal or dual) infeasibility.

    Returns
    -------
    str
        "solved", "inaccurate", "infeasible-reported" or "failed" (:mod:`qpbench_husky.outcomes`).

    Raises
    ------
    UnknownProfileError
        When ``tolerance`` names no profile.
    """
    tol = _as_tolerance(tolerance)
    if exception is not None:
        return "failed"
    if reported_infeasible:
        return "infeasible-reported"
    if not found:
        return "failed"
    if x is None or kkt is None or not kkt.x_finite or not np.all(np.isfinite(np.asarray(x, dtype=float))):
        return "failed"  # found=True with no usable x is invalid output, not a near miss
    if reference is not None and reference.status in _NO_OPTIMUM:
        return "inaccurate"
    within = (kkt.primal_residual < tol.primal and kkt.dual_residual < tol.dual and kkt.duality_gap < tol.gap
              and kkt.dual_infeasibility < tol.dual)
    if not within:
        return "inaccurate"
    if reference is not None and reference.reliable and reference.cost is not None:
        if not abs(kkt.cost - reference.cost) <= tol.cost * max(1.0, abs(reference.cost)):
            return "inaccurate"
    return "solved"


def cost_error(cost: float, reference: ReferenceSolution | None) -> tuple[float, float]:
    """Cost suboptimality against the reference: ``(cost - cost_ref, (cost - cost_ref) / max(1,
    |cost_ref|))``; negative values mean a cost below the optimum (possible only for an infeasible x).
    NaN when the reference is missing or unreliable (no two solvers agreed)."""
    if reference is None or not reference.reliable or reference.cost is None:
        return float("nan"), float("nan")
    absolute = float(cost) - reference.cost
    return absolute, absolute / max(1.0, abs(reference.cost))


def first_input_error_n(x: Any, x_ref: Any, first_input_index: Any) -> float:
    """Max-abs error in newtons between the first MPC inputs (16: 12 ground forces, 4 thrusts) of
    ``x`` and ``x_ref``. ``first_input_index[k]`` is where input k sits in the decision vector, -1 when
    the input is eliminated from the QP (it is then 0 in both). Returns inf when ``x`` is missing or
    not finite, NaN when there is no reference or no index (e.g. imported foreign datasets)."""
    if first_input_index is None or x_ref is None:
        return float("nan")
    if x is None:
        return float("inf")
    x = np.asarray(x, dtype=float).reshape(-1)
    x_ref = np.asarray(x_ref, dtype=float).reshape(-1)
    index = np.asarray(first_input_index).reshape(-1)
    if not np.issubdtype(index.dtype, np.integer):
        raise DatasetError(f"first_input_index must hold integers, got dtype {index.dtype}")
    if index.size and (index.max() >= x_ref.shape[0] or index.min() < -1):
        raise DatasetError(f"first_input_index out of range for {x_ref.shape[0]} variables: "
                           f"min {index.min()}, max {index.max()}")
    if x.shape != x_ref.shape or not np.all(np.isfinite(x)):
        return float("inf")
    kept = index >= 0
    u = np.where(kept, x[np.where(kept, index, 0)], 0.0)
    u_ref = np.where(kept, x_ref[np.where(kept, index, 0)], 0.0)
    return float(np.max(np.abs(u - u_ref))) if u.size else 0.0
