#!/usr/bin/env python
"""Speed of the simulation loop: the ``stand`` scenario (5 s at 1 kHz by default), repeated.

Prints the median wall seconds, steps per second and real-time factor of the stepping loop over
``--repeat`` runs (default 3), plus the median CPU seconds of the process over each run, which
other load on the machine disturbs less than wall time. Target: real-time factor >= 10.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_stand.py [--json]
"""

from __future__ import annotations

from qpbench_husky.threads import pin_threads_env

pin_threads_env()  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

from qpbench_husky.closedloop.runner import run_scenario  # noqa: E402
from qpbench_husky.closedloop.scenarios import RunOptions  # noqa: E402
from qpbench_husky.envinfo import environment_metadata  # noqa: E402

#: The issue's performance target: simulated seconds per wall second.
TARGET_REAL_TIME_FACTOR = 10.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run (default 5)")
    parser.add_argument("--repeat", type=int, default=3, help="runs; medians are reported (default 3)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    options = RunOptions(scenario="stand", duration_s=args.duration)
    run_scenario(RunOptions(scenario="stand", duration_s=0.05))  # warm-up: imports, caches
    walls, cpus, phases = [], [], []
    for _ in range(args.repeat):
        cpu0 = time.process_time()
        summary = run_scenario(options).summary
        cpus.append(time.process_time() - cpu0)
        walls.append(summary["wall_s"])
        phases.append(summary["timing_s"])
        steps = summary["sim_steps"]
    wall = statistics.median(walls)
    result = {
        "scenario": "stand", "duration_s": args.duration, "repeat": args.repeat, "sim_steps": steps,
        "wall_s_median": round(wall, 4), "wall_s_all": walls,
        "steps_per_s_median": round(steps / wall, 1),
        "real_time_factor_median": round(args.duration / wall, 2),
        "cpu_s_median": round(statistics.median(cpus), 4),
        "timing_s_median": {k: round(statistics.median(p[k] for p in phases), 4) for k in phases[0]},
        "target_real_time_factor": TARGET_REAL_TIME_FACTOR,
        "meets_target": args.duration / wall >= TARGET_REAL_TIME_FACTOR,
        "cpu_model": environment_metadata()["cpu_model"],
    }
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:<24} {value}")
    return 0 if result["meets_target"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
