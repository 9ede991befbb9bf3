"""The report's figures, drawn from replay and closed-loop results (layer: report).

Each builder takes results DataFrames and returns a :class:`Figure` (PNG bytes, a title and a
one-line caption saying what to read from it), or None when the results hold nothing to draw.
Units are in every axis label; times in microseconds, forces in newtons, angles in radians.
matplotlib draws on its Agg canvas through :class:`matplotlib.figure.Figure` directly: pyplot (its
figure manager, backends and widgets) is never imported, and nothing is written to disk here.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure as MplFigure
from matplotlib.ticker import FuncFormatter, NullFormatter

from .pick import instance_times_s

__all__ = ["Figure", "runtime_ecdf", "performance_profile", "solve_time_along_trajectory", "accuracy_runtime_pareto",
           "closed_loop_trajectories", "push_with_without_thrust", "max_push_bars", "max_slowdown_bars",
           "main_profile", "PERIOD_S"]

#: The MPC's control period (100 Hz), marked on runtime axes.
PERIOD_S = 0.01
_US = 1e6
_DPI = 100
_WIDTH_IN = 7.5


@dataclass(frozen=True)
class Figure:
    """A drawn figure: ``name`` (file stem, anchor), ``title``, one-line ``caption``, ``png`` bytes."""

    name: str
    title: str
    caption: str
    png: bytes


#: Fixed margins around the axes, inches. A computed layout (matplotlib's constrained one) measures
#: every text of a figure in an extra pass, about half of the report's drawing time; these figures
#: are all one column of panels of known labels, so fixed margins hold them.
_LEFT_IN, _RIGHT_IN, _TOP_IN, _BOTTOM_IN = 1.0, 0.2, 0.35, 0.6
#: Between stacked panels, inches: with a shared x axis only the next title; else tick labels and
#: the x label too.
_GAP_SHARED_IN, _GAP_IN = 0.35, 0.95


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], squeeze: bool = True,
              sharex: bool = False, bottom_in: float = _BOTTOM_IN) -> tuple[MplFigure, Any]:
    """A figure on an Agg canvas and its axes (as ``plt.subplots``), laid out with fixed margins;
    ``bottom_in`` is the room under the lowest axes for tick labels and the x label."""
    fig = MplFigure(figsize=figsize)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=squeeze, sharex=sharex)
    _place(fig, nrows, _GAP_SHARED_IN if sharex else _GAP_IN, bottom_in)
    return fig, axes


def _place(fig: MplFigure, nrows: int, gap_in: float, bottom_in: float) -> None:
    width_in, height_in = fig.get_size_inches()
    axis_in = (height_in - _TOP_IN - bottom_in - (nrows - 1) * gap_in) / nrows
    fig.subplots_adjust(left=_LEFT_IN / width_in, right=1.0 - _RIGHT_IN / width_in, top=1.0 - _TOP_IN / height_in,
                        bottom=bottom_in / height_in, hspace=gap_in / axis_in if nrows > 1 else 0.2)


def _png(fig: MplFigure) -> bytes:
    buf = io.BytesIO()
    # Fixed margins (see _subplots): one draw, no layout pass, no tight bounding box.
    fig.savefig(buf, format="png", dpi=_DPI)
    return buf.getvalue()


def main_profile(replay: pd.DataFrame) -> str:
    """The profile the figures show: ``default`` when replayed, else the most replayed one."""
    profiles = replay["profile"].value_counts()
    return "default" if "default" in profiles.index else str(profiles.index[0])


def _cold(replay: pd.DataFrame) -> tuple[pd.DataFrame, str, str]:
    """Valid cells of the main profile in cold mode (warm when no cold run exists)."""
    profile = main_profile(replay)
    sub = replay[(replay["profile"] == profile) & (replay["outcome"] != "invalid-input")]
    mode = "cold" if (sub["mode"] == "cold").any() else str(sub["mode"].iloc[0])
    sub = sub[sub["mode"] == mode]
    return sub.assign(formulation=sub["formulation"].fillna("unknown")), profile, mode


def _label(solver: str, path: str) -> str:
    return solver if path == "qpsolvers" else f"{solver} ({path})"


#: One colour per solver in every figure (tab10 has ten; solvers beyond reuse them with a new marker).
_SOLVER_ORDER = ("clarabel", "daqp", "highs", "osqp", "piqp", "proxqp", "quadprog", "scs")


def _color(solver: str) -> tuple[float, ...]:
    k = _SOLVER_ORDER.index(solver) if solver in _SOLVER_ORDER else len(_SOLVER_ORDER) + abs(hash(solver)) % 2
    return matplotlib.colormaps["tab10"](k % 10)


def _style(solver: str, path: str) -> dict:
    """Colour by solver, line style by path (qpsolvers solid, native dashed, generated C dotted)."""
    ls = {"qpsolvers": "-", "native": "--"}.get(path, ":")
    return {"color": _color(solver), "ls": ls}


def _legend_below(ax: Axes, ncol: int = 4) -> None:
    """One legend under the figure, which grows by its height: the lines would hide data inside the
    axes, and a phone-width image has no room beside them."""
    fig = ax.get_figure(root=True)
    assert isinstance(fig, MplFigure)
    seen: dict[str, Any] = {}
    for axes in fig.axes:  # every panel's entries, once each
        for handle, label in zip(*axes.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    # About 150 characters of 7-point text fit across the figure: fewer columns for long labels.
    longest = max((len(label) for label in seen), default=1)
    ncol = max(1, min(ncol, 150 // (longest + 8)))
    rows = -(-len(seen) // ncol)
    legend_in = 0.16 * rows + 0.05
    # Where the panels are now, in inches, to keep them as they are above the added room.
    width_in, height_in = fig.get_size_inches()
    pars = fig.subplotpars
    nrows = len(fig.axes)
    axis_in = (pars.top - pars.bottom) * height_in / (nrows + (nrows - 1) * pars.hspace) if nrows > 1 else 0.0
    fig.set_size_inches(width_in, height_in + legend_in)
    _place(fig, max(nrows, 1), pars.hspace * axis_in, pars.bottom * height_in + legend_in)
    fig.legend(list(seen.values()), list(seen), fontsize=7, ncol=ncol, loc="lower center",
               bbox_to_anchor=(0.5, 0.05 / (height_in + legend_in)), frameon=False)


def _log_axis(ax: Axes, which: str, base: float = 10.0) -> None:
    """A log scale labelled 1, 10, 100, 1e+06... in plain text: matplotlib's default 10^k labels go
    through its TeX-like math parser, a noticeable share of drawing a small figure."""
    (ax.set_xscale if which == "x" else ax.set_yscale)("log", base=base)
    axis = ax.xaxis if which == "x" else ax.yaxis
    axis.set_major_formatter(FuncFormatter(lambda value, _pos: f"{value:g}"))
    axis.set_minor_formatter(NullFormatter())


def _period_line(ax: Axes, vertical: bool = True) -> None:
    (ax.axvline if vertical else ax.axhline)(PERIOD_S * _US, ls=":", color="r", lw=1.2, label="10 ms period")


def runtime_ecdf(replay: pd.DataFrame) -> Figure | None:
    """ECDF of per-instance solve times per (solver, path), log x, the 10 ms period marked."""
    if replay.empty:
        return None
    sub, profile, mode = _cold(replay)
    forms = sorted(sub["formulation"].unique())
    fig, axes = _subplots(len(forms), 1, figsize=(_WIDTH_IN, 4.4 * len(forms)),
                             squeeze=False)
    for ax, form in zip(axes[:, 0], forms):
        cells = sub[sub["formulation"] == form]
        for (solver, path), g in sorted(cells.groupby(["solver", "path"])):
            t = instance_times_s(g[g["outcome"].isin(["solved", "inaccurate"])]).dropna().to_numpy() * _US
            if t.size == 0:
                continue
            t.sort()
            # Normalised by every valid instance: a solver that fails some tops out below 1.
            ax.step(t, np.arange(1, t.size + 1) / len(g), where="post", lw=1.3, label=_label(solver, path),
                    **_style(solver, path))
        _period_line(ax)
        _log_axis(ax, "x")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("per-instance solve time [us] (log)")
        ax.set_ylabel("fraction of instances")
        ax.set_title(f"{form} formulation, profile {profile}, {mode}", fontsize=10)
        ax.grid(alpha=0.3, which="both")
    _legend_below(axes[0, 0])
    return Figure("runtime_ecdf", "Runtime ECDF per solver",
                  "Read how many instances each solver finishes within a time: curves further left are faster, a "
                  "curve that stays below 1 failed on some instances, and everything must sit left of the red "
                  "10 ms line.", _png(fig))


def performance_profile(replay: pd.DataFrame) -> Figure | None:
    """Dolan-More performance profile over (solver, path): fraction of instances solved within
    tau times the best solver's time, tau on a log2 axis; unsolved instances never count."""
    if replay.empty:
        return None
    sub, profile, mode = _cold(replay)
    sub = sub.assign(config=list(zip(sub["solver"], sub["path"])),
                     t=instance_times_s(sub).where(sub["outcome"] == "solved"))
    forms = sorted(sub["formulation"].unique())
    fig, axes = _subplots(len(forms), 1, figsize=(_WIDTH_IN, 4.4 * len(forms)),
                             squeeze=False)
    drawn = False
    for ax, form in zip(axes[:, 0], forms):
        table = sub[sub["formulation"] == form].pivot_table(index=["dataset", "instance_id"], columns="config",
                                                            values="t", aggfunc="first", dropna=False)
        best = table.min(axis=1)
        ratios = table.div(best, axis=0)
        finite = ratios.to_numpy()[np.isfinite(ratios.to_numpy())]
        if finite.size == 0:
            continue
        drawn = True
        tau = np.logspace(0, np.log2(max(2.0, finite.max() * 1.05)), 200, base=2.0)
        for config in ratios.columns:
            r = ratios[config].to_numpy()
            ax.step(tau, [(r <= x).sum() / len(r) for x in tau], where="post", lw=1.3, label=_label(*config),
                    **_style(*config))
        _log_axis(ax, "x", base=2)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("tau: solve time / best solver's time on the instance [-] (log2)")
        ax.set_ylabel("fraction solved within tau")
        ax.set_title(f"{form} formulation, profile {profile}, {mode}", fontsize=10)
        ax.grid(alpha=0.3, which="both")
    _legend_below(axes[0, 0])
    if not drawn:
        return None
    return Figure("performance_profile", "Dolan-More performance profile",
                  "Read the value at tau = 1 as how often a solver is the fastest, and how quickly a curve reaches "
                  "its plateau as how far behind the best it is when it is not; the plateau height is its success "
                  "rate.", _png(fig))


