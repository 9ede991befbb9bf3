"""The interface between the run loop and any controller: standing PD, walking MPC (layer: controller).

The run loop (``closedloop``) calls :meth:`Controller.reset` once, then :meth:`Controller.compute`
every simulator step; it attaches its per-MPC-step hooks (instance logger, benchmarks) with
:meth:`Controller.add_hook` and reads :attr:`Controller.stats` and :attr:`Controller.trace` at the
end. Every member is part of the protocol: the run loop needs no ``getattr`` probe.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..sim.world import RobotState
from .types import StepHook

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    """Called once per simulator step (1 kHz by default); an MPC controller re-plans at its own rate
    inside :meth:`compute`.

    Attributes
    ----------
    solves_qp : bool
        Whether the controller solves a QP (and so calls the hooks given to :meth:`add_hook`).
    """

    solves_qp: bool

    def reset(self, state: RobotState) -> None:
        """Start a run from ``state`` (counters and plans forgotten)."""
        ...

    def compute(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Commands for the measured ``state``.

        Parameters
        ----------
        state : RobotState
            The measured robot state.

        Returns
        -------
        tuple of ndarray
            Joint torques (12,) in N m and thruster commands (4,) in N.
        """
        ...

    def add_hook(self, hook: StepHook) -> None:
        """Call ``hook(problem, outcome, meta)`` after every MPC solve (never, if not :attr:`solves_qp`)."""
        ...

    @property
    def stats(self) -> dict[str, Any]:
        """Counters (``qp_failures`` at least) and ``timing_s``: per-part wall-time totals in seconds."""
        ...

    @property
    def trace(self) -> Mapping[str, Sequence[Any]]:
        """Per-MPC-step data for plots and results (e.g. ``t_s``, ``u0`` (16,) first inputs in N,
        ``contact``, ``status``), one entry per MPC step; empty for a controller without MPC."""
        ...
