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
Paths named by a prefix (:data:`EXTRA_PATH_PREFIXES`: ``target:NAME``, one per target of the
targets table) are served by one module, which also offers ``check_path(path)`` (the name is
valid and its tools are here; ``InputError`` otherwise). :func:`check_paths` is the one check of
``--paths`` values.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import Any

__all__ = ["EXTRA_PATHS", "EXTRA_PATH_PREFIXES", "EXTRA_PATH_COLUMNS", "TARGET_COLUMNS", "path_module",
           "check_path_solvers",
           "path_handler", "is_extra_path", "check_paths"]

#: Path name -> module implementing it.
EXTRA_PATHS: dict[str, str] = {
    "cvxpy": "qpbench_husky.codegen.paths",
    "codegen": "qpbench_husky.codegen.paths",
    "codegen-float32": "qpbench_husky.codegen.paths",
}
#: Path-name prefix -> module implementing every path of that family.
EXTRA_PATH_PREFIXES: dict[str, str] = {"target:": "qpbench_husky.target.paths"}
#: Result columns of the target paths (meanings in docs/CONTRACTS.md).
TARGET_COLUMNS: tuple[str, ...] = (
    "target_precision", "target_clock_hz", "target_instructions", "target_cycles_low", "target_cycles_high",
    "target_time_low_s", "target_time_high_s", "target_instruction_mix", "target_iterations",
    "target_systick_instructions", "target_code_bytes", "target_const_bytes", "target_static_ram_bytes",
    "target_heap_peak_bytes", "target_stack_peak_bytes", "target_qp_data_bytes", "target_double_routines",
    "target_setup_instructions", "target_setup_cycles_low", "target_setup_cycles_high", "target_flash_bytes")
#: Result columns an extra path may fill (from ``SolveReply.extras``).
EXTRA_PATH_COLUMNS: tuple[str, ...] = ("c_solve_time_s", "code_size_bytes", "data_size_bytes",
                                       "allocates_after_setup", *TARGET_COLUMNS)


def _prefix_of(path: str) -> str | None:
    return next((p for p in EXTRA_PATH_PREFIXES if path.startswith(p)), None)


def is_extra_path(path: str) -> bool:
    """Whether ``path`` is implemented above the bench layer (a name or a prefix registered here)."""
    return path in EXTRA_PATHS or _prefix_of(path) is not None


def check_paths(option: str, values: Any) -> tuple[str, ...]:
    """``values`` (path names) checked, in order, duplicates removed: the names of
    :data:`~qpbench_husky.vocabulary.PATHS`, or a prefixed name its module accepts.
    Raises :class:`~qpbench_husky.errors.InputError` naming the first bad one."""
    from ..vocabulary import PATHS, check_choice

    out = tuple(dict.fromkeys(values))
    check_choice(option, "path", [v for v in out if _prefix_of(v) is None], PATHS)
    for value in out:
        if _prefix_of(value) is not None:
            path_module(value).check_path(value)
    return out


def path_module(path: str) -> ModuleType:
    """The module implementing ``path`` (one of :data:`EXTRA_PATHS`, or a name with a prefix of
    :data:`EXTRA_PATH_PREFIXES`)."""
    prefix = _prefix_of(path)
    return importlib.import_module(EXTRA_PATH_PREFIXES[prefix] if prefix is not None else EXTRA_PATHS[path])


def path_handler(path: str) -> Callable[..., Any]:
    """``solve_request`` of the module implementing ``path``."""
    handler: Callable[..., Any] = path_module(path).solve_request
    return handler


def check_path_solvers(names: Any, paths: Any) -> tuple[str, ...]:
    """The replay's solver names, each checked once (:func:`qpbench_husky.solvers.check_solver`),
    except a solver with only a C build (QOCO) where a path that runs it is asked for."""
    from ..solvers import check_solver

    extra = {s for p in paths if is_extra_path(p) for s in path_module(p).supported_solvers(p, names)}
    return tuple(n if n in extra else check_solver(n, allow_test_solvers=True) for n in dict.fromkeys(names))
