"""The report's tables, as pandas DataFrames ready to render (layer: report).

Every builder reads results DataFrames and returns a DataFrame whose columns carry their units
(``us``, ``N``); numbers are rounded here so Markdown and HTML show the same digits. Per-solver
runtime and accuracy figures come from :func:`qpbench_husky.bench.summary.summarize`, the one home of
those statistics.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..bench.summary import OUTCOMES, summarize
from ..closedloop.results import says_not_measurable
from ..closedloop.tables import case_label
from .pick import instance_times_s, no_solver_survived

__all__ = ["environment", "replay_summary", "success_rates", "runtimes", "accuracy", "warm_vs_cold",
           "qpsolvers_overhead", "closed_loop_summary", "failure_counts", "failure_examples", "sci"]

_US = 1e6


def sci(value: Any) -> str:
    """A residual or error in scientific notation; '-' when missing."""
    return "-" if value is None or (isinstance(value, float) and np.isnan(value)) else f"{float(value):.1e}"


def _us(value: float | None) -> float | None:
    return None if value is None or np.isnan(value) else round(float(value) * _US, 1)


def environment(sessions: list[tuple[str, dict[str, Any]]]) -> pd.DataFrame:
    """One row per distinct measuring environment: CPU, OS, Python, key package versions, commit."""
    rows = []
    for source, session in sessions:
        env = session.get("environment") or session.get("envinfo") or {}
        if not env:
            continue
        pk = env.get("packages", {}) or {}
        rows.append({"results": source.rstrip("/").split("/")[-1], "CPU": env.get("cpu_model"),
                     "cores": env.get("cpu_count"), "governor": env.get("cpu_governor"), "OS": env.get("os"),
                     "Python": env.get("python"), "qpsolvers": pk.get("qpsolvers"), "numpy": pk.get("numpy"),
                     "threads": ",".join(f"{v}" for v in (env.get("threads") or {}).values()),
                     # 1-minute load average when the session started (2 cores: above 1, other work ran)
                     "load": (env.get("load_average_1_5_15") or ["-"])[0],
                     "commit": (env.get("git_commit") or "-")[:12]})
    return pd.DataFrame(rows).drop_duplicates(ignore_index=True) if rows else pd.DataFrame()


def replay_summary(replay: pd.DataFrame) -> pd.DataFrame:
    """summarize() rows of every formulation, flattened to one DataFrame (times in seconds)."""
    if replay.empty:
        return pd.DataFrame()
    form = replay["formulation"].fillna("unknown")
    rows = []
    for name in sorted(form.unique()):
        for r in summarize(replay[form == name]):
            rt = r.pop("runtime_s")
            rows.append({"formulation": name, **r, **{f"t_{k}": v for k, v in rt.items()}})
    return pd.DataFrame(rows)


def success_rates(summary: pd.DataFrame) -> pd.DataFrame:
    """Share of valid instances solved (%), one column per profile, rows (formulation, solver, path, mode)."""
    if summary.empty:
        return pd.DataFrame()
    table = summary.assign(rate=(summary["success_rate"] * 100).round(1)).pivot_table(
        index=["formulation", "solver", "path", "mode"], columns="profile", values="rate", aggfunc="first")
    table.columns = [f"{c} solved %" for c in table.columns]
    return table.reset_index()


def runtimes(summary: pd.DataFrame) -> pd.DataFrame:
    """Median, p99, max (us) and the shifted geometric mean relative to the best of its group
    (same formulation, profile and mode)."""
    if summary.empty:
        return pd.DataFrame()
    df = summary.copy()
    best = df.groupby(["formulation", "profile", "mode"])["t_shifted_geometric_mean"].transform("min")
    out = pd.DataFrame({
        "formulation": df["formulation"], "profile": df["profile"], "mode": df["mode"], "solver": df["solver"],
        "path": df["path"],
        # Out of the valid instances: invalid ones never reached a solver.
        "solved": [f"{o['solved']}/{n - o['invalid-input']}" for o, n in zip(df["outcomes"], df["n_cells"])],
        "median us": df["t_median"].map(_us), "p99 us": df["t_p99"].map(_us), "max us": df["t_max"].map(_us),
        "sgm us": df["t_shifted_geometric_mean"].map(_us),
        "sgm / best": (df["t_shifted_geometric_mean"] / best).round(2)})
    return out.sort_values(["formulation", "profile", "mode", "sgm / best"], ignore_index=True)


def accuracy(summary: pd.DataFrame) -> pd.DataFrame:
    """Largest residuals, cost error and first-input error per configuration."""
    if summary.empty:
        return pd.DataFrame()
    out = summary[["formulation", "profile", "mode", "solver", "path"]].copy()
    out["max primal res"] = summary["primal_residual_max"].map(sci)
    out["max dual res"] = summary["dual_residual_max"].map(sci)
    out["max gap"] = summary["duality_gap_max"].map(sci)
    out["max |cost err|"] = summary["cost_error_max"].map(sci)
    out["median |du0| N"] = summary["first_input_error_n_median"].map(sci)
    out["max |du0| N"] = summary["first_input_error_n_max"].map(sci)
    return out.sort_values(["formulation", "profile", "mode", "solver", "path"], ignore_index=True)


def warm_vs_cold(summary: pd.DataFrame) -> pd.DataFrame:
    """Median and p99 (us) cold against warm (previous solution shifted), and their ratio."""
    if summary.empty or not {"cold", "warm"} <= set(summary["mode"]):
        return pd.DataFrame()
    key = ["formulation", "profile", "solver", "path"]
    cold = summary[summary["mode"] == "cold"].set_index(key)
    warm = summary[summary["mode"] == "warm"].set_index(key)
    both = cold.index.intersection(warm.index)
    out = pd.DataFrame({
        "cold median us": cold.loc[both, "t_median"].map(_us), "warm median us": warm.loc[both, "t_median"].map(_us),
        "warm / cold median": (warm.loc[both, "t_median"] / cold.loc[both, "t_median"]).round(2),
        "cold p99 us": cold.loc[both, "t_p99"].map(_us), "warm p99 us": warm.loc[both, "t_p99"].map(_us),
        "cold solved %": (cold.loc[both, "success_rate"] * 100).round(1),
        "warm solved %": (warm.loc[both, "success_rate"] * 100).round(1)})
    return out.reset_index().sort_values(key, ignore_index=True)


def qpsolvers_overhead(replay: pd.DataFrame) -> pd.DataFrame:
    """Per solver with both paths: median per-instance time through ``qpsolvers.solve_problem``
    against the native stateful API, on the instances both answered."""
    if replay.empty or not {"qpsolvers", "native"} <= set(replay["path"]):
        return pd.DataFrame()
    answered = replay[replay["outcome"].isin(["solved", "inaccurate"])]
    answered = answered.assign(t=instance_times_s(answered), formulation=answered["formulation"].fillna("unknown"))
    key = ["formulation", "profile", "mode", "solver"]
    rows = []
    for k, g in answered.groupby(key):
        wide = g.pivot_table(index=["dataset", "instance_id"], columns="path", values="t", aggfunc="first")
        if not {"qpsolvers", "native"} <= set(wide.columns):
            continue
        wide = wide[["qpsolvers", "native"]].dropna()
        if wide.empty:
            continue
        q, n = float(wide["qpsolvers"].median()), float(wide["native"].median())
        rows.append({**dict(zip(key, k)), "instances": len(wide), "qpsolvers median us": _us(q),
                     "native median us": _us(n), "overhead us": _us(q - n), "qpsolvers / native": round(q / n, 2)})
    return pd.DataFrame(rows)


def _min(rows: pd.DataFrame, col: str) -> float | None:
    v = rows[col].dropna() if col in rows else pd.Series(dtype=float)
    return None if v.empty else round(float(v.min()), 2)


def _sum(rows: pd.DataFrame, col: str) -> int | None:
    return int(rows[col].fillna(0).sum()) if col in rows and len(rows) else None


def closed_loop_summary(loop: pd.DataFrame) -> pd.DataFrame:
    """Per closed-loop configuration: its benchmark runs (searches apart), survival rate over them,
    the cases it fell in (``*``: no configuration survived that case, so the pick does not count it),
    deadline misses, QP failures, solve times, max push survived with and without thrust, max
    slowdown survived. Processor-in-the-loop runs (a target latency: the C build on an emulated
    core) are the section "On the target"'s."""
    if not loop.empty and "latency" in loop:
        loop = loop[~loop["latency"].astype(str).str.startswith("target:")]
    if loop.empty:
        return pd.DataFrame()
    key = ["solver", "profile", "formulation", "mode"]
    all_runs = loop[loop["experiment"] == "run"]
    nobody = no_solver_survived(all_runs) if len(all_runs) else pd.Series(dtype=bool)
    rows = []
    for k, g in loop.groupby(key, dropna=False):
        runs = g[g["experiment"] == "run"]
        up = (runs["status"] == "ok") & runs["survived"].fillna(False).astype(bool)
        push = g[g["experiment"] == "max_push"]
        slow = g[g["experiment"] == "max_slowdown"]
        not_counted = nobody.reindex(runs.index, fill_value=False)
        fell = sorted({case_label(r) + ("*" if not_counted[i] else "") for i, r in runs[~up].iterrows()})
        rows.append({**dict(zip(key, k)), "runs": len(runs),
                     "survived %": round(100.0 * up.mean(), 1) if len(runs) else None,
                     "fell in": "; ".join(fell) or "-", "no solver up": int(not_counted.sum()),
                     "deadline misses": _sum(runs, "deadline_misses"), "QP failures": _sum(runs, "qp_failures"),
                     "solve p99 us": _us(runs["solve_time_p99_s"].max()) if "solve_time_p99_s" in runs and len(runs)
                     else None,
                     "solve max us": _us(runs["solve_time_max_s"].max()) if "solve_time_max_s" in runs and len(runs)
                     else None,
                     "max push N (thrust)": _min(push[push["thrust"].astype(bool)], "max_push_n"),
                     "max push N (no thrust)": _min(push[~push["thrust"].astype(bool)], "max_push_n"),
                     "max slowdown x": _min(slow, "max_slowdown") if not says_not_measurable(slow) or
                     slow["max_slowdown"].notna().any() else "not measurable"})
    return pd.DataFrame(rows)


