"""The pick on an embedded target (``pick --target cortex-m4f@168MHz``): the rules of
:mod:`.pick` where the target's own measurements replace the desktop's (layer: report).

The configurations are the target-path replay rows of that target (``target:NAME``, float64, and
``target:NAME-float32``; one precision when ``--target NAME-float32`` names it). Rules that differ
from the desktop pick:

1. **time**: the per-QP time is the high cycle estimate (``target_cycles_high``: the manual's
   worst case on the exact instruction mix) at the given clock; max(p99, max) must fit the
   period x (1 - margin). No slowdown: the cycles are the target's.
2. **memory**: RAM = the solver's and driver's static RAM + heap peak + stack peak + the QP's data
   (the largest over the instances) within the part's RAM; flash = what the solver puts in flash
   (code, constant data, initialised data's copy, with the libraries it calls) within the part's
   flash (a part with no flash, the Cortex-A72 board, skips it).
3. ``--no-dynamic-memory`` reads the firmware's measured heap calls after the first QP.
4. **closed loop**: the processor-in-the-loop runs of the same build (closed-loop rows with latency
   ``target:NAME-PRECISION@...:cpi=high`` of the same solver, profile, formulation and mode): the
   runs at the pick's clock when there are some (cases no configuration survived count for none);
   else the build's ``min_clock`` search (its lowest clock survived <= the pick's clock); else runs at
   other clocks (one survived at a clock <= the pick's: passes; one fell at a clock >= the pick's:
   fails). Desktop runs say nothing about the C build on the core. Nothing of that: "untested in the
   loop", which ranks after every tested configuration.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..closedloop.results import NOT_MEASURABLE
from ..closedloop.target_latency import TARGET_LATENCY_PREFIX, format_clock, parse_target_option
from ..errors import InputError
from ..target.table import Target, get_target
from ..vocabulary import target_path_parts

__all__ = ["TargetChoice", "target_choice", "target_cells", "target_times_s", "memory_rule", "target_loop_rule",
           "is_target_run"]


@dataclass(frozen=True)
class TargetChoice:
    """The target of ``--target``: its table row, the precision asked (None: both) and the clock (Hz)."""

    target: Target
    precision: str | None
    clock_hz: float

    @property
    def text(self) -> str:
        return f"{self.target.name}{'-' + self.precision if self.precision else ''} at {format_clock(self.clock_hz)}"


def target_choice(text: str) -> TargetChoice:
    """``NAME[-float32|-float64][@CLOCK]`` checked (:class:`InputError` naming ``--target``)."""
    name, precision, clock_hz = parse_target_option(text)
    return TargetChoice(get_target(name, option="--target"), precision, clock_hz)


def is_target_run(loop: pd.DataFrame) -> pd.Series:
    """Which closed-loop rows are processor-in-the-loop runs (a target latency)."""
    return loop["latency"].astype(str).str.startswith(TARGET_LATENCY_PREFIX)


def target_cells(replay: pd.DataFrame, choice: TargetChoice) -> pd.DataFrame:
    """The replay rows of ``choice``'s target paths; :class:`InputError` when there are none."""
    parts = replay["path"].astype(str).map(target_path_parts)
    mine = parts.map(lambda p: p is not None and p[0] == choice.target.name
                     and (choice.precision is None or p[1] == choice.precision))
    cells = replay[mine.astype(bool)]
    if cells.empty or "target_cycles_high" not in cells or cells["target_cycles_high"].isna().all():
        raise InputError(f"--target {choice.text}: the results hold no replay on that target (replay with "
                         f"--paths target:{choice.target.name},target:{choice.target.name}-float32)")
    return cells


def target_times_s(cells: pd.DataFrame, choice: TargetChoice) -> pd.Series:
    """Per-cell time (s) on the target: the high cycle estimate at the chosen clock."""
    return cells["target_cycles_high"].astype(float) / choice.clock_hz


def _max_int(cells: pd.DataFrame, column: str) -> int | None:
    if column not in cells or cells[column].isna().all():
        return None
    return int(cells[column].max())


def memory_rule(cells: pd.DataFrame, choice: TargetChoice) -> tuple[bool, str, dict[str, Any]]:
    """RAM and flash of the build against the part's (see the module docstring)."""
    parts = [_max_int(cells, c) for c in ("target_static_ram_bytes", "target_heap_peak_bytes",
                                          "target_stack_peak_bytes", "target_qp_data_bytes")]
    flash = _max_int(cells, "target_flash_bytes")
    info = {"ram_bytes": None if any(p is None for p in parts) else sum(p for p in parts if p is not None),
            "flash_bytes": flash}
    part = choice.target
    if info["ram_bytes"] is None:
        return False, "RAM unmeasured (no footprint in these results)", info
    ram_ok = info["ram_bytes"] <= part.ram_bytes
    text = (f"RAM {info['ram_bytes']:,} B (static {parts[0]:,} + heap {parts[1]:,} + stack {parts[2]:,} + QP data "
            f"{parts[3]:,}) {'<=' if ram_ok else '>'} {part.part}'s {part.ram_bytes:,} B")
    if not part.flash_bytes:
        return ram_ok, text + "; no flash on the part", info
    if flash is None:
        return False, text + "; flash unmeasured (results without target_flash_bytes: replay again)", info
    flash_ok = flash <= part.flash_bytes
    return ram_ok and flash_ok, text + f"; flash {flash:,} B {'<=' if flash_ok else '>'} {part.flash_bytes:,} B", info


