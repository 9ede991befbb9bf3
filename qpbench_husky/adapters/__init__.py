"""Our own solver functions registered under qpsolvers names, for solvers that qpsolvers cannot reach
on PyPI packages (layer: base).

qpsolvers calls a solver by name through ``qpsolvers.solvers.solve_function[name](problem, initvals,
verbose, **kwargs)``. For three solvers its backend imports a module that no PyPI package installs,
while a PyPI package does ship the solver under another entry point:

==============  ==================================  ==============================================
name            qpsolvers' backend imports          what we call instead
==============  ==================================  ==============================================
``qpswift``     ``qpSWIFT`` (built from source)      ``qpSWIFT_sparse_bindings`` (:mod:`.qpswift`)
``qpoases``     ``qpoases`` (built from source)      casadi's qpOASES plugin (:mod:`.qpoases`)
``hpipm``       ``hpipm_python`` (not on PyPI)       HPIPM's C API in casadi's wheel (:mod:`.hpipm`)
``hpipm_ocp``   (no qpsolvers backend)               HPIPM's OCP QP, same library (:mod:`.hpipm`)
==============  ==================================  ==============================================

:func:`register_adapters` puts each whose package is installed into qpsolvers' registry
(``solve_function``, ``available_solvers``, ``dense_solvers``/``sparse_solvers``), the way
``codegen/inloop.py`` registers the generated C solvers; :mod:`qpbench_husky.solvers` calls it on
import, so every process that checks a solver name (every command, the replay's workers, the
closed loop's children) has them. Whether a package is installed is decided without importing it
(``importlib.util.find_spec`` and, for HPIPM, the library files in casadi's package directory), so
the registration costs no import time; a solver whose package is absent (qpSWIFT has no aarch64
wheel) is simply not registered and is listed as not installed.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import qpsolvers
import qpsolvers.solvers

__all__ = ["Adapter", "ADAPTERS", "adapter_installed", "register_adapters", "installed_adapters"]


@dataclass(frozen=True)
class Adapter:
    """One registered solver: its qpsolvers ``name``, the ``module`` that must be importable, the PyPI
    ``distribution`` that provides it (and ``extra``, the qpbench-husky extra that installs it, if
    any), the matrix formats it takes and its solve function (``module:attr`` under this package)."""

    name: str
    module: str
    distribution: str
    dense: bool
    sparse: bool
    function: str
    extra: str | None = None
    #: Files that must exist in the module's package directory (HPIPM's libraries in casadi's).
    files: tuple[str, ...] = ()

    def solve_function(self) -> Callable[..., Any]:
        """The qpsolvers-style solve function (imports its module now)."""
        module_name, _, attr = self.function.partition(":")
        function: Callable[..., Any] = getattr(importlib.import_module(f"{__name__}.{module_name}"), attr)
        return function


ADAPTERS: dict[str, Adapter] = {a.name: a for a in (
    Adapter("qpswift", "qpSWIFT_sparse_bindings", "qpswift-sparse-bindings", True, True, "qpswift:solve_problem"),
    Adapter("qpoases", "casadi", "casadi", True, False, "qpoases:solve_problem", extra="casadi",
            files=("libcasadi_conic_qpoases.so",)),
    Adapter("hpipm", "casadi", "casadi", True, False, "hpipm:solve_dense", extra="casadi",
            files=("libhpipm.so", "libblasfeo.so")),
    Adapter("hpipm_ocp", "casadi", "casadi", False, True, "hpipm:solve_ocp", extra="casadi",
            files=("libhpipm.so", "libblasfeo.so")),
)}


def adapter_installed(adapter: Adapter) -> bool:
    """Whether the adapter's module (and its files) are installed, found without importing it."""
    try:
        spec = importlib.util.find_spec(adapter.module)
    except (ImportError, ValueError):
        return False
    if spec is None:
        return False
    if adapter.files:
        from pathlib import Path

        where = [Path(p) for p in (spec.submodule_search_locations or [])]
        return any(all((d / f).is_file() for f in adapter.files) for d in where)
    return True


def _lazy(adapter: Adapter) -> Callable[..., Any]:
    """The solve function, its module imported at the first call (registration stays import-free)."""
    def solve(problem: qpsolvers.Problem, **kwargs: Any) -> qpsolvers.Solution:
        function = adapter.solve_function()
        qpsolvers.solvers.solve_function[adapter.name] = function  # later calls go straight to it
        return function(problem, **kwargs)

    solve.__name__ = f"{adapter.name}_solve_problem"
    return solve


def register_adapters() -> tuple[str, ...]:
    """Register every installed adapter in qpsolvers' registry (idempotent); returns their names."""
    names = []
    for adapter in ADAPTERS.values():
        if not adapter_installed(adapter):
            continue
        names.append(adapter.name)
        if adapter.name in qpsolvers.available_solvers:
            continue
        qpsolvers.solvers.solve_function[adapter.name] = _lazy(adapter)
        qpsolvers.available_solvers.append(adapter.name)
        for wanted, registry in ((adapter.dense, qpsolvers.dense_solvers), (adapter.sparse, qpsolvers.sparse_solvers)):
            if wanted and adapter.name not in registry:
                registry.append(adapter.name)
    return tuple(names)


def installed_adapters() -> tuple[str, ...]:
    """Names of the adapters whose packages are installed here."""
    return tuple(a.name for a in ADAPTERS.values() if adapter_installed(a))
