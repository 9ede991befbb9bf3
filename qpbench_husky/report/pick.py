"""Rank solver configurations for the embedded target (layer: report; ``qpbench-husky pick``).

A configuration is one (solver, path, profile, formulation, horizon, mode) of the replay results:
across formulations and horizons the ranking answers "the fastest configuration that keeps the robot
up at this target"; ``formulations`` and ``horizons`` filters keep only some. It qualifies only if
every rule holds:

1. **time**: its p99 and its max per-instance solve time, times the target's slowdown ``S`` (how
   many times slower the robot's CPU is than the machine that measured), fit the control period
   times ``1 - margin``: ``S * max(p99, max) <= period * (1 - margin)``. (max >= p99, so the max
   decides; both are reported.)
2. **accuracy**: it met the tolerance on every replayed instance: at ``--tolerance T`` the primal
   residual, dual residual and duality gap of every valid instance's answer are <= T; without one,
   every valid instance is ``solved`` at the configuration's own profile. Invalid instances (rejected
   before any solver saw them) count for no solver.
3. **first input**: its largest first-input error against the reference solution is <= 1 N
   (:data:`MAX_DU0_N`), measured (a replay without a reference cannot qualify).
4. **closed loop**: it kept the robot up in every closed-loop run of the same (solver, profile,
   formulation, horizon, mode); where runs with latency emulated at slowdown ``S`` exist, those are the ones
   that count, else the latency-free runs and those emulating a CPU no slower than the target. A case (scenario, thrust, push, seed, latency, slowdown) in which *no* configuration
   kept the robot up is the robot's limit, not the solver's (the paper's push without thrusters), so
   it counts for none. Processor-in-the-loop runs (a target latency) are the target pick's, not this
   rule's. A configuration never run in the loop is "untested in the loop": it fails no rule for
   it, and ranks after every configuration that was tested.
5. optional filters from :mod:`.facts` (or, for generated C, the measured ``allocates_after_setup``):
   ``license="permissive"``, ``no_dynamic_memory=True``; ``codegen=True`` ranks only the generated-C
   paths (``codegen``, ``codegen-float32``) on the time measured inside C (``c_solve_time_s``).

Qualified configurations rank tested in the loop first, then by time margin (``period * (1 -
margin) - S * max``, larger first), then by accuracy (largest first-input error, then largest
residual, smaller first). Every configuration is returned with the reason it passed or failed.

``target="cortex-m4f@168MHz"`` judges the target-path rows of that target instead, on its cycles,
memory and processor-in-the-loop runs (:mod:`.pick_target`); without it, target paths are left out
(their rows hold no desktop time).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..errors import InputError
from ..vocabulary import check_formulation
from .facts import solver_facts
from .inputs import ResultsSet
from .pick_target import (
    TargetChoice,
    is_target_run,
    memory_rule,
    target_cells,
    target_choice,
    target_loop_rule,
    target_times_s,
)

__all__ = ["PickRules", "pick_configurations", "rules_dict", "CONFIG_COLUMNS", "MAX_DU0_N", "CODEGEN_PATHS",
           "instance_times_s", "no_solver_survived"]

#: Largest first-MPC-input error (N) a picked configuration may make: 1 N is 1.5 % of the robot's
#: 65 N weight, below what the legs' torque tracking resolves.
MAX_DU0_N = 1.0
#: The columns that make a configuration (``horizon`` -1 for instances of no known horizon, such as
#: imported foreign problems).
CONFIG_COLUMNS: tuple[str, ...] = ("solver", "path", "profile", "formulation", "horizon", "mode")
#: Closed-loop runs carry no path: a solver configuration behaves the same through any path.
_LOOP_COLUMNS: tuple[str, ...] = ("solver", "profile", "formulation", "horizon", "mode")
_NO_HORIZON = -1
CODEGEN_PATHS: tuple[str, ...] = ("codegen", "codegen-float32")
_ANSWERED = ("solved", "inaccurate")
#: Columns of a closed-loop case: the same situation, whichever solver is in the loop.
_CASE_COLUMNS: tuple[str, ...] = ("scenario", "thrust", "push_force_n", "seed", "latency", "slowdown", "period_ms",
                                  "on_miss")


def _case_keys(runs: pd.DataFrame) -> pd.Series:
    return pd.Series(["|".join(map(str, r)) for r in runs[list(_CASE_COLUMNS)].itertuples(index=False)],
                     index=runs.index, dtype=object)


def _up(runs: pd.DataFrame) -> pd.Series:
    return (runs["status"] == "ok") & runs["survived"].fillna(False).astype(bool)


def no_solver_survived(loop: pd.DataFrame) -> pd.Series:
    """Per benchmark run of ``loop`` (closed-loop rows, ``experiment == "run"``): True where no
    configuration kept the robot up in its case, the runs rule 4 does not count."""
    keys = _case_keys(loop)
    return ~keys.isin(set(keys[_up(loop)]))
_US = 1e6


@dataclass(frozen=True)
class PickRules:
    """The target: control period (ms), slowdown of its CPU against the measuring machine, timing
    margin (fraction of the period kept free), tolerance (None: each profile's own), filters."""

    period_ms: float = 10.0
    slowdown: float = 1.0
    margin: float = 0.2
    tolerance: float | None = None
    license: str | None = None
    codegen: bool = False
    no_dynamic_memory: bool = False
    max_du0_n: float = MAX_DU0_N
    #: Only configurations of these formulations / horizons (None: all, ranked across them).
    formulations: tuple[str, ...] | None = None
    horizons: tuple[int, ...] | None = None
    #: ``NAME[-PRECISION][@CLOCK]``: judge that target's replay rows (see :mod:`.pick_target`).
    target: str | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_ms) and self.period_ms > 0):
            raise InputError(f"--period-ms must be a positive number of milliseconds, got {self.period_ms}")
        if not (math.isfinite(self.slowdown) and self.slowdown > 0):
            raise InputError(f"--slowdown must be a positive factor (target CPU time / measured time), "
                             f"got {self.slowdown}")
        if not (0 <= self.margin < 1):
            raise InputError(f"--margin must be a fraction of the period in [0, 1), got {self.margin}")
        if self.tolerance is not None and not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(f"--tolerance must be a positive number, got {self.tolerance}")
        if self.license not in (None, "permissive"):
            raise InputError(f"--license accepts only 'permissive', got {self.license!r}")
        for formulation in self.formulations or ():
            check_formulation(formulation, option="--formulation")
        for horizon in self.horizons or ():
            if not isinstance(horizon, int) or isinstance(horizon, bool) or horizon < 1:
                raise InputError(f"--horizon: a horizon is a positive integer number of MPC steps, got {horizon!r}")
        if self.target is not None:
            if self.codegen:
                raise InputError("--target and --codegen: the target pick judges the emulated core's cycles, "
                                 "--codegen the desktop's C timings; give one")
            if self.slowdown != 1.0:
                raise InputError(f"--slowdown {self.slowdown:g} with --target: the time is the target's cycles at "
                                 "its clock (change the clock instead: --target NAME@CLOCK)")
            target_choice(self.target)  # one line for a bad target or clock, before any work

    @property
    def target_choice(self) -> TargetChoice | None:
        """The parsed ``target`` (None without one)."""
        return None if self.target is None else target_choice(self.target)

    @property
    def budget_s(self) -> float:
        """Time a solve may take on the target: period x (1 - margin), seconds."""
        return self.period_ms * 1e-3 * (1.0 - self.margin)


