"""Assemble the full report from replay and closed-loop results and write it (layer: report).

``write_report(paths, out_dir)`` writes ``out_dir/report.md`` (figures in ``out_dir/figures/``) and
the self-contained ``out_dir/report.html``, and returns a JSON-serialisable summary with the pick.
Every number is read from the results files; nothing is typed in.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from ..output import OutputDir
from . import figures as F
from . import tables as T
from .document import Document, Paragraph, Section, Table, render_html, render_markdown
from .facts import facts_table
from .horizon import at_one_horizon, horizon_section
from .inputs import ResultsSet, load_results
from .out_dir import FIGURES_DIR, check_report_dir
from .pick import PickRules, pick_configurations, rules_dict
from .provenance import Provenance, check_publishable, provenance_of
from .target_section import ANCHOR as TARGET_ANCHOR
from .target_section import target_section

__all__ = ["build_document", "write_report", "SECTION_ANCHORS", "pick_table", "picks_by_profile"]

#: Anchors of the sections every report has, in order (the browser test checks them).
SECTION_ANCHORS: tuple[str, ...] = ("summary", "environment", "pick", "success", "runtime", "accuracy", "warm-cold",
                                    "overhead", "closed-loop", TARGET_ANCHOR, "horizon", "failures", "facts", "method")


def _us(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e6:,.0f}"


def pick_table(entries: list[dict[str, Any]]) -> pd.DataFrame:
    """The pick's verdicts as a table: rank, configuration, times, accuracy, closed loop, reason."""
    return pd.DataFrame([{
        "rank": e["rank"] if e["rank"] is not None else "-", "solver": e["solver"], "path": e["path"],
        "profile": e["profile"], "formulation": e["formulation"],
        "H": e["horizon"] if e.get("horizon", -1) >= 0 else "-", "mode": e["mode"],
        "qualified": "yes" if e["qualified"] else "no", "p99 us": _us(e["p99_s"]), "max us": _us(e["max_s"]),
        "margin us": _us(e["time_margin_s"]), "max |du0| N": T.sci(e["du0_max_n"]),
        "solved": f"{e['n_solved']}/{e['n_instances']}",
        "loop runs up": (f"{e['loop_survived']}/{e['loop_runs']}" if e["loop_runs"] else (
            "untested" if not e.get("loop_tested", True) else "-"))
        + (f" (+{e['loop_not_counted']} not counted)" if e.get("loop_not_counted") else ""),
        "reason": e["reason"]} for e in entries])


def picks_by_profile(entries: list[dict[str, Any]]) -> dict[str, dict[str, Any] | None]:
    """The best qualified configuration per (profile, mode), keyed ``profile/mode`` (prefixed with
    the formulation when the results hold more than one), None where nothing qualified."""
    forms = {e["formulation"] for e in entries}
    out: dict[str, dict[str, Any] | None] = {}
    for e in entries:
        key = f"{e['profile']}/{e['mode']}" if len(forms) == 1 else f"{e['formulation']}/{e['profile']}/{e['mode']}"
        out.setdefault(key, None)
        if e["qualified"] and out[key] is None:  # entries come in rank order
            out[key] = {"solver": e["solver"], "path": e["path"], "p99_s": e["p99_s"], "max_s": e["max_s"],
                        "median_s": e["median_s"], "n_solved": e["n_solved"], "n_instances": e["n_instances"],
                        "loop_tested": e.get("loop_tested", True)}
    return out


def _codegen_table(replay: pd.DataFrame) -> pd.DataFrame | None:
    """The embedded-C facts measured in the replay (``codegen`` paths), None when there are none."""
    if replay.empty or "c_solve_time_s" not in replay:
        return None
    # The generated-C work's own summary of its rows. Our own module: an import error here is a bug
    # and must fail the report, not drop the table.
    from ..codegen.facts import codegen_facts

    table = codegen_facts(replay)
    if table.empty:
        return None
    for col in ("c_solve_median_s", "c_solve_p99_s", "c_solve_max_s", "python_call_median_s"):
        table[col[:-2] + "_us"] = table.pop(col).map(lambda v: None if pd.isna(v) else round(v * 1e6, 1))
    for col in ("du0_median_n", "du0_max_n"):
        table[col] = table[col].map(T.sci)
    return table


