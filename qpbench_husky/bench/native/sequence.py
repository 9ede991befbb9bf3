"""Replay instances in step order through a native backend, cold or warm-started.

Warm start uses the previous step's answer as the guess, the way a receding-horizon controller does.
How the previous solution maps onto the next decision vector depends on the MPC's layout, so it is a
parameter: ``shift(k, x_prev) -> guess or None`` for step ``k``. Without one, the previous answer is
used as it is (primal and multipliers) whenever the sizes match. Helpers build shifts for a
stage-major vector of equal stages (:func:`shift_by_one_stage`) and for logged instances whose meta
describes the controller's layout (:func:`shift_from_metas`, the harness's
:func:`qpbench_husky.bench.warmstart.shift_solution`). Only a found, finite previous answer is used;
a step without a guess starts cold. Cold replays pass no guess at all.

Layer: bench.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers

from ...answer import Answer
from .registry import native_backend

__all__ = ["SequenceStep", "ShiftFunction", "replay_sequence", "shift_by_one_stage", "shift_from_metas"]

#: ``shift(k, x_prev)``: initial guess (n_k,) for step k from the previous answer, or None (cold).
ShiftFunction = Callable[[int, np.ndarray], np.ndarray | None]


@dataclass(frozen=True)
class SequenceStep:
    """One replayed step: ``index`` in the sequence, what ``update`` did (``update_kind``), whether a
    guess was passed (``warm``), and the solver's raw ``result`` (to be checked with kkt_residuals)."""

    index: int
    update_kind: str
    warm: bool
    result: Answer


def shift_by_one_stage(v: np.ndarray, horizon: int) -> np.ndarray:
    """``v`` with the first of ``horizon`` equal stages dropped and the last repeated (a stage-major
    layout such as ``[u_0, x_1, u_1, x_2, ...]``); ``v`` unchanged when ``horizon`` does not divide its
    length."""
    if horizon < 2 or v.shape[0] % horizon:
        return v
    stages = v.reshape(horizon, -1)
    return np.concatenate([stages[1:], stages[-1:]]).reshape(-1)


def shift_from_metas(metas: Sequence[Mapping[str, Any]], sizes: Sequence[int]) -> ShiftFunction:
    """Shift for logged instances (``metas[k]`` the meta of step k, ``sizes[k]`` its number of
    variables): the controller's layout from the meta, inputs and states moved one step forward."""
    from ..warmstart import shift_solution

    def shift(k: int, x_prev: np.ndarray) -> np.ndarray | None:
        return shift_solution(x_prev, metas[k - 1], metas[k], sizes[k])[0]

    return shift


def replay_sequence(solver: str, problems: Iterable[qpsolvers.Problem], settings: str = "default",
                    warm: bool = True, shift: ShiftFunction | None = None,
                    options: Mapping[str, Any] | None = None) -> Iterator[SequenceStep]:
    """Set up ``solver``'s native backend on the first problem, then update and solve each problem in
    order; when ``warm``, pass the previous answer (through ``shift`` if given) as the guess."""
    backend = native_backend(solver)
    previous: Answer | None = None
    for index, problem in enumerate(problems):
        if index == 0:
            backend.setup(problem, settings, options)
            kind = "setup"
        else:
            kind = backend.update(problem)
        guess = None
        # Only a found, finite answer is a guess: on failure some solvers return placeholders (OSQP's
        # 2143289344.0 "NaN"), and warm-starting from those derails the following steps.
        if warm and previous is not None and previous.found and previous.x is not None \
                and bool(np.all(np.isfinite(previous.x))):
            guess = _guess(index, previous, backend.data, shift)
        if guess is None:
            result = backend.solve()
        else:
            result = backend.solve(guess["x"], y=guess.get("y"), z=guess.get("z"), z_box=guess.get("z_box"))
        yield SequenceStep(index=index, update_kind=kind, warm=guess is not None, result=result)
        previous = result


def _guess(index: int, previous: Answer, data: Any, shift: ShiftFunction | None
           ) -> dict[str, np.ndarray | None] | None:
    """The warm-start guess for step ``index``: shifted primal only (multiplier layouts are not
    known), or the previous primal and multipliers unchanged when no shift is given and sizes match."""
    assert previous.x is not None
    if data is None:  # instance rejected: nothing to warm-start
        return None
    if shift is not None:
        x = shift(index, previous.x)
        return None if x is None or x.shape[0] != data.n else {"x": x}
    if previous.x.shape[0] != data.n:
        return None
    sizes = {"y": data.m_eq, "z": data.m_in, "z_box": data.n if data.has_box else -1}
    guess: dict[str, np.ndarray | None] = {"x": previous.x}
    for name, size in sizes.items():
        value = getattr(previous, name)
        guess[name] = value if value is not None and value.shape[0] == size else None
    return guess
