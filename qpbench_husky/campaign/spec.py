"""What a campaign file holds: the kind of every key (:func:`check_types`) and the parsed campaign
(:class:`Campaign`, its :class:`SimulateStep` and :class:`ClosedLoopSection` entries). Layer: campaign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = ["Campaign", "SimulateStep", "ClosedLoopSection", "check_types", "is_kind", "STRING", "STRINGS", "NUMBER",
           "INTEGER", "INTEGERS", "BOOLEAN", "SWEEP_TYPES", "RUN_OPTION_TYPES", "RUN_OPTION_KEYS", "SIMULATE_TYPES", "REPLAY_TYPES", "TOP_TYPES",
           "SECTIONS", "CLOSED_LOOP_TYPES", "CLOSED_LOOP_KEYS", "REPLAY_TUNING_TYPES"]

#: What each key's value must be: one of the kinds of :func:`is_kind`.
STRING, STRINGS, NUMBER, INTEGER, BOOLEAN = ("a string", "a string or a list of strings", "a number",
                                                  "an integer", "true or false")
INTEGERS = "an integer or a list of integers"
RUN_OPTION_TYPES = {"duration_s": NUMBER, "seed": INTEGER, "solver": STRING, "formulation": STRING,
                     "horizon": INTEGER, "thrust": BOOLEAN, "warm_start": BOOLEAN, "push_force_n": NUMBER,
                     "path_half_width_m": NUMBER}
RUN_OPTION_KEYS = set(RUN_OPTION_TYPES)
#: Lists a [[simulate]] entry may sweep instead of one value: one logged run per combination.
SWEEP_TYPES = {"formulations": STRINGS, "horizons": INTEGERS}
SIMULATE_TYPES = {"scenario": STRING, "log": STRING, **RUN_OPTION_TYPES, **SWEEP_TYPES}
#: Replay keys passed on as they are (``every``: every k-th instance; ``repeats``: minimum timed
#: repeats per cell; ``timeout_s``: per-call timeout; the replay command's --every, --repeats, --timeout;
#: ``prefer_native``: a solver with a native backend on the native path only, the others through qpsolvers).
REPLAY_TUNING_TYPES = {"every": INTEGER, "repeats": INTEGER, "timeout_s": NUMBER, "prefer_native": BOOLEAN}
REPLAY_TYPES = {"datasets": STRINGS, "solvers": STRINGS, "settings": STRINGS, "modes": STRINGS,
                 "paths": STRINGS, "out": STRING, **REPLAY_TUNING_TYPES}
TOP_TYPES = {"name": STRING, "description": STRING}
SECTIONS = ("simulate", "replay", "closed_loop", "report")


def is_kind(value: Any, kind: str) -> bool:
    if kind == STRING:
        return isinstance(value, str)
    if kind == STRINGS:
        return isinstance(value, str) or (isinstance(value, list) and all(isinstance(v, str) for v in value))
    if kind == BOOLEAN:
        return isinstance(value, bool)
    if kind == INTEGER:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == INTEGERS:
        values = value if isinstance(value, list) else [value]
        return all(isinstance(v, int) and not isinstance(v, bool) for v in values)
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_types(table: dict[str, Any], types: dict[str, str], where: str) -> None:
    """:class:`InputError` for the first key of ``table`` not in ``types`` or of the wrong kind."""
    unknown = sorted(set(table) - set(types))
    if unknown:
        raise InputError(f"{where} has unknown keys {unknown} (known: {', '.join(sorted(types))})")
    for key, value in table.items():
        if not is_kind(value, types[key]):
            raise InputError(f"{where}: {key} must be {types[key]}, got {value!r}")


#: Keys of a [[closed_loop]] section besides ``out`` (see the module docstring), with their kinds.
CLOSED_LOOP_TYPES = {"solvers": STRINGS, "settings": STRINGS, "formulations": STRINGS, "horizons": INTEGERS,
                      "modes": STRINGS,
                      "scenarios": STRINGS, "thrust": STRINGS, "seeds": INTEGER, "push_force_n": NUMBER,
                      "latency": STRING, "slowdown": NUMBER, "period_ms": NUMBER, "on_miss": STRING,
                      "max_push": BOOLEAN, "max_slowdown": BOOLEAN, "min_clock": BOOLEAN, "duration_s": NUMBER,
                      "reference": BOOLEAN,
                      "workers": INTEGER, "timeout_s": NUMBER}
CLOSED_LOOP_KEYS = set(CLOSED_LOOP_TYPES)


@dataclass(frozen=True)
class SimulateStep:
    """One closed-loop run whose every MPC QP is logged to ``log``."""

    scenario: str
    log: Path
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ClosedLoopSection:
    """One [[closed_loop]] grid: its TOML values (checked by :func:`_closed_loop_grid`) and results path."""

    out: Path
    values: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Campaign:
    """A campaign definition (see the module docstring for the TOML form)."""

    name: str
    replay_out: Path | None
    simulate: tuple[SimulateStep, ...] = ()
    datasets: tuple[Path, ...] = ()
    solvers: tuple[str, ...] | str = "all"
    settings: tuple[str, ...] = ("default",)
    modes: tuple[str, ...] = ("cold",)
    paths: tuple[str, ...] = ("qpsolvers",)
    report_out: Path | None = None
    description: str = ""
    closed_loop: tuple[ClosedLoopSection, ...] = ()
    #: The [replay] section's ``every``, ``repeats``, ``timeout_s`` where given.
    replay_tuning: dict[str, Any] = field(default_factory=dict)