def _precision_of(path: str) -> str:
    parts = target_path_parts(path)
    return parts[1] if parts else ""


def target_loop_rule(key: dict[str, Any], loop: pd.DataFrame, choice: TargetChoice, survivable: set[str],
                     case_keys: Any, up: Any) -> tuple[bool | None, str, dict[str, Any]]:
    """The closed-loop rule of one target configuration: True (passed), False (failed) or None
    (untested in the loop), with its text and the counts."""
    none = {"loop_runs": 0, "loop_survived": 0}
    if loop.empty or "target_name" not in loop:
        return None, "untested in the loop (no processor-in-the-loop run of this build)", none
    mine = loop[is_target_run(loop) & (loop["target_name"] == choice.target.name)
                & (loop["target_precision"] == _precision_of(str(key["path"]))) & (loop["target_cpi"] == "high")]
    for col in ("solver", "profile", "formulation", "mode"):
        mine = mine[mine[col].astype(str) == str(key[col])]
    horizon = key.get("horizon")
    if horizon is not None and int(horizon) >= 1 and "horizon" in mine:  # as the desktop rule: an unknown horizon matches any
        mine = mine[mine["horizon"].astype(float) == float(horizon)]
    runs, searches = mine[mine["experiment"] == "run"], mine[mine["experiment"] == "min_clock"]
    limit = ~case_keys(runs).isin(survivable) if not runs.empty else pd.Series(dtype=bool)
    here_all = np.isclose(runs["target_clock_hz"].astype(float), choice.clock_hz, rtol=1e-6)
    skipped_n = int((limit & here_all).sum()) if len(runs) else 0
    runs = runs[~limit] if len(runs) else runs  # a case no configuration survived counts for none
    here = runs[np.isclose(runs["target_clock_hz"].astype(float), choice.clock_hz, rtol=1e-6)]
    if skipped_n and here.empty:
        return None, f"untested in the loop: its runs at {format_clock(choice.clock_hz)} are cases no solver survived", none
    if not here.empty:
        skipped = f" ({skipped_n} more where no solver kept it up)" if skipped_n else ""
        counted = here
        ok = up(counted)
        info = {"loop_runs": int(len(counted)), "loop_survived": int(ok.sum())}
        if ok.all():
            return True, f"survived {int(ok.sum())}/{len(counted)} processor-in-the-loop runs at " \
                         f"{format_clock(choice.clock_hz)}{skipped}", info
        bad = counted[~ok].iloc[0]
        at = "" if pd.isna(bad.get("t_fail_s")) else f" at {float(bad['t_fail_s']):.2f} s"
        return False, (f"fell in {int((~ok).sum())}/{len(counted)} processor-in-the-loop runs at "
                       f"{format_clock(choice.clock_hz)}, e.g. {bad['scenario']} seed {int(bad['seed'])}{at}: "
                       f"{bad.get('fail_reason') if bad['status'] == 'ok' else bad['status']}"), info
    found = searches[searches["status"] == "ok"]
    if not found.empty:
        clocks = found["min_clock_hz"].dropna().astype(float)
        if clocks.empty:
            errors = found["error"].fillna("").astype(str)
            if errors.str.startswith(NOT_MEASURABLE).any():
                return None, "untested in the loop: its min-clock search was not measurable", none
            return False, f"falls at every clock of its min-clock search ({errors.iloc[0]})", none
        worst = float(clocks.max())
        ok_clock = worst <= choice.clock_hz * (1 + 1e-9)
        return ok_clock, (f"min clock {format_clock(worst)} (beam walk, processor in the loop) "
                          f"{'<=' if ok_clock else '>'} {format_clock(choice.clock_hz)}"), none
    done = runs[runs["status"] == "ok"]
    clock = done["target_clock_hz"].astype(float)
    survived = up(done)
    slower_up = done[survived & (clock <= choice.clock_hz)]
    faster_down = done[~survived & (clock >= choice.clock_hz)]
    if not faster_down.empty:
        c = float(faster_down["target_clock_hz"].min())
        return False, f"fell in a processor-in-the-loop run at {format_clock(c)}, faster than the target", none
    if not slower_up.empty:
        c = float(slower_up["target_clock_hz"].max())
        return True, f"survived processor-in-the-loop runs at {format_clock(c)}, slower than the target", none
    return None, "untested in the loop (no processor-in-the-loop run of this build that decides)", none