def instance_times_s(df: pd.DataFrame, codegen: bool = False) -> pd.Series:
    """Per-instance solve time (s) of each answered cell: the median over timed repeats (the first
    call in an accuracy-only replay); for generated C, the time measured inside C."""
    if codegen:
        return df["c_solve_time_s"].astype(float)
    timed = df["timed"].fillna(False).astype(bool)
    return df["runtime_median_s"].where(timed, df["first_call_s"]).astype(float)


def _fmt_us(seconds: float) -> str:
    return f"{seconds * _US:,.0f} us" if seconds * _US >= 10 else f"{seconds * _US:.1f} us"


def _max(series: pd.Series) -> float | None:
    v = series.to_numpy(dtype=float)
    v = v[~np.isnan(v)]
    return float(v.max()) if v.size else None


def _closed_loop_rule(runs: pd.DataFrame, rules: PickRules, survivable: set[str]) -> tuple[bool | None, str,
                                                                                           dict[str, Any]]:
    """Did the configuration keep the robot up in every closed-loop run that counts? None: untested."""
    if runs.empty:
        return None, "untested in the loop (no closed-loop run of it)", {"loop_runs": 0, "loop_survived": 0,
                                                                           "loop_not_counted": 0}
    latency_off = runs["latency"].astype(str) == "off"
    slowdown = runs["slowdown"].astype(float)
    emulated = runs[~latency_off & np.isclose(slowdown, rules.slowdown)]
    # Without runs at the target's slowdown: the latency-free runs and those on CPUs no slower than
    # the target (a fall at 4x latency says nothing about a target at 1x).
    counted = emulated if not emulated.empty else runs[latency_off | (slowdown <= rules.slowdown)]
    where = f"latency emulated at slowdown {rules.slowdown:g}" if not emulated.empty else "closed-loop"
    limit = ~_case_keys(counted).isin(survivable)
    skipped = f" ({int(limit.sum())} more where no solver kept it up)" if limit.any() else ""
    counted = counted[~limit]
    up = _up(counted)
    info = {"loop_runs": int(len(counted)), "loop_survived": int(up.sum()), "loop_not_counted": int(limit.sum())}
    if counted.empty:
        return None, f"untested in the loop: its {int(limit.sum())} runs are cases no solver survived", info
    if up.all():
        return True, f"survived {int(up.sum())}/{len(counted)} {where} runs{skipped}", info
    bad = counted[~up].iloc[0]
    thrust = "thrust on" if bool(bad["thrust"]) else "thrust off"
    push = "" if pd.isna(bad.get("push_force_n")) else f", push {float(bad['push_force_n']):g} N"
    why = bad.get("fail_reason") if bad["status"] == "ok" else f"run {bad['status']}: {bad.get('error')}"
    at = "" if pd.isna(bad.get("t_fail_s")) else f" at {float(bad['t_fail_s']):.2f} s"
    return False, (f"fell in {int((~up).sum())}/{len(counted)} {where} runs another solver survived, e.g. "
                   f"{bad['scenario']} ({thrust}{push}, seed {int(bad['seed'])}){at}: {why}"), info


