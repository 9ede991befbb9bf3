"""Warm starts for sequence replays: the previous MPC solution shifted by one step.

At step k+1 a receding-horizon controller re-plans over the window that starts one step later, so the
natural initial guess is the previous plan moved forward: next u_j <- previous u_{j+1} and the last
input repeated (and, in the sparse formulation, next x_j <- previous x_{j+1}, last state repeated).

Which entry of the decision vector holds which input comes from the instance meta, in this order:
``input_index`` ((N, 16) int, -1 = eliminated), else rebuilt from ``contact_schedule`` ((N, 4) bool)
with ``first_input_index`` (whose thrust entries say whether thrusts are variables) and
``formulation``; inputs of one step are stored contiguously, stance-leg forces (3 per leg, legs in
order) then thrusts, as the controller lays them out. Without any of these the layout is unknown.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["shift_solution", "input_index_from_meta", "WARM_SHIFTED", "WARM_UNSHIFTED_LAYOUT",
           "WARM_COLD_SIZE", "WARM_COLD_NO_PREVIOUS", "WARM_NOT_APPLICABLE"]

N_INPUT = 16
N_STATE = 12

#: Values of the results' ``warm_start`` column.
WARM_SHIFTED = "shifted"                 # previous solution moved one step, last block repeated
WARM_UNSHIFTED_LAYOUT = "unshifted-layout-unknown"  # same size, layout unknown: previous x as is
WARM_COLD_SIZE = "cold-size-changed"     # sizes differ and layout unknown: no usable warm start
WARM_COLD_NO_PREVIOUS = "cold-no-previous"  # first step of a run, or previous solve failed
WARM_NOT_APPLICABLE = "none"             # cold-mode cell


def input_index_from_meta(meta: Mapping[str, Any]) -> np.ndarray | None:
    """(N, 16) int positions of every input of every horizon step, -1 if eliminated; None if the
    meta does not say."""
    if meta.get("input_index") is not None:
        index = np.asarray(meta["input_index"], dtype=np.int64)
        return index if index.ndim == 2 and index.shape[1] == N_INPUT else None
    schedule = meta.get("contact_schedule")
    first = meta.get("first_input_index")
    if schedule is None or first is None:
        return None
    schedule = np.asarray(schedule, dtype=bool)
    first = np.asarray(first, dtype=np.int64)
    if schedule.ndim != 2 or schedule.shape[1] != 4 or first.shape != (N_INPUT,):
        return None
    horizon = schedule.shape[0]
    with_thrust = bool(np.all(first[12:16] >= 0))
    pos = N_STATE * horizon if meta.get("formulation") == "sparse" else 0
    index = np.full((horizon, N_INPUT), -1, dtype=np.int64)
    for k in range(horizon):
        cols = [3 * leg + a for leg in np.flatnonzero(schedule[k]) for a in range(3)]
        cols += [12, 13, 14, 15] if with_thrust else []
        index[k, cols] = np.arange(pos, pos + len(cols))
        pos += len(cols)
    # Only trust the rebuilt layout if it reproduces the logged first step.
    return index if np.array_equal(index[0], first) else None


def _n_var(index: np.ndarray, meta: Mapping[str, Any]) -> int:
    states = N_STATE * index.shape[0] if meta.get("formulation") == "sparse" else 0
    return max(states, int(index.max()) + 1 if (index >= 0).any() else states)


def shift_solution(x_prev: np.ndarray | None, meta_prev: Mapping[str, Any],
                   meta_next: Mapping[str, Any], n_next: int) -> tuple[np.ndarray | None, str]:
    """Initial guess (n_next,) for the next instance from the previous solution, and how it was made
    (one of the ``WARM_*`` values). Eliminated inputs read as 0; inputs newly eliminated are dropped."""
    if x_prev is None or not np.all(np.isfinite(x_prev)):
        return None, WARM_COLD_NO_PREVIOUS
    x_prev = np.asarray(x_prev, dtype=float)
    idx_prev = input_index_from_meta(meta_prev)
    idx_next = input_index_from_meta(meta_next)
    layout_ok = (idx_prev is not None and idx_next is not None and idx_prev.shape == idx_next.shape
                 and _n_var(idx_prev, meta_prev) == x_prev.size and _n_var(idx_next, meta_next) == n_next
                 and meta_prev.get("formulation") == meta_next.get("formulation"))
    if not layout_ok:
        if x_prev.size == n_next:
            return x_prev.copy(), WARM_UNSHIFTED_LAYOUT
        return None, WARM_COLD_SIZE
    assert idx_prev is not None and idx_next is not None
    horizon = idx_prev.shape[0]
    inputs_prev = np.concatenate([x_prev, [0.0]])[idx_prev]  # (N, 16); -1 picks the appended 0
    shifted_inputs = np.vstack([inputs_prev[1:], inputs_prev[-1:]])
    x_next = np.zeros(n_next)
    active = idx_next >= 0
    x_next[idx_next[active]] = shifted_inputs[active]
    if meta_next.get("formulation") == "sparse":
        states_prev = x_prev[:N_STATE * horizon].reshape(horizon, N_STATE)
        x_next[:N_STATE * horizon] = np.vstack([states_prev[1:], states_prev[-1:]]).ravel()
    return x_next, WARM_SHIFTED
