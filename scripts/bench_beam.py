"""Benchmark: the 10 s beam walk with a solver in the loop; wall time and where it goes.

Usage: python scripts/bench_beam.py [--solver S] [--formulation dense] [--repeats 3] [--json]
Threads pinned to 1. Reports the median over repeats of the run's wall time, its real-time factor
and the split physics / kinematics / QP build / solve / leg control / rest. Targets (issue 12),
each a ratio of two figures of the same run (the median run):

* wall / the run's own physics time (``timing_s.physics``: ``World.state`` + ``World.step``)
  <= 1.4 (quadprog, dense);
* QP build / solve of the same QPs (``timing_s.qp_build`` / ``timing_s.solve``) <= 0.5 dense,
  <= 1 sparse.

The solver defaults to quadprog for the dense formulation and PIQP for the sparse one: quadprog
needs a positive definite Hessian, which the sparse formulation's (zero on the states) is not, so
every sparse quadprog solve fails and the walk falls.

The exit status is 0 when the run survived and both targets hold.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402

from qpbench_husky.closedloop.runner import run_scenario  # noqa: E402
from qpbench_husky.closedloop.scenarios import RunOptions  # noqa: E402

PARTS = ("physics", "kinematics", "qp_build", "solve", "leg_control", "hooks")


#: Target ratios (issue 12).
WALL_OVER_PHYSICS_MAX = 1.4
BUILD_OVER_SOLVE_MAX = {"dense": 0.5, "sparse": 1.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solver", default=None, help="default: quadprog (dense), piqp (sparse)")
    ap.add_argument("--formulation", default="dense")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.solver is None:
        args.solver = "piqp" if args.formulation == "sparse" else "quadprog"
    runs = [run_scenario(RunOptions("beam", solver=args.solver, formulation=args.formulation)).summary
            for _ in range(args.repeats)]
    walls = [r["wall_s"] for r in runs]
    med = runs[walls.index(statistics.median_low(walls))]
    split = {k: med["timing_s"].get(k, 0.0) for k in PARTS}
    split["rest"] = round(med["wall_s"] - sum(split.values()), 4)
    out = {"solver": args.solver, "formulation": args.formulation, "repeats": args.repeats,
           "wall_s_median": statistics.median(walls), "wall_s_all": walls,
           "real_time_factor": round(10.0 / statistics.median(walls), 2), "survived": med["survived"],
           "split_s_of_median_run": split,
           "wall_over_physics": round(med["wall_s"] / split["physics"], 3),
           "qp_build_over_solve": round(split["qp_build"] / split["solve"], 3) if split["solve"] else None}
    build_max = BUILD_OVER_SOLVE_MAX.get(args.formulation, 1.0)
    out["targets"] = {"wall_over_physics_max": WALL_OVER_PHYSICS_MAX, "qp_build_over_solve_max": build_max}
    ok = (med["survived"] and out["wall_over_physics"] <= WALL_OVER_PHYSICS_MAX
          and out["qp_build_over_solve"] is not None and out["qp_build_over_solve"] <= build_max)
    out["ok"] = bool(ok)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"beam 10 s, {args.solver}/{args.formulation}: wall {out['wall_s_median']:.2f} s (median of "
              f"{args.repeats}: {walls}), {out['real_time_factor']}x real time, survived={out['survived']}")
        print(f"  wall / physics      {out['wall_over_physics']:.3f}  (target <= {WALL_OVER_PHYSICS_MAX})")
        print(f"  QP build / solve    {out['qp_build_over_solve']:.3f}  (target <= {build_max})")
        for k, v in split.items():
            print(f"  {k:12s} {v:7.3f} s  ({100 * v / med['wall_s']:4.1f} %)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
