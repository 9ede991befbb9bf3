"""Measured facts of the C paths, from replay results (for ``pick --codegen`` and docs/embedded.md).

Layer: codegen (just above bench). One row per (solver, precision, formulation) of the ``codegen`` and
``codegen-float32`` rows of a replay results table.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["codegen_facts", "FACT_COLUMNS"]

_PRECISION = {"codegen": "float64", "codegen-float32": "float32"}
#: Columns of :func:`codegen_facts`' table (times in s, sizes in bytes, forces in N).
FACT_COLUMNS: tuple[str, ...] = (
    "solver", "precision", "formulation", "n_cells", "solved_fraction", "c_solve_median_s", "c_solve_p99_s",
    "c_solve_max_s", "python_call_median_s", "code_size_bytes", "data_size_bytes", "allocates_after_setup",
    "du0_median_n", "du0_max_n")


def codegen_facts(results: pd.DataFrame) -> pd.DataFrame:
    """Per (solver, precision, formulation) of the C-path rows in ``results`` (a replay results
    table as returned by ``bench.results.read_results(path)[0]``): fraction solved (our KKT
    check), C-side solve time median / p99 / max, the update + solve call seen from Python (median),
    footprint, whether any call allocated after setup, and |delta u0| against the reference (median,
    max, N). Empty (with these columns) when there are no C-path rows or no C columns."""
    if "path" not in results or "c_solve_time_s" not in results:
        return pd.DataFrame(columns=list(FACT_COLUMNS))
    rows = results[results["path"].isin(list(_PRECISION))]
    out = []
    for (solver, path, formulation), g in rows.groupby(["solver", "path", "formulation"], sort=True):
        c = g["c_solve_time_s"].dropna().to_numpy(dtype=float)
        du0 = g["first_input_error_n"].dropna().to_numpy(dtype=float) if "first_input_error_n" in g else np.zeros(0)
        allocs = g["allocates_after_setup"].dropna()
        out.append({
            "solver": solver, "precision": _PRECISION[path], "formulation": formulation, "n_cells": len(g),
            "solved_fraction": float((g["outcome"] == "solved").mean()),
            "c_solve_median_s": float(np.median(c)) if c.size else None,
            "c_solve_p99_s": float(np.percentile(c, 99)) if c.size else None,
            "c_solve_max_s": float(c.max()) if c.size else None,
            "python_call_median_s": float(g["runtime_median_s"].median()) if g["runtime_median_s"].notna().any() else None,
            "code_size_bytes": int(g["code_size_bytes"].max()) if g["code_size_bytes"].notna().any() else None,
            "data_size_bytes": int(g["data_size_bytes"].max()) if g["data_size_bytes"].notna().any() else None,
            "allocates_after_setup": bool(allocs.astype(bool).any()) if len(allocs) else None,
            "du0_median_n": float(np.median(du0)) if du0.size else None,
            "du0_max_n": float(du0.max()) if du0.size else None,
        })
    return pd.DataFrame(out, columns=list(FACT_COLUMNS))
