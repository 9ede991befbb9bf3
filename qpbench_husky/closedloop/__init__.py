"""Closed-loop benchmarks: the run loop with solvers in the loop (layer: closedloop)."""
