"""Registry of the QP solvers qpsolvers can call on this machine, and the one solver-name check
(layer: base).

Each entry says which installed distribution provides the solver, its version, and whether the
solver takes dense matrices, sparse (CSC) matrices, or both, as qpsolvers reports in
``qpsolvers.dense_solvers`` / ``qpsolvers.sparse_solvers``. Importing this module registers our own
adapters (:mod:`qpbench_husky.adapters`: qpSWIFT, qpOASES, HPIPM and HPIPM's OCP interface) in
qpsolvers' registry where their packages are installed, so they are checked, listed and called like
every other solver name.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import qpsolvers
import qpsolvers.solvers

from .adapters import ADAPTERS, register_adapters
from .errors import InputError

__all__ = ["SolverInfo", "available_solvers", "solver_info", "check_solver", "resolve_test_solver",
           "SOLVER_MODULES", "not_installed_solvers"]

#: qpsolvers solver name -> the top-level module its backend imports, where the two differ.
#: (Every other solver imports a module of its own name.)
SOLVER_MODULES: dict[str, str] = {
    "copt": "coptpy",
    "gurobi": "gurobipy",
    "highs": "highspy",
    "hpipm": "hpipm_python",
    "jaxopt_osqp": "jaxopt",
    "proxqp": "proxsuite",
    "qpswift": "qpSWIFT",
    "sip": "sip_qp_python",
}

register_adapters()


@dataclass(frozen=True)
class SolverInfo:
    """One solver: ``name`` as qpsolvers spells it, the ``distribution`` that provides it and its
    ``version`` (None when the installed metadata does not say), and the matrix formats it takes."""

    name: str
    distribution: str | None
    version: str | None
    dense: bool
    sparse: bool

    @property
    def matrix_format(self) -> str:
        """``"dense"``, ``"sparse"`` or ``"dense+sparse"``."""
        return "+".join(kind for kind, ok in (("dense", self.dense), ("sparse", self.sparse)) if ok)

    def as_dict(self) -> dict[str, object]:
        """JSON-serialisable form (used by ``qpbench-husky solvers --json``)."""
        return {"name": self.name, "distribution": self.distribution, "version": self.version,
                "dense": self.dense, "sparse": self.sparse, "matrix_format": self.matrix_format}


def _distribution_of(module: str) -> tuple[str | None, str | None]:
    """(distribution name, version) of the installed distribution providing ``module``."""
    # Wheels built with cmeel (proxsuite, pin) install under a prefix directory, so their files do
    # not map back to the module name; their distribution is named after the module instead.
    candidates = [*importlib.metadata.packages_distributions().get(module, []), module]
    for dist in candidates:
        try:
            return dist, importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None, None


def _is_adapter(name: str) -> bool:
    """True if qpsolvers calls our own adapter for ``name`` (:mod:`qpbench_husky.adapters`)."""
    function = qpsolvers.solvers.solve_function.get(name)
    return name in ADAPTERS and getattr(function, "__module__", "").startswith("qpbench_husky.adapters")


def _supported_by_qpsolvers(name: str) -> bool:
    """True if qpsolvers has an interface for ``name`` (installed or not)."""
    # qpsolvers.solvers defines ``<name>_solve_qp`` for every solver it supports (None when the
    # backend failed to import).
    return hasattr(qpsolvers.solvers, f"{name}_solve_qp")


def not_installed_solvers() -> tuple[str, ...]:
    """The solvers qpsolvers knows but cannot call here.

    Returns
    -------
    tuple of str
        Names of the solvers qpsolvers has an interface for whose backend is not installed, sorted.
    """
    known = {name[:-len("_solve_qp")] for name in dir(qpsolvers.solvers) if name.endswith("_solve_qp")} | set(ADAPTERS)
    return tuple(sorted(name for name in known if name not in qpsolvers.available_solvers))


@cache
def available_solvers() -> tuple[SolverInfo, ...]:
    """The solvers qpsolvers can call here.

    Returns
    -------
    tuple of SolverInfo
        Every solver in ``qpsolvers.available_solvers``, sorted by name, with the distribution that
        provides it, its version and the matrix formats it takes.
    """
    out = []
    for name in sorted(qpsolvers.available_solvers):
        dist, version = _distribution_of(ADAPTERS[name].module if _is_adapter(name) else SOLVER_MODULES.get(name, name))
        out.append(SolverInfo(name=name, distribution=dist, version=version,
                              dense=name in qpsolvers.dense_solvers,
                              sparse=name in qpsolvers.sparse_solvers))
    return tuple(out)


def resolve_test_solver(name: str) -> Callable[..., Any]:
    """The function named by a ``"module:function"`` solver name.

    Parameters
    ----------
    name : str
        ``"module:function"``: a function ``f(problem, initvals=None, **kwargs) -> qpsolvers.Solution``
        (a test solver) importable from ``sys.path``.

    Returns
    -------
    callable
        The function.

    Raises
    ------
    InputError
        When the module does not import or has no such callable.
    """
    module_name, _, attr = name.partition(":")
    if not module_name or not attr:
        raise InputError(f"solver {name!r}: expected a qpsolvers name or 'module:function'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(f"solver {name!r}: cannot import module {module_name!r} ({exc})") from None
    func: object = getattr(module, attr, None)
    if not callable(func):
        raise InputError(f"solver {name!r}: module {module_name!r} has no function {attr!r}")
    return func


def check_solver(name: str, allow_test_solvers: bool = False) -> str:
    """The one solver-name check, used by every command and by the replay worker.

    Parameters
    ----------
    name : str
        A solver name as qpsolvers spells it, or (with ``allow_test_solvers``) ``"module:function"``.
    allow_test_solvers : bool
        Accept ``"module:function"`` names of importable functions (the replay harness's test
        solvers).

    Returns
    -------
    str
        ``name``, unchanged.

    Raises
    ------
    InputError
        Naming the solver and listing the solvers that are available here.
    """
    if name in qpsolvers.available_solvers:
        return name
    if ":" in name and allow_test_solvers:
        resolve_test_solver(name)
        return name
    known = ", ".join(sorted(qpsolvers.available_solvers))
    # qpsolvers knows more solvers than are installed; say which case this is.
    adapter = ADAPTERS.get(name)
    if adapter is not None:
        how = f"pip install 'qpbench-husky[{adapter.extra}]'" if adapter.extra else f"pip install {adapter.distribution}"
        raise InputError(f"solver {name!r} needs the package {adapter.distribution}, not installed here "
                         f"(on a platform without its wheel it cannot be; otherwise: {how}; available: {known})")
    if _supported_by_qpsolvers(name):
        raise InputError(f"solver {name!r} is supported by qpsolvers but not installed here "
                         f"(available: {known})")
    raise InputError(f"unknown solver {name!r} (available: {known})")


def solver_info(name: str) -> SolverInfo:
    """The :class:`SolverInfo` of one available solver; :class:`InputError` if unknown."""
    check_solver(name)
    return next(info for info in available_solvers() if info.name == name)
