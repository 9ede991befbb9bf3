#!/usr/bin/env python3
"""Replay wall time against its budget.

* Point 9 of issue 5 (default): a replay of the beam dataset across all installed solvers at the
  default profile must take <= 5 min on this machine. Runs the same work as ``qpbench-husky replay
  DATASET --solvers all --settings default`` (timing on, one worker, reference solutions on).
  Without a DATASET it first logs a beam run (``qpbench-husky simulate beam --log``, 10 s of sim
  time = 1000 MPC QPs).
* ``--demo`` (issue 12): the replay part of ``qpbench-husky demo`` must take <= 2 min: every
  installed solver x cold, warm x qpsolvers, native paths at the default profile (the ``[replay]``
  section of ``runners/demo.toml``) over the demo's two logs, which it first makes as the demo does
  (beam walk and 15 N push, 1.5 s each, quadprog in the loop) unless DATASETs are given.

Each writes into a temporary results file and prints the wall time and its ratio to the budget.
Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_replay_wall_time.py [DATASET...] [--demo] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import qpsolvers  # noqa: E402

from qpbench_husky.bench.plan import CampaignConfig  # noqa: E402
from qpbench_husky.bench.replay import replay  # noqa: E402

LIMIT_S = 300.0
DEMO_LIMIT_S = 120.0
_CLI = [sys.executable, "-c", "from qpbench_husky.cli.main import console_main; console_main()"]


def _log(out: Path, *args: str) -> Path:
    subprocess.run([*_CLI, "simulate", *args, "--log", str(out), "--no-progress"], check=True,
                   stdout=subprocess.DEVNULL)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="*", type=Path, help="datasets to replay (default: log them now)")
    parser.add_argument("--demo", action="store_true", help="the demo's replay: cold, warm x qpsolvers, native")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    limit_s = DEMO_LIMIT_S if args.demo else LIMIT_S
    with tempfile.TemporaryDirectory(prefix="qpbench-wall-") as tmp:
        datasets = list(args.datasets)
        if not datasets and args.demo:
            datasets = [_log(Path(tmp) / "beam-dense", "beam", "--duration", "1.5"),
                        _log(Path(tmp) / "push-dense", "push", "--push-force", "15", "--duration", "1.5")]
        elif not datasets:
            datasets = [_log(Path(tmp) / "beam", "beam")]
        config = CampaignConfig(solvers=tuple(qpsolvers.available_solvers), profiles=("default",))
        if args.demo:
            config = dataclasses.replace(config, modes=("cold", "warm"), paths=("qpsolvers", "native"))
        t0 = time.monotonic()
        report = replay(datasets, config, Path(tmp) / "results.parquet", progress=True)
        wall = time.monotonic() - t0
    out = {"datasets": [str(d) for d in args.datasets] or ["logged now"], "demo": args.demo,
           "n_cells": report.n_rows_written, "solvers": list(config.solvers), "wall_time_s": wall,
           "cells_per_s": report.n_rows_written / wall, "limit_s": limit_s, "ratio": wall / limit_s,
           "ok": wall <= limit_s}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{out['n_cells']} cells ({len(config.solvers)} solvers) in {wall:.1f} s "
              f"({out['cells_per_s']:.0f} cells/s); limit {limit_s:.0f} s, ratio {out['ratio']:.2f}: "
              f"{'ok' if out['ok'] else 'TOO SLOW'}")
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
