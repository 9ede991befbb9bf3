"""Where each input of the MPC's horizon sits in the QP's decision vector, and the settings it depends
on (layer: controller).

:class:`MPCConfig` holds the MPC settings; :func:`decision_layout` gives the :class:`DecisionLayout` of a
contact schedule in a formulation (``dense``, ``sparse``, ``partial:B``): which inputs are variables
(swing-leg forces, and all thrusts when thrust is off, are eliminated), where they and the kept states
sit, and everything a QP build needs that depends only on the schedule and the settings (bounds, R and
Q diagonals, the friction pyramid's rows), computed once per layout and cached. The QP itself is
:mod:`.mpc_qp`'s.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from ..vocabulary import FORMULATIONS, PARTIAL_PREFIX, block_size, is_formulation
from .partial_qp import kept_state_steps

__all__ = ["MPCConfig", "DecisionLayout", "decision_layout", "friction_pyramid_rows", "DEFAULT_STATE_WEIGHTS",
           "MAX_HORIZON"]

#: Q diagonal (roll, pitch, yaw, x, y, z, wx, wy, wz, vx, vy, vz); the prototype's weights that walked.
DEFAULT_STATE_WEIGHTS: tuple[float, ...] = (100, 100, 10, 0, 50, 100, 1, 1, 1, 10, 10, 1)


#: Longest horizon accepted (steps): the condensed QP's P grows as its square (the paper's is 5).
MAX_HORIZON = 100


@dataclass(frozen=True)
class MPCConfig:
    """MPC settings. Forces in N, times in s."""

    horizon: int = 5
    dt_s: float = 0.01
    mu: float = 0.6
    fz_max_n: float = 150.0
    thrust_max_n: float = 20.0
    use_thrust: bool = True
    state_weights: tuple[float, ...] = DEFAULT_STATE_WEIGHTS
    #: R diagonal: one weight for ground-force components, one for thrusts.
    force_weight: float = 1e-4
    thrust_weight: float = 1e-4
    #: "nominal": penalise u - u_nom; "absolute": the paper's u' R u.
    input_cost: str = "nominal"

    def __post_init__(self) -> None:
        if not 1 <= self.horizon <= MAX_HORIZON:
            raise ValueError(f"horizon must be >= 1 and <= {MAX_HORIZON}, got {self.horizon}")
        if self.dt_s <= 0:
            raise ValueError(f"MPC dt must be positive, got {self.dt_s}")
        if len(self.state_weights) != 12:
            raise ValueError("state_weights needs 12 entries")
        if self.input_cost not in ("nominal", "absolute"):
            raise ValueError(f"input_cost must be 'nominal' or 'absolute', got {self.input_cost!r}")


@dataclass(frozen=True, eq=False)  # identity hash: layouts are cached and shared
class DecisionLayout:
    """Where each of the 16 inputs of each horizon step sits in the decision vector.

    ``input_index`` (N, 16) int: index into the decision vector, -1 if the input is eliminated
    (its value is 0). ``n_var`` is the decision vector's length, ``n_input_var`` the number of input
    variables, ``input_offset`` where they start (0 dense, 12 N sparse, 12 per kept state
    partial), ``state_steps`` the steps k whose state x_k is a variable, in order.
    """

    formulation: str
    input_index: np.ndarray
    n_input_var: int
    input_offset: int
    stance_ids: tuple[np.ndarray, ...] = field(repr=False)
    active_cols: tuple[np.ndarray, ...] = field(repr=False)
    #: Everything below depends only on the schedule and the config, so it is computed once per
    #: layout (layouts repeat with the gait and are cached): input bounds (nu,), R diagonal (nu,),
    #: decision index of each stance leg's f_z (for u_nom), and the friction rows as COO triplets.
    lb_u: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    ub_u: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    r_diag: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    friction_coo: tuple[np.ndarray, np.ndarray, np.ndarray, int] = field(repr=False, default=(
        np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), 0))
    #: Q diagonal over the horizon (12 N,); each step's inputs as a slice of the input variables
    #: (they are contiguous); 1 / n_stance at each stance f_z entry, so u_nom = m g * share (nu,).
    state_w: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    step_slices: tuple[slice, ...] = field(repr=False, default=())
    fz_share: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    state_steps: tuple[int, ...] = ()

    @property
    def horizon(self) -> int:
        return int(self.input_index.shape[0])

    @property
    def n_var(self) -> int:
        return self.input_offset + self.n_input_var

    @property
    def first_input_index(self) -> np.ndarray:
        """(16,) positions of u_0's entries, -1 where eliminated."""
        return self.input_index[0].copy()

    def inputs(self, z: np.ndarray) -> np.ndarray:
        """All inputs (N, 16) from a decision vector, eliminated entries 0."""
        zz = np.concatenate([np.asarray(z, dtype=float), [0.0]])
        return zz[self.input_index]  # index -1 picks the appended 0

    def states(self, z: np.ndarray) -> np.ndarray:
        """The state variables (len(state_steps), 12) of a decision vector: x_1..x_N in the sparse
        formulation, the block ends in ``partial:B``."""
        if not self.state_steps:
            raise ValueError(f"the {self.formulation} formulation has no state variables")
        return np.asarray(z[:self.input_offset]).reshape(len(self.state_steps), 12)