def _pick_sentence(best: dict[str, Any] | None, rules: PickRules) -> str:
    if best is None:
        return (f"**No configuration qualifies** for a {rules.period_ms:g} ms period at slowdown {rules.slowdown:g} "
                f"with a {rules.margin:g} margin; the table says why each one failed.")
    # Count only the instances actually solved (an answered but inaccurate one is not "solved").
    horizon = f", horizon {best['horizon']}" if best.get("horizon", -1) >= 0 else ""
    return (f"**Pick: {best['solver']}** ({best['path']} path, {best['profile']} profile, {best['formulation']} "
            f"formulation{horizon}, {best['mode']}): p99 {_us(best['p99_s'])} us, max {_us(best['max_s'])} us per QP, "
            f"{best['n_solved']} of {best['n_instances']} instances solved"
            + (f" ({best['n_invalid']} invalid instances not sent to solvers)" if best["n_invalid"] else "")
            + f", max |du0| {T.sci(best['du0_max_n'])} N, "
            f"{best['time_margin_s'] * 1e6:,.0f} us of margin in the {rules.budget_s * 1e3:g} ms budget"
            + ("." if best.get("loop_tested", True) else "; **untested in the loop** (no closed-loop run of it "
               "was given, and no tested configuration qualified)."))


def build_document(results: ResultsSet, rules: PickRules | None = None,
                   provenance: Provenance | None = None) -> tuple[Document, dict[str, Any]]:
    """The report of ``results`` and its JSON-serialisable summary; ``provenance`` (by default that of
    the results' sessions, rendered by this tree) is stated under the environment."""
    rules = rules or PickRules()
    provenance = provenance or provenance_of([s for _, s in results.sessions])
    replay, loop = results.replay, results.closed_loop
    desktop = not replay.empty and not replay["path"].astype(str).str.startswith("target:").all()
    entries = pick_configurations(results, rules) if desktop else []  # target paths: "On the target"
    # The sections below the pick show one horizon; the horizon section compares them all.
    (replay, shown), (loop, _) = at_one_horizon(results.replay), at_one_horizon(results.closed_loop)
    best = entries[0] if entries and entries[0]["qualified"] else None
    summary = T.replay_summary(replay)
    every_cell, every_run = results.replay, results.closed_loop
    n_inst = every_cell.groupby(["dataset", "instance_id"]).ngroups if not every_cell.empty else 0
    sources = ", ".join(f"`{Path(p).name}` ({k})" for p, k in results.sources)
    n_runs = int((every_run["experiment"] == "run").sum()) if not every_run.empty else 0
    n_searches = len(every_run) - n_runs
    doc = Document("qpbench-husky report", (
        f"From {sources}: {len(every_cell)} replay cells on {n_inst} MPC QP instances, {n_runs} closed-loop runs and "
        f"{n_searches} max-push / max-slowdown searches. Times in microseconds (us) per QP, forces in newtons (N), "
        "angles in radians (rad)."))

    s = Section("summary", "Summary")
    s.add(Paragraph(_pick_sentence(best, rules) if entries else (
        "The replay results are on embedded targets only: their pick, on each target's cycles, memory and "
        "processor-in-the-loop runs, is in \"On the target\"." if not replay.empty else
        "No replay results were given, so there is no solver pick; closed-loop results only.")))
    if shown is not None:
        s.add(Paragraph(f"These results hold several MPC horizons: the pick ranks across them; the sections from "
                        f"\"Success rate\" to \"Closed loop\" show horizon {shown} and \"Horizon and condensing\" "
                        "compares them all."))
    if not replay.empty:
        solvers = sorted(replay["solver"].unique())
        s.add(Paragraph(f"Solvers replayed: {', '.join(solvers)}; profiles {', '.join(sorted(replay['profile'].unique()))}; "
                        f"modes {', '.join(sorted(replay['mode'].unique()))}; paths "
                        f"{', '.join(sorted(replay['path'].unique()))}."))
    doc.sections.append(s)

    s = Section("environment", "Environment and versions")
    env = T.environment(results.sessions)
    s.add(Table(env, "Machine and package versions of every session that wrote these results.") if not env.empty
          else Paragraph("The results carry no environment metadata."))
    s.add(Paragraph(provenance.sentence()))
    doc.sections.append(s)

    s = Section("pick", "Solver pick for the embedded target")
    s.add(Paragraph(
        f"Rules (`qpbench-husky pick`): S x max(p99, max) solve time <= {rules.period_ms:g} ms x (1 - {rules.margin:g}) "
        f"at slowdown S = {rules.slowdown:g}; every replayed instance "
        + ("solved at its profile" if rules.tolerance is None else f"within residuals {rules.tolerance:g}")
        + f"; max |du0| <= {rules.max_du0_n:g} N; the robot kept up in every closed-loop run of the configuration "
        "(one never run in the loop is untested and ranks after every tested one). Qualified configurations rank "
        "by time margin, then accuracy. Rerun `qpbench-husky pick` with the target's slowdown, `--license "
        "permissive`, `--codegen` or `--no-dynamic-memory` for another target; the C builds on an emulated core are "
        "judged in \"On the target\" (`pick --target NAME@CLOCK`)."))
    if entries:
        s.add(Table(pick_table(entries), "Every configuration with the reason it passed or failed."))
    doc.sections.append(s)

    s = Section("success", "Success rate per profile")
    rates = T.success_rates(summary)
    s.add(Table(rates, "Share of valid instances solved (our own KKT check at the profile's tolerance and the "
                       "reference cost), per settings profile.") if not rates.empty
          else Paragraph("No replay results were given."))
    doc.sections.append(s)

    s = Section("runtime", "Runtime")
    times = T.runtimes(summary)
    if not times.empty:
        s.add(Table(times, "Per-instance solve time (median over timed repeats) over instances: median, p99, max; "
                           "sgm is the shifted geometric mean (10 us shift), relative to the best of its group."))
    s.add(F.runtime_ecdf(replay), F.performance_profile(replay), F.solve_time_along_trajectory(replay))
    if times.empty:
        s.add(Paragraph("No replay results were given."))
    doc.sections.append(s)

    s = Section("accuracy", "Accuracy")
    acc = T.accuracy(summary)
    if not acc.empty:
        s.add(Table(acc, "Largest residuals of our KKT check (problem units), cost error against the reference "
                         "solution, and the error of the first MPC input u0 against it (N)."))
    s.add(F.accuracy_runtime_pareto(replay))
    if acc.empty:
        s.add(Paragraph("No replay results were given."))
    doc.sections.append(s)

    s = Section("warm-cold", "Warm versus cold start")
    wc = T.warm_vs_cold(summary)
    s.add(Table(wc, "Warm: the instances replayed in step order, initial guess = the previous solution shifted one "
                    "step (solvers without warm-start support ignore it).") if not wc.empty
          else Paragraph("These results have no cold/warm pair (replay with `--modes cold,warm`)."))
    doc.sections.append(s)

    s = Section("overhead", "qpsolvers overhead versus the native path")
    ov = T.qpsolvers_overhead(replay)
    s.add(Table(ov, "Median per-instance time through `qpsolvers.solve_problem` (problem conversion and a fresh "
                    "solver setup every call) against the native API (set up once, update values per step).")
          if not ov.empty else Paragraph("These results have no solver replayed through both paths "
                                         "(replay with `--paths qpsolvers,native`)."))
    doc.sections.append(s)

    s = Section("closed-loop", "Closed loop")
    cl = T.closed_loop_summary(loop)
    if cl.empty:
        s.add(Paragraph("No closed-loop results were given: the robot was not simulated with these solvers in the "
                        "loop (a campaign's `[[closed_loop]]` sections write them)."))
    else:
        s.add(Table(cl, "Per configuration: its benchmark runs (the max-push and max-slowdown searches apart), "
                        "the share the robot survived, the cases it fell in (scenario, push force, run length, "
                        "thrust, latency), how many of its runs are cases no configuration survived (the pick "
                        "does not count those: marked *), deadline misses (solves past the period), QP failures, "
                        "solve times in the loop, largest push survived (N) and largest CPU slowdown survived."))
        s.add(*F.closed_loop_trajectories(loop))
        s.add(F.push_with_without_thrust(loop), F.max_push_bars(loop), F.max_slowdown_bars(loop))
    doc.sections.append(s)

    doc.sections.append(target_section(results, rules))
    doc.sections.append(horizon_section(results.replay, results.closed_loop))

    s = Section("failures", "Failure taxonomy")
    counts, examples = T.failure_counts(replay, loop), T.failure_examples(replay, loop)
    if not counts.empty:
        s.add(Table(counts, "Outcomes other than solved, per solver and path (replay cells), and closed-loop runs "
                            "that fell, crashed or timed out."))
    s.add(Table(examples, "One example per failure kind.") if not examples.empty
          else Paragraph("No failure of any kind: every cell was solved and every closed-loop run survived."))
    doc.sections.append(s)

    s = Section("facts", "Solver facts")
    present = sorted(set(replay["solver"]) if not replay.empty else set()
                     | (set(loop["solver"]) if not loop.empty else set()))
    s.add(Table(facts_table(present or None), "Properties that rule a solver in or out of an embedded build, each "
                                              "with its source (`qpbench_husky/report/facts.py`)."))
    measured = _codegen_table(replay)
    if measured is not None:
        s.add(Table(measured, "Measured on the generated-C paths: solve time inside C (us), code and data size, "
                              "whether any call allocated after setup, first-input error (N)."))
    doc.sections.append(s)

    s = Section("method", "Method")
    s.add(Paragraph("Replay: every logged MPC QP solved by every solver in an isolated worker with BLAS pinned to one "
                    "thread, a warm-up call and repeated timed calls (median kept); solvers interleaved in a seeded "
                    "order. Accuracy is our own KKT check, never the solver's status alone. Closed loop: the "
                    "PyBullet simulation with the solver in the MPC, judged by the failure rule of the run loop. "
                    "Timing figures depend on the machine and its load: compare solvers within one report."))
    doc.sections.append(s)

    out = {"results": [p for p, _ in results.sources], "rules": rules_dict(rules), "pick": best,
           "provenance": provenance.as_dict(),
           "picks": picks_by_profile(entries), "configurations": entries,
           "sections": [sec.anchor for sec in doc.sections], "figures": [f.name for f in doc.figures()]}
    return doc, out


