#!/usr/bin/env python3
"""The C path beside the qpsolvers and native paths on the beam log, the footprint table, and the
closed loop with the float32 C solvers in the loop.

1. One replay (``qpbench_husky.bench.replay``, the same harness and KKT check as any replay) of the
   beam logs (``--formulations``, first ``--limit`` instances each) with the paths qpsolvers, native,
   cvxpy, codegen and codegen-float32, for osqp and qoco (qoco has no qpsolvers backend here: C path
   only; clarabel's cvxpy and native rows are there for scale). All paths of an instance run in one
   worker, in a random order per instance, so machine drift hits them alike. Printed per (solver,
   path, formulation): fraction solved, median time seen from Python, median C-side solve time,
   and its ratio to the qpsolvers path of the same solver.
2. The facts table of :func:`qpbench_husky.codegen.facts.codegen_facts` (footprint, allocation after
   setup, |delta u0| against the float64 reference).
3. Closed loop on the beam (``--duration-s``) with ``c-osqp-float32`` and ``c-qoco-float32`` in the
   loop (and their float64 builds): survived, QP failures.

Example::

    .venv/bin/python scripts/bench_codegen.py --limit 100 --out reports/codegen/codegen.parquet \
        --json-out reports/codegen/bench_codegen.json
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported (same as qpbench_husky.threads)

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _replay(args: argparse.Namespace) -> object:
    from qpbench_husky.bench.plan import CampaignConfig
    from qpbench_husky.bench.replay import replay
    from qpbench_husky.bench.results import read_results

    datasets = [ROOT / "problems" / f"beam-{f}" for f in args.formulations]
    config = CampaignConfig(solvers=("osqp", "qoco", "clarabel"), paths=("qpsolvers", "native", "cvxpy", "codegen",
                                                                         "codegen-float32"), timeout_s=5.0)
    replay(datasets, config, args.out, limit=args.limit, progress=True)
    return read_results(args.out)[0]


def _times_table(df: object) -> list[dict[str, object]]:
    rows = []
    for (solver, formulation), g in df.groupby(["solver", "formulation"]):
        base = g[g["path"] == "qpsolvers"]["runtime_median_s"].median()
        for path, h in g.groupby("path"):
            py = h["runtime_median_s"].median()
            c = h["c_solve_time_s"].median() if h["c_solve_time_s"].notna().any() else float("nan")
            rows.append({"solver": solver, "formulation": formulation, "path": path, "n": len(h),
                         "solved": float((h["outcome"] == "solved").mean()), "python_median_us": py * 1e6,
                         "c_solve_median_us": c * 1e6,
                         "qpsolvers_over_this": float(base / py) if np.isfinite(base) and py else float("nan")})
    return rows


def _closed_loop(args: argparse.Namespace) -> list[dict[str, object]]:
    from qpbench_husky.closedloop.runner import run_scenario
    from qpbench_husky.closedloop.scenarios import RunOptions
    from qpbench_husky.codegen.inloop import register_c_solver

    out = []
    for solver in ("osqp", "qoco"):
        for precision in ("float64", "float32"):
            name = register_c_solver(solver, precision, "dense")
            r = run_scenario(RunOptions(scenario="beam", duration_s=args.duration_s, solver=name, formulation="dense"))
            s = r.summary
            out.append({"solver": name, "survived": s["survived"], "t_end_s": s["t_end_s"],
                        "qp_failures": s["qp_failures"], "rms_lateral_m": s["rms_lateral_m"]})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=100, help="instances per beam log")
    parser.add_argument("--formulations", nargs="+", default=["dense", "sparse"])
    parser.add_argument("--out", default="/tmp/qpbench-husky-codegen.parquet", help="replay results file")
    parser.add_argument("--duration-s", type=float, default=10.0, help="closed-loop beam duration")
    parser.add_argument("--no-closed-loop", action="store_true")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--json-out", type=Path, help="also write the figures as a record (command, load, commit) "
                                                      "that pages publish, e.g. reports/codegen/bench_codegen.json")
    args = parser.parse_args()
    from qpbench_husky.codegen.facts import codegen_facts
    from qpbench_husky.envinfo import load_average, write_record

    load_before = load_average()
    df = _replay(args)
    times = _times_table(df)
    facts = codegen_facts(df)
    loop = [] if args.no_closed_loop else _closed_loop(args)
    if args.json_out:
        write_record(args.json_out, {"limit": args.limit, "times": times, "facts": facts.to_dict(orient="records"),
                                     "closed_loop": loop, "duration_s": args.duration_s}, sys.argv, load_before)
    if args.json:
        print(json.dumps({"times": times, "facts": facts.to_dict(orient="records"), "closed_loop": loop}, indent=1,
                         default=str))
        return
    print("per-QP time on the beam log (median over instances; Python = the call seen from Python)")
    print(f"{'solver':<9} {'form':<6} {'path':<16} {'n':>4} {'solved':>7} {'python us':>10} {'C solve us':>10} "
          f"{'qpsolvers/this':>14}")
    for r in times:
        print(f"{r['solver']:<9} {r['formulation']:<6} {r['path']:<16} {r['n']:>4} {r['solved']:>7.2f} "
              f"{r['python_median_us']:>10.1f} {r['c_solve_median_us']:>10.1f} {r['qpsolvers_over_this']:>14.2f}")
    print()
    print(facts.to_string(index=False))
    for r in loop:
        print(f"closed loop beam {args.duration_s:g} s, {r['solver']}: survived={r['survived']} "
              f"t_end={r['t_end_s']} s qp_failures={r['qp_failures']} rms_lateral={r['rms_lateral_m']} m")


if __name__ == "__main__":
    main()