def solve_time_along_trajectory(replay: pd.DataFrame) -> Figure | None:
    """Solve time against simulated time for the longest replayed run, contact switches marked."""
    if replay.empty or "t_s" not in replay or replay["t_s"].isna().all():
        return None
    sub, profile, mode = _cold(replay)
    sizes = sub.groupby("dataset")["instance_id"].nunique()
    dataset = str(sizes.idxmax())
    cells = sub[sub["dataset"] == dataset].sort_values("t_s")
    fig, ax = _subplots(figsize=(_WIDTH_IN, 4.2))
    answered = cells[cells["outcome"].isin(["solved", "inaccurate"])]
    answered = answered.assign(t=instance_times_s(answered))
    # One line per solver (its faster path) keeps the figure readable.
    fastest = answered.groupby(["solver", "path"])["t"].median().reset_index().sort_values("t").drop_duplicates("solver")
    for solver, path in sorted(zip(fastest["solver"], fastest["path"])):
        ok = answered[(answered["solver"] == solver) & (answered["path"] == path)]
        ax.plot(ok["t_s"], ok["t"] * _US, ".-", ms=2.5, lw=0.8, label=_label(solver, path), color=_color(solver))
    steps = cells.drop_duplicates("instance_id").sort_values("t_s")
    masks = steps["contact_mask"].astype(str).to_numpy()
    switches = steps["t_s"].to_numpy()[1:][masks[1:] != masks[:-1]]
    for k, t in enumerate(switches):
        ax.axvline(t, color="0.6", lw=0.6, ls="--", label="contact switch" if k == 0 else None)
    _period_line(ax, vertical=False)
    _log_axis(ax, "y")
    ax.set_xlabel("simulated time of the MPC step [s]")
    ax.set_ylabel("solve time [us] (log)")
    ax.set_title(f"{dataset.rstrip('/').split('/')[-1]}, profile {profile}, {mode} (each solver's faster path)",
                 fontsize=10)
    ax.grid(alpha=0.3, which="both")
    _legend_below(ax)
    return Figure("solve_time_trajectory", "Solve time along the trajectory",
                  "Read whether solve times jump at contact switches (dashed lines, where the QP's structure "
                  "changes) and how close the slowest steps come to the red 10 ms line.", _png(fig))