def write_report(paths: Sequence[str | Path], out_dir: str | Path, rules: PickRules | None = None,
                 option: str = "--out", force: bool = False, allow_dirty: bool = False) -> dict[str, Any]:
    """Write ``out_dir/report.md`` (with ``figures/*.png``) and ``out_dir/report.html``; return the
    summary of :func:`build_document` plus the written paths. ``option`` names ``out_dir`` in the
    error for a directory that cannot take the report (:func:`~.out_dir.check_report_dir`); the
    files follow the output policy (all or none; ``force`` replaces files qpbench-husky did not write).
    A committed report (under the repository's ``reports/``) of a dirty tree is refused unless
    ``allow_dirty`` (:mod:`.provenance`)."""
    out_dir = check_report_dir(out_dir, option, force)
    results = load_results(paths)  # checks every file before anything is written
    provenance = provenance_of([s for _, s in results.sessions], allow_dirty)
    check_publishable(provenance, out_dir)
    doc, summary = build_document(results, rules, provenance)
    with OutputDir(out_dir, f"{option} {out_dir}", force=force) as target:
        for fig in doc.figures():
            target.write(f"{FIGURES_DIR}/{fig.name}.png", fig.png)
        target.write("report.md", render_markdown(doc))
        target.write("report.html", render_html(doc))
        target.commit()
    summary.update({"report_md": str(out_dir / "report.md"), "report_html": str(out_dir / "report.html")})
    return summary
