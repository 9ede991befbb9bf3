#!/usr/bin/env python3
"""The main job's time budget: ``make demo`` <= 8 min including the install, ``qpbench-husky demo
--quick`` about 1 min.

Times, side by side in one run, a fresh ``pip install -e .`` into a new virtual environment (what
``make demo`` does first; skipped with ``--no-install``), then ``qpbench-husky demo --quick`` and
the full ``qpbench-husky demo``, each into a fresh temporary directory, and prints each wall time
against its target. Usage::

    .venv/bin/python scripts/bench_demo.py [--no-install] [--quick-only] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Targets, seconds.
FULL_TARGET_S = 8 * 60.0
QUICK_TARGET_S = 60.0


def _timed(argv: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-install", action="store_true", help="Skip timing the install step.")
    parser.add_argument("--quick-only", action="store_true", help="Time demo --quick only.")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    cli = str(Path(sys.executable).with_name("qpbench-husky"))
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        if not args.no_install:
            venv = Path(tmp) / "venv"
            out["install_s"] = _timed([sys.executable, "-m", "venv", str(venv)], env) + _timed(
                [str(venv / "bin" / "pip"), "install", "-q", "-e", str(ROOT)], env)
        out["quick_s"] = _timed([cli, "demo", "--quick", "--no-progress", "--out", str(Path(tmp) / "quick")], env)
        if not args.quick_only:
            out["full_s"] = _timed([cli, "demo", "--no-progress", "--out", str(Path(tmp) / "full")], env)
    if args.json:
        print(json.dumps(out))
        return
    print(f"demo --quick: {out['quick_s']:.0f} s (target about {QUICK_TARGET_S:.0f} s, ratio "
          f"{out['quick_s'] / QUICK_TARGET_S:.2f})")
    if "full_s" in out:
        total = out["full_s"] + out.get("install_s", 0.0)
        print(f"make demo: {total:.0f} s = install {out.get('install_s', 0.0):.0f} s + demo {out['full_s']:.0f} s "
              f"(target <= {FULL_TARGET_S:.0f} s, ratio {total / FULL_TARGET_S:.2f})")


if __name__ == "__main__":
    main()
