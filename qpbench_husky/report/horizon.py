"""The report's horizon-and-condensing section: how the QP's shape (horizon H, formulation and block
size B) changes the solver ranking, the robot and the cost on the target (layer: report).

Results of several horizons are grouped by (formulation, block size, horizon). Per solver, its native
path where it was replayed (the set-up-once deployment), else qpsolvers; the main profile, cold. A
(solver, shape) point counts only where the solver solved every valid instance of that shape: a
median over the instances it happened to solve would flatter it. The other sections of the report
show one horizon (:func:`at_one_horizon`); this one compares them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..closedloop.results import says_not_measurable
from ..vocabulary import TARGET_PATH_PREFIX, block_size, is_formulation
from .document import Paragraph, Section, Table
from .figures import PERIOD_S, Figure, _color, _legend_below, _log_axis, _png, _subplots, main_profile
from .pick import PickRules, instance_times_s

__all__ = ["PAPER_HORIZON", "at_one_horizon", "horizons_of", "shapes", "size_curves", "leaders", "dense_pays",
           "slowdown_bounds",
           "closed_loop_quality", "target_counts", "solve_time_vs_size", "quality_vs_horizon", "target_vs_horizon",
           "horizon_section"]

#: The paper's horizon (steps): what the other sections show when results hold several.
PAPER_HORIZON = 5
_US = 1e6
_FORM_STYLE = {"dense": ("-", "o"), "sparse": ("--", "s")}
_SHAPE = ["formulation", "block_size", "horizon"]


def _form_style(formulation: str) -> tuple[str, str]:
    return _FORM_STYLE.get(formulation, (":", "^"))


def horizons_of(df: pd.DataFrame) -> list[int]:
    """The horizons (steps) the rows of ``df`` hold, ascending."""
    if df.empty or "horizon" not in df:
        return []
    return sorted(int(h) for h in df["horizon"].dropna().unique())


def at_one_horizon(df: pd.DataFrame) -> tuple[pd.DataFrame, int | None]:
    """The rows at the horizon the report's other sections show (the paper's 5 when present, else the
    shortest), rows of no known horizon kept; and that horizon, None when ``df`` holds at most one."""
    horizons = horizons_of(df)
    if len(horizons) < 2:
        return df, None
    shown = PAPER_HORIZON if PAPER_HORIZON in horizons else horizons[0]
    return df[df["horizon"].isna() | (df["horizon"] == shown)], shown


def _with_shape(df: pd.DataFrame) -> pd.DataFrame:
    """Rows of a known formulation and horizon with their block size (derived for older results)."""
    df = df[df["horizon"].notna() & df["formulation"].map(is_formulation)]
    derived = [block_size(f, int(h)) for f, h in zip(df["formulation"], df["horizon"])]
    given = df["block_size"] if "block_size" in df else pd.Series(np.nan, index=df.index)
    return df.assign(horizon=df["horizon"].astype(int),
                     block_size=given.fillna(pd.Series(derived, index=df.index, dtype=float)).astype(int))


def shapes(replay: pd.DataFrame) -> pd.DataFrame:
    """One row per (formulation, block size, horizon) replayed: instances and the QP's size (median and
    range of variables, equality and inequality rows)."""
    if replay.empty:
        return pd.DataFrame()
    inst = _with_shape(replay).drop_duplicates(["dataset", "instance_id"])
    if inst.empty:  # no MPC QP among them (imported problems carry no horizon)
        return pd.DataFrame()
    rows = []
    for key, g in inst.groupby(_SHAPE):
        rows.append({**dict(zip(_SHAPE, key)), "instances": len(g),
                     "variables": f"{int(g['n_var'].median())} ({int(g['n_var'].min())}-{int(g['n_var'].max())})",
                     "equality rows": int(g["n_eq"].median()), "inequality rows": int(g["n_ineq"].median())})
    return pd.DataFrame(rows).sort_values(["horizon", "block_size"], ascending=[True, False], ignore_index=True)


def size_curves(replay: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, path, formulation, block size, horizon): median variables, median and p99
    per-instance solve time (s) and whether every valid instance was solved (``complete``)."""
    if replay.empty:
        return pd.DataFrame()
    profile = main_profile(replay)
    sub = _with_shape(replay[(replay["profile"] == profile) & replay["path"].isin(["qpsolvers", "native"])
                             & (replay["outcome"] != "invalid-input")])
    if sub.empty:
        return pd.DataFrame()
    sub = sub[sub["mode"] == ("cold" if (sub["mode"] == "cold").any() else sub["mode"].iloc[0])]
    native = set(sub.loc[sub["path"] == "native", "solver"])
    sub = sub[sub["path"] == sub["solver"].map(lambda s: "native" if s in native else "qpsolvers")]
    rows = []
    for key, g in sub.groupby(["solver", "path", *_SHAPE]):
        t = instance_times_s(g[g["outcome"].isin(["solved", "inaccurate"])]).dropna().to_numpy()
        rows.append({**dict(zip(["solver", "path", *_SHAPE], key)), "n_var": float(g["n_var"].median()),
                     "instances": len(g), "solved": int((g["outcome"] == "solved").sum()),
                     "median_s": float(np.median(t)) if t.size else None,
                     "p99_s": float(np.quantile(t, 0.99)) if t.size else None})
    out = pd.DataFrame(rows)
    return out.assign(complete=(out["solved"] == out["instances"]) & out["median_s"].notna())


