#!/usr/bin/env python3
"""Per-instance time of qpsolvers.solve_problem versus the solver's native API, side by side.

For each solver with a native backend, and each instance in step order:

* (a) ``qpsolvers.solve_problem(problem, solver, **options)``: the one-shot path;
* (b) the native path: the solver object is set up once on the first instance, then every instance is
  ``backend.update(problem)`` + ``backend.solve()`` (cold: no initial guess), the embedded path.
  Its time includes our conversion of a ``qpsolvers.Problem`` into the solver's layout; the table
  also shows the solver's own update and solve calls apart, and the one-off setup.

Both paths use the same native options (the settings profile mapped by the backend). Timing: BLAS and
OpenMP pinned to one thread, garbage collection off while timing, one untimed warm-up pass, then
``--repeats`` passes; the solvers and the two paths are interleaved in a random order per instance
(seeded), so drifts of a noisy machine hit all of them alike. Per instance we keep the median over
passes; the table quotes the median over instances. Every answer of the last pass is checked with our
own KKT residuals (never the solver's flag): "ok" counts answers with all residuals below the profile's
validation tolerance.

Examples::

    .venv/bin/python scripts/bench_native_vs_qpsolvers.py                 # foreign LIPMWALK problems
    .venv/bin/python scripts/bench_native_vs_qpsolvers.py --matrix-format sparse --json
    .venv/bin/python scripts/bench_native_vs_qpsolvers.py --dataset problems/beam_run --limit 200
"""

from __future__ import annotations

import os
import sys

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported (same as qpbench_husky.threads)

import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import click  # noqa: E402
import numpy as np  # noqa: E402
import qpsolvers  # noqa: E402
import scipy.sparse as spa  # noqa: E402
from tqdm import tqdm  # noqa: E402

from qpbench_husky.bench.kkt import kkt_residuals  # noqa: E402
from qpbench_husky.bench.native import NATIVE_BACKENDS, native_backend  # noqa: E402
from qpbench_husky.bench.profiles import PROFILES  # noqa: E402
from qpbench_husky.bench.timing import gc_disabled  # noqa: E402
from qpbench_husky.envinfo import environment_metadata  # noqa: E402
from qpbench_husky.errors import InputError  # noqa: E402
from qpbench_husky.solvers import check_solver  # noqa: E402
from qpbench_husky.threads import limit_threads  # noqa: E402

#: Solvers qpsolvers only calls on dense problems.
DENSE_ONLY = ("daqp", "quadprog")
DEFAULT_FOREIGN = Path(__file__).resolve().parents[2] / "shared" / "foreign" / "mpc_qpbenchmark"


def load_instances(dataset: Path | None, foreign: Path, limit: int | None) -> list[qpsolvers.Problem]:
    """Problems in step order: from a logged dataset (qpbench_husky.log.reader) or foreign npz files."""
    if dataset is not None:
        try:
            from qpbench_husky.log.reader import open_dataset
        except ImportError as exc:
            raise InputError(f"cannot read datasets yet: {exc}") from None
        problems = []
        for instance in open_dataset(dataset).iter_instances():
            problems.append(instance.problem)
            if limit is not None and len(problems) >= limit:
                break
        return problems
    paths = sorted(foreign.glob("*.npz"), key=lambda p: (len(p.stem), p.stem))
    if not paths:
        raise InputError(f"no .npz problems in {foreign}")
    return [qpsolvers.Problem.load(str(p)) for p in paths[:limit]]


def convert(problem: qpsolvers.Problem, matrix_format: str) -> qpsolvers.Problem:
    """The problem with matrices made dense or CSC (or left as they are)."""
    if matrix_format == "as-is":
        return problem

    def fmt(M: Any) -> Any:
        if M is None:
            return None
        if matrix_format == "sparse":
            return spa.csc_matrix(M)
        return M.toarray() if spa.issparse(M) else np.asarray(M)

    return qpsolvers.Problem(fmt(problem.P), problem.q, fmt(problem.G), problem.h, fmt(problem.A), problem.b,
                             problem.lb, problem.ub)


def _checked(problem: qpsolvers.Problem, x: Any, y: Any, z: Any, z_box: Any, tol: float) -> bool:
    report = kkt_residuals(problem, x, y, z, z_box)
    return report.x_finite and report.max_residual() < tol


