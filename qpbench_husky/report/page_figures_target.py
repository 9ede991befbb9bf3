"""Published-figure snippets of the embedded-target findings (layer: report; see :mod:`.page_figures`).

Source: ``reports/target/results/`` (``runners/target.toml``): the C builds of DAQP, OSQP and QOCO
replayed on the emulated Cortex-M4F and Cortex-M7 and run in the loop. Snippets (each a block of
``reports/target/README.md``):

- ``target.fit``: per target at its part's clock (Cortex-M4F 168 MHz, Cortex-M7 480 MHz), every
  build (solver, precision, formulation) of the shipped beam and push logs with the pick's verdict
  (``pick --target``: high cycle estimate within the 10 ms period less a 20 % margin, RAM and flash
  within the part's, processor-in-the-loop survival), its p99 and max times (low and high estimate)
  and memory;
- ``target.gap``: per target, by how much the builds closest to fitting miss the budget and the
  clock their worst QP would need (high and low estimate);
- ``target.alternatives``: what would fit, each measured: a shorter horizon (the 3 s beam walks at
  horizons 5, 4 and 3), the sparse formulation, a factorisation reused across steps (the solve
  phase after the driver's set-up); for DAQP and OSQP on both targets;
- ``target.loop``: the processor-in-the-loop runs (beam, push) and the min clock per build;
- ``target.accuracy``: float32 against float64 (|du0| against the float64 reference);
- ``target.summary``: the findings in sentences, numbers from the tables above.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..tables import text_table
from ..target.facts import target_facts
from ..target.table import get_target
from .inputs import ResultsSet
from .pick import PickRules, pick_configurations
from .published import Sources, snippet

__all__ = ["TARGET_RESULTS", "TARGETS", "BLOCKS"]

#: The committed results of ``runners/target.toml``.
TARGET_RESULTS = "reports/target/results"
#: The targets the findings are about, at their reference parts' clocks.
TARGETS = ("cortex-m4f", "cortex-m7")
#: The shipped logs (the findings' main set) and the horizon study's 3 s beam walks.
SHIPPED = ("beam-dense", "push-dense", "beam-sparse", "push-sparse")
HORIZONS = {5: "beam-dense-3s-h5", 4: "beam-dense-3s-h4", 3: "beam-dense-3s-h3"}


def _load(sources: Sources, results: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    replay = sources.replay(f"{results}/replay.parquet")[0]
    replay = replay.assign(log=replay["dataset"].astype(str).map(lambda d: d.rstrip("/").split("/")[-1]))
    loop = sources.closed_loop(f"{results}/closed_loop.parquet")[0]
    return replay, loop


def _mhz(clock_hz: float) -> str:
    """A clock for reading: whole MHz (a bisection's last digits are its tolerance, not a result)."""
    return f"{clock_hz / 1e6:,.0f} MHz"


def _ms(seconds: Any) -> str:
    return "-" if seconds is None or pd.isna(seconds) else f"{float(seconds) * 1e3:.1f}"


def _kb(b: Any) -> str:
    return "-" if b is None or pd.isna(b) else f"{float(b) / 1024:.0f}"


def _table(rows: list[dict[str, Any]]) -> str:
    return text_table(rows, style="markdown") if rows else "(no rows)"


def _results_set(replay: pd.DataFrame, loop: pd.DataFrame) -> Any:
    return ResultsSet(replay=replay, closed_loop=loop)


def _pick(replay: pd.DataFrame, loop: pd.DataFrame, target: str) -> list[dict[str, Any]]:
    return pick_configurations(_results_set(replay, loop), PickRules(target=target))


def _times(cells: pd.DataFrame, clock_hz: float, column: str = "target_cycles_high") -> np.ndarray:
    ok = cells[cells["outcome"].isin(["solved", "inaccurate"])]
    return ok[column].dropna().to_numpy(dtype=float) / clock_hz


def _precision(path: str) -> str:
    return "float32" if path.endswith("-float32") else "float64"


def fit_block(replay: pd.DataFrame, loop: pd.DataFrame) -> tuple[str, dict[str, list[dict[str, Any]]]]:
    shipped = replay[replay["log"].isin(SHIPPED)]
    parts, picks = [], {}
    for target in TARGETS:
        part = get_target(target)
        entries = _pick(shipped, loop, target)
        picks[target] = entries
        rows = []
        for e in entries:
            cells = shipped[(shipped["solver"] == e["solver"]) & (shipped["path"] == e["path"])
                            & (shipped["formulation"] == e["formulation"])]
            low = _times(cells, part.clock_hz, "target_cycles_low")
            rows.append({"build": f"{e['solver']} {_precision(e['path'])} {e['formulation']}",
                         "verdict": ("fits" if e["loop_tested"] else "fits, untested in the loop") if e["qualified"]
                         else "does not fit", "QPs": e["n_instances"],
                         "p99 / max ms (high)": f"{_ms(e['p99_s'])} / {_ms(e['max_s'])}",
                         "p99 ms (low)": _ms(np.percentile(low, 99)) if low.size else "-",
                         "RAM KB": _kb(e.get("ram_bytes")), "flash KB": _kb(e.get("flash_bytes")),
                         "failed rules": "; ".join(r.split(" (")[0] if "budget" not in r else "time" for r in
                                                   e["reasons_failed"]) or "-"})
        parts.append(f"**{target}** ({part.part} at {part.clock_hz / 1e6:g} MHz, {part.ram_bytes // 1024} KB RAM, "
                     f"{part.flash_bytes // 1024} KB flash; budget {e['budget_s'] * 1e3:g} ms per QP):\n\n" + _table(rows))
    return "\n\n".join(parts), picks


def gap_block(picks: dict[str, list[dict[str, Any]]], replay: pd.DataFrame) -> tuple[str, list[dict[str, Any]]]:
    shipped = replay[replay["log"].isin(SHIPPED)]
    rows = []
    for target, entries in picks.items():
        part = get_target(target)
        timed = [e for e in entries if e["max_s"] is not None]
        for e in sorted(timed, key=lambda e: max(e["p99_s"], e["max_s"]))[:3]:
            cells = shipped[(shipped["solver"] == e["solver"]) & (shipped["path"] == e["path"])
                            & (shipped["formulation"] == e["formulation"])]
            need = max(e["p99_s"], e["max_s"])
            low = _times(cells, part.clock_hz, "target_cycles_low").max()
            rows.append({"target": target, "build": f"{e['solver']} {_precision(e['path'])} {e['formulation']}",
                         "max ms (high)": _ms(need), "over the budget": f"{need / e['budget_s']:.1f}x",
                         "clock for the budget, MHz (high / low)":
                             f"{part.clock_hz * need / e['budget_s'] / 1e6:.0f} / {part.clock_hz * low / e['budget_s'] / 1e6:.0f}",
                         "_target": target, "_factor": need / e["budget_s"], "_build": e})
    table = _table([{k: v for k, v in r.items() if not k.startswith("_")} for r in rows])
    return table, rows


def _alt_row(target: str, label: str, cells: pd.DataFrame, clock_hz: float, budget_s: float,
             solve_phase: bool = False) -> dict[str, Any] | None:
    ok = cells[cells["outcome"].isin(["solved", "inaccurate"])]
    if ok.empty:
        return None
    cycles = ok["target_cycles_high"] - (ok["target_setup_cycles_high"] if solve_phase else 0.0)
    t = cycles.dropna().to_numpy(dtype=float) / clock_hz
    need = max(np.percentile(t, 99), t.max())
    n_var = int(ok["n_var"].max()) if "n_var" in ok and ok["n_var"].notna().any() else None
    return {"target": target, "alternative": label, "largest QP (variables)": n_var if n_var is not None else "-",
            "p99 / max ms (high)": f"{_ms(np.percentile(t, 99))} / {_ms(t.max())}",
            "fits the budget": "yes" if need <= budget_s else f"no ({need / budget_s:.1f}x)",
            "_fits": need <= budget_s, "_need": need}


def alternatives_block(replay: pd.DataFrame) -> tuple[str, list[dict[str, Any]]]:
    budget = PickRules().budget_s
    rows = []
    builds = {"cortex-m4f": (("daqp", "target:cortex-m4f-float32"), ("osqp", "target:cortex-m4f-float32")),
              "cortex-m7": (("daqp", "target:cortex-m7"), ("daqp", "target:cortex-m7-float32"),
                            ("osqp", "target:cortex-m7-float32"))}
    for target, pairs in builds.items():
        part = get_target(target)
        for solver, path in pairs:
            build = f"{solver} {_precision(path)}"
            mine = replay[(replay["solver"] == solver) & (replay["path"] == path)]
            dense = mine[mine["log"].isin(("beam-dense", "push-dense"))]
            candidates = [(f"{build}, dense, horizon 5 (as shipped)", dense, False),
                          (f"{build}, sparse formulation", mine[mine["log"].isin(("beam-sparse", "push-sparse"))], False),
                          (f"{build}, dense, factorisation reused (solve phase only)", dense, True)]
            candidates += [(f"{build}, dense, horizon {h} (3 s beam walk)", mine[mine["log"] == log], False)
                           for h, log in HORIZONS.items()]
            for label, cells, phase in candidates:
                row = _alt_row(target, label, cells, part.clock_hz, budget, solve_phase=phase)
                if row is not None:
                    rows.append(row)
    return _table([{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]), rows


def loop_block(loop: pd.DataFrame) -> tuple[str, list[dict[str, Any]]]:
    pil = loop[loop["latency"].astype(str).str.startswith("target:")]
    rows = []
    for (solver, target, precision, form), g in pil.groupby(["solver", "target_name", "target_precision",
                                                              "formulation"]):
        runs = g[(g["experiment"] == "run") & (g["status"] == "ok")]
        cells: dict[str, Any] = {"build": f"{solver} {target} {precision} {form}",
                                 "clock": _mhz(float(runs["target_clock_hz"].iloc[0])) if len(runs) else "-"}
        for scenario in ("beam", "push"):
            r = runs[runs["scenario"] == scenario]
            if r.empty:
                cells[f"{scenario}: survived, misses / steps"] = "-"
                continue
            up = "yes" if bool(r["survived"].iloc[0]) else f"no, fell at {float(r['t_fail_s'].iloc[0]):.2f} s"
            cells[f"{scenario}: survived, misses / steps"] = \
                f"{up}, {int(r['deadline_misses'].iloc[0])} / {len(r['latency_s'].iloc[0])}"
        search = g[g["experiment"] == "min_clock"]
        value = search["min_clock_hz"].dropna()
        cells["min clock (beam)"] = _mhz(float(value.iloc[0])) if len(value) else (
            "not measurable" if search["error"].fillna("").str.startswith("not measurable").any()
            else ("-" if search.empty else str(search["error"].iloc[0])))
        cells["insns per step p99"] = "-" if runs.empty else f"{runs['target_instructions_p99'].max():,.0f}"
        cells["_min_clock"] = float(value.iloc[0]) if len(value) else None
        cells["_solver"], cells["_target"], cells["_precision"], cells["_form"] = solver, target, precision, form
        cells["_beam"] = None if runs[runs["scenario"] == "beam"].empty else bool(
            runs[runs["scenario"] == "beam"]["survived"].iloc[0])
        rows.append(cells)
    return _table([{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]), rows


def accuracy_block(replay: pd.DataFrame) -> str:
    facts = target_facts(replay[replay["log"].isin(SHIPPED)])
    rows = [{"solver": r.solver, "target": r.target, "precision": r.precision, "form": r.formulation,
             "solved": f"{r.solved_fraction:.2f}", "abs du0 median / max N": f"{r.du0_median_n:.2g} / {r.du0_max_n:.2g}",
             "double code in float32": {True: "yes", False: "no"}.get(r.double_routines, "-")}
            for r in facts.itertuples() if r.target in TARGETS]
    return _table(rows)


def summary_block(picks: dict[str, list[dict[str, Any]]], gaps: list[dict[str, Any]], alts: list[dict[str, Any]],
                  loops: list[dict[str, Any]]) -> str:
    lines = []
    for target, entries in picks.items():
        part = get_target(target)
        fits = [e for e in entries if e["qualified"]]
        where = f"a {target} at {part.clock_hz / 1e6:g} MHz ({part.part})"
        if fits:
            names = ", ".join(f"{e['solver']} {_precision(e['path'])} {e['formulation']}" for e in fits)
            lines.append(f"- On {where}, {len(fits)} build(s) fit at 100 Hz: {names} (table fit).")
        else:
            best = min((g for g in gaps if g["_target"] == target), key=lambda g: g["_factor"], default=None)
            lines.append(f"- On {where}, no build fits at 100 Hz (table fit)" + (
                f"; the closest, {best['build']}, needs {best['over the budget']} the budget at its worst QP "
                f"(high estimate), a clock of {best['clock for the budget, MHz (high / low)'].split(' / ')[0]} MHz "
                f"({best['clock for the budget, MHz (high / low)'].split(' / ')[1]} MHz on the low estimate; table "
                "gap)." if best else "."))
        good = [a for a in alts if a["target"] == target and a["_fits"] and "as shipped" not in a["alternative"]]
        if good:
            lines.append(f"- What fits the budget on the {target} (table alternatives): "
                         + "; ".join(f"{a['alternative']} (max {a['p99 / max ms (high)'].split(' / ')[1]} ms)"
                                     for a in good) + ".")
        else:
            lines.append(f"- None of the measured alternatives fits the budget on the {target} (table alternatives).")
        for r in loops:
            if r["_target"] == target and r["_min_clock"] is not None and r["_solver"] == "daqp":
                lines.append(f"- In the loop, daqp {r['_precision']} {r['_form']} keeps the robot on the 10 s beam walk "
                             f"down to {_mhz(r['_min_clock'])} on the {target} (table loop; the part runs at "
                             f"{part.clock_hz / 1e6:g} MHz).")
    return "\n".join(lines)


def _blocks(results: pd.DataFrame, loop: pd.DataFrame) -> dict[str, str]:
    fit, picks = fit_block(results, loop)
    gap, gaps = gap_block(picks, results)
    alts, alt_rows = alternatives_block(results)
    loops, loop_rows = loop_block(loop)
    return {"fit": fit, "gap": gap, "alternatives": alts, "loop": loops, "accuracy": accuracy_block(results),
            "summary": summary_block(picks, gaps, alt_rows, loop_rows)}


def _block(sources: Sources, name: str, results: str) -> str:
    """One block of the findings; the six are computed once per rendering (the pick is the cost)."""
    blocks = sources.derived(("target-findings", results), lambda: _blocks(*_load(sources, results)))
    _load(sources, results)  # the files this snippet read, also when the blocks came from the cache
    return str(blocks[name])


#: The findings' blocks: snippet ``target.NAME`` -> what it shows.
BLOCKS = {"fit": "Which build fits each target at its part's clock (table).",
          "gap": "By how much the builds closest to the budget miss it (table).",
          "alternatives": "What would fit, each alternative measured (table).",
          "loop": "Processor-in-the-loop runs and min clock per build (table).",
          "accuracy": "float32 builds against the float64 reference (table).",
          "summary": "The findings in sentences, numbers from the tables."}


def _register(name: str, doc: str) -> None:
    def block(sources: Sources, results: str = TARGET_RESULTS) -> str:
        return _block(sources, name, results)

    block.__name__, block.__doc__ = name, doc
    snippet(f"target.{name}")(block)


for _name, _doc in BLOCKS.items():
    _register(_name, _doc)
