"""The project's published-figure snippets (layer: report; the mechanism is :mod:`.published`).

Each function reads committed files through :class:`~.published.Sources` and returns the Markdown a
page shows between its markers. The committed files:

* ``reports/paper_reproduction.json`` (``scripts/reproduce_paper.py``), and any JSON record, through
  the generic ``json.value`` snippet;
* ``reports/replay/shipped.parquet`` (``runners/shipped_profiles.toml``);
* ``reports/latest/replay.parquet``, ``reports/latest/closed_loop.parquet`` (``qpbench-husky demo
  --out reports/latest``);
* ``reports/closed_loop/results.parquet`` (``runners/closed_loop.toml`` and ``closed_loop_margins.toml``);
* ``reports/codegen/codegen.parquet``, ``reports/codegen/closed_loop.json``
  (``scripts/bench_codegen.py --record reports/codegen``).

Closed-loop snippets live in :mod:`.page_figures_loop`.
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from ..bench.summary import summarize
from ..errors import InputError
from .published import Sources, snippet

__all__ = ["SHIPPED", "provenance_note", "fmt_ms", "fmt_range", "commits_of", "finite", "display_name", "display_names"]

SHIPPED = "reports/replay/shipped.parquet"
#: The solvers the shipped report's README paragraph compares with the picks (added last).
_ADDED_LAST = ("ecos", "cvxopt", "kvxopt", "qpalm")


#: How the pages write solver names (qpsolvers' names elsewhere: a solver added later reads as its name).
_DISPLAY = {"clarabel": "Clarabel", "cvxopt": "CVXOPT", "daqp": "DAQP", "ecos": "ECOS", "highs": "HiGHS",
            "kvxopt": "KVXOPT", "osqp": "OSQP", "piqp": "PIQP", "proxqp": "ProxQP", "qpalm": "QPALM",
            "quadprog": "quadprog", "scs": "SCS"}


def display_name(solver: str) -> str:
    """A solver's name as the pages write it."""
    return _DISPLAY.get(solver, solver)


def display_names(solvers: Any) -> str:
    """Solvers' names as a sentence lists them: "A", "A and B", "A, B and C" ("none" for none)."""
    names = [display_name(s) for s in solvers]
    return ", ".join(names[:-1]) + (" and " if len(names) > 1 else "") + names[-1] if names else "none"


def _get(data: Any, key: str) -> Any:
    """``data`` at a path of keys joined by ``/`` (list items by index: ``a/b/0``)."""
    for part in key.split("/"):
        if isinstance(data, list):
            data = data[int(part)]
        elif isinstance(data, dict) and part in data:
            data = data[part]
        else:
            raise InputError(f"no value at {key!r} (missing {part!r})")
    return data


@snippet("json.value")
def json_value(sources: Sources, file: str, key: str, fmt: str = "g", scale: str = "1", op: str = "") -> str:
    """One number of a committed JSON file: ``key`` a path (``a/b/0``), ``op`` ``max``/``min`` over a list,
    times ``scale``, formatted with ``fmt`` (Python format spec)."""
    value = _get(sources.json(file), key)
    if op:
        if op not in ("max", "min") or not isinstance(value, list):
            raise InputError(f"op={op} needs a list value and max or min")
        value = max(value) if op == "max" else min(value)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise InputError(f"{file} {key}: not a number ({value!r})")
    return format(float(value) * float(scale), fmt)


def commits_of(sessions: list[dict[str, Any]]) -> list[str]:
    """The distinct commits recorded by ``sessions`` (12 hex digits, '-dirty' kept), in order."""
    out: list[str] = []
    for s in sessions:
        commit = str((s.get("environment") or {}).get("git_commit") or "unknown")
        short = commit[:12] + ("-dirty" if commit.endswith("-dirty") else "")
        if short not in out:
            out.append(short)
    return out


def provenance_note(sessions: list[dict[str, Any]]) -> str:
    """'commit X' or, for results of a changed tree, the warning that no commit reproduces them."""
    commits = commits_of(sessions)
    dirty = [c for c in commits if c.endswith("-dirty")]
    text = f"commit{'s' if len(commits) > 1 else ''} {', '.join(commits)}"
    return text + ("; measured on a changed tree, so no commit reproduces them exactly" if dirty else "")


def fmt_ms(seconds: float) -> str:
    """Milliseconds with two significant figures (one decimal at least below 10 ms)."""
    ms = seconds * 1e3
    return f"{ms:.2g}" if ms < 10 else f"{ms:.0f}"


