#!/usr/bin/env python3
"""Point 9 of issue 5: does the replay harness add <= 5 % (or <= 5 us) to a solver's median?

For each solver, on the same instance, side by side and interleaved over several rounds:

* bare: ``qpsolvers.solve_problem(problem, solver)`` in a plain tight loop in this process, each call
  timed with ``time.perf_counter`` (BLAS/OpenMP pinned to one thread, as in the harness);
* harness: the same call timed by the harness's worker subprocess (``SolverWorker.solve`` with a
  repeat policy of the same length), i.e. the figure a replay writes to ``runtime_median_s``.

The figure per side is the median over rounds of each round's per-call median; rounds alternate
which side runs first. Exit status 0 when every solver is within the limit.

``--interleaved`` (issue 12): both sides in the same process, batch after batch: a bare batch and a
harness batch (the worker's own request handler, ``worker_child._solve_qpsolvers`` -> ``time_call``, called in
this process: the code the worker runs per request, without the pipe, which is outside the timed
region anyway), alternating which goes first, for ``--rounds`` >= 10 rounds. The figure is the
median over rounds of the per-round ratio harness median / bare median, with its spread (the
inter-quartile range of the ratios, and the 95 % confidence interval of their median, as in the
replay's adaptive repeats); a solver whose bare loop itself drifts between rounds then still gives
a stable ratio. "stable" means that interval is within +-2 % (more rounds narrow it). Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_harness_overhead.py \
        [--instance PATH.npz] [--solvers all] [--rounds N] [--calls N] [--interleaved] [--json]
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

from qpbench_husky.bench.protocol import SolveReply, SolveRequest  # noqa: E402
from qpbench_husky.bench.timing import RepeatPolicy, median_ci_rel  # noqa: E402
from qpbench_husky.bench.worker import SolverWorker  # noqa: E402
from qpbench_husky.bench.worker_child import _solve_qpsolvers  # noqa: E402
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


#: Interleaved mode: the median ratio is "stable" when its 95 % confidence interval is within +-this.
STABLE_SPREAD = 0.02
MIN_INTERLEAVED_ROUNDS = 10


def harness_inprocess_median_s(problem: qpsolvers.Problem, solver: str, calls: int) -> float:
    """Median per-call time of the worker's request handler run in this process (same calls)."""
    policy = RepeatPolicy(min_repeats=calls, min_total_s=0.0, max_repeats=calls, warmup=1)
    reply = _solve_qpsolvers(SolveRequest(solver=solver, profile="default", path="qpsolvers", problem=problem,
                                          initvals=None, kwargs={}, timing=True, policy=policy), {}, lambda _msg: None)
    if not reply.times_s:
        raise RuntimeError(f"{solver}: harness call failed: {reply.exception}")
    return statistics.median(reply.times_s)


def interleaved_rows(problem: qpsolvers.Problem, solvers: list[str], rounds: int, calls_for: Any) -> list[dict[str, Any]]:
    """Per solver: median and spread of the per-round ratio harness / bare, same process."""
    rows = []
    for solver in solvers:
        calls = calls_for(solver)
        ratios, bare, harness = [], [], []
        for r in range(rounds):
            if r % 2 == 0:
                b = bare_median_s(problem, solver, calls)
                h = harness_inprocess_median_s(problem, solver, calls)
            else:
                h = harness_inprocess_median_s(problem, solver, calls)
                b = bare_median_s(problem, solver, calls)
            bare.append(b)
            harness.append(h)
            ratios.append(h / b)
        q1, med, q3 = statistics.quantiles(ratios, n=4, method="inclusive")
        spread = median_ci_rel(ratios)
        b_med = statistics.median(bare)
        overhead = (med - 1.0) * b_med
        rows.append({"solver": solver, "calls_per_round": calls, "rounds": rounds, "ratio_median": med,
                     "ratio_q1": q1, "ratio_q3": q3, "ratio_min": min(ratios), "ratio_max": max(ratios),
                     "ratio_spread_rel": spread, "stable": spread <= STABLE_SPREAD,
                     "bare_median_s": b_med, "bare_drift_rel": (max(bare) - min(bare)) / b_med,
                     "overhead_s": overhead, "limit_s": max(REL_LIMIT * b_med, ABS_LIMIT_S),
                     "ok": overhead <= max(REL_LIMIT * b_med, ABS_LIMIT_S)})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--instance", type=Path, default=DEFAULT_INSTANCE, help="qpsolvers Problem .npz")
    parser.add_argument("--solvers", default="all", help="comma-separated, or 'all' installed")
    # Interleaved defaults: many short batches (20 calls) cancel the load's drift, which moves a
    # slow solver's bare loop by tens of percent within seconds; 200 rounds then put the 95 %
    # interval of the median ratio within +-2 % for every solver, even on a loaded machine.
    parser.add_argument("--rounds", type=int, default=None, help="default: 7, or 200 with --interleaved")
    parser.add_argument("--calls", type=int, default=None,
                        help="timed calls per side per round; default: 200, or 20 with --interleaved")
    parser.add_argument("--interleaved", action="store_true",
                        help="both sides in this process, batches alternating; median of per-round ratios")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.rounds is None:
        args.rounds = 200 if args.interleaved else 7
    if args.calls is None:
        args.calls = 20 if args.interleaved else 200
    if args.interleaved and args.rounds < MIN_INTERLEAVED_ROUNDS:
        print(f"bench_harness_overhead: error: --interleaved needs --rounds >= {MIN_INTERLEAVED_ROUNDS}",
              file=sys.stderr)
        return 2
    if not args.instance.is_file():
        print(f"bench_harness_overhead: error: {args.instance}: no such instance file", file=sys.stderr)
        return 2
    warnings.simplefilter("ignore")
    _limits = limit_threads()  # noqa: F841
    problem = qpsolvers.Problem.load(str(args.instance))
    solvers = qpsolvers.available_solvers if args.solvers == "all" else args.solvers.split(",")
    def calls_for(solver: str) -> int:
        return args.calls if solver not in ("highs", "scs", "clarabel", "osqp") else max(20, args.calls // 4)

    if args.interleaved:
        rows = interleaved_rows(problem, solvers, args.rounds, calls_for)
        if args.json:
            print(json.dumps({"instance": str(args.instance), "mode": "interleaved", "results": rows}, indent=2))
        else:
            print(f"instance {args.instance.name}; same process, {args.rounds} alternating rounds; ratio = harness "
                  f"median / bare median per round; stable = 95 % CI of the median ratio within "
                  f"+-{100 * STABLE_SPREAD:.0f} %")
            print(f"{'solver':<10} {'ratio':>7} {'IQR':>15} {'CI +-%':>9} stable {'bare us':>9} {'bare drift %':>13}"
                  f" {'overhead us':>12}  ok")
            for r in rows:
                print(f"{r['solver']:<10} {r['ratio_median']:>7.4f} {r['ratio_q1']:>7.4f}-{r['ratio_q3']:<7.4f} "
                      f"{100 * r['ratio_spread_rel']:>9.2f} {'yes' if r['stable'] else 'NO ':<6} "
                      f"{r['bare_median_s'] * 1e6:>9.2f} {100 * r['bare_drift_rel']:>13.1f} "
                      f"{r['overhead_s'] * 1e6:>12.2f}  {'yes' if r['ok'] else 'NO'}")
        return 0 if all(r["ok"] and r["stable"] for r in rows) else 1
    rows: list[dict[str, Any]] = []
    with SolverWorker(timeout_s=5.0) as worker:
        for solver in solvers:
            calls = calls_for(solver)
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