def _dynamic_memory(solver: str, cells: pd.DataFrame) -> bool | None:
    """Measured ``allocates_after_setup`` of generated C where present, else the facts table."""
    if "allocates_after_setup" in cells and cells["allocates_after_setup"].notna().any():
        return bool(cells["allocates_after_setup"].dropna().astype(bool).any())
    facts = solver_facts(solver)
    return None if facts is None else facts.dynamic_memory_after_setup


def _judge(key: dict[str, Any], cells: pd.DataFrame, runs: pd.DataFrame, rules: PickRules,
           survivable: set[str]) -> dict[str, Any]:
    """One configuration's measurements and the verdict of every rule."""
    passed: list[str] = []
    failed: list[str] = []
    choice = rules.target_choice
    valid = cells[cells["outcome"] != "invalid-input"]
    answered = valid[valid["outcome"].isin(_ANSWERED)]
    t = (target_times_s(answered, choice) if choice else instance_times_s(answered, rules.codegen)).dropna()
    n_valid, n_solved = int(len(valid)), int((valid["outcome"] == "solved").sum())
    entry: dict[str, Any] = dict(key)
    entry.update({"n_instances": n_valid, "n_solved": n_solved, "n_invalid": int(len(cells) - n_valid)})

    if n_valid == 0:
        failed.append("no valid replayed instance")
        p99 = worst = None
    elif len(t) < n_valid:
        p99 = float(np.quantile(t, 0.99)) if len(t) else None
        worst = float(t.max()) if len(t) else None
        failed.append(f"no solve time for {n_valid - len(t)}/{n_valid} instances (no answer)")
    else:
        p99, worst = float(np.quantile(t, 0.99)), float(t.max())
        need = rules.slowdown * max(p99, worst)
        scale = (f"(high cycle estimate at {choice.text.split(' at ')[-1]})" if choice
                 else f"x slowdown {rules.slowdown:g} = {_fmt_us(need)}")
        text = (f"p99 {_fmt_us(p99)}, max {_fmt_us(worst)} {scale} "
                f"{'<=' if need <= rules.budget_s else '>'} budget {_fmt_us(rules.budget_s)} "
                f"({rules.period_ms:g} ms x (1 - {rules.margin:g}))")
        (passed if need <= rules.budget_s else failed).append(text)
    entry.update({"p99_s": p99, "max_s": worst, "median_s": float(np.median(t)) if len(t) else None,
                  "budget_s": rules.budget_s,
                  "time_margin_s": None if worst is None or p99 is None
                  else rules.budget_s - rules.slowdown * max(p99, worst)})

    residual = answered[["primal_residual", "dual_residual", "duality_gap"]].max(axis=1) if len(answered) else \
        pd.Series(dtype=float)
    entry["residual_max"] = _max(residual)
    if n_valid:
        if rules.tolerance is None:
            ok = n_solved == n_valid
            text = f"{n_solved}/{n_valid} instances solved at profile {key['profile']}"
        else:
            within = int((residual <= rules.tolerance).sum())
            ok = within == n_valid
            text = f"{within}/{n_valid} instances with residuals <= {rules.tolerance:g}"
        (passed if ok else failed).append(text)

    du0 = _max(answered["first_input_error_n"]) if len(answered) else None
    entry["du0_max_n"] = du0
    if du0 is None:
        if n_valid:
            failed.append("|du0| unmeasured (no reference solution)")
    elif du0 <= rules.max_du0_n and answered["first_input_error_n"].notna().sum() == len(answered):
        passed.append(f"max |du0| {du0:.2g} N <= {rules.max_du0_n:g} N")
    elif du0 > rules.max_du0_n:
        failed.append(f"max |du0| {du0:.2g} N > {rules.max_du0_n:g} N")
    else:
        failed.append("|du0| unmeasured on some instances (no reference solution)")

    if choice is not None:
        mem_ok, text, mem = memory_rule(cells, choice)
        entry.update(mem)
        (passed if mem_ok else failed).append(text)
        verdict, text, info = target_loop_rule(key, runs, choice, survivable, _case_keys, _up)
    else:
        verdict, text, info = _closed_loop_rule(runs, rules, survivable)
    entry.update(info)
    untested = [text] if verdict is None else []
    if verdict is not None:
        (passed if verdict else failed).append(text)

    facts = solver_facts(str(key["solver"]))
    if rules.license == "permissive":
        if facts is None:
            failed.append("license unknown (not in the solver-facts table)")
        elif facts.license_kind != "permissive":
            failed.append(f"license {facts.license} is {facts.license_kind}")
        else:
            passed.append(f"license {facts.license}")
    if rules.no_dynamic_memory:
        dyn = _dynamic_memory(str(key["solver"]), cells)
        if dyn is None:
            failed.append("dynamic memory after setup not documented")
        elif dyn:
            failed.append("allocates memory after setup")
        else:
            passed.append("no dynamic memory after setup")
    if rules.codegen:
        for col in ("code_size_bytes", "data_size_bytes"):
            entry[col] = _max(cells[col]) if col in cells else None

    entry.update({"qualified": not failed, "loop_tested": verdict is not None, "reasons_passed": passed,
                  "reasons_failed": failed, "reasons_untested": untested,
                  "reason": "; ".join(failed if failed else passed + untested)})
    return entry


