#!/usr/bin/env python3
"""What the executable's exit costs: the same ``replay ... --report`` through ``main()`` (the normal
interpreter exit, which tears down every module) and through ``console_main()`` (what the
``qpbench-husky`` executable runs: atexit handlers, a flush, then ``os._exit``), alternating.

Prints the median wall time of each over the rounds and the median of the paired differences,
seconds. Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_exit.py [--rounds 5] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

DATASET = Path(__file__).resolve().parents[1] / "problems" / "beam-dense"
ENTRIES = {"main": "from qpbench_husky.cli.main import main; main()",
           "console_main": "from qpbench_husky.cli.main import console_main; console_main()"}


def wall_s(entry: str, work: Path) -> float:
    """Wall time of one replay of 20 beam instances x 3 solvers with its report, seconds."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    cmd = [sys.executable, "-c", ENTRIES[entry], "replay", str(DATASET), "--limit", "20",
           "--solvers", "quadprog,daqp,osqp", "--out", str(work / "r.parquet"), "--report", str(work / "report"),
           "--no-progress"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    walls: dict[str, list[float]] = {name: [] for name in ENTRIES}
    with tempfile.TemporaryDirectory(prefix="qpbench-exit-") as tmp:
        for r in range(args.rounds):
            order = list(ENTRIES) if r % 2 == 0 else list(reversed(ENTRIES))  # alternate who goes first
            for name in order:
                walls[name].append(wall_s(name, Path(tmp) / name))
    saved = [a - b for a, b in zip(walls["main"], walls["console_main"])]
    out = {"rounds": args.rounds, "wall_s": walls, "median_s": {k: statistics.median(v) for k, v in walls.items()},
           "saved_median_s": statistics.median(saved)}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for name, values in walls.items():
            print(f"{name}: median {out['median_s'][name]:.3f} s ({', '.join(f'{v:.2f}' for v in values)})")
        print(f"saved by console_main's exit: median {out['saved_median_s']:.3f} s per command "
              f"({', '.join(f'{v:.2f}' for v in saved)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
