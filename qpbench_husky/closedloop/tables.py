"""Markdown tables of closed-loop results: who stays up, the margins, and where the solver decides.

Layer: closedloop (pandas only; figures belong to the report layer). :func:`closed_loop_markdown`
turns a results DataFrame (:mod:`.results`) into one markdown document.

Survival is counted over seeds: "3/3" means all three perturbed starts kept the robot up. Margins
are medians over seeds. A *decisive case* under embedded latency is a slowdown S at which, for the
same formulation, at least one solver configuration survives (its max slowdown >= S) and another
one, which survives without latency, falls (its max slowdown < S).
"""

from __future__ import annotations

import math
from typing import Any

from .results import says_not_measurable

__all__ = ["closed_loop_markdown", "decisive_cases", "case_label"]

_CONFIG = ["solver", "profile", "formulation", "horizon", "mode"]


def _fmt(value: Any, digits: str = ".3g") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int,)) and not isinstance(value, bool):
        return str(value)
    return format(float(value), digits)


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _finite(value: Any) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def case_label(row: Any) -> str:
    """A closed-loop run's case with its parameters: scenario, push force, run length, thrust and,
    when emulated, latency (e.g. ``push 15 N, 3 s, no thrust``, ``beam 5 s, thrust, latency measured x12``)."""
    parts = [str(row["scenario"])]
    if row["scenario"] == "push":
        force = row.get("push_force_n")
        parts[0] += f" {float(force):g} N" if _finite(force) else " (scenario's default force)"
    # The planned length; results written before it was recorded give the simulated time of a run
    # that survived (a fall's planned length is then unknown).
    duration = row.get("planned_duration_s")
    if not _finite(duration) and bool(row.get("survived")):
        duration = row.get("duration_s")
    if _finite(duration):
        parts.append(f"{float(duration):g} s")
    parts.append("thrust" if bool(row["thrust"]) else "no thrust")
    latency = str(row.get("latency") or "off")
    if latency != "off":
        parts.append(f"latency {latency}" + (f" x{float(row['slowdown']):g}" if latency == "measured" else ""))
    return ", ".join(parts)


def _survival(df: Any) -> str:
    runs = df[df["experiment"] == "run"].copy()
    if runs.empty:
        return "No runs."
    runs["variant"] = runs.apply(lambda r: case_label(r.drop(["latency"])), axis=1)
    variants = sorted(runs["variant"].unique())
    header = ["solver", "profile", "form", "H", "mode", "latency"] + [f"{v}: up" for v in variants] + [
        "QP fails (mean)", "solve med / p99 ms", "du0 med / max N", "peak thrust N (max over runs)",
        "crashed/timeout"]
    rows = []
    for key, group in runs.groupby(_CONFIG + ["latency"], sort=True):
        line = [str(k) for k in key]
        for v in variants:
            g = group[group["variant"] == v]
            ok = g[g["status"] == "ok"]
            line.append(f"{int(ok['survived'].sum())}/{len(g)}" if len(g) else "-")
        ok = group[group["status"] == "ok"]
        line.append(_fmt(ok["qp_failures"].mean(), ".1f") if len(ok) else "-")
        line.append(f"{_fmt(ok['solve_time_median_s'].median() * 1e3)} / {_fmt(ok['solve_time_p99_s'].median() * 1e3)}"
                    if len(ok) else "-")
        line.append(f"{_fmt(ok['du0_median_n'].median())} / {_fmt(ok['du0_max_n'].max())}" if len(ok) else "-")
        peaks = [max(p) for p in ok["peak_thrust_n"] if p is not None and len(p)]
        line.append(_fmt(max(peaks), ".1f") if peaks else "-")
        line.append(str(int((group["status"] != "ok").sum())))
        rows.append(line)
    return _table(header, rows)