def _label(row: Any) -> str:
    return f"{row['solver']}{' (native)' if row['path'] == 'native' else ''} {row['formulation']}"


def leaders(curves: pd.DataFrame) -> pd.DataFrame:
    """Per horizon: the fastest and second-fastest configuration (solver, path, formulation) by median
    and the fastest by p99, among those that solved every instance; ``crossover`` marks a horizon whose
    fastest configuration differs from the previous horizon's."""
    done = curves[curves["complete"]] if not curves.empty else curves
    rows, previous = [], None
    for horizon, g in (done.groupby("horizon") if not done.empty else []):
        ranked = g.sort_values("median_s")
        first, second = ranked.iloc[0], ranked.iloc[1] if len(ranked) > 1 else None
        by_p99 = g.sort_values("p99_s").iloc[0]
        leader = _label(first)
        rows.append({"horizon": int(horizon), "fastest (median)": leader, "median us": round(first["median_s"] * _US, 1),
                     "runner-up": "-" if second is None else _label(second),
                     "runner-up / fastest": "-" if second is None else round(second["median_s"] / first["median_s"], 2),
                     "fastest (p99)": _label(by_p99), "p99 us": round(by_p99["p99_s"] * _US, 1),
                     "crossover": "-" if previous in (None, leader) else f"{leader} overtakes {previous}"})
        previous = leader
    return pd.DataFrame(rows)


def dense_pays(curves: pd.DataFrame) -> pd.DataFrame:
    """Per solver replayed in the dense and another formulation: at each horizon ``H=h`` its dense
    median over its best other formulation's ("0.43 vs sparse": dense takes 0.43 of the time; "dense
    fails" where dense missed instances the other formulation solved, "only dense" the reverse), and
    the horizon from which dense no longer pays (above 1, or failing where another formulation
    solves; a horizon that no formulation solves decides nothing)."""
    rows = []
    for solver, g in (curves.groupby("solver") if not curves.empty else []):
        dense = g[g["formulation"] == "dense"].set_index("horizon")
        other = g[(g["formulation"] != "dense") & g["complete"]]
        if dense.empty or g["formulation"].nunique() < 2:
            continue
        cells, stops = {}, None
        for h in sorted(set(dense.index) | set(other["horizon"])):
            best = other[other["horizon"] == h].sort_values("median_s").head(1)
            dense_ok = h in dense.index and bool(dense.loc[h, "complete"])
            if dense_ok and not best.empty:
                ratio = dense.loc[h, "median_s"] / best["median_s"].iloc[0]
                cells[f"H={h}"] = f"{ratio:.2f} vs {best['formulation'].iloc[0]}"
                paying = ratio <= 1.0
            elif not best.empty:
                cells[f"H={h}"], paying = f"dense fails, {best['formulation'].iloc[0]} solves", False
            else:  # "neither solves" says nothing of whether dense pays
                cells[f"H={h}"], paying = ("only dense solves" if dense_ok else "neither solves"), True
            if not paying and stops is None:
                stops = h
        rows.append({"solver": solver, **cells, "dense stops paying at": "-" if stops is None else f"H={stops}"})
    return pd.DataFrame(rows)


def slowdown_bounds(curves: pd.DataFrame, rules: PickRules | None = None) -> pd.DataFrame:
    """Per (solver, formulation), at each horizon ``H=h``: the largest CPU slowdown at which its p99
    solve still fits the period less the margin (the pick's time rule, :class:`~.pick.PickRules`;
    "-" where not every instance was solved)."""
    rules = rules or PickRules()
    if curves.empty:
        return pd.DataFrame()
    rows = []
    for (solver, path, formulation), g in curves.groupby(["solver", "path", "formulation"]):
        cells = {f"H={int(r.horizon)}": round(rules.budget_s / r.p99_s, 2) if r.complete and r.p99_s else "-"
                 for r in g.sort_values("horizon").itertuples()}
        rows.append({"solver": solver, "path": path, "formulation": formulation, **cells})
    return pd.DataFrame(rows).astype(object).fillna("-")  # "-" in float columns


