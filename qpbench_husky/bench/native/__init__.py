"""Native (stateful) solver APIs: set up once, update per instance, solve; the embedded-deployment path.

``NATIVE_BACKENDS`` maps a solver name (as qpsolvers spells it) to its backend class; every backend
has ``setup(problem, settings)``, ``update(problem) -> "vectors" | "matrices" | "resetup"`` and
``solve(initvals=None, *, y=None, z=None, z_box=None) -> NativeResult``. See
:mod:`qpbench_husky.bench.native.base` for the meaning of the timing fields. Results are claims:
check them with :func:`qpbench_husky.bench.kkt.kkt_residuals`.

Warm start per backend (``WARM_START_NOTES``): OSQP (x, y iterates), ProxQP (x, y, z iterates) and
DAQP (working set) take a guess; PIQP and Clarabel (interior point) and quadprog take none.
"""

from __future__ import annotations

from .base import (PROFILE_EPS_ABS, NativeBackend, NativeResult, UnknownNativeBackendError,
                   UnknownProfileError)
from .clarabel_backend import ClarabelBackend
from .daqp_backend import DAQPBackend
from .osqp_backend import OSQPBackend
from .piqp_backend import PIQPBackend
from .proxqp_backend import ProxQPBackend
from .quadprog_backend import QuadprogBackend

__all__ = ["NATIVE_BACKENDS", "WARM_START_NOTES", "NativeBackend", "NativeResult", "PROFILE_EPS_ABS",
           "UnknownProfileError", "UnknownNativeBackendError", "native_backend"]

#: solver name -> backend class.
NATIVE_BACKENDS: dict[str, type[NativeBackend]] = {
    cls.name: cls for cls in (ClarabelBackend, DAQPBackend, OSQPBackend, PIQPBackend, ProxQPBackend,
                              QuadprogBackend)}

#: solver name -> what warm start means through its native API.
WARM_START_NOTES: dict[str, str] = {name: cls.warm_start_note for name, cls in NATIVE_BACKENDS.items()}


def native_backend(name: str) -> NativeBackend:
    """A fresh backend object for solver ``name``; raises an InputError naming the known ones."""
    try:
        return NATIVE_BACKENDS[name]()
    except KeyError:
        raise UnknownNativeBackendError(
            f"no native backend for solver {name!r}; known: {', '.join(sorted(NATIVE_BACKENDS))}") from None


from .sequence import SequenceStep, replay_sequence, shift_by_one_stage  # noqa: E402  (uses native_backend)

__all__ += ["SequenceStep", "replay_sequence", "shift_by_one_stage"]
