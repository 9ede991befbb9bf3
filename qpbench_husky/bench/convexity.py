"""Convexity of a QP: whether its cost matrix has a negative eigenvalue (layer: bench)."""

from __future__ import annotations

import numpy as np
import qpsolvers
import scipy.sparse as spa
import scipy.sparse.linalg as spla

__all__ = ["detect_nonconvex"]


def detect_nonconvex(problem: qpsolvers.Problem, tol: float = 1e-9) -> bool:
    """True when the symmetrised P has an eigenvalue below ``-tol * max(1, |largest eigenvalue|)``.
    Dense eigen-decomposition up to 2000 variables, Lanczos (scipy eigsh) beyond."""
    P = problem.P
    n = P.shape[0]
    if spa.issparse(P) and n > 2000:
        P_sym = ((P + P.T) * 0.5).tocsc()
        smallest = float(spla.eigsh(P_sym, k=1, which="SA", return_eigenvectors=False)[0])
        largest = float(spla.eigsh(P_sym, k=1, which="LM", return_eigenvectors=False)[0])
    else:
        dense = P.toarray() if spa.issparse(P) else np.asarray(P, dtype=float)
        eig = np.linalg.eigvalsh(0.5 * (dense + dense.T)) if n else np.zeros(1)
        smallest, largest = float(eig[0]), float(np.max(np.abs(eig)))
    return smallest < -tol * max(1.0, abs(largest))
