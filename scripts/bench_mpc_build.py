"""Benchmark: wall time of one MPC QP build (model discretisation + Problem), per formulation and horizon.

Usage: python scripts/bench_mpc_build.py [--horizons 5,10,20,40] [--formulations dense,sparse,partial:4]
       [--repeats 2000] [--json]
Threads are pinned to 1. Reports medians over repeats of each part of a step's QP construction
(Pinocchio lever-arm readout, contact schedule + layout, discretisation, Problem build), cycling
through a trot's schedules so the layout cache behaves as in the loop. Target (issue 3): the QP
build (discretise + Problem), dense, horizon 5, <= 100 us per step on one core here. The dense build is
the compiled kernel at every horizon (its loops take the horizon from the arrays: one machine-code
version for all; ``--horizons`` reports each horizon's cost and whether the compiled path was taken).

With ``--solve`` it also times quadprog (through qpsolvers) on each dense QP it built, interleaved
with the builds, and prints the ratio (lever arms + schedule + discretise + build) / solve of the
same QPs: issue 12's dense target (<= 0.5) measured outside the simulator, whose physics steps
between MPC steps evict the build's data from the caches (``scripts/bench_beam.py`` measures the
in-loop ratio).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import qpsolvers  # noqa: E402

from qpbench_husky.controller.centroidal import CentroidalModel  # noqa: E402
from qpbench_husky.controller.gait import TrotGait  # noqa: E402
from qpbench_husky.controller.mpc_qp import MPCConfig, build_mpc_problem, decision_layout  # noqa: E402
from qpbench_husky.robot import DEFAULT_PARAMS, Kinematics  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", default="5", help="comma-separated MPC horizons (steps)")
    ap.add_argument("--formulations", default="dense,sparse", help="comma-separated: dense, sparse, partial:B")
    ap.add_argument("--repeats", type=int, default=2000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--solve", action="store_true", help="also time quadprog on the dense QPs (ratio build / solve)")
    args = ap.parse_args()
    rows = [bench(int(h), f, args.repeats, args.solve) for h in args.horizons.split(",")
            for f in args.formulations.split(",")]
    if args.json:
        print(json.dumps(rows))
        return
    for v in rows:
        print(f"{v['formulation']:10s} horizon {v['horizon']:3d}: QP build (discretise + Problem) median "
              f"{v['qp_build_median_us']:8.1f} us (p90 {v['qp_build_p90_us']:8.1f}); with lever arms and schedule "
              f"{v['total_median_us']:8.1f} us" + ("" if v["compiled"] is None else
                                                   f"; compiled dense kernel: {'yes' if v['compiled'] else 'no'}"))
        if "solve_median_us" in v:
            print(f"{'':10s} quadprog solve of the same QPs median {v['solve_median_us']:6.1f} us; "
                  f"build / solve {v['build_over_solve']:.3f} (target <= 0.5)")


def bench(horizon: int, formulation: str, repeats: int, solve: bool) -> dict:
    """The medians of one (horizon, formulation), see the module docstring."""
    from qpbench_husky.controller.lazy_kernels import build_kernels
    from qpbench_husky.controller.mpc_qp import dense_kernel_inputs

    kin = Kinematics()
    kin.update(np.array([0, 0, 0.38]), np.array([0, 0, 0, 1.0]), DEFAULT_PARAMS.nominal_joint_angles_rad(0.03))
    model = CentroidalModel(kin.mass_kg, kin.trunk_inertia(np.array([0, 0, 0.38])))
    cfg = MPCConfig(horizon=horizon)
    gait = TrotGait()
    x0 = np.zeros(12)
    x0[5] = 0.38
    x_ref = np.tile(x0, (cfg.horizon, 1))
    origin = np.array([0, 0, 0.38])
    parts = {"lever_arms": [], "schedule_layout": [], "discretise": [], "build_problem": []}
    solves: list[float] = []
    compiled = None
    for i in range(repeats):
        t_s = 0.3 + 0.01 * (i % 30)
        t0 = time.perf_counter()
        d, r, e = kin.lever_arms(origin)
        t1 = time.perf_counter()
        schedule = gait.contact_schedule(t_s, cfg.horizon, cfg.dt_s)
        layout = decision_layout(schedule, cfg, formulation)
        t2 = time.perf_counter()
        dyn = model.discrete(0.0, d, r, e, cfg.dt_s)
        t3 = time.perf_counter()
        problem = build_mpc_problem(dyn, x0, x_ref, schedule, cfg, model.mass_kg, formulation, layout)
        t4 = time.perf_counter()
        if formulation == "dense" and compiled is None:  # the kernel answers False for dynamics it cannot take
            all_cols, var_step, _ = dense_kernel_inputs(layout)
            nu = all_cols.shape[0]
            compiled = bool(build_kernels().dense_condensed(
                dyn.A, dyn.B, dyn.c, x0, x_ref, layout.state_w, layout.r_diag, np.zeros(nu), all_cols, var_step,
                np.empty((nu, nu)), np.empty(nu)))
        if solve and formulation == "dense":
            t5 = time.perf_counter()
            qpsolvers.solve_problem(problem, "quadprog")
            solves.append(time.perf_counter() - t5)
        for key, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            parts[key].append(dt)
    res = {"horizon": horizon, "formulation": formulation, "compiled": compiled}
    skip = repeats // 10  # drop the first 10 % (layout cache warm-up)
    for key, values in parts.items():
        res[f"{key}_median_us"] = round(float(np.median(values[skip:])) * 1e6, 1)
    total = np.sum([np.array(v[skip:]) for v in parts.values()], axis=0) * 1e6
    qp = (np.array(parts["discretise"][skip:]) + np.array(parts["build_problem"][skip:])) * 1e6
    res["qp_build_median_us"] = round(float(np.median(qp)), 1)
    res["qp_build_p90_us"] = round(float(np.percentile(qp, 90)), 1)
    res["total_median_us"] = round(float(np.median(total)), 1)
    if solves:
        res["solve_median_us"] = round(float(np.median(solves[skip:])) * 1e6, 1)
        res["build_over_solve"] = round(res["total_median_us"] / res["solve_median_us"], 3)
    return res


if __name__ == "__main__":
    main()
