"""Pin BLAS/OpenMP to one thread: threaded BLAS on 16x16 matrices is ~100x slower on this machine (layer: base)."""

from __future__ import annotations

import os

__all__ = ["THREAD_ENV_VARS", "pin_threads_env", "limit_threads"]

THREAD_ENV_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                   "NUMEXPR_NUM_THREADS")


def pin_threads_env() -> None:
    """Set the thread variables to 1 unless the user set them; call before numpy is imported."""
    for var in THREAD_ENV_VARS:
        os.environ.setdefault(var, "1")


def limit_threads() -> object:
    """Limit already-loaded BLAS/OpenMP pools to one thread (threadpoolctl); keep the returned
    object alive for as long as the limit should hold."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1)
