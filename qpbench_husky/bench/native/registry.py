"""The native backends by solver name (layer: bench).

``NATIVE_BACKENDS`` maps a solver name (as qpsolvers spells it) to its backend class;
:func:`native_backend` makes a fresh backend object.
"""

from __future__ import annotations

import importlib

from ...errors import SolverError
from .base import NativeBackend, UnknownNativeBackendError

__all__ = ["NATIVE_BACKENDS", "WARM_START_NOTES", "native_backend"]

#: module -> backend class name, one per solver.
_MODULES: dict[str, str] = {
    "clarabel_backend": "ClarabelBackend", "daqp_backend": "DAQPBackend", "osqp_backend": "OSQPBackend",
    "piqp_backend": "PIQPBackend", "proxqp_backend": "ProxQPBackend", "qpalm_backend": "QPALMBackend",
    "quadprog_backend": "QuadprogBackend"}


def _load_backends() -> dict[str, type[NativeBackend]]:
    """Import every backend. Their solver packages are dependencies of this package, so a backend
    that does not import is a broken installation or a bug: an error, never a silent drop."""
    backends: dict[str, type[NativeBackend]] = {}
    package = __name__.rpartition(".")[0]
    for module_name, class_name in _MODULES.items():
        try:
            module = importlib.import_module(f"{package}.{module_name}")
        except ImportError as exc:
            raise SolverError(f"native backend {module_name} does not import: {exc} "
                              f"(reinstall the package with its dependencies)") from exc
        cls = getattr(module, class_name)
        backends[cls.name] = cls
    return backends


#: solver name -> backend class.
NATIVE_BACKENDS: dict[str, type[NativeBackend]] = _load_backends()

#: solver name -> what warm start means through its native API.
WARM_START_NOTES: dict[str, str] = {name: cls.warm_start_note for name, cls in NATIVE_BACKENDS.items()}


def native_backend(name: str) -> NativeBackend:
    """A fresh backend object.

    Parameters
    ----------
    name : str
        Solver name as qpsolvers spells it, a key of :data:`NATIVE_BACKENDS`.

    Returns
    -------
    NativeBackend
        The backend, not yet set up.

    Raises
    ------
    UnknownNativeBackendError
        An InputError naming the solvers that have a native backend.
    """
    try:
        return NATIVE_BACKENDS[name]()
    except KeyError:
        raise UnknownNativeBackendError(
            f"no native backend for solver {name!r}; known: {', '.join(sorted(NATIVE_BACKENDS))}") from None