def fmt_range(values_s: list[float]) -> str:
    """'a-b' ms of the smallest and largest value (one value: 'a')."""
    lo, hi = fmt_ms(min(values_s)), fmt_ms(max(values_s))
    return lo if lo == hi else f"{lo}-{hi}"


def _shipped_summary(sources: Sources) -> tuple[pd.DataFrame, list[dict[str, Any]], list[dict[str, Any]]]:
    df, sessions = sources.replay(SHIPPED)
    rows = []
    form = df["formulation"].fillna("unknown")
    for name in sorted(form.unique()):
        for r in summarize(df[form == name]):
            rows.append({"formulation": name, **r})
    return df, sessions, rows


def _pick(rows: list[dict[str, Any]], formulation: str, profile: str) -> dict[str, Any] | None:
    """The shipped report's pick (its rule: every valid instance solved, |du0| <= 1 N, lowest p99)."""
    from .replay_report import pick_solver

    return pick_solver([r for r in rows if r["formulation"] == formulation], profile, "cold")


@snippet("shipped.findings")
def shipped_findings(sources: Sources) -> str:
    """The paragraph on the shipped datasets' report: picks per formulation and profile, the solvers
    added last against them, their failures, and the conversions the overhead split shows."""
    df, sessions, rows = _shipped_summary(sources)
    n_inst = df.groupby(["formulation", "dataset", "instance_id"]).ngroups
    profiles = sorted(df["profile"].unique())
    per_form = {f: df[df["formulation"] == f].groupby(["dataset", "instance_id"]).ngroups
                for f in ("dense", "sparse")}
    parts = [f"The shipped datasets' report ([reports/replay/shipped.md]({sources.link('reports/replay/shipped.md')}): "
             f"{len(df):,} cells on {n_inst} instances, {provenance_note(sessions)})"]
    picks = {}
    for form in ("dense", "sparse"):
        names = {p: _pick(rows, form, p) for p in profiles}
        same = {(b["solver"], b["path"]) for b in names.values() if b is not None}
        picks[form] = names
        if len(same) == 1 and all(names.values()):
            solver, path = same.pop()
            parts.append(f"picks {display_name(solver)} ({path}) on the {form} formulation at every profile")
        else:
            parts.append(f"picks on the {form} formulation: " + ", ".join(
                f"{p} {display_name(b['solver'])} ({b['path']})" if b else f"{p} none" for p, b in names.items()))
    text = parts[0] + " " + parts[1] + " and " + parts[2].replace("picks ", "", 1) + "."

    def medians(form: str, solvers: tuple[str, ...]) -> list[float]:
        return [r["runtime_s"]["median"] for r in rows if r["formulation"] == form and r["profile"] == "default"
                and r["solver"] in solvers and r["runtime_s"]["median"] is not None]

    slow = {f: medians(f, _ADDED_LAST) for f in ("dense", "sparse")}
    dense, sparse = picks["dense"].get("default"), picks["sparse"].get("default")
    if slow["dense"] and slow["sparse"] and dense is not None and sparse is not None:
        text += (f" The solvers added last ({', '.join(display_name(s) for s in _ADDED_LAST)}) have per-QP "
                 f"medians of {fmt_range(slow['dense'])} ms (dense) and {fmt_range(slow['sparse'])} ms (sparse) at "
                 f"`default`, against {fmt_ms(dense['runtime_s']['median'])} ms and "
                 f"{fmt_ms(sparse['runtime_s']['median'])} ms for the picks.")
    text += " " + _shipped_outcomes(df, per_form, profiles) + " " + _shipped_split(rows)
    return text


def _solved_everywhere(df: pd.DataFrame, solver: str, profiles: list[str]) -> bool:
    g = df[(df["solver"] == solver) & df["profile"].isin(profiles)]
    return bool(len(g)) and bool((g["outcome"] == "solved").all())


