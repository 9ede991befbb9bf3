#!/usr/bin/env python3
"""Point 9 of issue 5: a replay of the beam dataset across all installed solvers at the default
profile must take <= 5 min on this machine.

Runs the same work as ``qpbench-husky replay DATASET --solvers all --settings default`` (timing on,
one worker, reference solutions on) into a temporary results file and reports the wall time.
Without a DATASET it first logs a beam run (``qpbench-husky simulate beam --log``, 10 s of sim
time = 1000 MPC QPs). Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_replay_wall_time.py [DATASET] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import qpsolvers  # noqa: E402

from qpbench_husky.bench.campaign import CampaignConfig  # noqa: E402
from qpbench_husky.bench.replay import replay  # noqa: E402

LIMIT_S = 300.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", nargs="?", type=Path, help="dataset to replay (default: log a beam run)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="qpbench-wall-") as tmp:
        dataset = args.dataset
        if dataset is None:
            dataset = Path(tmp) / "beam"
            subprocess.run([sys.executable, "-c", "from qpbench_husky.cli.main import main; main()", "simulate",
                            "beam", "--log", str(dataset), "--no-progress"], check=True, stdout=subprocess.DEVNULL)
        config = CampaignConfig(solvers=tuple(qpsolvers.available_solvers), profiles=("default",))
        t0 = time.monotonic()
        report = replay([dataset], config, Path(tmp) / "results.parquet", progress=True)
        wall = time.monotonic() - t0
    out = {"dataset": str(args.dataset or "beam (logged now)"), "n_cells": report.n_rows_written,
           "solvers": list(config.solvers), "wall_time_s": wall, "limit_s": LIMIT_S, "ok": wall <= LIMIT_S}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{out['n_cells']} cells ({len(config.solvers)} solvers) in {wall:.1f} s; limit {LIMIT_S:.0f} s: "
              f"{'ok' if out['ok'] else 'TOO SLOW'}")
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
