"""The interface between the run loop and any controller (standing PD, walking MPC)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ..state import RobotState

__all__ = ["Controller"]


class Controller(Protocol):
    """Called once per simulator step (1 kHz by default).

    ``compute`` returns joint torques (12,) in N m and thruster commands (4,) in N. An MPC
    controller re-plans at its own rate inside ``compute``.
    """

    def reset(self, state: RobotState) -> None: ...

    def compute(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]: ...

    @property
    def stats(self) -> dict[str, Any]:
        """Counters (e.g. ``qp_failures``) and per-part wall-time totals in seconds."""
        ...