def closed_loop_quality(loop: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, formulation, horizon) of the closed loop: survival of the runs, RMS lateral error of
    the beam walk (median over seeds, mm), peak thrust of the pushed walk with thrust (worst seed, N),
    max push survived with thrust and max slowdown (worst seed), and the slowdown at which the worst p99
    in-loop solve fills the period (from the runs, where no search was made)."""
    if loop.empty:
        return pd.DataFrame()
    loop = _with_shape(loop)
    if loop.empty:
        return pd.DataFrame()
    rows = []
    for key, g in loop.groupby(["solver", "formulation", "block_size", "horizon"]):
        runs = g[(g["experiment"] == "run") & (g["latency"] == "off")]
        up = (runs["status"] == "ok") & runs["survived"].fillna(False).astype(bool)
        beam = runs[(runs["scenario"] == "beam") & runs["thrust"].astype(bool)]
        push = runs[(runs["scenario"] == "push") & runs["thrust"].astype(bool)]
        searches = g[(g["experiment"] == "max_push") & g["thrust"].astype(bool)]
        slow = g[g["experiment"] == "max_slowdown"]
        p99 = runs["solve_time_p99_s"].max() if len(runs) else np.nan
        rows.append({
            "solver": key[0], "formulation": key[1], "block_size": int(key[2]), "horizon": int(key[3]),
            "runs": len(runs), "survived %": round(100.0 * up.mean(), 1) if len(runs) else None,
            "RMS lateral mm (beam)": round(1e3 * float(beam["rms_lateral_m"].median()), 3) if len(beam) else None,
            "peak thrust N (push)": round(float(max(max(v) for v in push["peak_thrust_n"])), 2) if len(push) else None,
            "max push N (thrust)": float(searches["max_push_n"].min()) if searches["max_push_n"].notna().any() else None,
            "max slowdown x": (float(slow["max_slowdown"].min()) if slow["max_slowdown"].notna().any()
                               else ("not measurable" if says_not_measurable(slow) else None)),
            "p99 slowdown bound x": round(float(runs["period_ms"].min()) * 1e-3 / p99, 2) if p99 > 0 else None})
    return pd.DataFrame(rows).sort_values(["formulation", "solver", "horizon"], ignore_index=True)


def target_counts(replay: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, target path, formulation, horizon) of the target rows: instructions per QP (median,
    p99), the target's time at its clock (high estimate, p99, ms) and the lowest clock that fits the
    p99 QP's high cycle estimate in the 10 ms period (MHz)."""
    if replay.empty or "target_instructions" not in replay:
        return pd.DataFrame()
    rows_in = replay[replay["path"].astype(str).str.startswith(TARGET_PATH_PREFIX) & replay["target_instructions"].notna()]
    if rows_in.empty:
        return pd.DataFrame()
    rows = []
    for key, g in _with_shape(rows_in).groupby(["solver", "path", "formulation", "horizon"]):
        n = g["target_instructions"].to_numpy(dtype=float)
        cycles = g["target_cycles_high"].to_numpy(dtype=float)
        rows.append({"solver": key[0], "target": key[1][len(TARGET_PATH_PREFIX):], "formulation": key[2],
                     "horizon": int(key[3]), "QPs": len(g), "solved": int((g["outcome"] == "solved").sum()),
                     "instructions median": int(np.median(n)), "instructions p99": int(np.quantile(n, 0.99)),
                     "p99 ms (high)": round(float(np.nanquantile(g["target_time_high_s"], 0.99)) * 1e3, 2),
                     "min clock MHz (p99, high)": round(float(np.nanquantile(cycles, 0.99)) / PERIOD_S / 1e6, 1)})
    return pd.DataFrame(rows)


def _form_color(formulation: str, formulations: list[str]) -> Any:
    """One colour per formulation, the same in every panel (dense, sparse, then each partial:B)."""
    import matplotlib

    order = ["dense", "sparse", *sorted(f for f in formulations if f not in ("dense", "sparse"))]
    return matplotlib.colormaps["tab10"](order.index(formulation) % 10 if formulation in order else 9)