#: Layouts by (schedule bytes, shape, formulation, id(config)), each stored with its config (an id
#: is only a key while its object lives). In front of _cached_layout's LRU cache, whose key hashes
#: the config dataclass field by field on every call.
_LAYOUTS_BY_ID: dict[tuple[bytes, tuple[int, ...], str, int], tuple[MPCConfig, DecisionLayout]] = {}


def decision_layout(contact_schedule: np.ndarray, config: MPCConfig, formulation: str) -> DecisionLayout:
    """Layout for a (N, 4) bool contact schedule (cached: a gait repeats a few schedules)."""
    schedule = contact_schedule
    if not (isinstance(schedule, np.ndarray) and schedule.dtype == np.bool_ and schedule.flags.c_contiguous):
        schedule = np.ascontiguousarray(contact_schedule, dtype=bool)
    key = (schedule.tobytes(), schedule.shape, formulation, id(config))
    hit = _LAYOUTS_BY_ID.get(key)
    if hit is not None and hit[0] is config:
        return hit[1]
    if not is_formulation(formulation) or block_size(formulation, schedule.shape[0]) > schedule.shape[0]:
        raise ValueError(f"unknown formulation {formulation!r} for horizon {schedule.shape[0]} (expected one of "
                         f"{FORMULATIONS} or {PARTIAL_PREFIX}B, 1 <= B <= N)")
    layout = _cached_layout(key[0], schedule.shape, config, formulation)
    if len(_LAYOUTS_BY_ID) >= 1024:
        _LAYOUTS_BY_ID.clear()
    _LAYOUTS_BY_ID[key] = (config, layout)
    return layout


@functools.lru_cache(maxsize=256)
def _cached_layout(schedule_bytes: bytes, shape: tuple[int, int], config: MPCConfig,
                   formulation: str) -> DecisionLayout:
    contact_schedule = np.frombuffer(schedule_bytes, dtype=bool).reshape(shape)
    n = contact_schedule.shape[0]
    state_steps = kept_state_steps(formulation, n)
    offset = 12 * len(state_steps)
    index = np.full((n, 16), -1, dtype=np.int64)
    stance_ids, active_cols = [], []
    pos = offset
    for k in range(n):
        stance = np.flatnonzero(contact_schedule[k])
        cols = [3 * int(leg) + a for leg in stance for a in range(3)]
        if config.use_thrust:
            cols += [12, 13, 14, 15]
        cols_arr = np.array(cols, dtype=np.int64)
        index[k, cols_arr] = np.arange(pos, pos + cols_arr.size)
        pos += cols_arr.size
        stance_ids.append(stance)
        active_cols.append(cols_arr)
    all_cols = np.concatenate(active_cols)
    mu_f = config.mu * config.fz_max_n
    per_input_lb = np.array([-mu_f, -mu_f, 0.0] * 4 + [0.0] * 4)
    # x/y force bounds are the friction pyramid's own limit +-mu f_z,max: redundant, but finite,
    # so every solver gets a clean box.
    per_input_ub = np.array([mu_f, mu_f, config.fz_max_n] * 4 + [config.thrust_max_n] * 4)
    index.setflags(write=False)  # shared by every caller of the cache
    sizes = [c.size for c in active_cols]
    starts = np.concatenate([[0], np.cumsum(sizes)])
    fz_share = np.zeros(pos - offset)
    for k in range(n):
        if stance_ids[k].size:
            fz_share[index[k, 3 * stance_ids[k] + 2] - offset] = 1.0 / stance_ids[k].size
    return DecisionLayout(
        formulation=formulation, input_index=index, n_input_var=pos - offset, input_offset=offset,
        stance_ids=tuple(stance_ids), active_cols=tuple(active_cols),
        lb_u=per_input_lb[all_cols], ub_u=per_input_ub[all_cols],
        r_diag=np.where(all_cols < 12, config.force_weight, config.thrust_weight),
        friction_coo=_friction_coo(index, stance_ids, config.mu),
        state_w=np.tile(np.asarray(config.state_weights, dtype=float), n),
        step_slices=tuple(slice(int(starts[k]), int(starts[k + 1])) for k in range(n)),
        fz_share=fz_share, state_steps=state_steps)


def friction_pyramid_rows(mu: float) -> np.ndarray:
    """(4, 3) rows c with c @ (f_x, f_y, f_z) <= 0: +-f_x <= mu f_z, +-f_y <= mu f_z."""
    return np.array([[1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu], [0.0, -1.0, -mu]])


def _friction_coo(input_index: np.ndarray, stance_ids: list[np.ndarray],
                  mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """COO triplets (rows, cols, vals) and row count of the friction pyramid over all stance legs
    and steps, in decision-vector columns."""
    rows_c = friction_pyramid_rows(mu)
    leg_cols = [input_index[k, 3 * leg:3 * leg + 3] for k in range(len(stance_ids)) for leg in stance_ids[k]]
    m = len(leg_cols)
    if m == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), 0
    cols3 = np.array(leg_cols)                                   # (m, 3)
    r = np.broadcast_to((4 * np.arange(m)[:, None] + np.arange(4)[None, :])[:, :, None], (m, 4, 3))
    c = np.broadcast_to(cols3[:, None, :], (m, 4, 3))
    v = np.broadcast_to(rows_c[None, :, :], (m, 4, 3))
    keep = v != 0.0
    return r[keep], c[keep], v[keep], 4 * m
