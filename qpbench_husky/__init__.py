"""qpbench-husky: QP-solver benchmarks on the MPC of a thrust-assisted quadruped.

Data flows one way: robot model -> simulation -> controller (builds a ``qpsolvers.Problem``) -> solve
-> instance log (``problems/``) -> replay / closed-loop benchmarks -> results (Parquet) -> reports.

The public API below is imported on first use (``qpbench_husky.replay`` imports the replay harness
only when asked for), so that ``import qpbench_husky`` stays cheap for the worker processes.

Layer: package.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Public name -> module that defines it.
_API: dict[str, str] = {
    "QpbenchError": "errors", "InputError": "errors", "DatasetError": "errors", "SolverError": "errors",
    "OUTCOMES": "outcomes", "FORMULATIONS": "vocabulary", "MODES": "vocabulary", "PATHS": "vocabulary",
    "Answer": "answer", "check_solver": "solvers", "available_solvers": "solvers",
    "environment_metadata": "envinfo", "PROFILES": "bench.profiles", "get_profile": "bench.profiles",
    "solver_kwargs": "bench.profiles", "kkt_residuals": "bench.kkt", "reference_solution": "bench.reference",
    "classify": "bench.classify", "CampaignConfig": "bench.plan", "replay": "bench.replay",
}

__all__ = [
    "__version__", "QpbenchError", "InputError", "DatasetError", "SolverError", "OUTCOMES", "FORMULATIONS",
    "MODES", "PATHS", "Answer", "check_solver", "available_solvers", "environment_metadata", "PROFILES",
    "get_profile", "solver_kwargs", "kkt_residuals", "reference_solution", "classify", "CampaignConfig", "replay",
]

if TYPE_CHECKING:
    from .answer import Answer
    from .bench.classify import classify
    from .bench.kkt import kkt_residuals
    from .bench.plan import CampaignConfig
    from .bench.profiles import PROFILES, get_profile, solver_kwargs
    from .bench.reference import reference_solution
    from .bench.replay import replay
    from .envinfo import environment_metadata
    from .errors import DatasetError, InputError, QpbenchError, SolverError
    from .outcomes import OUTCOMES
    from .solvers import available_solvers, check_solver
    from .vocabulary import FORMULATIONS, MODES, PATHS


def __getattr__(name: str) -> Any:
    """The public name ``name``, imported from its module on first use (PEP 562)."""
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'qpbench_husky' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