def _shipped_outcomes(df: pd.DataFrame, per_form: dict[str, int], profiles: list[str]) -> str:
    n_all = sum(per_form.values())
    out = []
    both = [s for s in ("cvxopt", "kvxopt") if _solved_everywhere(df, s, profiles)]
    if both:
        out.append(f"{' and '.join(display_name(s) for s in both)} solve all {n_all} shipped instances at the "
                   f"report's {len(profiles)} profiles")
    q = df[(df["solver"] == "qpalm") & (df["path"] == "qpsolvers")]
    if len(q):
        default_ok = int(((q["profile"] == "default") & (q["outcome"] == "solved")).sum())
        mid = q[(q["profile"] == "mid_accuracy") & (q["formulation"] == "sparse")]
        out.append(f"QPALM (qpsolvers) solves {default_ok} of {n_all} at `default` and misses `mid_accuracy` "
                   f"on {int((mid['outcome'] != 'solved').sum())} of {len(mid)} sparse instances")
    e = df[(df["solver"] == "ecos") & (df["profile"] == "default")]
    if len(e):
        fails = {f: int((e[e["formulation"] == f]["outcome"] != "solved").sum()) for f in ("sparse", "dense")}
        out.append(f"ECOS fails {fails['sparse']} of {per_form['sparse']} sparse instances and {fails['dense']} of "
                   f"{per_form['dense']} dense ones at `default`, the only profile that applies to it")
    return (out[0][0].upper() + "; ".join(out)[1:] + ".") if out else ""


def _split(rows: list[dict[str, Any]], solver: str, form: str, path: str) -> dict[str, Any] | None:
    return next((r for r in rows if r["solver"] == solver and r["formulation"] == form and r["path"] == path
                 and r["profile"] == "default" and r["build_time_median_s"] is not None), None)


def _shipped_split(rows: list[dict[str, Any]]) -> str:
    """The conversions seen in the build/solve split: ECOS's cone rewrite, CVXOPT's matrix type,
    QPALM's CSC conversion and setup against its native update."""
    out = []
    ecos = _split(rows, "ecos", "dense", "qpsolvers")
    if ecos:
        share = ecos["build_time_median_s"] / ecos["runtime_s"]["median"]
        out.append(f"ECOS's cone reformulation is {fmt_ms(ecos['build_time_median_s'])} ms of its \"build\" "
                   f"({share:.0%} of the call, dense)")
    cvx = _split(rows, "cvxopt", "sparse", "qpsolvers")
    if cvx:
        share = cvx["build_time_median_s"] / cvx["runtime_s"]["median"]
        out.append(f"CVXOPT's conversion to its sparse matrix type {fmt_ms(cvx['build_time_median_s'])} ms "
                   f"({share:.0%}) on the sparse formulation")
    qp = [r for f in ("dense", "sparse") if (r := _split(rows, "qpalm", f, "qpsolvers"))]
    nat = [r for f in ("dense", "sparse") if (r := _split(rows, "qpalm", f, "native"))]
    if qp and nat:
        builds = [r["build_time_median_s"] for r in qp]
        updates_us = [r["build_time_median_s"] * 1e6 for r in nat]
        lo, hi = f"{min(updates_us):.0f}", f"{max(updates_us):.0f}"
        out.append(f"QPALM's qpsolvers \"build\" (CSC conversion plus solver set-up, {fmt_range(builds)} ms) "
                   f"becomes a {lo if lo == hi else f'{lo}-{hi}'} us update on its native path")
    if not out:
        return ""
    return "The overhead split shows the conversions: " + "; ".join(out) + "."


def finite(values: Any) -> list[float]:
    """The finite floats of ``values``."""
    return [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]


DEMO_REPLAY, DEMO_LOOP = "reports/latest/replay.parquet", "reports/latest/closed_loop.parquet"


def _demo(sources: Sources) -> tuple[Any, list[dict[str, Any]]]:
    """The default campaign's results and the pick's verdicts at the default target."""
    from .pick import PickRules, pick_configurations

    results = sources.results(DEMO_REPLAY, DEMO_LOOP)
    return results, pick_configurations(results, PickRules())


@snippet("demo.count")
def demo_count(sources: Sources, what: str) -> str:
    """A count of the default campaign: ``instances`` (logged QPs), ``solvers``, ``cells`` (replay),
    ``runs`` (closed-loop benchmark runs), ``searches`` (max-push / max-slowdown), or ``cells_per_s``
    (replay cells finished per second, first to last)."""
    results = sources.results(DEMO_REPLAY, DEMO_LOOP)
    replay, loop = results.replay, results.closed_loop
    if what == "cells_per_s":
        done = replay["finished_unix_s"].dropna()
        return f"{len(done) / (done.max() - done.min()):.0f}"
    counts = {"instances": replay.groupby(["dataset", "instance_id"]).ngroups, "solvers": replay["solver"].nunique(),
              "cells": len(replay), "runs": int((loop["experiment"] == "run").sum()),
              "searches": int((loop["experiment"] != "run").sum())}
    if what not in counts:
        raise InputError(f"what={what}: one of {', '.join([*counts, 'cells_per_s'])}")
    return f"{counts[what]:,}"


