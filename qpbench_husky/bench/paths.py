"""Registration of the replay paths implemented outside the bench layer (dispatch by name).

Layer: bench. The bench never imports those modules at import time: a path maps to a module
name, imported in the worker process (and in the parent to prepare a campaign) when a campaign
uses the path. Each module offers

- ``solve_request(request, chains, send) -> SolveReply`` (worker process, like the native path;
  ``chains`` is per-worker state keyed by ``request.chain``),
- ``supported_solvers(path, solvers) -> tuple[str, ...]``: which of ``solvers`` have cells,
- ``prepare(path, config, shapes) -> None`` (parent, before the run: e.g. build C code once;
  ``shapes`` lists the (formulation, horizon) pairs of the instances).

Values of :data:`EXTRA_PATH_COLUMNS` that a reply puts in ``extras`` become result columns.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import Any

__all__ = ["EXTRA_PATHS", "EXTRA_PATH_COLUMNS", "path_module", "path_handler"]

#: Path name -> module implementing it.
EXTRA_PATHS: dict[str, str] = {
    "cvxpy": "qpbench_husky.codegen.paths",
    "codegen": "qpbench_husky.codegen.paths",
    "codegen-float32": "qpbench_husky.codegen.paths",
}
#: Result columns an extra path may fill (from ``SolveReply.extras``).
EXTRA_PATH_COLUMNS: tuple[str, ...] = ("c_solve_time_s", "code_size_bytes", "data_size_bytes",
                                       "allocates_after_setup")


def path_module(path: str) -> ModuleType:
    """The module implementing ``path`` (one of :data:`EXTRA_PATHS`)."""
    return importlib.import_module(EXTRA_PATHS[path])


def path_handler(path: str) -> Callable[..., Any]:
    """``solve_request`` of the module implementing ``path``."""
    return path_module(path).solve_request
