"""The report's section "On the target" (layer: report): the C solvers on the emulated embedded
cores, from the target paths of the replay and the processor-in-the-loop runs of the closed loop.

Tables: per build (solver, target, precision, formulation) the instructions per QP and the time at
the part's clock (low and high estimate; the solve phase after the set-up apart), RAM and flash
needed, allocation after setup, double-precision code in float32 builds, accuracy; float32 against
float64 accuracy; the pick on each target at its part's clock (:mod:`.pick_target`); the
processor-in-the-loop runs (survival, deadline misses, instructions per step, min clock). Figures:
:mod:`.target_figures`.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from ..closedloop.results import NOT_MEASURABLE
from ..closedloop.target_latency import format_clock
from ..errors import InputError
from ..target.facts import target_facts
from .document import Paragraph, Section, Table
from .inputs import ResultsSet
from .pick import PickRules, pick_configurations
from .pick_target import is_target_run
from .target_figures import min_clock_bars, target_footprint_bars, target_rows, target_time_ecdf

__all__ = ["target_section", "target_facts_table", "float32_accuracy_table", "loop_table", "target_pick_table",
           "ANCHOR"]

ANCHOR = "target"


def _ms(seconds: Any) -> Any:
    return None if seconds is None or pd.isna(seconds) else round(float(seconds) * 1e3, 2)


def _int(value: Any) -> Any:
    return None if value is None or pd.isna(value) else f"{int(value):,}"


def _g(value: Any, digits: int = 2) -> Any:
    return None if value is None or pd.isna(value) else f"{float(value):.{digits}g}"


def target_facts_table(replay: pd.DataFrame) -> pd.DataFrame:
    """Per build: instructions, time at the part's clock, set-up share, memory, accuracy."""
    facts = target_facts(replay)
    return pd.DataFrame([{
        "solver": r.solver, "target": r.target, "precision": r.precision, "form": r.formulation,
        "solved": f"{r.solved_fraction:.2f}", "insns median": _int(r.instructions_median),
        "insns p99": _int(r.instructions_p99), "insns max": _int(r.instructions_max),
        "clock MHz": None if r.clock_hz is None or pd.isna(r.clock_hz) else f"{r.clock_hz / 1e6:g}",
        "ms p99 low": _ms(r.time_low_p99_s), "ms p99 high": _ms(r.time_high_p99_s),
        "solve phase ms p99 high": _ms(r.solve_phase_time_high_p99_s), "set-up share": _g(r.setup_share_median),
        "iterations median / max": None if r.iterations_median is None or pd.isna(r.iterations_median)
        else f"{r.iterations_median:g} / {r.iterations_max:g}",
        "RAM B": _int(r.ram_bytes), "flash B": _int(r.flash_bytes),
        "allocates after setup": {True: "yes", False: "no"}.get(r.allocates_after_setup, "-"),
        "double code": {True: "yes", False: "no"}.get(r.double_routines, "-"),
        "abs du0 median / max N": f"{_g(r.du0_median_n)} / {_g(r.du0_max_n)}"} for r in facts.itertuples()])


def float32_accuracy_table(replay: pd.DataFrame) -> pd.DataFrame:
    """float32 against float64 builds of each solver on each target: solved share and |du0|."""
    facts = target_facts(replay)
    rows = []
    for (solver, target, form), g in facts.groupby(["solver", "target", "formulation"]):
        by = {r.precision: r for r in g.itertuples()}
        if "float32" not in by:
            continue
        f32, f64 = by["float32"], by.get("float64")
        rows.append({"solver": solver, "target": target, "form": form, "float32 solved": f"{f32.solved_fraction:.2f}",
                     "float32 abs du0 median / max N": f"{_g(f32.du0_median_n)} / {_g(f32.du0_max_n)}",
                     "float64 solved": f"{f64.solved_fraction:.2f}" if f64 is not None else "-",
                     "float64 abs du0 median / max N": f"{_g(f64.du0_median_n)} / {_g(f64.du0_max_n)}"
                     if f64 is not None else "-",
                     "float32 double code": {True: "yes", False: "no"}.get(f32.double_routines, "-")})
    return pd.DataFrame(rows)