def solve_time_vs_size(curves: pd.DataFrame) -> Figure | None:
    """Median (solid) and p99 (dashed) solve time against the QP's variables (log-log), one panel per
    solver with one line per formulation (the same axes in every panel), points where every instance
    was solved."""
    done = curves[curves["complete"]] if not curves.empty else curves
    if done.empty or done.groupby(["solver", "formulation"]).size().max() < 2:
        return None
    solvers = sorted(done["solver"].unique(), key=lambda s: done.loc[done["solver"] == s, "median_s"].min())
    formulations = sorted(done["formulation"].unique())
    ncols = 2
    nrows = -(-len(solvers) // ncols)
    fig, axes = _subplots(nrows, ncols, figsize=(7.5, 1.9 * nrows + 0.9), squeeze=False, sharex=True)
    fig.subplots_adjust(wspace=0.3)
    for ax in axes.ravel()[len(solvers):]:
        ax.set_visible(False)
    low, high = done["median_s"].min() * _US / 1.5, done["p99_s"].max() * _US * 1.5
    for ax, solver in zip(axes.ravel(), solvers):
        for formulation, g in done[done["solver"] == solver].groupby("formulation"):
            g = g.sort_values("n_var")
            color = _form_color(formulation, formulations)
            ax.plot(g["n_var"], g["median_s"] * _US, "-", marker=_form_style(formulation)[1], ms=3.5, lw=1.2,
                    color=color, label=formulation)
            ax.plot(g["n_var"], g["p99_s"] * _US, "--", lw=0.9, color=color)
        path = done.loc[done["solver"] == solver, "path"].iloc[0]
        ax.axhline(PERIOD_S * _US, ls=":", color="r", lw=1.0)
        _log_axis(ax, "x")
        _log_axis(ax, "y")
        ax.set_ylim(low, high)
        ax.set_title(solver + (" (native)" if path == "native" else ""), fontsize=9, pad=2)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, which="both")
    for column in range(ncols):  # x tick labels under the lowest visible panel of each column
        below = [ax for ax in axes[:, column] if ax.get_visible()]
        if below:
            below[-1].xaxis.set_tick_params(labelbottom=True)
    for ax in axes[:, 0]:
        ax.set_ylabel("time per QP [us]", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("variables (log)", fontsize=8)
    axes[0, 0].plot([], [], "k-", lw=1.2, label="median")
    axes[0, 0].plot([], [], "k--", lw=0.9, label="p99")
    axes[0, 0].plot([], [], ":", color="r", label="10 ms period")
    _legend_below(axes[0, 0], ncol=6)
    return Figure("horizon_solve_time_vs_size", "Solve time against QP size",
                  "Read each panel as one solver growing with the horizon (its points: H = 5, 10, 20, 40 in each "
                  "formulation, by the QP's variables); compare a panel's lines for where condensing pays, and "
                  "panels at the same height for the ranking. The panels share their axes; a missing point is a "
                  "shape the solver did not solve on every instance.", _png(fig))


def _horizon_axis(ax: Any, horizons: list[int]) -> None:
    _log_axis(ax, "x", base=2)
    ax.set_xticks(horizons, [str(h) for h in horizons])


def quality_vs_horizon(quality: pd.DataFrame) -> Figure | None:
    """Closed-loop quality against the horizon, one line per (solver, formulation): RMS lateral error,
    peak thrust under the push, max push survived with thrust, and the max slowdown (the search where
    made, else the p99 bound, hollow markers)."""
    if quality.empty or quality["horizon"].nunique() < 2:
        return None
    horizons = sorted(quality["horizon"].unique())
    fig, axes = _subplots(4, 1, figsize=(7.5, 10.5), sharex=True)
    panels = (("RMS lateral mm (beam)", "RMS lateral error, beam [mm]"),
              ("peak thrust N (push)", "peak thrust, push [N]"), ("max push N (thrust)", "max push survived [N]"),
              ("max slowdown x", "max slowdown [x] (log)"))
    for (solver, formulation), g in quality.groupby(["solver", "formulation"]):
        g = g.sort_values("horizon")
        ls, marker = _form_style(formulation)
        style = {"ls": ls, "marker": marker, "ms": 4, "lw": 1.1, "color": _color(solver)}
        for ax, (column, _) in zip(axes, panels):
            values = pd.to_numeric(g[column], errors="coerce")
            if column == "max slowdown x" and values.isna().all():
                ax.plot(g["horizon"], g["p99 slowdown bound x"], mfc="none", **style)
                continue
            ax.plot(g["horizon"], values, label=f"{solver} {formulation}" if column == panels[0][0] else None,
                    **style)
    axes[2].axhline(40.0, ls=":", color="r", lw=1, label="the paper's 40 N push")
    _log_axis(axes[3], "y")
    for ax, (_, ylabel) in zip(axes, panels):
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3, which="both")
    _horizon_axis(axes[3], horizons)
    axes[3].set_xlabel("MPC horizon [steps of 10 ms] (log2)")
    axes[0].set_title("closed-loop quality against the horizon", fontsize=10)
    _legend_below(axes[3], ncol=3)
    return Figure("horizon_closed_loop_quality", "Closed-loop quality against the horizon",
                  "Read whether a longer look-ahead tracks the beam better, needs less thrust or survives a larger "
                  "push (red: the paper's 40 N claim), and what it costs in CPU margin (bottom: hollow markers are "
                  "the p99 bound where no slowdown search was run).", _png(fig))


