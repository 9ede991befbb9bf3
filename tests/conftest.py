"""Test set-up: pin BLAS/OpenMP to one thread before numpy or any solver is imported.

Threaded BLAS on the controller's tiny matrices is ~100x slower on this 2-core machine, and the
simulation tests time nothing but still should not fight each other for cores.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"
