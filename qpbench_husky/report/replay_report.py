"""Comparison report of a replay campaign: per-solver tables, a runtime plot and a solver pick.

Input: a results Parquet file written by ``qpbench-husky replay``. Output: Markdown (and a PNG).
Every number in the report is read from the results file; nothing is typed in.

Solver pick: among the (solver, path) pairs that solved *every* valid instance at the chosen profile
and mode (our own KKT check) and whose first MPC input is never more than :data:`MAX_DU0_N` off the
reference solution's, the one with the lowest p99 per-instance runtime: an MPC at 100 Hz is bounded by
its slow solves, not its median. Ties go to the lower median. The u_0 bound matters at the loose
``default`` profile (tolerance 1), where answers 40 N off can still count as solved.

Layer: report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from ..bench.profiles import PROFILES, not_applicable_reason  # noqa: E402
from ..bench.results import read_results  # noqa: E402
from ..bench.summary import summarize  # noqa: E402
from ..output import OutputDir  # noqa: E402
from .provenance import Provenance, check_publishable, provenance_of  # noqa: E402

__all__ = ["pick_solver", "replay_report", "write_replay_report", "MAX_DU0_N"]

#: Largest error of the first MPC input (N) a picked solver may make: 1 N is 1.5 % of the robot's
#: 65 N weight, below what the legs' torque tracking resolves.
MAX_DU0_N = 1.0

_US = 1e6


def pick_solver(rows: list[dict[str, Any]], profile: str = "default", mode: str = "cold") -> dict[str, Any] | None:
    """The summary row of the recommended (solver, path) for ``profile`` and ``mode``; None if no
    solver solved every instance."""
    ok = [r for r in rows if r["profile"] == profile and r["mode"] == mode and r["success_rate"] == 1.0
          and r["runtime_s"]["p99"] is not None
          and (r["first_input_error_n_max"] is None or r["first_input_error_n_max"] <= MAX_DU0_N)]
    if not ok:
        return None
    return min(ok, key=lambda r: (r["runtime_s"]["p99"], r["runtime_s"]["median"]))


def _solved_phrase(row: dict[str, Any]) -> str:
    """What the pick solved, counting solved cells only: invalid-input instances never reached it."""
    solved, n_invalid = row["outcomes"]["solved"], row["outcomes"]["invalid-input"]
    text = f"all {solved} valid instances solved"
    return text + (f" ({n_invalid} invalid instances not sent to solvers)" if n_invalid else "")


def _fmt_us(value: float | None) -> str:
    return "-" if value is None else f"{value * _US:,.0f}"


def _fmt_e(value: float | None) -> str:
    return "-" if value is None else f"{value:.1e}"


def _table(rows: list[dict[str, Any]]) -> list[str]:
    from ..tables import text_table

    cells = []
    for r in sorted(rows, key=lambda r: (r["mode"], r["runtime_s"]["shifted_geometric_mean"] or 1e9)):
        o, t = r["outcomes"], r["runtime_s"]
        other = sum(v for k, v in o.items() if k not in ("solved", "inaccurate"))
        cells.append({"solver": r["solver"], "path": r["path"], "mode": r["mode"],
                      "solved": f"{o['solved']}/{r['n_cells']}", "inaccurate": o["inaccurate"], "failed/other": other,
                      "median us": _fmt_us(t["median"]), "p90 us": _fmt_us(t["p90"]), "p99 us": _fmt_us(t["p99"]),
                      "max us": _fmt_us(t["max"]), "sgm us": _fmt_us(t["shifted_geometric_mean"]),
                      "max primal res": _fmt_e(r["primal_residual_max"]), "max gap": _fmt_e(r["duality_gap_max"]),
                      "max abs du0 N": _fmt_e(r["first_input_error_n_max"])})
    return text_table(cells, style="markdown").splitlines()


def _runtime_plot(df: pd.DataFrame, profile: str, path: Path) -> None:
    """Box plot of per-instance median runtimes per (formulation, solver, path, mode) at ``profile``."""
    sub = df[(df["profile"] == profile) & df["outcome"].isin(["solved", "inaccurate"]) & df["timed"].astype(bool)]
    sub = sub.assign(formulation=sub["formulation"].fillna("unknown"))
    groups = sorted(sub.groupby(["formulation", "solver", "path", "mode"]),
                    key=lambda kv: (kv[0][0], kv[1]["runtime_median_s"].median()))
    if not groups:
        return
    fig, ax = plt.subplots(figsize=(9, 0.35 * len(groups) + 1.5))
    ax.boxplot([g["runtime_median_s"].to_numpy() * _US for _, g in groups], orientation="horizontal",
               whis=(1, 99), showfliers=False)
    ax.set_yticks(range(1, len(groups) + 1), [" / ".join(k) for k, _ in groups], fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("per-instance median runtime [us] (box: quartiles, whiskers: p1-p99)")
    ax.set_title(f"replay runtimes, profile {profile}")
    ax.axvline(10_000, ls=":", color="r")
    ax.text(10_000, 0.6, " 10 ms = one 100 Hz period", color="r", fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)  # into the caller's staging folder (write_replay_report)
    plt.close(fig)


def replay_report(results_path: Path, figure_path: Path | None = None,
                  provenance: Provenance | None = None) -> tuple[str, dict[str, Any]]:
    """Markdown report and a JSON-serialisable summary of the campaign in ``results_path``;
    ``provenance`` by default that of its sessions rendered by this tree."""
    df, sessions = read_results(results_path)
    provenance = provenance or provenance_of(sessions)
    env = sessions[-1].get("environment", {}) if sessions else {}
    datasets = sorted(df["dataset"].unique()) if "dataset" in df else []
    lines = [f"# Replay report: {', '.join(Path(d).name for d in datasets)}", "",
             f"Generated by `qpbench-husky report {results_path.name}` from the results file; "
             f"{len(df)} cells, {df['instance_id'].nunique()} instances.", ""]
    if env:
        pk = env.get("packages", {})
        lines += [f"Machine: {env.get('cpu_model')} ({env.get('cpu_count')} cores, governor "
                  f"{env.get('cpu_governor')}), {env.get('os')}, Python {env.get('python')}, "
                  f"qpsolvers {pk.get('qpsolvers')}.", ""]
    lines += [provenance.sentence(), ""]
    picks: dict[str, Any] = {}
    rows: list[dict[str, Any]] = []
    not_applicable: list[dict[str, str]] = []
    # The formulation is the controller designer's choice, made before the solver's: one section each.
    formulation = df["formulation"].fillna("unknown") if "formulation" in df else pd.Series("unknown", index=df.index)
    for form in sorted(formulation.unique()):
        sub_rows = summarize(df[formulation == form])
        for r in sub_rows:
            r["formulation"] = form
        rows += sub_rows
        n_inst = df.loc[formulation == form, "instance_id"].nunique()
        for profile in sorted({r["profile"] for r in sub_rows}):
            prof_rows = [r for r in sub_rows if r["profile"] == profile]
            lines += [f"## {form} formulation, profile `{profile}` ({n_inst} instances)", ""] + _table(prof_rows) + [""]
            # A profile that does not apply to a solver has no cells: say so rather than leave a gap.
            for solver in sorted({r["solver"] for r in sub_rows}):
                reason = not_applicable_reason(solver, profile) if profile in PROFILES else None
                if reason is not None:
                    not_applicable.append({"formulation": form, "solver": solver, "profile": profile,
                                           "reason": reason})
                    lines += [f"Profile `{profile}` does not apply to {solver} (not run): {reason}.", ""]
            for mode in sorted({r["mode"] for r in prof_rows}):
                best = pick_solver(prof_rows, profile, mode)
                key = f"{profile}/{mode}" if form in ("dense", "unknown") and len(set(formulation)) == 1 else \
                    f"{form}/{profile}/{mode}"
                picks[key] = None if best is None else {
                    "solver": best["solver"], "path": best["path"], "p99_s": best["runtime_s"]["p99"],
                    "median_s": best["runtime_s"]["median"]}
                text = ("no solver solved every instance within the u_0 bound" if best is None else
                        f"**{best['solver']}** ({best['path']} path): p99 {_fmt_us(best['runtime_s']['p99'])} us, "
                        f"median {_fmt_us(best['runtime_s']['median'])} us, {_solved_phrase(best)}")
                lines += [f"Pick ({mode}): {text}.", ""]
    if figure_path is not None and "default" in set(df["profile"]):
        _runtime_plot(df, "default", figure_path)
        lines += [f"![runtimes]({figure_path.name})", ""]
    lines += ["Runtimes are medians over repeats of one instance (then median, p90, p99, max over instances); "
              "sgm is the shifted geometric mean with a 10 us shift. \"solved\" means our own KKT check at the "
              "profile's tolerance passed and the cost matches the reference; du0 is the error of the first "
              f"MPC input against the reference solution. Pick: every instance solved, max du0 <= {MAX_DU0_N} N, "
              "then the lowest p99.", ""]
    return "\n".join(lines), {"results": str(results_path), "picks": picks, "solvers": rows,
                               "not_applicable": not_applicable, "provenance": provenance.as_dict()}


def write_replay_report(results_path: Path, out_md: Path, force: bool = False,
                        allow_dirty: bool = False) -> dict[str, Any]:
    """Write the Markdown report (and ``<stem>_runtimes.png`` beside it) under the output policy
    (:class:`~qpbench_husky.output.OutputDir`: both or neither; ``force`` replaces files qpbench-husky
    did not write); return the summary. A committed report of a dirty tree is refused unless
    ``allow_dirty`` (:mod:`.provenance`)."""
    out_md = Path(out_md)
    provenance = provenance_of(read_results(results_path)[1], allow_dirty)
    check_publishable(provenance, out_md)
    fig_name = out_md.stem + "_runtimes.png"
    with OutputDir(out_md.absolute().parent, f"report {out_md}", force=force) as target:
        target.check([out_md.name, fig_name])
        text, summary = replay_report(Path(results_path), target.staging / fig_name, provenance)
        target.write(out_md.name, text)
        target.commit()
    return summary
