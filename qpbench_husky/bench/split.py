"""What qpsolvers' ``build_time`` / ``solve_time`` split contains, per solver (qpsolvers 4.x).

qpsolvers starts its "solve" clock just before the one call it makes into the solver and its
"build" clock at entry, so "build" is our-problem-to-solver-format conversion plus whatever solver
calls come before that one call. Where a solver has a separate setup step (OSQP, PIQP, Clarabel,
HiGHS) the factorisation falls into "build"; where it has a single entry point (quadprog, DAQP,
ProxQP's one-shot ``solve``, SCS) everything the solver does falls into "solve". The two figures
therefore cannot be compared across solvers as "setup vs iterations"; compare the totals, or the
native path, for that.

On the ``native`` path the results' ``build_time_s`` is the per-step update (new vectors or matrix
values pushed into the solver object, plus our layout conversion) and ``solve_time_s`` the native
solve call; the one-off setup is ``setup_time_s``.

Layer: bench.
"""

from __future__ import annotations

__all__ = ["BUILD_SOLVE_SPLIT", "NATIVE_SPLIT", "split_meaning"]

#: solver -> (what "build" holds; what "solve" holds), qpsolvers path.
BUILD_SOLVE_SPLIT: dict[str, tuple[str, str]] = {
    "clarabel": ("CSC conversion, cone stacking and the DefaultSolver constructor (data copy, "
                 "equilibration, KKT structure)", "solver.solve(): interior-point iterations with their "
                 "numeric factorisations"),
    "daqp": ("stacking bounds, G and A into DAQP's dense two-sided form", "daqp.solve: everything the "
             "solver does (factorisation of H and the active-set iterations)"),
    "highs": ("CSC conversion, HighsModel assembly, Highs() object and passModel", "run(): the QP solve"),
    "osqp": ("CSC conversion, stacking [G; A; I], OSQP() and setup(), which factorises the KKT matrix "
             "(the dominant cost on small QPs), and the warm start", "solve(): ADMM iterations only"),
    "piqp": ("conversion and solver.setup() (KKT structure and first factorisation)",
             "solve(): interior-point iterations"),
    "proxqp": ("merging G and the bounds into ProxQP's C, l, u only",
               "the one-shot proxsuite solve: model setup, factorisation and iterations"),
    "quadprog": ("conversion to quadprog's form (C = -G', b = -h, equalities first)",
                 "solve_qp: Cholesky of P and the dual active-set iterations"),
    "scs": ("cone data: stacking A, G and the box cone into CSC", "scs.solve: setup (factorisation) and "
            "iterations"),
}

NATIVE_SPLIT: tuple[str, str] = ("per-step update() of the native solver object plus our layout conversion",
                                 "the native solve call")


def split_meaning(solver: str, path: str = "qpsolvers") -> dict[str, str] | None:
    """{"build": ..., "solve": ...} for a solver and path, None when unknown (e.g. a test solver)."""
    pair = NATIVE_SPLIT if path == "native" else BUILD_SOLVE_SPLIT.get(solver)
    return None if pair is None else {"build": pair[0], "solve": pair[1]}
