"""Processor in the loop: every MPC step's QP solved by the solver's C build inside an emulated core,
the robot given that answer, and the step's latency the core's counted cycles at the chosen clock.

Layer: closedloop (uses the target layer: firmware images, the emulator session). One
:class:`ProcessorInLoop` serves one run, in the process that runs it (the closed loop's child
process): it boots one emulator (:class:`~qpbench_husky.target.session.EmulatorSession`, kept for
the whole run; a crashed emulator boots afresh at the next step) and registers a qpsolvers name for
the run's controller, so the controller stays as it is (it solves by name):

- the answer is the firmware's: x and the multipliers in the build's precision (float32 values on
  a float32 build), checked by the controller as any solver's answer;
- the latency of the step is ``cycles / clock`` with the cycle estimate of the latency (``high``:
  the manual's worst case, or ``low``) applied to the QP's exact instruction mix; the controller's
  deadline handling (:mod:`qpbench_husky.controller.delay`) does the rest;
- a QP the core did not answer (the firmware faulted, QEMU died, the instruction budget ran out) is
  a failed solve; its latency is its counted cycles when the count reached the budget, else
  :data:`LOST_LATENCY_PERIODS` periods (a deadline miss);
- the emulator runs without ``-icount`` (the SysTick cross-check of the replay is not needed here;
  the plugin's count is the same either way).

Checks before any work (:func:`check_target_run`): the solver has a target build, the tools are
here, DAQP's sources are fetched, and OSQP (whose fixed structure is read back from the QP, see
:mod:`qpbench_husky.codegen.inloop`) runs with thrust on.
"""

from __future__ import annotations

import logging
from types import TracebackType
from typing import Any

import numpy as np
import qpsolvers

from ..errors import InputError, SolverError
from .target_latency import TargetLatency

__all__ = ["ProcessorInLoop", "check_target_run", "LOST_LATENCY_PERIODS", "TARGET_RUN_COLUMNS"]

log = logging.getLogger(__name__)

#: Latency of a QP the emulated core did not answer, in periods (a deadline miss).
LOST_LATENCY_PERIODS = 2.0
#: The closed-loop columns a processor-in-the-loop run fills (null in every other run).
TARGET_RUN_COLUMNS: tuple[str, ...] = (
    "target_name", "target_precision", "target_clock_hz", "target_cpi", "target_instructions_median",
    "target_instructions_p99", "target_instructions_max", "target_boots")


def check_target_run(latency: TargetLatency, solver: str, formulation: str, thrust: bool) -> None:
    """:class:`InputError` (one line) unless ``solver`` can run on ``latency``'s target here."""
    from ..target.build import TARGET_SOLVERS, check_build
    from ..target.table import get_target
    from ..target.toolchain import require

    if solver not in TARGET_SOLVERS:
        raise InputError(f"--latency {latency.text}: solver {solver!r} has no target build "
                         f"(target builds: {', '.join(TARGET_SOLVERS)})")
    check_build(solver, latency.precision)
    require(get_target(latency.target))
    if solver == "daqp":
        from ..codegen.daqp_source import daqp_sources

        daqp_sources()  # names the fetch step when absent
    if solver == "osqp" and not thrust:
        raise InputError(f"--latency {latency.text}: OSQP's target build reads the MPC layout back from the QP, "
                         "which needs thrust on (use daqp or qoco with thrust off)")
    del formulation  # every formulation has a build (OSQP's per formulation, made at first use)


