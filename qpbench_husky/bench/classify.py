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

Validation tolerances per settings profile are qpbenchmark's: default 1, low_accuracy 1e-3,
mid_accuracy 1e-6, high_accuracy 1e-9 (the same number for primal, dual and gap).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import qpsolvers
import scipy.sparse as spa
import scipy.sparse.linalg as spla

from ..errors import DatasetError, InputError
from .kkt import KKTReport

if TYPE_CHECKING:  # reference.py imports detect_nonconvex from here
    from .reference import ReferenceSolution

__all__ = ["OUTCOMES", "PROFILE_TOLERANCE", "Tolerance", "UnknownProfileError", "classify", "cost_error",
           "first_input_error_n", "detect_nonconvex"]

#: Every outcome a replay cell can have.
OUTCOMES: tuple[str, ...] = ("solved", "inaccurate", "infeasible-reported", "failed", "crashed", "timeout",
                             "invalid-input")

#: Settings profile -> validation tolerance on primal residual, dual residual and duality gap.
PROFILE_TOLERANCE: dict[str, float] = {
    "default": 1.0, "low_accuracy": 1e-3, "mid_accuracy": 1e-6, "high_accuracy": 1e-9}

#: Reference statuses meaning the problem has no optimal solution to find.
_NO_OPTIMUM = ("infeasible", "unbounded", "nonconvex")


class UnknownProfileError(InputError):
    """A settings profile name that is not one of :data:`PROFILE_TOLERANCE`."""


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
        try:
            return cls.uniform(PROFILE_TOLERANCE[profile])
        except KeyError:
            raise UnknownProfileError(f"unknown settings profile {profile!r}; expected one of "
                                      f"{', '.join(PROFILE_TOLERANCE)}") from None


def _as_tolerance(tolerance: Tolerance | float | str) -> Tolerance:
    if isinstance(tolerance, Tolerance):
        return tolerance
    if isinstance(tolerance, str):
        return Tolerance.for_profile(tolerance)
    return Tolerance.uniform(float(tolerance))


def classify(found: bool | None, x: Any, kkt: KKTReport | None, reference: ReferenceSolution | None,
             tolerance: Tolerance | float | str, exception: BaseException | str | None = None,
             reported_infeasible: bool = False) -> str:
    """Outcome of one solve (see the module docstring): "solved", "inaccurate", "infeasible-reported"
    or "failed". ``kkt`` is :func:`~qpbench_husky.bench.kkt.kkt_residuals` of the answer (None when
    there is no x); ``reference`` may be None (no cost check); ``tolerance`` a :class:`Tolerance`, a
    number, or a profile name."""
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


def detect_nonconvex(problem: qpsolvers.Problem, tol: float = 1e-9) -> bool:
    """True when the symmetrised P has an eigenvalue below ``-tol * max(1, |largest eigenvalue|)``.
    Dense eigen-decomposition up to 2000 variables, Lanczos (scipy eigsh) beyond."""
    P = problem.P
    n = P.shape[0]
    if spa.issparse(P) and n > 2000:
        P_sym = ((P + P.T) * 0.5).tocsc()
        smallest = float(spla.eigsh(P_sym, k=1, which="SA", return_eigenvectors=False)[0])
        largest = float(spla.eigsh(P_sym, k=1, which="LM", return_eigenvectors=False)[0])
    else:
        dense = P.toarray() if spa.issparse(P) else np.asarray(P, dtype=float)
        eig = np.linalg.eigvalsh(0.5 * (dense + dense.T)) if n else np.zeros(1)
        smallest, largest = float(eig[0]), float(np.max(np.abs(eig)))
    return smallest < -tol * max(1.0, abs(largest))
