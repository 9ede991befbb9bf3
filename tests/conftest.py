"""Test set-up: pin BLAS/OpenMP to one thread before numpy or any solver is imported.

Threaded BLAS on the controller's tiny matrices is ~100x slower on this 2-core machine, and the
simulation tests time nothing but still should not fight each other for cores.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"


import pytest  # noqa: E402 - after the thread pinning above


@pytest.fixture(scope="session")
def target_cache(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201 - a generator fixture
    """A private firmware-image cache for the test session (tests/target_support.py), shared by every
    target test so each image is built once."""
    from target_support import private_cache

    yield from private_cache(tmp_path_factory.mktemp("target-cache"))
