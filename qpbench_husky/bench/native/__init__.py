"""Native (stateful) solver APIs: set up once, update per instance, solve; the embedded-deployment
path (layer: bench).

``NATIVE_BACKENDS`` (:mod:`.registry`) maps a solver name (as qpsolvers spells it) to its backend
class; every backend has ``setup(problem, settings="default", options=None)``, ``update(problem) -> "vectors" | "matrices" | "resetup" | "rejected"`` and
``solve(initvals=None, *, y=None, z=None, z_box=None) -> Answer``. See
:mod:`qpbench_husky.bench.native.base` for the meaning of the timing fields. Results are claims:
check them with :func:`qpbench_husky.bench.kkt.kkt_residuals`.

Warm start per backend (``WARM_START_NOTES``): OSQP (x, y iterates), ProxQP (x, y, z iterates),
QPALM (x, y) and DAQP (working set) take a guess; PIQP and Clarabel (interior point) and quadprog take none.
"""

from __future__ import annotations

from ...answer import Answer
from ..profiles import UnknownProfileError
from .base import NativeBackend, UnknownNativeBackendError
from .registry import NATIVE_BACKENDS, WARM_START_NOTES, native_backend
from .sequence import SequenceStep, ShiftFunction, replay_sequence, shift_by_one_stage, shift_from_metas

__all__ = ["NATIVE_BACKENDS", "WARM_START_NOTES", "NativeBackend", "Answer", "UnknownProfileError",
           "UnknownNativeBackendError", "native_backend", "SequenceStep", "ShiftFunction", "replay_sequence",
           "shift_by_one_stage", "shift_from_metas"]
