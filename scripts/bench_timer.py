"""Timer resolution and the timing loop's own overhead on this machine (speed target of the harness).

Targets: smallest non-zero ``perf_counter`` step below 10 us, and a no-op timed through
``bench.timing.time_call`` costing less than 5 us (two clock reads and one Python call). Prints the
figures and their ratio to the targets; exit status 1 when a target is missed. Run with BLAS pinned:
``OMP_NUM_THREADS=1 .venv/bin/python scripts/bench_timer.py``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from qpbench_husky.bench.timing import harness_overhead_s, timer_resolution_s  # noqa: E402

MIN_STEP_TARGET_S = 1e-5
OVERHEAD_TARGET_S = 5e-6


def main() -> int:
    res = timer_resolution_s(20000)
    overhead = harness_overhead_s(20000)
    out = {"timer": res, "harness_overhead_s": overhead,
           "min_step_over_target": res["min_step_s"] / MIN_STEP_TARGET_S,
           "overhead_over_target": overhead / OVERHEAD_TARGET_S}
    print(json.dumps(out, indent=2))
    return 0 if out["min_step_over_target"] < 1 and out["overhead_over_target"] < 1 else 1


if __name__ == "__main__":
    sys.exit(main())