def accuracy_runtime_pareto(replay: pd.DataFrame) -> Figure | None:
    """Median solve time against the largest first-input error per configuration, the Pareto front
    (no other configuration both faster and more accurate) drawn as a line."""
    if replay.empty or replay["first_input_error_n"].isna().all():
        return None
    answered = replay[replay["outcome"].isin(["solved", "inaccurate"])]
    answered = answered.assign(t=instance_times_s(answered))
    points = answered.groupby(["solver", "path", "profile", "mode"]).agg(
        t=("t", "median"), du0=("first_input_error_n", "max")).dropna().reset_index()
    if points.empty:
        return None
    points["du0"] = points["du0"].clip(lower=1e-12)  # exact answers still show on a log axis
    fig, ax = _subplots(figsize=(_WIDTH_IN, 4.8))
    markers = dict(zip(sorted(points["profile"].unique()), "osD^v"))
    for (solver, profile), g in points.groupby(["solver", "profile"]):
        ax.scatter(g["t"] * _US, g["du0"], marker=markers[profile], s=28, color=_color(solver), alpha=0.85)
    # Legend: colour = solver, marker = profile.
    for solver in sorted(points["solver"].unique()):
        ax.scatter([], [], color=_color(solver), marker="o", label=solver)
    for profile, marker in markers.items():
        ax.scatter([], [], color="0.4", marker=marker, label=f"profile {profile}")
    order = points.sort_values(["t", "du0"])
    front, best = [], np.inf
    for _, row in order.iterrows():
        if row["du0"] < best:
            front.append(row)
            best = row["du0"]
    front_df = pd.DataFrame(front)
    ax.plot(front_df["t"] * _US, front_df["du0"], "k--", lw=1, label="Pareto front")
    ax.axhline(1.0, color="r", ls=":", lw=1, label="|du0| = 1 N (pick bound)")
    _log_axis(ax, "x")
    _log_axis(ax, "y")
    ax.set_xlabel("median solve time [us] (log)")
    ax.set_ylabel("max |du0| over instances [N] (log)")
    ax.grid(alpha=0.3, which="both")
    _legend_below(ax, ncol=5)
    return Figure("accuracy_runtime_pareto", "Accuracy against runtime",
                  "Read the dashed Pareto front: each configuration on it is the fastest for its accuracy; "
                  "points above the red 1 N line give first inputs too far off to fly.", _png(fig))


