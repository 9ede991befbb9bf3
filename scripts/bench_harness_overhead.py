#!/usr/bin/env python3
"""Point 9 of issue 5: does the replay harness add <= 5 % (or <= 5 us) to a solver's median?

For each solver, on the same instance, side by side and interleaved over several rounds:

* bare: ``qpsolvers.solve_problem(problem, solver)`` in a plain tight loop in this process, each call
  timed with ``time.perf_counter`` (BLAS/OpenMP pinned to one thread, as in the harness);
* harness: the same call timed by the harness's worker subprocess (``SolverWorker.solve`` with a
  repeat policy of the same length), i.e. the figure a replay writes to ``runtime_median_s``.

The figure per side is the median over rounds of each round's per-call median; rounds alternate
which side runs first. Exit status 0 when every solver is within the limit. Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_harness_overhead.py \
        [--instance PATH.npz] [--solvers all] [--rounds 7] [--calls 200] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import qpsolvers  # noqa: E402

from qpbench_husky.bench.timing import RepeatPolicy  # noqa: E402
from qpbench_husky.bench.worker import SolveReply, SolveRequest, SolverWorker  # noqa: E402
from qpbench_husky.threads import limit_threads  # noqa: E402

DEFAULT_INSTANCE = Path(__file__).resolve().parents[2] / "shared" / "foreign" / "mpc_qpbenchmark" / "LIPMWALK0.npz"
#: The target of the issue: overhead <= max(5 % of the bare median, 5 us).
REL_LIMIT = 0.05
ABS_LIMIT_S = 5e-6


def bare_median_s(problem: qpsolvers.Problem, solver: str, calls: int) -> float:
    """Median per-call time of a plain loop over ``solve_problem``, after one warm-up call."""
    qpsolvers.solve_problem(problem, solver)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        qpsolvers.solve_problem(problem, solver)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def harness_median_s(worker: SolverWorker, problem: qpsolvers.Problem, solver: str, calls: int) -> float:
    """Median per-call time as the harness measures it (worker subprocess, same number of calls)."""
    policy = RepeatPolicy(min_repeats=calls, min_total_s=0.0, max_repeats=calls, warmup=1)
    reply = worker.solve(SolveRequest(solver=solver, profile="default", path="qpsolvers", problem=problem,
                                      initvals=None, kwargs={}, timing=True, policy=policy))
    if not isinstance(reply, SolveReply) or not reply.times_s:
        raise RuntimeError(f"{solver}: harness call failed: {reply}")
    return statistics.median(reply.times_s)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--instance", type=Path, default=DEFAULT_INSTANCE, help="qpsolvers Problem .npz")
    parser.add_argument("--solvers", default="all", help="comma-separated, or 'all' installed")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=200, help="timed calls per side per round")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if not args.instance.is_file():
        print(f"bench_harness_overhead: error: {args.instance}: no such instance file", file=sys.stderr)
        return 2
    warnings.simplefilter("ignore")
    _limits = limit_threads()  # noqa: F841
    problem = qpsolvers.Problem.load(str(args.instance))
    solvers = qpsolvers.available_solvers if args.solvers == "all" else args.solvers.split(",")
    rows: list[dict[str, Any]] = []
    with SolverWorker(timeout_s=5.0) as worker:
        for solver in solvers:
            calls = args.calls if solver not in ("highs", "scs", "clarabel", "osqp") else max(20, args.calls // 4)
            bare, harness = [], []
            for r in range(args.rounds):
                # Alternate which side goes first, so a load change on this shared machine hits both.
                if r % 2 == 0:
                    bare.append(bare_median_s(problem, solver, calls))
                    harness.append(harness_median_s(worker, problem, solver, calls))
                else:
                    harness.append(harness_median_s(worker, problem, solver, calls))
                    bare.append(bare_median_s(problem, solver, calls))
            b, h = statistics.median(bare), statistics.median(harness)
            limit = max(REL_LIMIT * b, ABS_LIMIT_S)
            # The least-disturbed round of each side: on a shared machine a systematic overhead shows
            # here too, while load bursts mostly do not.
            b_best, h_best = min(bare), min(harness)
            rows.append({"solver": solver, "calls_per_round": calls, "rounds": args.rounds, "bare_median_s": b,
                         "harness_median_s": h, "overhead_s": h - b, "overhead_rel": (h - b) / b,
                         "bare_best_round_s": b_best, "harness_best_round_s": h_best,
                         "limit_s": limit, "ok": h - b <= limit})
    if args.json:
        print(json.dumps({"instance": str(args.instance), "results": rows}, indent=2))
    else:
        print(f"instance {args.instance.name}; medians of {args.rounds} round medians; limit max(5 %, 5 us)")
        print(f"{'solver':<10} {'bare us':>9} {'harness us':>11} {'overhead us':>12} {'rel %':>7}  ok  "
              f"{'best-round bare/harness us':>27}")
        for r in rows:
            print(f"{r['solver']:<10} {r['bare_median_s'] * 1e6:>9.2f} {r['harness_median_s'] * 1e6:>11.2f} "
                  f"{r['overhead_s'] * 1e6:>12.2f} {100 * r['overhead_rel']:>7.1f}  {'yes' if r['ok'] else 'NO ':<3} "
                  f"{r['bare_best_round_s'] * 1e6:>13.2f} / {r['harness_best_round_s'] * 1e6:.2f}")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
