"""The report's figures of the embedded targets (layer: report; section "On the target").

- :func:`target_time_ecdf`: per target, the ECDF of the time per QP at the part's clock, a band
  from the low to the high cycle estimate per (solver, precision), the control period marked;
- :func:`target_footprint_bars`: per target, what each build needs in RAM (static, heap peak,
  stack peak, the QP's data, stacked) and in flash, against the part's RAM and flash;
- :func:`min_clock_bars`: the lowest clock at which the beam walk survived with the build in the
  loop, against the part's clock.

Drawn as the other figures are (:mod:`.figures`: Agg canvas, fixed margins, one colour per solver).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..target.table import load_targets
from ..vocabulary import target_path_parts
from .figures import PERIOD_S, Figure, _color, _legend_below, _log_axis, _png, _subplots

__all__ = ["target_time_ecdf", "target_footprint_bars", "min_clock_bars", "target_rows"]

_WIDTH_IN = 7.5
_MS = 1e3
_KB = 1024.0


def target_rows(replay: pd.DataFrame) -> pd.DataFrame:
    """The target-path rows with ``target`` and ``precision`` columns (empty when none)."""
    if replay.empty or "target_cycles_high" not in replay:
        return pd.DataFrame()
    rows = replay[replay["path"].astype(str).str.startswith("target:")]
    parts = rows["path"].astype(str).map(target_path_parts)
    return rows.assign(target=parts.map(lambda p: p[0]), precision=parts.map(lambda p: p[1]))


def _part_clock(target: str, rows: pd.DataFrame) -> float:
    clock = rows["target_clock_hz"].dropna()
    if len(clock):
        return float(clock.iloc[0])
    return float(load_targets()[target].clock_hz)


def target_time_ecdf(replay: pd.DataFrame) -> Figure | None:
    """Per target: ECDF of the time per QP at the part's clock, low-high band per build."""
    rows = target_rows(replay)
    if rows.empty:
        return None
    rows = rows[rows["outcome"].isin(["solved", "inaccurate"]) & rows["target_cycles_high"].notna()]
    targets = sorted(rows["target"].unique())
    if not targets:
        return None
    fig, axes = _subplots(len(targets), 1, figsize=(_WIDTH_IN, 4.2 * len(targets)), squeeze=False)
    for ax, target in zip(axes[:, 0], targets):
        sub = rows[rows["target"] == target]
        clock = _part_clock(target, sub)
        for (solver, precision, form), g in sorted(sub.groupby(["solver", "precision", "formulation"])):
            low = np.sort(g["target_cycles_low"].to_numpy(dtype=float)) / clock * _MS
            high = np.sort(g["target_cycles_high"].to_numpy(dtype=float)) / clock * _MS
            y = np.arange(1, len(high) + 1) / len(high)
            ls = "-" if precision == "float32" else "--"
            label = f"{solver} {precision}" + ("" if form == "dense" else f" {form}")
            ax.fill_betweenx(y, low, high, color=_color(solver), alpha=0.15, step="post")
            ax.step(high, y, where="post", lw=1.3, ls=ls, color=_color(solver), label=label + " (high)")
        ax.axvline(PERIOD_S * _MS, ls=":", color="r", lw=1.2, label="10 ms period")
        _log_axis(ax, "x")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(f"time per QP at {clock / 1e6:g} MHz [ms] (log): line = high estimate, band = low to high")
        ax.set_ylabel("fraction of QPs")
        ax.set_title(f"{target}", fontsize=10)
        ax.grid(alpha=0.3, which="both")
    _legend_below(axes[0, 0], ncol=3)
    return Figure("target_time_ecdf", "Time per QP on the target",
                  "Read how many QPs each C build solves within the 10 ms period on the part at its clock: the line "
                  "is the cycle model's worst case (high), the band reaches down to its best case (low); a build "
                  "fits only where its line is left of the red line at the top.", _png(fig))


