"""Types shared by the controller and whatever attaches to its per-step hook (logging, benchmarks)
(layer: controller).

The controller builds a ``qpsolvers.Problem`` each MPC step, solves it, and then calls every hook
with ``(problem, outcome, meta)``. Hooks must not modify the problem.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import qpsolvers

__all__ = ["StepMeta", "SolveOutcome", "StepHook", "STATE_NAMES", "N_STATE", "N_INPUT"]

#: MPC state x = [roll, pitch, yaw, p (3), omega (3), p_dot (3)], world frame, SI units.
STATE_NAMES: tuple[str, ...] = ("roll", "pitch", "yaw", "x", "y", "z", "wx", "wy", "wz", "vx", "vy", "vz")
N_STATE = 12
#: MPC input u = [u_g1..u_g4 (3 each, N), u_t1..u_t4 (N)].
N_INPUT = 16


@dataclass(frozen=True)
class StepMeta:
    """What one MPC step was: enough to reproduce and to filter logged instances.

    Shapes: ``contact_schedule`` (horizon, 4) bool, row 0 is the current step's contact mask;
    ``x0`` (12,); ``x_ref`` (horizon, 12); ``first_input_index`` says where u_0's 16 entries sit
    in the decision vector (-1 entries mark inputs eliminated from the QP, e.g. swing-leg forces).
    """

    run_id: str
    scenario: str
    formulation: str
    horizon: int
    dt_s: float
    step_index: int
    t_s: float
    contact_schedule: np.ndarray
    gait_phase: float
    x0: np.ndarray
    x_ref: np.ndarray
    solver: str
    solver_settings: dict[str, Any] = field(default_factory=dict)
    first_input_index: np.ndarray = field(default_factory=lambda: np.full(N_INPUT, -1))

    @property
    def contact_mask(self) -> np.ndarray:
        """Current step's stance legs, (4,) bool."""
        return self.contact_schedule[0]


@dataclass(frozen=True)
class SolveOutcome:
    """Result of one in-loop solve.

    ``status`` is one of :data:`qpbench_husky.outcomes.SOLVER_OUTCOMES`: "solved", "inaccurate"
    (the solver claimed a finite solution that fails our constraint check) or "failed" (the solver
    raised, claimed no solution, or gave NaN/inf entries); ``error`` says why when it is not "solved".
    ``solution`` is the solver's answer (an :class:`~qpbench_husky.answer.Answer` from
    :func:`~qpbench_husky.controller.solve.solve_checked`; any ``qpsolvers.Solution`` when read back
    from a log), None when the solver raised. ``solve_time_s`` is the wall time of the
    ``qpsolvers.solve_problem`` call.
    ``used_fallback`` is True when the applied input came from the previous plan.
    """

    solution: qpsolvers.Solution | None
    status: str
    solve_time_s: float
    used_fallback: bool
    error: str | None = None


class StepHook(Protocol):
    """Called once per MPC step, after the solve."""

    def __call__(self, problem: qpsolvers.Problem, outcome: SolveOutcome, meta: StepMeta) -> None: ...