@snippet("demo.headline")
def demo_headline(sources: Sources) -> str:
    """The README's headline: who solves every logged QP, and the pick with its figures and the
    closed-loop runs its rule does not count."""
    from .pick import PickRules

    results, entries = _demo(sources)
    replay = results.replay
    valid = replay[replay["outcome"] != "invalid-input"]
    unsolved = sorted({s for s, g in valid.groupby("solver") if (g["outcome"] != "solved").any()})
    n_inst = replay.groupby(["dataset", "instance_id"]).ngroups
    rules = PickRules()
    text = (f"Headline: on the {n_inst} logged QPs "
            + (f"every solver but {display_names(unsolved)} solves every instance"
               if unsolved else "every solver solves every instance"))
    best = entries[0] if entries and entries[0]["qualified"] else None
    if best is None:
        return text + f", and no configuration qualifies for a {rules.period_ms:g} ms period."
    text += (f", and the pick for a {rules.period_ms:g} ms period with a {rules.margin:.0%} margin is "
             f"{display_name(best['solver'])} through its {best['path']} API ({best['formulation']}, {best['mode']} "
             f"start): p99 {best['p99_s'] * 1e6:.0f} us, max {best['max_s'] * 1e6:.0f} us per QP on this machine, "
             f"first input within {best['du0_max_n']:.1g} N of the reference")
    if best["loop_runs"]:
        text += (f", and it kept the robot up in all {best['loop_runs']} of its closed-loop runs that the pick "
                 "counts")
        if best["loop_not_counted"]:
            from ..closedloop.tables import case_label
            from .pick import no_solver_survived

            loop = results.closed_loop[results.closed_loop["experiment"] == "run"]
            nobody = loop[no_solver_survived(loop)]
            cases = sorted({case_label(r) for _, r in nobody.iterrows()})
            text += (f"; its other {best['loop_not_counted']} runs are cases no solver survived "
                     f"({'; '.join(cases)}), which count for none")
    return text + f" ({provenance_note([s for _, s in results.sessions])})."


CODEGEN = "reports/codegen/bench_codegen.json"


def load_note(record: dict[str, Any]) -> str:
    """When a record was measured and how loaded the machine was (1-minute load average, 2 cores)."""
    load = record.get("load_average_before") or record.get("load_average_1_5_15")
    busy = "" if load is None else (f", load average {load[0]:.1f} on 2 cores before it started"
                                   + (": a loaded machine, absolute times inflated" if load[0] > 0.5 else ""))
    return f"measured {record['finished_utc']}{busy}, {provenance_note([record])}"


@snippet("codegen.times")
def codegen_times(sources: Sources, file: str = CODEGEN) -> str:
    """Median per-QP time (us) per solver, formulation and path; "C" the solve timed inside C."""
    record = sources.json(file)
    rows = pd.DataFrame(record["result"]["times"])

    def cell(g: pd.DataFrame, path: str, c: bool = False) -> str:
        h = g[g["path"] == path]
        if h.empty:
            return "-"
        py = f"{h['python_median_us'].iloc[0]:.0f}"
        return f"{py} / {h['c_solve_median_us'].iloc[0]:.0f}" if c else py

    lines = ["| solver | formulation | qpsolvers | native | codegen (Python / C) | codegen-float32 (Python / C) "
             "| cvxpy |", "|---|---|---:|---:|---:|---:|---:|"]
    for (solver, form), g in rows.groupby(["solver", "formulation"], sort=False):
        lines.append(f"| {solver} | {form} | {cell(g, 'qpsolvers')} | {cell(g, 'native')} | "
                     f"{cell(g, 'codegen', True)} | {cell(g, 'codegen-float32', True)} | {cell(g, 'cvxpy')} |")
    solved = rows[rows["path"].str.startswith("codegen")]
    short = [f"{r.solver} {r.path} {r.formulation} ({r.solved:.0%})" for r in solved.itertuples() if r.solved < 1]
    return ("\n".join(lines) + f"\n\nFirst {record['result']['limit']} instances of each beam log "
            f"({load_note(record)}). Every C row solved all of them by our KKT check"
            + (f" except {', '.join(short)}" if short else "") + ".")