def pick_configurations(results: ResultsSet, rules: PickRules) -> list[dict[str, Any]]:
    """Every configuration, qualified ones first in rank order (``rank`` 1, 2, ...), then the rest;
    each a JSON-serialisable dict with its measurements and ``reason``."""
    replay = results.replay
    if replay.empty:
        raise InputError("no replay results given: the pick needs replayed solve times and accuracy")
    choice = rules.target_choice
    on_target = replay["path"].astype(str).str.startswith("target:")
    if choice is not None:
        replay = target_cells(replay, choice)
    elif on_target.all():
        raise InputError("the replay results hold target paths only, whose rows have no desktop time: judge them on "
                         "their target with --target NAME@CLOCK (e.g. --target cortex-m4f@168MHz)")
    else:
        replay = replay[~on_target]
    if rules.codegen:
        has_c = "c_solve_time_s" in replay.columns
        replay = replay[replay["path"].isin(CODEGEN_PATHS)]
        if not has_c or replay.empty or replay["c_solve_time_s"].isna().all():
            raise InputError("--codegen: the results hold no generated-C timings (replay rows with path "
                             f"{' or '.join(CODEGEN_PATHS)} and c_solve_time_s); replay the codegen paths first")
    # Rows without a horizon (a frame built without the column) are one configuration of unknown horizon.
    horizon = replay["horizon"] if "horizon" in replay.columns else pd.Series(_NO_HORIZON, index=replay.index)
    replay = replay.assign(formulation=replay["formulation"].fillna("unknown"),
                           horizon=horizon.fillna(_NO_HORIZON).astype(int))
    replay = _filtered(replay, rules, "replay results")
    loop = results.closed_loop
    survivable: set[str] = set()
    if not loop.empty:
        survivable = set(_case_keys(loop[loop["experiment"] == "run"])[_up(loop[loop["experiment"] == "run"])])
        # The desktop pick counts desktop runs; the target pick reads its processor-in-the-loop runs itself.
        loop = loop if choice is not None else loop[(loop["experiment"] == "run") & ~is_target_run(loop)]
    entries = []
    for key, cells in replay.groupby(list(CONFIG_COLUMNS), sort=True):
        key_d = dict(zip(CONFIG_COLUMNS, key))
        key_d["horizon"] = int(key_d["horizon"])
        if loop.empty or choice is not None:
            runs = loop
        else:
            mask = np.ones(len(loop), dtype=bool)
            for col in _LOOP_COLUMNS:
                if col == "horizon" and (col not in loop.columns or key_d[col] == _NO_HORIZON):
                    continue  # a horizon unknown on either side matches runs at any horizon
                mask &= (loop[col].astype(str) == str(key_d[col])).to_numpy()
            runs = loop[mask]
        entries.append(_judge(key_d, cells, runs, rules, survivable))
    good = sorted((e for e in entries if e["qualified"]),
                  key=lambda e: (not e["loop_tested"], -e["time_margin_s"], e["du0_max_n"], e["residual_max"] or 0.0))
    for rank, e in enumerate(good, 1):
        e["rank"] = rank
    rest = [e for e in entries if not e["qualified"]]
    for e in rest:
        e["rank"] = None
    return good + rest


def _filtered(replay: pd.DataFrame, rules: PickRules, what: str) -> pd.DataFrame:
    """The rows of the formulations and horizons the rules keep; :class:`InputError` naming what the
    results hold when a filter keeps nothing."""
    for column, values, option in (("formulation", rules.formulations, "--formulation"),
                                   ("horizon", rules.horizons, "--horizon")):
        if values is None:
            continue
        kept = replay[replay[column].isin(list(values))]
        if kept.empty:
            held = ", ".join(str(v) for v in sorted(set(replay[column]), key=str))
            raise InputError(f"{option} {','.join(map(str, values))}: no {what} of that {column} (they hold {held})")
        replay = kept
    return replay


def rules_dict(rules: PickRules) -> dict[str, Any]:
    """The rules as a JSON-serialisable dict (with the budget), for ``--json`` and the report."""
    return {**asdict(rules), "budget_s": rules.budget_s}
