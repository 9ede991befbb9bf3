#!/usr/bin/env python3
"""Regenerate the canonical QP-instance datasets shipped in problems/.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/make_problems.py

For each scenario (beam 10 s, push with thrusters, trot) and formulation (dense, sparse) this runs
the closed loop through ``qpbench_husky.closedloop.runner.run_scenario`` with a ``QPLogObserver`` (what
``qpbench-husky simulate ... --log DIR`` does), then keeps every ``--every``-th MPC step of the
full log (10 -> one QP per 0.1 s of sim time) recompressed with zstd, as
``problems/<scenario>-<formulation>/``. In-loop solvers: quadprog for dense, piqp for sparse
(quadprog takes dense matrices only). Each result is validated; the script exits 1 if any
instance is invalid. A dataset replaces the old one only once it is complete.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from qpbench_husky.threads import pin_threads_env

pin_threads_env()

from qpbench_husky.closedloop.observers import QPLogObserver  # noqa: E402
from qpbench_husky.closedloop.runner import run_scenario  # noqa: E402
from qpbench_husky.closedloop.scenarios import FORMULATIONS, SCENARIOS, RunOptions  # noqa: E402
from qpbench_husky.log.compact import compact_dataset  # noqa: E402
from qpbench_husky.log.validate import validate_dataset  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
#: scenario -> simulated seconds (None: the scenario's default). Beam: the paper's 10 s walk.
CANONICAL: dict[str, float | None] = {"beam": 10.0, "push": None, "trot": None}
SEED = 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "problems", help="where the datasets go")
    parser.add_argument("--scenarios", default=",".join(CANONICAL), help="comma-separated scenario names")
    parser.add_argument("--formulations", default=",".join(FORMULATIONS))
    parser.add_argument("--every", type=int, default=10, help="keep every k-th MPC step of each run")
    parser.add_argument("--dense-solver", default="quadprog", help="in-loop solver of the dense formulation")
    parser.add_argument("--sparse-solver", default="piqp",
                        help="in-loop solver of the sparse formulation (must take sparse matrices; quadprog "
                             "refuses them)")
    parser.add_argument("--duration", type=float, default=None,
                        help="override every scenario's simulated seconds (for quick checks)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    args = parser.parse_args()

    scenarios = [s for s in args.scenarios.split(",") if s]
    formulations = [f for f in args.formulations.split(",") if f]
    unknown = [s for s in scenarios if s not in SCENARIOS] + [f for f in formulations if f not in FORMULATIONS]
    if unknown:
        print(f"make_problems: error: unknown scenario or formulation: {', '.join(unknown)} "
              f"(scenarios: {', '.join(sorted(SCENARIOS))}; formulations: {', '.join(FORMULATIONS)})",
              file=sys.stderr)
        return 2

    summary = []
    all_valid = True
    with tempfile.TemporaryDirectory(prefix="make_problems.") as tmp:
        for scenario in scenarios:
            for formulation in formulations:
                name = f"{scenario}-{formulation}"
                duration = args.duration if args.duration is not None else CANONICAL.get(scenario)
                solver = args.sparse_solver if formulation == "sparse" else args.dense_solver
                options = RunOptions(scenario=scenario, duration_s=duration, seed=SEED, formulation=formulation,
                                     solver=solver, thrust=True, progress=True)
                result = run_scenario(options, observers=[QPLogObserver(Path(tmp) / name)])
                kept = compact_dataset(Path(tmp) / name, args.out / name, every=args.every, overwrite=True)
                report = validate_dataset(args.out / name)
                all_valid &= report.ok
                size = sum(p.stat().st_size for p in (args.out / name).iterdir())
                entry = {"dataset": name, "solver": solver, "duration_s": result.summary["t_end_s"],
                         "survived": result.summary["survived"], "instances": kept,
                         "invalid": len(report.invalid), "bytes": size}
                summary.append(entry)
                if not args.json:
                    print(f"{args.out / name}: {kept} instances ({solver}, {result.summary['t_end_s']:.2f} s sim, "
                          f"survived={result.summary['survived']}), {len(report.invalid)} invalid, "
                          f"{size / 1e6:.2f} MB")
    total = sum(e["bytes"] for e in summary)
    if args.json:
        print(json.dumps({"datasets": summary, "total_bytes": total, "all_valid": all_valid}, indent=1))
    else:
        print(f"total {total / 2**20:.2f} MiB")
    return 0 if all_valid else 1


if __name__ == "__main__":
    sys.exit(main())
