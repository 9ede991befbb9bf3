"""Benchmark: the 10 s beam walk with a solver in the loop; wall time and where it goes.

Usage: python scripts/bench_beam.py [--solver quadprog] [--formulation dense] [--repeats 3] [--json]
Threads pinned to 1. Reports the median over repeats of the run's wall time, its real-time factor
and the split physics / kinematics / QP build / solve / leg control / rest. Target (issue 3): >= 5x
real time with quadprog on one core here.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402

from qpbench_husky.closedloop.runner import run_scenario  # noqa: E402
from qpbench_husky.closedloop.scenarios import RunOptions  # noqa: E402

PARTS = ("physics", "kinematics", "qp_build", "solve", "leg_control", "hooks")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solver", default="quadprog")
    ap.add_argument("--formulation", default="dense")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    runs = [run_scenario(RunOptions("beam", solver=args.solver, formulation=args.formulation)).summary
            for _ in range(args.repeats)]
    walls = [r["wall_s"] for r in runs]
    med = runs[walls.index(statistics.median_low(walls))]
    split = {k: med["timing_s"].get(k, 0.0) for k in PARTS}
    split["rest"] = round(med["wall_s"] - sum(split.values()), 4)
    out = {"solver": args.solver, "formulation": args.formulation, "repeats": args.repeats,
           "wall_s_median": statistics.median(walls), "wall_s_all": walls,
           "real_time_factor": round(10.0 / statistics.median(walls), 2), "survived": med["survived"],
           "split_s_of_median_run": split}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"beam 10 s, {args.solver}/{args.formulation}: wall {out['wall_s_median']:.2f} s (median of "
              f"{args.repeats}: {walls}), {out['real_time_factor']}x real time, survived={out['survived']}")
        for k, v in split.items():
            print(f"  {k:12s} {v:7.3f} s  ({100 * v / med['wall_s']:4.1f} %)")


if __name__ == "__main__":
    main()
