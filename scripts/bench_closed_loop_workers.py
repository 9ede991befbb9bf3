#!/usr/bin/env python3
"""Closed-loop scaling: the same latency-off campaign on 1 and on 2 local worker processes.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_closed_loop_workers.py \
        [--campaign runners/closed_loop.toml] [--repeats 1]

Without ``--campaign`` the grid is small (4 solvers x dense x 3 s beam walk x 4 seeds = 16 runs: enough
runs that the last straggler does not dominate the 2-worker time, as in a real campaign);
with it, every latency-off configuration of that campaign file runs (its measured-latency margin
sections are left out: they run on one worker by design). Each repeat runs the grid once per worker
count, alternating, each into a fresh results file; the medians of the wall times are compared.
Target (issue 8): speed-up = t(1 worker) / t(2 workers) >= 1.8 on an otherwise idle 2-core machine.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from qpbench_husky.threads import pin_threads_env

pin_threads_env()

from qpbench_husky.closedloop.benchmark import Grid, expand, run_closed_loop  # noqa: E402
from qpbench_husky.closedloop.scenarios import parse_latency  # noqa: E402


def _configs(campaign: Path | None) -> list:
    if campaign is None:
        return expand(Grid(solvers=("quadprog", "daqp", "osqp", "proxqp"), scenarios=("beam",), seeds=4,
                           duration_s=3.0))
    from qpbench_husky.campaign import _closed_loop_grid, load_campaign

    loaded = load_campaign(campaign)
    configs = [c for s in loaded.closed_loop for c in expand(_closed_loop_grid(s, str(campaign))[0])]
    return [c for c in configs if parse_latency(c.latency)[0] != "measured"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaign", type=Path, default=None, help="campaign TOML whose closed-loop grid to run")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    configs = _configs(args.campaign)
    times: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory(prefix="bench_cl_workers.") as tmp:
        for r in range(args.repeats):
            for workers in (1, 2):
                out = Path(tmp) / f"r{r}-w{workers}.parquet"
                t0 = time.perf_counter()
                summary = run_closed_loop(configs, out, workers=workers)
                times[workers].append(time.perf_counter() - t0)
                if summary["ok"] != len(configs):
                    raise SystemExit(f"bench_closed_loop_workers: {summary}")
    one, two = statistics.median(times[1]), statistics.median(times[2])
    print(json.dumps({"runs": len(configs), "repeats": args.repeats, "cores": os.cpu_count(),
                      "wall_1_worker_s": round(one, 2), "wall_2_workers_s": round(two, 2),
                      "speedup": round(one / two, 3), "target": 1.8, "load_avg_1min": os.getloadavg()[0],
                      "all_s": {str(k): [round(v, 2) for v in vs] for k, vs in times.items()}}))


if __name__ == "__main__":
    main()
