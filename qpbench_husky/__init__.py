"""qpbench-husky: QP-solver benchmarks on the MPC of a thrust-assisted quadruped.

Data flows one way: robot model -> simulation -> controller (builds a ``qpsolvers.Problem``) -> solve
-> instance log (``problems/``) -> replay / closed-loop benchmarks -> results (Parquet) -> reports.

Layer: package.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
