"""Replay instances in step order through a native backend, cold or warm-started.

Warm start uses the previous step's answer as the guess, the way a receding-horizon controller does:
``x`` (and the multipliers) of step k-1 shifted by one stage (drop the first stage, repeat the last)
when the decision vector is stage-major with ``horizon`` equal stages; unshifted when no horizon is
given or a vector's length is not a multiple of it. A step whose dimensions differ from the previous
one, or that follows a step whose solve was not found, starts cold. Cold replays pass no guess at all.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers

from . import native_backend
from .base import NativeResult

__all__ = ["SequenceStep", "replay_sequence", "shift_by_one_stage"]


@dataclass(frozen=True)
class SequenceStep:
    """One replayed step: ``index`` in the sequence, what ``update`` did (``update_kind``), whether a
    guess was passed (``warm``), and the solver's raw ``result`` (to be checked with kkt_residuals)."""

    index: int
    update_kind: str
    warm: bool
    result: NativeResult


def shift_by_one_stage(v: np.ndarray | None, horizon: int | None) -> np.ndarray | None:
    """``v`` with its first of ``horizon`` equal stages dropped and the last repeated; ``v`` itself
    when the horizon is unknown or does not divide its length."""
    if v is None or horizon is None or horizon < 2 or v.shape[0] % horizon:
        return v
    stages = v.reshape(horizon, -1)
    return np.concatenate([stages[1:], stages[-1:]]).reshape(-1)


def replay_sequence(solver: str, problems: Iterable[qpsolvers.Problem], settings: str = "default",
                    warm: bool = True, horizon: int | None = None,
                    options: Mapping[str, Any] | None = None) -> Iterator[SequenceStep]:
    """Set up ``solver``'s native backend on the first problem, then update and solve each problem in
    order; warm-start from the shifted previous answer when ``warm`` (see the module docstring)."""
    backend = native_backend(solver)
    previous: NativeResult | None = None
    previous_n: int | None = None
    for index, problem in enumerate(problems):
        n = int(np.asarray(problem.q).shape[0])
        if index == 0:
            backend.setup(problem, settings, options)
            kind = "setup"
        else:
            kind = backend.update(problem)
        # Only a found, finite answer is a guess: on failure some solvers return placeholders (OSQP's
        # 2143289344.0 "NaN"), and warm-starting from those derails the following steps.
        use_guess = (warm and previous is not None and previous.found and previous.x is not None
                     and previous_n == n and bool(np.all(np.isfinite(previous.x))))
        if use_guess:
            assert previous is not None
            data = backend.data
            expected = {"y": data.m_eq, "z": data.m_in, "z_box": data.n} if data is not None else {}

            def guess(name: str) -> np.ndarray | None:
                value = getattr(previous, name)
                if value is None or value.shape[0] != expected.get(name, -1):
                    return None
                return shift_by_one_stage(value, horizon)

            result = backend.solve(shift_by_one_stage(previous.x, horizon), y=guess("y"), z=guess("z"),
                                   z_box=guess("z_box"))
        else:
            result = backend.solve()
        yield SequenceStep(index=index, update_kind=kind, warm=use_guess, result=result)
        previous, previous_n = result, n
