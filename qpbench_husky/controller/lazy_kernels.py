"""Access to the compiled kernels of :mod:`.build_kernels`, importing them (and numba) on first use
(layer: controller): the replay and the reports import the controller's layout code but must not
import numba.
"""

from __future__ import annotations

import functools
from types import ModuleType

__all__ = ["build_kernels"]


@functools.cache
def build_kernels() -> ModuleType:
    """The :mod:`qpbench_husky.controller.build_kernels` module (imported once; ~60 ns afterwards)."""
    from . import build_kernels as module
    return module
