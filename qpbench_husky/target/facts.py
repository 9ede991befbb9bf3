"""Measured facts of the target paths, from replay results: one row per (solver, target, precision,
formulation) (``qpbench-husky target summary``, the tables of docs/embedded.md, the pick on a target).

Layer: target.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..vocabulary import target_path_parts

__all__ = ["target_facts", "TARGET_FACT_COLUMNS"]

#: Columns of :func:`target_facts` (instructions and cycles per QP, times in s, bytes, N).
TARGET_FACT_COLUMNS: tuple[str, ...] = (
    "solver", "target", "precision", "formulation", "n_cells", "solved_fraction", "instructions_median",
    "instructions_p99", "instructions_max", "cycles_low_median", "cycles_high_p99", "time_high_p99_s",
    "time_high_max_s", "clock_hz", "code_bytes", "const_bytes", "static_ram_bytes", "heap_peak_bytes",
    "stack_peak_bytes", "qp_data_max_bytes", "allocates_after_setup", "double_routines", "du0_median_n",
    "du0_max_n", "time_low_p99_s", "ram_bytes", "flash_bytes", "setup_share_median", "solve_phase_time_high_p99_s",
    "iterations_median", "iterations_max")


def _q(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


def _max_int(series: pd.Series) -> int | None:
    return int(series.max()) if series.notna().any() else None


def target_facts(results: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, target, precision, formulation) of the target-path rows of a replay results table:
    fraction solved (our KKT check), instructions per QP (median, p99, max), cycle estimates, the
    time at the part's clock from the high estimate (p99, max), footprint (code, constant data,
    static RAM; heap and stack peaks over the QPs; the largest QP's data), whether any QP allocated
    after setup, whether a float32 build links double-precision code, and |du0| over the answered
    cells (solved or inaccurate: median, max, N). Also: the low estimate's p99 time; the RAM the
    build needs (static RAM + heap peak + stack peak + the largest QP's data) and its flash; the
    median share of the count spent before the driver's phase mark (the set-up: DAQP's LDP
    transformation, OSQP's update and refactorisation, QOCO's set-up or update) and the p99 time of
    the rest, the solve phase (high estimate, at the part's clock); iterations (median, max)."""
    if "path" not in results or "target_instructions" not in results:
        return pd.DataFrame(columns=list(TARGET_FACT_COLUMNS))
    rows = results[results["path"].astype(str).str.startswith("target:")]
    out = []
    for (solver, path, formulation), g in rows.groupby(["solver", "path", "formulation"], sort=True):
        target, precision = target_path_parts(str(path)) or ("", "")
        ins = g["target_instructions"].dropna().to_numpy(dtype=float)
        low = g["target_cycles_low"].dropna().to_numpy(dtype=float)
        high = g["target_cycles_high"].dropna().to_numpy(dtype=float)
        t_high = g["target_time_high_s"].dropna().to_numpy(dtype=float)
        answered = g[g["outcome"].isin(["solved", "inaccurate"])]
        du0 = answered["first_input_error_n"].dropna().to_numpy(dtype=float)
        du0 = du0[np.isfinite(du0)]
        allocs = g["allocates_after_setup"].dropna()
        doubles = g["target_double_routines"].dropna()
        clock = g["target_clock_hz"].dropna()
        t_low = g["target_time_low_s"].dropna().to_numpy(dtype=float)
        ram_parts = [_max_int(g[c]) for c in ("target_static_ram_bytes", "target_heap_peak_bytes",
                                              "target_stack_peak_bytes", "target_qp_data_bytes")]
        setup = g[["target_instructions", "target_setup_instructions", "target_cycles_high",
                   "target_setup_cycles_high", "target_clock_hz"]].dropna() if "target_setup_instructions" in g \
            else pd.DataFrame()
        solve_phase = ((setup["target_cycles_high"] - setup["target_setup_cycles_high"]) / setup["target_clock_hz"]
                       ).to_numpy(dtype=float) if len(setup) else np.zeros(0)
        share = (setup["target_setup_instructions"] / setup["target_instructions"]).to_numpy(dtype=float) \
            if len(setup) else np.zeros(0)
        iters = g["target_iterations"].dropna().to_numpy(dtype=float)
        out.append({
            "solver": solver, "target": target, "precision": precision, "formulation": formulation,
            "n_cells": len(g), "solved_fraction": float((g["outcome"] == "solved").mean()),
            "instructions_median": _q(ins, 50), "instructions_p99": _q(ins, 99),
            "instructions_max": float(ins.max()) if ins.size else None,
            "cycles_low_median": _q(low, 50), "cycles_high_p99": _q(high, 99), "time_high_p99_s": _q(t_high, 99),
            "time_high_max_s": float(t_high.max()) if t_high.size else None,
            "clock_hz": float(clock.iloc[0]) if len(clock) else None,
            "code_bytes": _max_int(g["target_code_bytes"]), "const_bytes": _max_int(g["target_const_bytes"]),
            "static_ram_bytes": _max_int(g["target_static_ram_bytes"]),
            "heap_peak_bytes": _max_int(g["target_heap_peak_bytes"]),
            "stack_peak_bytes": _max_int(g["target_stack_peak_bytes"]),
            "qp_data_max_bytes": _max_int(g["target_qp_data_bytes"]),
            "allocates_after_setup": bool(allocs.astype(bool).any()) if len(allocs) else None,
            "double_routines": bool(doubles.astype(bool).any()) if len(doubles) else None,
            "du0_median_n": _q(du0, 50), "du0_max_n": float(du0.max()) if du0.size else None,
            "time_low_p99_s": _q(t_low, 99),
            "ram_bytes": None if any(v is None for v in ram_parts) else sum(v for v in ram_parts if v is not None),
            "flash_bytes": _max_int(g["target_flash_bytes"]) if "target_flash_bytes" in g else None,
            "setup_share_median": _q(share, 50), "solve_phase_time_high_p99_s": _q(solve_phase, 99),
            "iterations_median": _q(iters, 50), "iterations_max": float(iters.max()) if iters.size else None,
        })
    return pd.DataFrame(out, columns=list(TARGET_FACT_COLUMNS))