class ProcessorInLoop:
    """The target build of ``solver`` for one run (see the module docstring). Use as a context
    manager in the thread that runs the simulation; :attr:`solver_name` is the qpsolvers name to put
    in the run's options, :meth:`latency_s` the run's latency function."""

    def __init__(self, latency: TargetLatency, solver: str, formulation: str, horizon: int, profile: str,
                 period_s: float) -> None:
        self.latency = latency
        self.solver = solver
        self.formulation = formulation
        self.horizon = int(horizon)
        self.profile = profile
        self.period_s = float(period_s)
        self.solver_name = f"qpt-{solver}-{latency.target}-{latency.precision}"
        self.instructions: list[int] = []
        #: Per MPC step: the latency of the step (s).
        self.latencies_s: list[float] = []
        #: Wall time spent here in the session's calls (encode, emulation, reply), s.
        self.host_s = 0.0
        self._session: Any = None

    def __enter__(self) -> ProcessorInLoop:
        from ..codegen.inloop import register_solver_function
        from ..codegen.runtime import c_tolerances
        from ..target.build import built_image
        from ..target.session import EmulatorSession
        from ..target.table import get_target

        target = get_target(self.latency.target)
        image = built_image(self.solver, target, self.latency.precision, self.formulation, self.horizon)
        self._session = EmulatorSession(image, target, icount=False,
                                        settings=c_tolerances(self.solver, self.latency.precision, self.profile))
        self._session.start()  # boots now: its time is the run's setup, not its first step
        register_solver_function(self.solver_name, self._solve)
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        from ..codegen.inloop import unregister_c_solver

        unregister_c_solver(self.solver_name)
        if self._session is not None:
            self._session.close()

    # the qpsolvers function -------------------------------------------------------------------
    def _solve(self, problem: qpsolvers.Problem, initvals: Any = None, verbose: bool = False,
               **kwargs: Any) -> qpsolvers.Solution:
        """Solve on the core; qpsolvers' keyword arguments are ignored (the firmware has its
        settings from the profile since boot) and so is ``initvals`` (target runs are cold)."""
        layout = None
        if self.solver == "osqp":
            from ..codegen.inloop import cached_layout_of_problem

            layout = cached_layout_of_problem(problem, self.formulation, self.horizon)
        reply = self._session.solve(problem, layout)
        self.host_s += reply.host_s
        self.latencies_s.append(self._latency_of(reply))
        if reply.instructions is not None and reply.outcome is None:
            self.instructions.append(int(reply.instructions))
        if reply.outcome is not None:
            log.info("target QP %d %s: %s", len(self.latencies_s), reply.outcome, reply.error)
        answer = reply.answer()
        sol = qpsolvers.Solution(problem)
        sol.found = answer.found
        sol.x, sol.y, sol.z, sol.z_box = answer.x, answer.y, answer.z, answer.z_box
        sol.extras = {"status": reply.status_text, "iterations": reply.iterations, "instructions": reply.instructions}
        return sol

    def _latency_of(self, reply: Any) -> float:
        cycles = reply.cycles_high if self.latency.cpi == "high" else reply.cycles_low
        if cycles is None:
            return LOST_LATENCY_PERIODS * self.period_s
        return float(cycles) / self.latency.clock_hz

    # the run's latency function ----------------------------------------------------------------
    def latency_s(self, mpc_index: int, solve_time_s: float) -> float:
        """The latency (s) of MPC step ``mpc_index``: its QP's cycles on the core at the clock. The
        desktop's ``solve_time_s`` (the emulation's wall time) plays no part."""
        if len(self.latencies_s) != mpc_index + 1:
            raise SolverError(f"processor in the loop: MPC step {mpc_index} has {len(self.latencies_s)} "
                              "target answers (one per step expected)")
        return self.latencies_s[mpc_index]

    # the results row ---------------------------------------------------------------------------
    def columns(self) -> dict[str, Any]:
        """The :data:`TARGET_RUN_COLUMNS` of the run."""
        ins = np.asarray(self.instructions, dtype=float)
        return {"target_name": self.latency.target, "target_precision": self.latency.precision,
                "target_clock_hz": self.latency.clock_hz, "target_cpi": self.latency.cpi,
                "target_instructions_median": float(np.median(ins)) if ins.size else None,
                "target_instructions_p99": float(np.percentile(ins, 99)) if ins.size else None,
                "target_instructions_max": float(ins.max()) if ins.size else None,
                "target_boots": int(self._session.boots) if self._session is not None else 0}
