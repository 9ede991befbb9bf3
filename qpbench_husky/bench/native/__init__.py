"""Native (stateful) solver APIs: set up once, update per instance, solve; the embedded-deployment path.

``NATIVE_BACKENDS`` maps a solver name (as qpsolvers spells it) to its backend class, for the solvers
whose Python package imports here; every backend has ``setup(problem, settings="default",
options=None)``, ``update(problem) -> "vectors" | "matrices" | "resetup" | "rejected"`` and
``solve(initvals=None, *, y=None, z=None, z_box=None) -> NativeResult``. See
:mod:`qpbench_husky.bench.native.base` for the meaning of the timing fields. Results are claims:
check them with :func:`qpbench_husky.bench.kkt.kkt_residuals`.

Warm start per backend (``WARM_START_NOTES``): OSQP (x, y iterates), ProxQP (x, y, z iterates),
QPALM (x, y) and DAQP (working set) take a guess; PIQP and Clarabel (interior point) and quadprog take none.
"""

from __future__ import annotations

import importlib
import logging

from .base import (PROFILE_EPS_ABS, NativeBackend, NativeResult, UnknownNativeBackendError,
                   UnknownProfileError)

__all__ = ["NATIVE_BACKENDS", "WARM_START_NOTES", "NativeBackend", "NativeResult", "PROFILE_EPS_ABS",
           "UnknownProfileError", "UnknownNativeBackendError", "native_backend", "SequenceStep",
           "ShiftFunction", "replay_sequence", "shift_by_one_stage", "shift_from_metas"]

_LOG = logging.getLogger(__name__)

#: module -> backend class name, one per solver.
_MODULES: dict[str, str] = {
    "clarabel_backend": "ClarabelBackend", "daqp_backend": "DAQPBackend", "osqp_backend": "OSQPBackend",
    "piqp_backend": "PIQPBackend", "proxqp_backend": "ProxQPBackend", "qpalm_backend": "QPALMBackend",
    "quadprog_backend": "QuadprogBackend"}


def _load_backends() -> dict[str, type[NativeBackend]]:
    backends: dict[str, type[NativeBackend]] = {}
    for module_name, class_name in _MODULES.items():
        try:
            module = importlib.import_module(f"{__name__}.{module_name}")
        except ImportError as exc:  # solver package not installed: no native backend for it
            _LOG.debug("native backend %s unavailable: %s", module_name, exc)
            continue
        cls = getattr(module, class_name)
        backends[cls.name] = cls
    return backends


#: solver name -> backend class (installed solvers only).
NATIVE_BACKENDS: dict[str, type[NativeBackend]] = _load_backends()

#: solver name -> what warm start means through its native API.
WARM_START_NOTES: dict[str, str] = {name: cls.warm_start_note for name, cls in NATIVE_BACKENDS.items()}


def native_backend(name: str) -> NativeBackend:
    """A fresh backend object for solver ``name``; raises an InputError naming the known ones."""
    try:
        return NATIVE_BACKENDS[name]()
    except KeyError:
        raise UnknownNativeBackendError(
            f"no native backend for solver {name!r}; known: {', '.join(sorted(NATIVE_BACKENDS))}") from None


from .sequence import (SequenceStep, ShiftFunction, replay_sequence, shift_by_one_stage,  # noqa: E402
                       shift_from_metas)  # (sequence uses native_backend, defined above)