def _runs(loop: pd.DataFrame) -> pd.DataFrame:
    if loop.empty or "trace_t_s" not in loop:
        return pd.DataFrame()
    runs = loop[(loop["experiment"] == "run") & (loop["status"] == "ok")]
    return runs[runs["trace_t_s"].map(lambda v: v is not None and len(v) > 0)]


def _run_label(row: pd.Series, varying: list[str]) -> str:
    text = " ".join([str(row["solver"]), *(str(row[c]) for c in varying)])
    if not row["survived"]:
        text += f" (fell at {float(row['t_fail_s']):.2f} s)" if pd.notna(row.get("t_fail_s")) else " (fell)"
    return text


def closed_loop_trajectories(loop: pd.DataFrame) -> list[Figure]:
    """Per scenario: lateral position, roll and total thrust of every solver's run overlaid (one
    seed, thrust on, no emulated latency where such a run exists)."""
    runs = _runs(loop)
    out: list[Figure] = []
    if runs.empty:
        return out
    for scenario in sorted(runs["scenario"].unique()):
        sc = runs[runs["scenario"] == scenario]
        sc = sc[sc["thrust"].astype(bool)] if sc["thrust"].astype(bool).any() else sc
        sc = sc[sc["latency"] == "off"] if (sc["latency"] == "off").any() else sc
        sc = sc[sc["seed"] == sc["seed"].min()]
        if "push_force_n" in sc and sc["push_force_n"].notna().any():
            sc = sc[sc["push_force_n"] == sc["push_force_n"].max()]
        # Name only the configuration columns that differ between the overlaid runs.
        varying = [c for c in ("formulation", "mode", "profile") if sc[c].nunique() > 1]
        fig, axes = _subplots(3, 1, figsize=(_WIDTH_IN, 7.2), sharex=True)
        for _, row in sc.sort_values("solver").iterrows():
            label = _run_label(row, varying)
            style = {"lw": 1.1, "label": label, "color": _color(str(row["solver"])),
                     "ls": "--" if row["formulation"] == "sparse" else "-"}
            axes[0].plot(row["trace_t_s"], row["trace_y_m"], **style)
            axes[1].plot(row["trace_t_s"], row["trace_roll_rad"], **style)
            axes[2].plot(row["trace_t_s"], row["trace_thrust_total_n"], **style)
        axes[0].set_ylabel("lateral position y [m]")
        axes[1].set_ylabel("roll [rad]")
        axes[2].set_ylabel("total thrust [N]")
        axes[2].set_xlabel("time [s]")
        push = ""
        if "push_force_n" in sc and sc["push_force_n"].notna().any():
            push = f", push {float(sc['push_force_n'].iloc[0]):g} N"
        axes[0].set_title(f"{scenario}{push}, thrust on, seed {int(sc['seed'].iloc[0])}", fontsize=10)
        for ax in axes:
            ax.grid(alpha=0.3)
        _legend_below(axes[2])
        out.append(Figure(f"closed_loop_{scenario}", f"Closed-loop trajectories: {scenario}",
                          f"Read whether the solvers' {scenario} runs coincide (same robot behaviour) and which one "
                          "leaves the pack: drift in y, growing roll, or thrust saturation mark the weaker answers.",
                          _png(fig)))
    return out


