"""The one answer type of a QP solve, shared by the controller, the replay worker, the native
backends and the reference solution (layer: base).

:class:`Answer` is a ``qpsolvers.Solution`` (problem, ``x`` (n,), ``y`` (m_eq,), ``z`` (m_in,),
``z_box`` (n,) in qpsolvers' sign convention, ``found``, ``extras``, ``build_time``/``solve_time``
in seconds) and so computes its own residuals (``primal_residual()``, ``dual_residual()``,
``duality_gap()``) as qpsolvers does; the harness's fuller check is
:func:`qpbench_husky.bench.kkt.kkt_residuals`. It adds what the stateful native APIs report: the
solver's status text, its iteration count, the setup/update/conversion times and what preceded the
solve.

``found`` is the solver's claim, never the verdict: the verdict is an outcome
(:mod:`qpbench_husky.outcomes`) decided from the residuals.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers

from .errors import MalformedAnswerError

__all__ = ["Answer", "UPDATE_KINDS", "answer_vector"]

#: What preceded a native solve: a first setup, new vectors only, new matrix values (same pattern),
#: a new setup (dimensions or pattern changed), data rejected before solving, or nothing (solved again).
UPDATE_KINDS: tuple[str, ...] = ("setup", "vectors", "matrices", "resetup", "rejected", "none")


@dataclass
class Answer(qpsolvers.Solution):  # type: ignore[misc, unused-ignore]  # qpsolvers is read as Any (pyproject.toml)
    """A solver's answer to one QP, with its timings.

    Attributes
    ----------
    status : str
        The solver's own status text ("" when it gives none).
    iterations : int or None
        Iterations as the solver counts them (None when it does not say).
    setup_time_s : float
        Seconds of the setup that preceded this solve (native path; 0.0 after a plain update).
    update_time_s : float
        Seconds in the solver's own update calls before this solve (native path).
    convert_time_s : float
        Seconds of our Python work turning a ``qpsolvers.Problem`` into the solver's layout.
    update_kind : str
        One of :data:`UPDATE_KINDS` (native path), "" otherwise.
    warm_started : bool
        Whether an initial guess was passed to the solver.

    Notes
    -----
    ``solve_time`` (inherited, seconds) is the solver call itself; :attr:`solve_time_s` reads it.
    """

    status: str = ""
    iterations: int | None = None
    setup_time_s: float = 0.0
    update_time_s: float = 0.0
    convert_time_s: float = 0.0
    update_kind: str = ""
    warm_started: bool = False

    @property
    def solve_time_s(self) -> float:
        """Seconds of the solver call (qpsolvers' ``solve_time``; NaN when unknown)."""
        return float("nan") if self.solve_time is None else float(self.solve_time)

    @property
    def has_finite_x(self) -> bool:
        """True when there is a primal answer and every entry is finite."""
        return self.x is not None and bool(np.all(np.isfinite(self.x)))

    @classmethod
    def from_solution(cls, solution: qpsolvers.Solution, **fields: Any) -> Answer:
        """The answer holding a ``qpsolvers.Solution``'s arrays (not copied).

        Parameters
        ----------
        solution : qpsolvers.Solution
            What ``qpsolvers.solve_problem`` returned.
        **fields
            Values of the added attributes (e.g. ``status``).

        Returns
        -------
        Answer
            The answer; ``status`` defaults to the solver's status found in ``solution.extras``.
        """
        if not isinstance(solution, qpsolvers.Solution):
            raise MalformedAnswerError(f"the solver returned a {type(solution).__name__}, not a qpsolvers.Solution")
        extras = solution.extras if isinstance(solution.extras, dict) else {}
        fields.setdefault("status", _status_text(extras))
        problem = solution.problem
        q = getattr(problem, "q", None)
        n = None if q is None else int(np.size(q))
        return cls(problem=problem, extras=extras, found=solution.found, obj=solution.obj,
                   x=answer_vector("x", solution.x, n), y=answer_vector("y", solution.y),
                   z=answer_vector("z", solution.z), z_box=answer_vector("z_box", solution.z_box),
                   build_time=solution.build_time, solve_time=solution.solve_time, **fields)

    def detached(self) -> Answer:
        """A shallow copy to send to another process: without its problem (the receiver has it and
        re-attaches it by assigning ``problem``) and without the solver's raw ``extras`` (some hold
        solver objects that do not pickle; :attr:`status` keeps their status text)."""
        copy = Answer.__new__(Answer)
        copy.__dict__.update(self.__dict__)
        copy.problem = None  # the receiver re-attaches its own copy (qpsolvers is read untyped)
        copy.extras = {}
        return copy


def answer_vector(name: str, value: Any, size: int | None = None) -> np.ndarray | None:
    """A solver's ``x`` (``y``, ``z``, ``z_box``) as a 1-D float array (float64 arrays are not
    copied); None stays None. :class:`~qpbench_husky.errors.MalformedAnswerError` if it is not a
    vector of numbers, or has not ``size`` entries when that is given."""
    if value is None:
        return None
    try:
        vector = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise MalformedAnswerError(f"the solver's {name} is not a vector of numbers "
                                   f"({type(value).__name__})") from None
    if vector.ndim != 1:
        if vector.ndim == 0 or max(vector.shape) != vector.size:
            raise MalformedAnswerError(f"the solver's {name} has shape {vector.shape}, not a vector")
        vector = vector.reshape(-1)
    if size is not None and vector.size != size:
        raise MalformedAnswerError(f"the solver's {name} has {vector.size} entries, the problem needs {size}")
    return vector


def _status_text(extras: dict[str, Any]) -> str:
    """The solver's status in qpsolvers' ``extras`` ("status" or "info.status"), at most 80 characters."""
    for key in ("status", "info"):
        value = extras.get(key)
        if value is None:
            continue
        status = getattr(value, "status", value)
        return str(status)[:80]
    return ""