def target_vs_horizon(counts: pd.DataFrame) -> Figure | None:
    """Instructions per QP on the target against the horizon, median (solid) and p99 (dashed), one line
    per (solver, target, formulation)."""
    if counts.empty or counts["horizon"].nunique() < 2:
        return None
    fig, ax = _subplots(figsize=(7.5, 4.6))
    for (solver, target, formulation), g in counts.groupby(["solver", "target", "formulation"]):
        g = g.sort_values("horizon")
        _, marker = _form_style(formulation)
        color = _color(solver)
        ax.plot(g["horizon"], g["instructions median"], "-", marker=marker, color=color, ms=4,
                label=f"{solver} {target} {formulation}")
        ax.plot(g["horizon"], g["instructions p99"], "--", marker=marker, color=color, ms=3, mfc="none")
    _log_axis(ax, "y")
    _horizon_axis(ax, sorted(counts["horizon"].unique()))
    ax.set_xlabel("MPC horizon [steps] (log2)")
    ax.set_ylabel("instructions per QP (log)")
    ax.set_title("on the target: median (solid) and p99 (dashed) instructions per QP", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    _legend_below(ax, ncol=2)
    return Figure("horizon_target_instructions", "Instructions per QP on the target against the horizon",
                  "Read how the cost of one QP on the microcontroller grows with the look-ahead: exact counts, so "
                  "the curves do not depend on the machine's load.", _png(fig))


def horizon_section(replay: pd.DataFrame, loop: pd.DataFrame) -> Section:
    """The section (anchor ``horizon``) for every row of the results (all horizons)."""
    s = Section("horizon", "Horizon and condensing")
    table = shapes(replay)
    horizons = sorted(set(horizons_of(replay)) | set(horizons_of(loop)))
    if len(horizons) < 2:
        s.add(Paragraph("These results hold one MPC horizon" + (f" ({horizons[0]} steps)" if horizons else "")
                        + ": run a horizon sweep (`qpbench-husky campaign runners/horizon_sweep.toml`, or "
                        "`--horizons 5,10,20,40` of `closed-loop`) to compare horizons and block sizes."))
    s.add(Paragraph("Formulations: `dense` condenses the whole horizon into the inputs, `sparse` keeps every state, "
                    "`partial:B` condenses blocks of B steps and keeps each block's end state. Per solver its native "
                    "path where replayed, else qpsolvers; main profile, cold."))
    if not table.empty:
        s.add(Table(table, "The QPs replayed, per (formulation, block size, horizon): size as variables (median, "
                           "range over contact schedules) and constraint rows."))
    curves = size_curves(replay)
    s.add(solve_time_vs_size(curves))
    lead = leaders(curves)
    if not lead.empty:
        s.add(Table(lead, "Fastest configuration at each horizon (every instance solved), and where it changes."))
    pays = dense_pays(curves)
    if not pays.empty:
        s.add(Table(pays, "Dense median over the best other formulation's, per solver and horizon (below 1: "
                          "condensing pays)."))
    bounds = slowdown_bounds(curves)
    if not bounds.empty:
        budget = PickRules()
        s.add(Table(bounds, f"Largest CPU slowdown at which the p99 solve fits the {budget.period_ms:g} ms period "
                            f"less a {budget.margin:g} margin (the pick's time rule), per configuration and horizon."))
    quality = closed_loop_quality(loop)
    if not quality.empty:
        s.add(Table(quality, "Closed loop per (solver, formulation, horizon): runs survived, beam tracking, thrust "
                             "under the push, margins (worst seed)."))
        s.add(quality_vs_horizon(quality))
    counts = target_counts(replay)
    if not counts.empty:
        s.add(Table(counts, "On the target: instructions per QP, time at the part's clock and the lowest clock that "
                            "fits the p99 QP in the 10 ms period."))
        s.add(target_vs_horizon(counts))
    return s