def run(problems: list[qpsolvers.Problem], solvers: list[str], profile: str, repeats: int, seed: int,
        progress: bool) -> dict[str, Any]:
    """Time both paths; return per-solver summaries (times in microseconds)."""
    rng = np.random.default_rng(seed)
    backends = {name: native_backend(name) for name in solvers}
    setup_us = {}
    for name, backend in backends.items():
        setup_us[name] = 1e6 * backend.setup(problems[0], profile)
    n = len(problems)
    shape = (len(solvers), repeats, n)
    t_qpsolvers = np.full(shape, np.nan)
    t_native = np.full(shape, np.nan)
    t_native_solve = np.full(shape, np.nan)
    t_native_update = np.full(shape, np.nan)
    t_native_convert = np.full(shape, np.nan)
    ok_qpsolvers = np.zeros(len(solvers), dtype=int)
    ok_native = np.zeros(len(solvers), dtype=int)
    resetups = np.zeros(len(solvers), dtype=int)
    tol = PROFILES[profile].tolerance
    total = (repeats + 1) * n
    bar = tqdm(total=total, desc="instances", disable=not progress, file=sys.stderr)
    warnings.simplefilter("ignore")  # qpsolvers' conversion warnings would be timed otherwise
    try:
        for rep in range(-1, repeats):  # rep -1: warm-up pass, not recorded
            for i, problem in enumerate(problems):
                order = rng.permutation(2 * len(solvers))  # (solver, path) pairs in random order
                last = rep == repeats - 1
                for slot in order:
                    s, path = divmod(int(slot), 2)
                    name = solvers[s]
                    if path == 0:
                        with gc_disabled():
                            start = time.perf_counter()
                            sol = qpsolvers.solve_problem(problem, solver=name, **backends[name].options)
                            elapsed = time.perf_counter() - start
                        if rep >= 0:
                            t_qpsolvers[s, rep, i] = 1e6 * elapsed
                        if last:
                            ok_qpsolvers[s] += bool(sol.found) and _checked(problem, sol.x, sol.y, sol.z,
                                                                             sol.z_box, tol)
                    else:
                        backend = backends[name]
                        with gc_disabled():
                            start = time.perf_counter()
                            kind = backend.update(problem)
                            result = backend.solve()
                            elapsed = time.perf_counter() - start
                        if rep >= 0:
                            t_native[s, rep, i] = 1e6 * elapsed
                            t_native_solve[s, rep, i] = 1e6 * result.solve_time_s
                            t_native_update[s, rep, i] = 1e6 * result.update_time_s
                            t_native_convert[s, rep, i] = 1e6 * result.convert_time_s
                            resetups[s] += kind == "resetup"
                        if last:
                            ok_native[s] += result.found and _checked(problem, result.x, result.y, result.z,
                                                                      result.z_box, tol)
                bar.update(1)
    finally:
        bar.close()
    summary: dict[str, Any] = {}
    for s, name in enumerate(solvers):
        def med(a: np.ndarray, s: int = s) -> float:
            return float(np.median(np.median(a[s], axis=0)))  # median over instances of per-instance medians

        qp_us, native_us = med(t_qpsolvers), med(t_native)
        summary[name] = {
            "qpsolvers_median_us": qp_us, "native_median_us": native_us,
            "native_solver_calls_median_us": med(t_native_solve + t_native_update),
            "native_solve_median_us": med(t_native_solve), "native_update_median_us": med(t_native_update),
            "native_convert_median_us": med(t_native_convert), "native_setup_us": setup_us[name],
            "speedup": qp_us / native_us if native_us > 0 else float("nan"),
            "qpsolvers_ok": int(ok_qpsolvers[s]), "native_ok": int(ok_native[s]), "instances": n,
            "native_resetups": int(resetups[s]),
            "warm_start": NATIVE_BACKENDS[name].warm_start_note,
        }
    return summary


