"""The outcomes of one QP solve, one vocabulary for the controller and the harness (layer: base).

* ``solved``: the solver claimed a solution and our own check accepts it;
* ``inaccurate``: the solver claimed a solution that our check rejects (residuals or constraint
  violation above the tolerance, a cost off the reference, or an answer to a problem with none);
* ``infeasible-reported``: the solver reported (primal or dual) infeasibility;
* ``failed``: the solver raised, returned without claiming a solution, or claimed one with no x or
  an x with NaN/inf entries (nothing a controller could apply);
* ``crashed``: the process running the solver died (segfault, abort);
* ``timeout``: the solve ran past its time limit;
* ``invalid-input``: the instance was rejected by the validator before any solver saw it.

The closed loop's controller can only tell the first four apart (it runs the solver in-process); the
replay harness decides all seven (:mod:`qpbench_husky.bench.classify` the first four).
"""

from __future__ import annotations

from typing import Final, Literal

__all__ = ["Outcome", "OUTCOMES", "SOLVED", "INACCURATE", "INFEASIBLE_REPORTED", "FAILED", "CRASHED",
           "TIMEOUT", "INVALID_INPUT", "SOLVER_OUTCOMES", "HARNESS_OUTCOMES", "ANSWERED_OUTCOMES"]

#: Type of an outcome string.
Outcome = Literal["solved", "inaccurate", "infeasible-reported", "failed", "crashed", "timeout",
                  "invalid-input"]

SOLVED: Final = "solved"
INACCURATE: Final = "inaccurate"
INFEASIBLE_REPORTED: Final = "infeasible-reported"
FAILED: Final = "failed"
CRASHED: Final = "crashed"
TIMEOUT: Final = "timeout"
INVALID_INPUT: Final = "invalid-input"

#: Every outcome, in report order.
OUTCOMES: tuple[str, ...] = (SOLVED, INACCURATE, INFEASIBLE_REPORTED, FAILED, CRASHED, TIMEOUT, INVALID_INPUT)
#: Outcomes decided from the solver's answer (by the controller or the classifier).
SOLVER_OUTCOMES: tuple[str, ...] = (SOLVED, INACCURATE, INFEASIBLE_REPORTED, FAILED)
#: Outcomes decided by the harness around the solver call.
HARNESS_OUTCOMES: tuple[str, ...] = (CRASHED, TIMEOUT, INVALID_INPUT)
#: Outcomes that come with a primal answer x (usable, e.g., as a warm start).
ANSWERED_OUTCOMES: frozenset[str] = frozenset({SOLVED, INACCURATE})