def _margins(df: Any) -> str:
    push = df[(df["experiment"] == "max_push") & (df["status"] == "ok")]
    slow = df[(df["experiment"] == "max_slowdown") & (df["status"] == "ok")]
    if push.empty and slow.empty:
        return "No margin experiments in these results."
    keys = sorted({tuple(r) for r in push[_CONFIG].values.tolist()} | {tuple(r) for r in slow[_CONFIG].values.tolist()})
    header = ["solver", "profile", "form", "H", "mode", "max push N, thrust", "max push N, no thrust", "max slowdown",
              "seeds"]
    rows = []
    for key in keys:
        def pick(frame: Any, key: tuple[Any, ...] = key) -> Any:
            mask = True
            for col, val in zip(_CONFIG, key):
                mask = mask & (frame[col] == val)
            return frame[mask]

        p, s = pick(push), pick(slow)
        on, off = p[p["thrust"]]["max_push_n"], p[~p["thrust"].astype(bool)]["max_push_n"]
        rows.append([*map(str, key), _fmt(on.median(), ".1f") if len(on) else "-",
                     _fmt(off.median(), ".1f") if len(off) else "-",
                     _fmt(s["max_slowdown"].median(), ".3g") if s["max_slowdown"].notna().any()
                     else ("not measurable" if says_not_measurable(s) else "-"),
                     str(max(len(p), len(s)))])
    return _table(header, rows)


def decisive_cases(df: Any) -> list[dict[str, Any]]:
    """Per formulation and horizon, the slowdown at which surviving configurations are split (see the module
    docstring): the median max slowdown of each configuration, and a slowdown S halfway (in log
    scale) between the smallest surviving margin above it and the largest failing margin below."""
    slow = df[(df["experiment"] == "max_slowdown") & (df["status"] == "ok")]
    cases = []
    for (formulation, horizon), group in slow.groupby(["formulation", "horizon"]):
        margins = {f"{r.solver} ({r.profile}, {r.mode})": r.max_slowdown
                   for r in group.groupby(["solver", "profile", "mode"])["max_slowdown"].median().reset_index().itertuples()}
        finite = {k: v for k, v in margins.items() if v == v and v is not None}
        if len(finite) < 2:
            continue
        values = sorted(set(finite.values()))
        # The widest gap between consecutive margins: S there separates the two groups most clearly.
        gaps = [(values[i + 1] / values[i], i) for i in range(len(values) - 1) if values[i] > 0]
        if not gaps:
            continue
        ratio, i = max(gaps)
        s = math.sqrt(values[i] * values[i + 1])
        cases.append({"formulation": formulation, "horizon": int(horizon), "slowdown": s,
                      "survive": sorted(k for k, v in finite.items() if v >= s),
                      "fall": sorted(k for k, v in finite.items() if v < s),
                      "no_margin": sorted(k for k, v in margins.items() if k not in finite),
                      "margins": finite})
    return cases


def closed_loop_markdown(df: Any, title: str = "Closed-loop results") -> str:
    """The results as a markdown document: survival per configuration, margins, decisive cases."""
    parts = [f"# {title}", "",
             "One row per solver configuration; `up` counts the seeds (perturbed starts) that kept the robot up. "
             "Solve times are in-loop wall times on the machine that ran the campaign; du0 is the first-input "
             "deviation from a high-accuracy reference solve of the same QP (N).", "",
             "## Survival", "", _survival(df), "", "## Margins (medians over seeds)", "", _margins(df), "",
             "## Where the solver choice decides survival under embedded latency", ""]
    cases = decisive_cases(df)
    if not cases:
        parts.append("No case found in these results: no formulation has two configurations with different "
                     "measured max slowdowns.")
    for case in cases:
        parts.append(f"- **{case['formulation']}, horizon {case['horizon']}**, slowdown S = {case['slowdown']:.3g} (measured latency = "
                     f"in-loop solve time here x S): stay up: {', '.join(case['survive']) or '-'}; fall: "
                     f"{', '.join(case['fall']) or '-'}. Max slowdowns: " + ", ".join(
                         f"{k} {v:.3g}" for k, v in sorted(case["margins"].items(), key=lambda kv: -kv[1])) + "."
                     + (f" Fall already without latency: {', '.join(case['no_margin'])}." if case["no_margin"] else ""))
    return "\n".join(parts) + "\n"