def failure_counts(replay: pd.DataFrame, loop: pd.DataFrame) -> pd.DataFrame:
    """Counts of every outcome other than ``solved`` per (solver, path), plus closed-loop falls,
    crashes and timeouts per solver."""
    rows = []
    if not replay.empty:
        for (solver, path), g in replay.groupby(["solver", "path"]):
            counts = g["outcome"].value_counts()
            rows.append({"solver": solver, "where": f"replay, {path}", "cells": len(g),
                         **{o: int(counts.get(o, 0)) for o in OUTCOMES if o != "solved"}})
    if not loop.empty:
        for solver, g in loop[loop["experiment"] == "run"].groupby("solver"):
            rows.append({"solver": solver, "where": "closed loop", "cells": len(g),
                         "fell": int(((g["status"] == "ok") & ~g["survived"].fillna(False).astype(bool)).sum()),
                         "crashed": int((g["status"] == "crashed").sum()),
                         "timeout": int((g["status"] == "timeout").sum())})
    if not rows:
        return pd.DataFrame()
    return pd.DataFrame(rows).fillna(0).astype({c: int for c in ("cells",)})


def failure_examples(replay: pd.DataFrame, loop: pd.DataFrame) -> pd.DataFrame:
    """One example per failure kind, with its count: which instance (or run), which solver, and what
    the solver or our check said."""
    rows = []
    if not replay.empty:
        bad = replay[replay["outcome"] != "solved"]
        for outcome in [o for o in OUTCOMES if o in set(bad["outcome"])]:
            g = bad[bad["outcome"] == outcome]
            ex = g.iloc[0]
            detail = next((str(ex[c]) for c in ("error", "validation_errors", "status_text")
                           if isinstance(ex.get(c), str) and ex.get(c)), "")
            if outcome == "inaccurate":
                detail = (f"primal {sci(ex['primal_residual'])}, dual {sci(ex['dual_residual'])}, gap "
                          f"{sci(ex['duality_gap'])} vs tolerance {sci(ex['tolerance'])}; {detail}").rstrip("; ")
            rows.append({"kind": outcome, "count": len(g),
                         "example": f"{str(ex['dataset']).rstrip('/').split('/')[-1]} {ex['instance_id']}",
                         "solver": f"{ex['solver']} ({ex['path']}, {ex['profile']}, {ex['mode']})",
                         "detail": detail[:160]})
    if not loop.empty:
        runs = loop[loop["experiment"] == "run"]
        fell = runs[(runs["status"] == "ok") & ~runs["survived"].fillna(False).astype(bool)]
        for kind, g in (("closed loop: fell", fell), ("closed loop: crashed", runs[runs["status"] == "crashed"]),
                        ("closed loop: timeout", runs[runs["status"] == "timeout"])):
            if g.empty:
                continue
            ex = g.iloc[0]
            where = f"{case_label(ex)}, seed {int(ex['seed'])}"
            detail = str(ex.get("fail_reason") if kind.endswith("fell") else ex.get("error"))
            if kind.endswith("fell") and pd.notna(ex.get("t_fail_s")):
                detail = f"at {float(ex['t_fail_s']):.2f} s: {detail}"
            rows.append({"kind": kind, "count": len(g), "example": where,
                         "solver": f"{ex['solver']} ({ex['formulation']}, {ex['mode']})", "detail": detail[:160]})
    return pd.DataFrame(rows)