def target_footprint_bars(replay: pd.DataFrame) -> Figure | None:
    """Per target: RAM (stacked parts) and flash per build, against the part's."""
    rows = target_rows(replay)
    if rows.empty or "target_static_ram_bytes" not in rows:
        return None
    targets = sorted(rows["target"].unique())
    known = load_targets()
    fig, axes = _subplots(len(targets), 2, figsize=(_WIDTH_IN, 3.6 * len(targets) + 0.4), squeeze=False,
                          bottom_in=1.2)
    fig.subplots_adjust(wspace=0.45)
    parts = (("target_static_ram_bytes", "static RAM"), ("target_heap_peak_bytes", "heap peak"),
             ("target_stack_peak_bytes", "stack peak"), ("target_qp_data_bytes", "QP data"))
    for (ax_ram, ax_flash), target in zip(axes, targets):
        sub = rows[rows["target"] == target]
        builds = sorted(sub.groupby(["solver", "precision", "formulation"]).groups)
        labels = [f"{s} {p}" + ("" if f == "dense" else f" {f}") for s, p, f in builds]
        x = np.arange(len(builds))
        bottom = np.zeros(len(builds))
        for k, (col, name) in enumerate(parts):
            values = np.array([float(sub[(sub["solver"] == s) & (sub["precision"] == p) & (sub["formulation"] == f)][col]
                                     .max()) / _KB for s, p, f in builds])
            values = np.nan_to_num(values)
            ax_ram.bar(x, values, 0.7, bottom=bottom, label=name, color=f"C{k}")
            bottom += values
        flash = [float(sub[(sub["solver"] == s) & (sub["precision"] == p) & (sub["formulation"] == f)]
                       ["target_flash_bytes"].max()) / _KB if "target_flash_bytes" in sub else np.nan
                 for s, p, f in builds]
        ax_flash.bar(x, np.nan_to_num(flash), 0.7, color="0.5")
        part = known.get(target)
        if part is not None:
            ax_ram.axhline(part.ram_bytes / _KB, color="r", ls=":", lw=1.2, label="the part's RAM / flash")
            if part.flash_bytes:
                ax_flash.axhline(part.flash_bytes / _KB, color="r", ls=":", lw=1.2)
        for ax, what in ((ax_ram, "RAM"), (ax_flash, "flash")):
            ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=7)
            ax.set_ylabel(f"{what} [KB]")
            ax.set_title(f"{target}: {what}" + (f" (part: {part.part})" if part is not None else ""), fontsize=9)
            ax.grid(alpha=0.3, axis="y")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, fontsize=7, ncol=len(names), loc="lower center", frameon=False)
    return Figure("target_footprint", "Footprint against the part",
                  "Read whether each build fits the reference part: the stacked RAM bar (static data, heap and "
                  "stack peaks, the QP's own data) must stay under the red line of the part's RAM, the flash bar "
                  "(code, constants, initialised data) under its flash.", _png(fig))


def min_clock_bars(loop: pd.DataFrame) -> Figure | None:
    """The lowest clock survived per build (processor in the loop), against the part's clock."""
    if loop.empty or "min_clock_hz" not in loop:
        return None
    rows = loop[(loop["experiment"] == "min_clock") & loop["min_clock_hz"].notna()]
    if rows.empty:
        return None
    known = load_targets()
    rows = rows.assign(build=[f"{s} {t} {p}" + ("" if f == "dense" else f" {f}") for s, t, p, f in
                              zip(rows["solver"], rows["target_name"], rows["target_precision"], rows["formulation"])])
    table = rows.groupby("build")["min_clock_hz"].max().sort_index() / 1e6
    fig, ax = _subplots(figsize=(_WIDTH_IN, 4.0), bottom_in=1.4)
    colors = [_color(b.split()[0]) for b in table.index]
    ax.bar(np.arange(len(table)), table.to_numpy(), 0.7, color=colors)
    seen = set()
    for i, build in enumerate(table.index):
        target = build.split()[1]
        part = known.get(target)
        if part is not None:
            ax.hlines(part.clock_hz / 1e6, i - 0.45, i + 0.45, colors="r", linestyles=":",
                      label=None if target in seen else f"{target}: {part.part} {part.clock_hz / 1e6:g} MHz")
            seen.add(target)
    ax.set_xticks(np.arange(len(table)), list(table.index), rotation=30, ha="right", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("lowest clock survived [MHz] (log)")
    ax.set_title("min clock: 10 s beam walk with the C build in the loop (high cycle estimate)", fontsize=10)
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=7)
    return Figure("min_clock", "Lowest clock survived on the target",
                  "Read the clock a part needs for the robot to keep walking with that build solving its MPC: a bar "
                  "below the red mark of the reference part's clock has headroom, one above it needs a faster part.",
                  _png(fig))
