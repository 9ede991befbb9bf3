#!/usr/bin/env python3
"""Cost of the QP-instance log in the closed loop: the same scenario run with and without
``--log``, alternating, several repeats; medians reported.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_logging.py \
        --scenario trot --duration 3 --repeats 5

Figures: ``loop_wall_s`` is the runner's stepping-loop wall time (``summary["wall_s"]``);
``total_s`` also counts setup (world, controller, opening the logger) - the logger's one-off
start-up cost shows there. Overhead = median(with) / median(without) - 1. The per-instance cost
of the logger alone (append + chunk writes, no simulation) is measured on the QPs the run logged,
and compared to the per-MPC-step wall time of the loop without logging. The hook's own time in the
loop (the controller's ``timing_s["hooks"]``) over the loop wall without logging is the steadiest
figure of the logger's share: a difference of two loop walls moves with the machine's load by more
than the logger costs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from qpbench_husky.threads import pin_threads_env

pin_threads_env()

from qpbench_husky.closedloop.observers import QPLogObserver  # noqa: E402
from qpbench_husky.closedloop.runner import run_scenario  # noqa: E402
from qpbench_husky.closedloop.scenarios import RunOptions  # noqa: E402
from qpbench_husky.log.reader import open_dataset  # noqa: E402
from qpbench_husky.log.writer import InstanceLogger  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="trot")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run")
    parser.add_argument("--formulation", default="dense", choices=["dense", "sparse"])
    parser.add_argument("--solver", default=None,
                        help="in-loop solver (default: quadprog for dense, piqp for sparse: quadprog refuses "
                             "sparse matrices, and a run whose solves all fail would not be representative)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    solver = args.solver or ("piqp" if args.formulation == "sparse" else "quadprog")

    # log: what `simulate --log DIR` does (shared-memory logger, writer process);
    # log_in_process: the plain InstanceLogger in the control loop, for comparison.
    modes = ("off", "log", "log_in_process")
    with tempfile.TemporaryDirectory() as tmp:
        loop: dict[str, list[float]] = {m: [] for m in modes}
        total: dict[str, list[float]] = {m: [] for m in modes}
        hooks: dict[str, list[float]] = {m: [] for m in modes}
        summaries = {}
        for r in range(args.repeats):
            for mode in modes:  # interleaved, so drift in machine load hits every mode alike
                base = RunOptions(scenario=args.scenario, duration_s=args.duration, solver=solver,
                                  formulation=args.formulation)
                start = time.perf_counter()
                if mode == "off":
                    result = run_scenario(base)
                elif mode == "log":  # exactly what `simulate --log DIR` does
                    result = run_scenario(base, observers=[QPLogObserver(Path(tmp) / f"run{r}")])
                else:
                    with InstanceLogger(Path(tmp) / f"inproc{r}", {"bench": "in process"}) as logger:
                        result = run_scenario(base, hooks=[logger])
                total[mode].append(time.perf_counter() - start)
                loop[mode].append(result.summary["wall_s"])
                hooks[mode].append(result.summary["timing_s"].get("hooks", 0.0))
                summaries[mode] = result.summary
        n_instances = len(open_dataset(Path(tmp) / "run0"))

        # The logger alone, on the QPs of one run captured through the same hook: per-instance cost
        # without the simulation around it.
        captured: list[tuple] = []
        run_scenario(RunOptions(scenario=args.scenario, duration_s=args.duration, formulation=args.formulation,
                                solver=solver),
                     hooks=[lambda problem, outcome, meta: captured.append((problem, outcome, meta))])
        per_instance = []
        for r in range(args.repeats):
            start = time.perf_counter()
            with InstanceLogger(Path(tmp) / f"alone{r}", {"bench": "logger alone"}) as logger:
                for problem, outcome, meta in captured:
                    logger(problem, outcome, meta)
            per_instance.append((time.perf_counter() - start) / len(captured))
        size_bytes = sum(p.stat().st_size for p in (Path(tmp) / "run0").iterdir())

    med = {k: {m: statistics.median(v[m]) for m in v} for k, v in (("loop", loop), ("total", total))}
    step_wall_s = med["loop"]["off"] / n_instances
    figures = {
        "scenario": args.scenario, "formulation": args.formulation, "solver": solver, "duration_s": args.duration,
        "survived": summaries["off"]["survived"], "repeats": args.repeats, "instances_per_run": n_instances,
        "n_vars": int(captured[0][0].q.size) if captured else None,
        "loop_wall_s": loop, "total_s": total, "median_loop_wall_s": med["loop"], "median_total_s": med["total"],
        "loop_overhead": {m: med["loop"][m] / med["loop"]["off"] - 1.0 for m in modes[1:]},
        "total_overhead": {m: med["total"][m] / med["total"]["off"] - 1.0 for m in modes[1:]},
        # The hook's own time, timed in the loop by the controller ("hooks"): steadier than a
        # difference of two loop walls, which this VM's load moves by more than the logger costs.
        "hook_in_loop_per_instance_s": {m: statistics.median(hooks[m]) / n_instances for m in modes[1:]},
        "hook_in_loop_vs_loop": {m: statistics.median(hooks[m]) / med["loop"]["off"] for m in modes[1:]},
        "logger_alone_per_instance_s": statistics.median(per_instance),
        "loop_wall_per_mpc_step_s": step_wall_s,
        "logger_alone_vs_step_wall": statistics.median(per_instance) / step_wall_s,
        "logger_alone_vs_1ms_budget": statistics.median(per_instance) / 1e-3,
        "dataset_bytes": size_bytes,
    }
    if args.json:
        print(json.dumps(figures, indent=1))
        return
    print(f"{args.scenario} ({args.formulation}, {solver}, {figures['n_vars']} vars), {args.duration} s sim, "
          f"{n_instances} QPs per run, {args.repeats} repeats (medians):")
    for mode in modes[1:]:
        print(f"  {mode:<15} loop wall {med['loop'][mode]:.3f} s vs {med['loop']['off']:.3f} s without: "
              f"{100 * figures['loop_overhead'][mode]:+.1f} %; incl. setup {med['total'][mode]:.3f} s vs "
              f"{med['total']['off']:.3f} s: {100 * figures['total_overhead'][mode]:+.1f} %")
        print(f"  {'':<15} its hook, timed in the loop: {1e6 * figures['hook_in_loop_per_instance_s'][mode]:.0f} us "
              f"per QP = {100 * figures['hook_in_loop_vs_loop'][mode]:.1f} % of the loop without logging")
    print(f"  logger alone: {1e6 * figures['logger_alone_per_instance_s']:.0f} us per instance = "
          f"{100 * figures['logger_alone_vs_step_wall']:.1f} % of the {1e3 * step_wall_s:.2f} ms loop wall per MPC "
          f"step, {100 * figures['logger_alone_vs_1ms_budget']:.1f} % of a 1 ms step budget")
    print(f"  dataset size {size_bytes / 1e6:.2f} MB ({size_bytes / max(1, n_instances) / 1e3:.1f} kB per QP)")


if __name__ == "__main__":
    sys.exit(main())
