"""Warm starts for sequence replays: the previous MPC solution shifted by one step.

At step k+1 a receding-horizon controller re-plans over the window that starts one step later, so the
natural initial guess is the previous plan moved forward: next u_j <- previous u_{j+1} and the last
input repeated (and, for the state variables of the sparse and partially condensed formulations, next
x_k <- previous x_{k+1}, the last state repeated; :func:`~qpbench_husky.controller.partial_qp.shift_states`).

Which entry of the decision vector holds which input is the controller's own
:class:`~qpbench_husky.controller.mpc_qp.DecisionLayout`, rebuilt from the instance meta
(``contact_schedule`` (N, 4) bool, ``formulation``, and ``first_input_index``, whose thrust entries say
whether thrusts are variables) and trusted only if it reproduces the logged ``first_input_index``; the
shift itself is the controller's :func:`~qpbench_husky.controller.solve.shift_plan`, so replay and
closed loop warm-start the same way. Without that meta (e.g. imported foreign problems) the layout is
unknown.

Layer: bench.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..vocabulary import block_size, is_formulation

if TYPE_CHECKING:
    from ..controller.mpc_qp import DecisionLayout

__all__ = ["shift_solution", "layout_from_meta", "WARM_SHIFTED", "WARM_UNSHIFTED_LAYOUT",
           "WARM_COLD_SIZE", "WARM_COLD_NO_PREVIOUS", "WARM_NOT_APPLICABLE", "QPSOLVERS_INITVALS_IGNORED"]

#: Solvers whose qpsolvers wrapper never passes ``initvals`` to the solver: the only use of it in
#: ``qpsolvers/solvers/<name>_.py`` (qpsolvers 4.x) is a warning (under ``verbose`` for clarabel,
#: piqp and quadprog; always for ecos and highs, a ``warnings.warn`` the replay's worker filters
#: out). A warm call to them is the cold call: the replay times it once for both modes.
#: ``tests/test_replay_warmstart.py`` checks each installed one answers bit for bit the same with
#: and without ``initvals``. (QPALM is not here: its wrapper forwards ``initvals`` as a setting.)
#: :func:`qpbench_husky.bench.cells.ignores_initvals` adds the native backends without warm start.
#: pyqpmad's wrapper passes initvals as qpmad's primal argument, which qpmad only writes (the same test
#: holds it to that); our own adapters (``qpbench_husky.adapters``: hpipm, hpipm_ocp, qpoases, qpswift)
#: take no guess on the qpsolvers path (qpOASES's hot start is its native path's).
QPSOLVERS_INITVALS_IGNORED: frozenset[str] = frozenset({"clarabel", "ecos", "highs", "piqp", "quadprog", "pyqpmad",
                                                        "hpipm", "hpipm_ocp", "qpoases", "qpswift"})

#: Values of the results' ``warm_start`` column.
WARM_SHIFTED = "shifted"                 # previous solution moved one step, last block repeated
WARM_UNSHIFTED_LAYOUT = "unshifted-layout-unknown"  # same size, layout unknown: previous x as is
WARM_COLD_SIZE = "cold-size-changed"     # sizes differ and layout unknown: no usable warm start
WARM_COLD_NO_PREVIOUS = "cold-no-previous"  # first step of a run, or previous solve failed
WARM_NOT_APPLICABLE = "none"             # cold-mode cell


def layout_from_meta(meta: Mapping[str, Any]) -> DecisionLayout | None:
    """The decision layout of a logged MPC instance; None if the meta does not determine it."""
    # The controller is imported only when an MPC layout is rebuilt (warm replays of our own logs):
    # a cold replay, or one of foreign problems, never loads it.
    from ..controller.mpc_qp import MPCConfig, decision_layout
    from ..controller.types import N_INPUT

    schedule, first = meta.get("contact_schedule"), meta.get("first_input_index")
    if schedule is None or first is None or not is_formulation(meta.get("formulation")):
        return None
    schedule = np.asarray(schedule, dtype=bool)
    first = np.asarray(first, dtype=np.int64)
    if schedule.ndim != 2 or schedule.shape[1] != 4 or schedule.shape[0] < 1 or first.shape != (N_INPUT,):
        return None
    if block_size(str(meta["formulation"]), schedule.shape[0]) > schedule.shape[0]:
        return None
    config = MPCConfig(horizon=schedule.shape[0], use_thrust=bool(np.all(first[12:16] >= 0)))
    layout = decision_layout(schedule, config, str(meta["formulation"]))
    # Only trust the rebuilt layout if it reproduces the logged first step.
    return layout if np.array_equal(layout.first_input_index, first) else None


def shift_solution(x_prev: np.ndarray | None, meta_prev: Mapping[str, Any],
                   meta_next: Mapping[str, Any], n_next: int,
                   layout_of: Callable[[Mapping[str, Any]], DecisionLayout | None] | None = None
                   ) -> tuple[np.ndarray | None, str]:
    """Initial guess (n_next,) for the next instance from the previous solution, and how it was made
    (one of the ``WARM_*`` values). Eliminated inputs read as 0; inputs newly eliminated are dropped.
    ``layout_of`` replaces :func:`layout_from_meta` (e.g. a cache of it: a replay shifts every
    solver's answer between the same two instances)."""
    if x_prev is None or not np.all(np.isfinite(x_prev)):
        return None, WARM_COLD_NO_PREVIOUS
    x_prev = np.asarray(x_prev, dtype=float)
    layout_of = layout_of or layout_from_meta
    prev, nxt = layout_of(meta_prev), layout_of(meta_next)
    if (prev is None or nxt is None or prev.horizon != nxt.horizon or prev.formulation != nxt.formulation
            or prev.n_var != x_prev.size or nxt.n_var != n_next):
        if x_prev.size == n_next:
            return x_prev.copy(), WARM_UNSHIFTED_LAYOUT
        return None, WARM_COLD_SIZE
    from ..controller.solve import shift_plan

    states = prev.states(x_prev) if prev.state_steps else None
    return shift_plan(prev.inputs(x_prev), states, nxt), WARM_SHIFTED