def format_table(summary: dict[str, Any]) -> str:
    """Plain-text table of the summary (times in microseconds)."""
    columns = [("solver", "", 10), ("qpsolvers", "qpsolvers_median_us", 11), ("native", "native_median_us", 9),
               ("calls", "native_solver_calls_median_us", 8), ("solve", "native_solve_median_us", 8),
               ("update", "native_update_median_us", 8), ("convert", "native_convert_median_us", 9),
               ("setup", "native_setup_us", 9)]
    header = "".join(f"{title:<{w}}" if not key else f"{title:>{w}}" for title, key, w in columns)
    header += f"{'speedup':>9}{'ok qps':>9}{'ok nat':>9}"
    lines = [header, "-" * len(header)]
    for name, row in summary.items():
        line = f"{name:<10}" + "".join(f"{row[key]:>{w}.1f}" for _, key, w in columns[1:])
        line += f"{row['speedup']:>8.2f}x{row['qpsolvers_ok']:>5}/{row['instances']:<3}"
        line += f"{row['native_ok']:>5}/{row['instances']:<3}"
        lines.append(line)
    lines.append("times in us: native = update() + solve() wall time including our layout conversion; "
                 "calls = the solver's own update + solve calls")
    return "\n".join(lines)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--dataset", type=click.Path(path_type=Path, exists=True), default=None,
              help="Logged dataset (qpbench_husky.log) to replay; default: the foreign LIPMWALK problems.")
@click.option("--foreign", type=click.Path(path_type=Path), default=DEFAULT_FOREIGN, show_default=True,
              help="Folder of qpsolvers .npz problems used when no --dataset is given.")
@click.option("--solvers", default="all", show_default=True,
              help="Comma-separated solvers with a native backend, or 'all' (installed ones).")
@click.option("--settings", "profile", type=click.Choice(list(PROFILES)), default="default",
              show_default=True, help="Settings profile (qpbenchmark's meaning).")
@click.option("--matrix-format", type=click.Choice(["as-is", "dense", "sparse"]), default="as-is",
              show_default=True, help="Convert matrices first (sparse exercises the CSC backends).")
@click.option("--repeats", type=click.IntRange(min=1), default=7, show_default=True,
              help="Timed passes over all instances (after one warm-up pass).")
@click.option("--limit", type=click.IntRange(min=1), default=None, help="Use only the first N instances.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the interleaving order.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document instead of the table.")
def main(dataset: Path | None, foreign: Path, solvers: str, profile: str, matrix_format: str, repeats: int,
         limit: int | None, seed: int, as_json: bool) -> None:
    """Median per-instance time: qpsolvers.solve_problem vs the native set-up-once/update path."""
    names = sorted(n for n in NATIVE_BACKENDS if n in qpsolvers.available_solvers) if solvers == "all" \
        else [s.strip() for s in solvers.split(",") if s.strip()]
    for name in names:
        check_solver(name)
    unknown = [s for s in names if s not in NATIVE_BACKENDS]
    if unknown:
        raise InputError(f"no installed native backend for: {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(NATIVE_BACKENDS))}")
    problems = [convert(p, matrix_format) for p in load_instances(dataset, foreign, limit)]
    if not problems:
        raise InputError("no instances to replay")
    if any(p.has_sparse for p in problems):
        # qpsolvers refuses sparse problems for quadprog (and densifies for DAQP): not comparable.
        dense_only = [n for n in names if n in DENSE_ONLY]
        if dense_only and solvers != "all":
            raise InputError(f"{', '.join(dense_only)} need dense problems: add --matrix-format dense")
        names = [n for n in names if n not in DENSE_ONLY]
    _limits = limit_threads()
    summary = run(problems, names, profile, repeats, seed, progress=True)
    if as_json:
        click.echo(json.dumps({"profile": profile, "matrix_format": matrix_format, "repeats": repeats,
                               "instances": len(problems), "seed": seed,
                               "timer_resolution_s": time.get_clock_info("perf_counter").resolution,
                               "solvers": summary, "environment": environment_metadata()}, indent=2))
    else:
        click.echo(f"{len(problems)} instances, profile {profile}, matrices {matrix_format}, {repeats} passes; "
                   "medians over instances of per-instance medians")
        click.echo(format_table(summary))


if __name__ == "__main__":
    from qpbench_husky.cli.main import run_command

    run_command(main, prog="bench_native_vs_qpsolvers")