def loop_table(loop: pd.DataFrame) -> pd.DataFrame:
    """Processor-in-the-loop runs and min-clock searches per build and clock."""
    if loop.empty or "target_name" not in loop:
        return pd.DataFrame()
    pil = loop[is_target_run(loop)]
    rows = []
    keys = ["solver", "target_name", "target_precision", "formulation", "profile", "mode"]
    for key, g in pil.groupby(keys, dropna=False):
        runs = g[g["experiment"] == "run"]
        for clock, r in runs.groupby("target_clock_hz"):
            up = (r["status"] == "ok") & r["survived"].fillna(False).astype(bool)
            rows.append({**dict(zip(["solver", "target", "precision", "form", "profile", "mode"], key)),
                         "clock": format_clock(float(clock)), "cpi": ", ".join(sorted(r["target_cpi"].dropna().unique())),
                         "runs": len(r), "survived": f"{int(up.sum())}/{len(r)}",
                         "scenarios": ", ".join(sorted(set(r["scenario"]))),
                         "deadline misses": int(r["deadline_misses"].fillna(0).sum()),
                         "insns per step median": _int(r["target_instructions_median"].median()),
                         "p99": _int(r["target_instructions_p99"].max()), "max": _int(r["target_instructions_max"].max()),
                         "min clock": "-"})
        for _, m in g[g["experiment"] == "min_clock"].iterrows():
            text = format_clock(float(m["min_clock_hz"])) if pd.notna(m["min_clock_hz"]) else (
                "not measurable" if str(m.get("error") or "").startswith(NOT_MEASURABLE) else str(m.get("error") or "-"))
            rows.append({**dict(zip(["solver", "target", "precision", "form", "profile", "mode"], key)),
                         "clock": "search", "cpi": m.get("target_cpi"), "runs": 1,
                         "survived": "-", "scenarios": m["scenario"], "deadline misses": m.get("deadline_misses"),
                         "insns per step median": _int(m.get("target_instructions_median")),
                         "p99": _int(m.get("target_instructions_p99")), "max": _int(m.get("target_instructions_max")),
                         "min clock": text})
    return pd.DataFrame(rows)


def target_pick_table(results: ResultsSet, target: str, rules: PickRules) -> pd.DataFrame:
    """The pick on ``target`` at its part's clock, every build with its reason."""
    try:
        entries = pick_configurations(results, PickRules(period_ms=rules.period_ms, margin=rules.margin,
                                                         tolerance=rules.tolerance, target=target))
    except InputError:
        return pd.DataFrame()
    return pd.DataFrame([{
        "rank": e["rank"] if e["rank"] is not None else "-", "solver": e["solver"], "path": e["path"],
        "form": e["formulation"], "verdict": ("pass" if e["loop_tested"] else "untested in the loop")
        if e["qualified"] else "fail", "p99 ms (high)": _ms(e["p99_s"]), "max ms (high)": _ms(e["max_s"]),
        "RAM B": _int(e.get("ram_bytes")), "flash B": _int(e.get("flash_bytes")),
        "reason": e["reason"]} for e in entries])


def target_section(results: ResultsSet, rules: PickRules) -> Section:
    """The section (anchor :data:`ANCHOR`), with a paragraph saying so when there are no target results."""
    s = Section(ANCHOR, "On the target")
    rows = target_rows(results.replay)
    loop = results.closed_loop
    has_loop = not loop.empty and "target_name" in loop and bool(is_target_run(loop).any())
    if rows.empty and not has_loop:
        s.add(Paragraph("No target results were given: replay with `--paths target:cortex-m4f-float32,target:cortex-m7` "
                        "and run `closed-loop --latency target:cortex-m4f@168MHz` for the C solvers on an emulated core."))
        return s
    s.add(Paragraph("The C solvers cross-compiled for each target and run in QEMU on the logged QPs: instructions "
                    "counted exactly by our plugin, cycles from the target's cycle model (low: the manual's best "
                    "case, high: its worst, on the measured instruction mix; zero wait states), time at the "
                    "reference part's clock. The solve phase is the count after the driver's set-up (DAQP's LDP "
                    "transformation of H and A, OSQP's update and refactorisation): what a controller that could "
                    "reuse that set-up across steps would still pay."))
    if not rows.empty:
        s.add(Table(target_facts_table(results.replay), "Per build: instructions per QP, time at the part's clock "
                                                         "(p99 of the low and high estimates, ms), the solve phase's p99 "
                                                         "(high), the set-up's median share of the count, RAM (static + "
                                                         "heap + stack + QP data) and flash needed (B), accuracy (N)."))
        s.add(target_time_ecdf(results.replay), target_footprint_bars(results.replay))
        acc = float32_accuracy_table(results.replay)
        if not acc.empty:
            s.add(Table(acc, "float32 against float64 builds: share solved by our KKT check and the first input's "
                             "error against the float64 reference (N)."))
        for target in sorted(rows["target"].unique()):
            pick = target_pick_table(results, target, rules)
            if not pick.empty:
                s.add(Table(pick, f"`pick --target {target}` at the part's clock ({rules.period_ms:g} ms period, margin "
                                  f"{rules.margin:g}): every build with its reason."))
    if has_loop:
        s.add(Table(loop_table(loop), "Processor in the loop: the C build solved every MPC QP on the emulated core, "
                                      "the robot got its answer after its cycles at the clock; runs survived, deadline "
                                      "misses, instructions per step, and the lowest clock the beam walk survived."))
        s.add(min_clock_bars(loop))
    return s
