"""Closed-loop results: one Parquet file, one row per run (configuration), schema-versioned.

Layer: closedloop. The store is the replay's (:class:`~qpbench_husky.bench.results.ResultsStore`:
atomic part files, compaction, resume by key, sessions in the key-value metadata) with this
module's schema, kind ``closed-loop-results`` and key columns. Column meanings: docs/CONTRACTS.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa

from ..bench.results import ResultsStore, check_results_output
from ..bench.results_check import ValueRules
from ..errors import DatasetError
from ..vocabulary import FORMULATIONS, MODES, ON_MISS, PARTIAL_PREFIX

__all__ = ["CLOSED_LOOP_SCHEMA", "CLOSED_LOOP_RULES", "EXPERIMENTS", "NOT_MEASURABLE", "KEY_COLUMNS", "KIND",
           "LATER_KEY_DEFAULTS",
           "SCHEMA_VERSION", "STATUSES", "ClosedLoopStore", "read_closed_loop_results", "check_closed_loop_output",
           "says_not_measurable", "not_measurable_error"]

KIND = "closed-loop-results"
KEY_COLUMNS: tuple[str, ...] = ("experiment", "solver", "profile", "formulation", "horizon", "mode", "scenario",
                                "thrust", "seed", "push_force_n", "latency", "slowdown", "period_ms", "on_miss")
#: Key columns added after the first files were written, with the value those files are read with:
#: every closed-loop run before the horizon was an axis ran the paper's horizon of 5 steps.
LATER_KEY_DEFAULTS: dict[str, object] = {"horizon": 5}

_F64, _STR, _I64, _BOOL = pa.float64(), pa.string(), pa.int64(), pa.bool_()
_LIST = pa.list_(_F64)

#: Times in seconds, forces in newtons, angles in radians; nullable where not applicable.
CLOSED_LOOP_SCHEMA = pa.schema([
    # key
    ("experiment", _STR), ("solver", _STR), ("profile", _STR), ("formulation", _STR), ("horizon", _I64), ("mode", _STR),
    ("scenario", _STR), ("thrust", _BOOL), ("seed", _I64), ("push_force_n", _F64), ("latency", _STR),
    ("slowdown", _F64), ("period_ms", _F64), ("on_miss", _STR),
    # run
    ("status", _STR), ("error", _STR), ("survived", _BOOL), ("t_fail_s", _F64), ("fail_reason", _STR),
    ("duration_s", _F64), ("distance_m", _F64), ("rms_lateral_m", _F64), ("rms_height_err_m", _F64),
    ("rms_vx_err_mps", _F64), ("max_abs_roll_rad", _F64), ("max_abs_pitch_rad", _F64),
    ("peak_thrust_n", _LIST), ("mean_thrust_n", _LIST), ("thrust_impulse_ns", _F64),
    ("max_friction_ratio_mpc", _F64), ("max_friction_ratio_sim", _F64), ("qp_failures", _I64),
    ("fallback_uses", _I64), ("max_consecutive_failures", _I64), ("solve_time_median_s", _F64),
    ("solve_time_p99_s", _F64), ("solve_time_max_s", _F64), ("deadline_misses", _I64),
    ("du0_median_n", _F64), ("du0_max_n", _F64), ("max_push_n", _F64), ("max_slowdown", _F64),
    ("wall_s", _F64), ("backend", _STR), ("n_workers", _I64), ("worker_pid", _I64), ("planned_duration_s", _F64),
    # traces
    ("trace_t_s", _LIST), ("trace_y_m", _LIST), ("trace_roll_rad", _LIST), ("trace_thrust_total_n", _LIST),
    ("mpc_t_s", _LIST), ("latency_s", _LIST),
    # processor in the loop (latency target:...; null elsewhere): the target, its build's precision,
    # the clock (Hz) and cycle estimate of the latency, instructions per MPC step (median, p99, max),
    # emulator boots; experiment min_clock: the lowest clock survived (Hz)
    ("target_name", _STR), ("target_precision", _STR), ("target_clock_hz", _F64), ("target_cpi", _STR),
    ("target_instructions_median", _F64), ("target_instructions_p99", _F64), ("target_instructions_max", _F64),
    ("target_boots", _I64), ("min_clock_hz", _F64),
])
#: Columns added after schema version 1 was first written (files without them read them as null).
LATER_COLUMNS = frozenset({"target_name", "target_precision", "target_clock_hz", "target_cpi",
                           "target_instructions_median", "target_instructions_p99", "target_instructions_max",
                           "target_boots", "min_clock_hz"})


#: Version of :data:`CLOSED_LOOP_SCHEMA` (files of another version are refused).
SCHEMA_VERSION = 1
#: A run's ``status``: it finished ("ok"), its process died ("crashed"), or it ran past its limit.
STATUSES: tuple[str, ...] = ("ok", "crashed", "timeout")
#: Start of the ``error`` of a search row (status "ok") whose margin is null because the runs could
#: not measure it (:mod:`.experiment`); reports print "not measurable" for it.
NOT_MEASURABLE = "not measurable"
#: ``experiment``: one simulation, or a search (:mod:`.experiment`, :mod:`.min_clock`).
EXPERIMENTS: tuple[str, ...] = ("run", "max_push", "max_slowdown", "min_clock")

#: What the columns may hold (checked on every read, :mod:`qpbench_husky.bench.results_check`).
CLOSED_LOOP_RULES = ValueRules(
    required=tuple(k for k in KEY_COLUMNS if k != "push_force_n") + ("status",),
    choices={"status": STATUSES, "experiment": EXPERIMENTS, "mode": MODES, "formulation": FORMULATIONS,
             "on_miss": ON_MISS, "target_cpi": ("low", "high"), "target_precision": ("float32", "float64")},
    prefixed={"formulation": (PARTIAL_PREFIX,)},
    times=("duration_s", "t_fail_s", "solve_time_median_s", "solve_time_p99_s", "solve_time_max_s", "wall_s"),
    nonnegative=("push_force_n", "max_push_n", "rms_lateral_m", "rms_height_err_m", "rms_vx_err_mps",
                 "max_abs_roll_rad", "max_abs_pitch_rad", "thrust_impulse_ns", "max_friction_ratio_mpc",
                 "max_friction_ratio_sim", "du0_median_n", "du0_max_n", "target_instructions_median",
                 "target_instructions_p99", "target_instructions_max"),
    positive=("slowdown", "period_ms", "max_slowdown", "target_clock_hz", "min_clock_hz"),
    counts=("seed", "horizon", "qp_failures", "fallback_uses", "max_consecutive_failures", "deadline_misses", "n_workers",
            "target_boots"),
    nonnegative_lists=("peak_thrust_n", "mean_thrust_n", "latency_s"),
    when_ok={("status", "ok"): ("survived",)},
)


class ClosedLoopStore(ResultsStore):
    """The closed-loop results at ``path`` (a ``.parquet`` file plus its ``.parts`` directory);
    ``writable`` False opens for reading only."""

    def __init__(self, path: str | Path, writable: bool = True) -> None:
        super().__init__(path, schema=CLOSED_LOOP_SCHEMA, kind=KIND, key_columns=KEY_COLUMNS,
                         schema_version=SCHEMA_VERSION, writable=writable, rules=CLOSED_LOOP_RULES,
                         later_columns=LATER_COLUMNS, later_defaults=LATER_KEY_DEFAULTS)


def not_measurable_error(where: str, period_ms: float) -> str:
    """The ``error`` of a search row that ended on a trial ``where`` ("at slowdown 40", "at 12MHz")
    whose every answer missed its deadline and which the robot survived."""
    return (f"{NOT_MEASURABLE}: the robot survived {where} with every answer past its {period_ms:g} ms deadline, so "
            "the walk does not need the solver's answers in this run (give a longer duration)")


def says_not_measurable(rows: Any) -> bool:
    """True if a search row of the DataFrame ``rows`` says its margin could not be measured."""
    if len(rows) == 0 or "error" not in rows:
        return False
    return bool(rows["error"].fillna("").astype(str).str.startswith(NOT_MEASURABLE).any())


def check_closed_loop_output(path: str | Path) -> None:
    """The output policy for closed-loop results about to be written at ``path``
    (:func:`~qpbench_husky.bench.results.check_results_output`); creates nothing."""
    check_results_output(path, KIND, SCHEMA_VERSION)


def read_closed_loop_results(path: str | Path) -> tuple[Any, list[dict[str, Any]]]:
    """Closed-loop results as a pandas DataFrame (main file plus any parts) and the sessions."""
    store = ClosedLoopStore(path, writable=False)
    if not store.exists():
        raise DatasetError(f"{path}: no such results file")
    table, sessions = store.load()
    return table.to_pandas(), sessions