def _bytes(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{int(v)}"


@snippet("codegen.footprint")
def codegen_footprint(sources: Sources, file: str = CODEGEN) -> str:
    """Footprint, allocation after setup, C solve p99 and first-input error of each generated solver."""
    record = sources.json(file)
    lines = ["| solver | precision | formulation | code | static data | allocates after setup | C solve p99 us | "
             "median / max abs du0 |", "|---|---|---|---:|---:|---|---:|---:|"]
    for r in record["result"]["facts"]:
        alloc = "-" if r["allocates_after_setup"] is None else ("yes" if r["allocates_after_setup"] else "no")
        lines.append(f"| {r['solver']} | {r['precision']} | {r['formulation']} | {_bytes(r['code_size_bytes'])} | "
                     f"{_bytes(r['data_size_bytes'])} | {alloc} | {r['c_solve_p99_s'] * 1e6:.0f} | "
                     f"{r['du0_median_n']:.1g} / {r['du0_max_n']:.2g} |")
    return "\n".join(lines)


@snippet("codegen.closed_loop")
def codegen_closed_loop(sources: Sources, file: str = CODEGEN) -> str:
    """The beam walks with the C solvers in the loop."""
    record = sources.json(file)
    runs = record["result"]["closed_loop"]
    if not runs:
        return "not run"
    parts = []
    for r in runs:
        end = "survived" if r["survived"] else f"fell at {float(r['t_end_s']):.2f} s"
        parts.append(f"`{r['solver']}` {end} ({r['qp_failures']} QP failures)")
    return "; ".join(parts) + f" ({record['result']['duration_s']:g} s beam walk, dense)"


PERFORMANCE = "reports/performance"


def _scalars(result: Any, prefix: str = "", depth: int = 0) -> list[str]:
    """``key value`` of the numbers in a record's result, two levels deep at most."""
    out: list[str] = []
    if isinstance(result, dict) and depth < 2:
        for k, v in result.items():
            out += _scalars(v, f"{prefix}{k}.", depth + 1)
    elif isinstance(result, (int, float)) and not isinstance(result, bool):
        out.append(f"{prefix.rstrip('.')} {result:.4g}")
    elif isinstance(result, bool):
        out.append(f"{prefix.rstrip('.')} {'yes' if result else 'no'}")
    return out


@snippet("performance.records")
def performance_records(sources: Sources, folder: str = PERFORMANCE) -> str:
    """Every record in ``folder`` (``scripts/record.py``): its command, when and how loaded, and the
    numbers it printed."""
    files = sorted((sources.root / folder).glob("*.json")) if (sources.root / folder).is_dir() else []
    if not files:
        return (f"none yet in `{folder}/`: every figure of the earlier rounds went unrecorded, and each is to be "
                "re-measured on an idle machine with the command of its row.")
    lines = []
    for path in files:
        rel = str(path.relative_to(sources.root))
        record = sources.json(rel)
        numbers = "; ".join(_scalars(record["result"])[:12])
        missed = " **target missed** (exit 1);" if record.get("exit_status") else ""
        lines.append(f"- `{rel}`: `{' '.join(record['command'])}` ({load_note(record)}):{missed} {numbers}")
    return "\n".join(lines)


MUTATION = "reports/mutation.json"


@snippet("mutation.scores")
def mutation_scores(sources: Sources, file: str = MUTATION) -> str:
    """The mutation score per module (``scripts/mutation.py --json-out``)."""
    record = sources.json(file)
    lines = ["| module | file (functions) | tests | killed / mutants | score | survivors | measured |",
             "|---|---|---|---:|---:|---:|---|"]
    for r in record["result"]:
        functions = [f.strip("*").split("*")[-1].replace("__mutmut_", "") for f in r["functions"]]
        where = f"`{r['path']}`" + (f" ({', '.join(functions)})" if functions else "")
        files: dict[str, int] = {}
        for test in r["tests"]:
            files[test.split("::")[0]] = files.get(test.split("::")[0], 0) + 1
        tests = ", ".join(f"`{f}`" + (f" ({n} test{'s' if n > 1 else ''})" if any("::" in t for t in r["tests"]) else "")
                          for f, n in files.items())
        lines.append(f"| {r['module']} | {where} | {tests} | {r['killed']} / {r['total']} | "
                     f"{100.0 * r['score']:.1f} % | {r['survived']} | {r.get('finished_utc', '-')} |")
    return "\n".join(lines) + f"\n\n(Record: {provenance_note([record])}.)"