def push_with_without_thrust(loop: pd.DataFrame) -> Figure | None:
    """The paper's comparison: the same push with thrust on and off (one solver, one seed)."""
    runs = _runs(loop)
    if runs.empty:
        return None
    push = runs[runs["scenario"] == "push"]
    pairs = push.groupby(["solver", "formulation", "mode", "profile", "seed", "push_force_n", "latency"],
                         dropna=False)["thrust"].nunique()
    pairs = pairs[pairs == 2]
    if pairs.empty:
        return None
    # Prefer quadprog, the controller's default solver; otherwise the first pair.
    keys = sorted(pairs.index, key=lambda k: (k[0] != "quadprog", str(k)))
    key = keys[0]
    mask = np.ones(len(push), dtype=bool)
    for col, value in zip(pairs.index.names, key):
        mask &= (push[col].isna() if pd.isna(value) else push[col] == value).to_numpy()
    pair = push[mask]
    fig, axes = _subplots(3, 1, figsize=(_WIDTH_IN, 7.2), sharex=True)
    for _, row in pair.sort_values("thrust", ascending=False).iterrows():
        style = "-" if row["thrust"] else "--"
        label = ("with thrust" if row["thrust"] else "without thrust") + (
            "" if row["survived"] else f" (fell at {float(row['t_fail_s']):.2f} s)")
        axes[0].plot(row["trace_t_s"], row["trace_y_m"], style, label=label)
        axes[1].plot(row["trace_t_s"], row["trace_roll_rad"], style, label=label)
        axes[2].plot(row["trace_t_s"], row["trace_thrust_total_n"], style, label=label)
    axes[0].set_ylabel("lateral position y [m]")
    axes[1].set_ylabel("roll [rad]")
    axes[2].set_ylabel("total thrust [N]")
    axes[2].set_xlabel("time [s]")
    force = "" if pd.isna(key[5]) else f" {float(key[5]):g} N"
    axes[0].set_title(f"lateral push{force}: with vs without thrusters ({key[0]}, seed {int(key[4])})", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    return Figure("push_thrust_comparison", "Push recovery with and without thrusters",
                  "Read the paper's claim: with thrusters (solid) the robot should keep y and roll bounded after the "
                  "push where without them (dashed) it drifts or falls.", _png(fig))


def _bars(table: pd.DataFrame, ylabel: str, title: str, ref: float | None = None) -> MplFigure:
    fig, ax = _subplots(figsize=(_WIDTH_IN, 4.0), bottom_in=1.1)  # solver names at 30 degrees
    table.plot.bar(ax=ax, rot=30, width=0.75)
    if ref is not None:
        ax.axhline(ref, color="r", ls=":", lw=1)
    ax.set_ylabel(ylabel)
    ax.set_xlabel("solver")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return fig


def max_push_bars(loop: pd.DataFrame) -> Figure | None:
    """Largest push survived per solver, with and without thrust."""
    if loop.empty or "max_push_n" not in loop:
        return None
    rows = loop[(loop["experiment"] == "max_push") & loop["max_push_n"].notna()]
    if rows.empty:
        return None
    table = rows.assign(thrust=rows["thrust"].map({True: "with thrust", False: "without thrust"})).pivot_table(
        index="solver", columns="thrust", values="max_push_n", aggfunc="min")
    fig = _bars(table, "largest lateral push survived [N]", "max push survived (0.5 N resolution, worst seed)")
    return Figure("max_push", "Max push survived",
                  "Read the gap between the bars of a solver as what the thrusters buy, and differences between "
                  "solvers as the closed-loop cost of their answers.", _png(fig))


def max_slowdown_bars(loop: pd.DataFrame) -> Figure | None:
    """Largest CPU slowdown (emulated latency) each solver survives."""
    if loop.empty or "max_slowdown" not in loop:
        return None
    rows = loop[(loop["experiment"] == "max_slowdown") & loop["max_slowdown"].notna()]
    if rows.empty:
        return None
    table = rows.assign(scenario=rows["scenario"].astype(str)).pivot_table(
        index="solver", columns="scenario", values="max_slowdown", aggfunc="min")
    fig = _bars(table, "largest slowdown survived [x]", "max CPU slowdown survived (solve latency emulated)", ref=1.0)
    return Figure("max_slowdown", "Max slowdown survived",
                  "Read how many times slower a CPU each solver tolerates before the robot falls: the embedded "
                  "target's slowdown must stay below its bar.", _png(fig))
