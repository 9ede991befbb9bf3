"""Fingerprint of a short closed-loop run: the trajectory and every logged MPC QP, bit for bit.

Used by ``tests/test_bit_identical.py``; ``python tests/bit_identical_support.py`` regenerates the
stored fingerprint (only when a change to the trajectory or the QPs is intended).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CASES", "fingerprint", "FINGERPRINT_PATH"]

FINGERPRINT_PATH = Path(__file__).parent / "data" / "bit_identical_fingerprint.json"
#: (scenario, formulation, duration_s): a beam walk well past the gait start (0.3 s), both builds.
CASES: tuple[tuple[str, str, float], ...] = (("beam", "dense", 1.0), ("beam", "sparse", 0.6))
_QP_FIELDS = ("P", "q", "G", "h", "A", "b", "lb", "ub")


def _digest_array(h: Any, value: Any) -> None:
    """Feed one array (dense or scipy.sparse; None allowed) into hash ``h``, shape and dtype included."""
    if value is None:
        h.update(b"none")
        return
    if hasattr(value, "tocsc"):
        csc = value.tocsc()
        csc.sort_indices()
        for part in (csc.data, csc.indices, csc.indptr):
            _digest_array(h, np.ascontiguousarray(part))
        h.update(repr(csc.shape).encode())
        return
    arr = np.ascontiguousarray(value)
    h.update(f"{arr.dtype.str}{arr.shape}".encode())
    h.update(arr.tobytes())


def fingerprint(scenario: str, formulation: str, duration_s: float) -> dict[str, Any]:
    """sha256 of the run's trace arrays (each) and of each logged QP and its meta (x0, x_ref,
    schedule, first-input index), plus the first solution's first input for readable diffs."""
    from qpbench_husky.closedloop.runner import run_scenario
    from qpbench_husky.closedloop.scenarios import RunOptions

    qp_digests: list[str] = []

    def hook(problem: Any, outcome: Any, meta: Any) -> None:
        h = hashlib.sha256()
        for name in _QP_FIELDS:
            _digest_array(h, getattr(problem, name))
        for arr in (meta.x0, meta.x_ref, meta.contact_schedule, meta.first_input_index):
            _digest_array(h, arr)
        h.update(outcome.status.encode())
        _digest_array(h, None if outcome.solution is None else outcome.solution.x)
        qp_digests.append(h.hexdigest())

    result = run_scenario(RunOptions(scenario, duration_s=duration_s, solver="quadprog",
                                     formulation=formulation), hooks=[hook])
    trace = {}
    for key in sorted(result.trace):
        h = hashlib.sha256()
        _digest_array(h, np.asarray(result.trace[key]))
        trace[key] = h.hexdigest()
    return {"trace": trace, "qps": qp_digests, "n_qps": len(qp_digests),
            "survived": result.summary["survived"],
            "final_base_pos_m": [float(v).hex() for v in result.trace["base_pos_m"][-1]]}


def main() -> None:
    import pinocchio
    import pybullet  # noqa: F401
    import qpsolvers

    out = {"versions": {"numpy": np.__version__, "pinocchio": pinocchio.__version__,
                        "qpsolvers": qpsolvers.__version__},
           "cases": {f"{s}/{f}/{d}": fingerprint(s, f, d) for s, f, d in CASES}}
    FINGERPRINT_PATH.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {FINGERPRINT_PATH}")


if __name__ == "__main__":
    main()
