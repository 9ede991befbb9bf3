"""Messages between the replay and its worker child (layer: bench).

Framed by :mod:`qpbench_husky.execution.framing` over the pipes of a
:class:`~qpbench_husky.execution.ChildProcess`. The parent sends :class:`SolveRequest` or
:class:`ReferenceRequest` (``None`` asks the child to exit); the child sends ``("ready", pid)`` once,
``("first-call-done", seconds)`` before a timing phase, then a :class:`SolveReply` (or, for a
reference, the reference or a :class:`~qpbench_husky.execution.WorkerFailure`). A path with a slow
one-time setup (CVXPY) brackets it with ``("setup-started", budget_s)`` and ``("setup-done",)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the parent starts workers before it imports qpsolvers (see worker.prestart_workers)
    from ..answer import Answer

__all__ = ["SolveRequest", "SolveReply", "ReferenceRequest"]


@dataclass(frozen=True)
class SolveRequest:
    """One cell to run in the child.

    ``path`` is "qpsolvers" (``solve_problem`` per call) or "native" (stateful native API, set up
    once per ``chain`` and updated per instance). ``initvals`` (n,) is the warm start or None.
    ``timing`` False means a single call (accuracy-only replay). ``kwargs`` are the profile's solver
    settings for the qpsolvers path (the native path takes the ``profile`` name). ``policy`` is a :class:`~qpbench_husky.bench.timing.RepeatPolicy`.
    """

    solver: str
    profile: str
    path: str
    problem: Any
    initvals: Any
    kwargs: dict[str, Any]
    timing: bool
    policy: Any
    chain: str | None = None
    #: The instance's meta (contact schedule, x0, ...): the cvxpy and C paths need the MPC layout.
    meta: Any = None
    #: Names the instance (problem and meta) within a campaign. The worker sends an instance's data
    #: to its child once: the following cells of it go with ``problem`` and ``meta`` None, and the
    #: child answers each on its own copy of the arrays it kept (an MPC instance is ~100 kB pickled,
    #: more than a fast solve costs).
    instance_key: str | None = None


@dataclass(frozen=True)
class ReferenceRequest:
    """Compute ``bench.reference.reference_solution(problem)`` in the child."""

    problem: Any


@dataclass
class SolveReply:
    """What the child measured. Times in seconds.

    ``answer``: the solver's :class:`~qpbench_husky.answer.Answer` to the evaluated call (None when
    it raised or returned nothing; ``exception`` then says why). The child sends it detached (no
    problem, no raw extras) and :meth:`SolverWorker.solve <qpbench_husky.bench.worker.SolverWorker.solve>` re-attaches
    the request's. ``first_call_s``: wall time of the evaluated call; ``times_s``: the timed repeats
    (empty when timing is off); ``build_time_s``/``solve_time_s``: medians over repeats of qpsolvers'
    own split (qpsolvers path; for the native path "build" is the per-step update plus our layout
    conversion, "solve" the native solve call); ``setup_time_s``: native setup when this request
    performed one.
    """

    answer: Answer | None = None
    exception: str | None = None
    first_call_s: float = float("nan")
    times_s: tuple[float, ...] = ()
    build_time_s: float | None = None
    solve_time_s: float | None = None
    setup_time_s: float | None = None
    native_setup: bool = False
    worker_pid: int = 0
    #: Result columns a registered extra path measured (names in ``bench.paths.EXTRA_PATH_COLUMNS``).
    columns: dict[str, Any] = field(default_factory=dict)
    #: ``crashed`` or ``timeout`` when a process the path runs (an emulator) failed: the cell is
    #: then recorded like a dead worker, with ``exception`` as its error.
    outcome: str | None = None

    @property
    def found(self) -> bool:
        """The solver's claim (False without an answer)."""
        return self.answer is not None and bool(self.answer.found)
