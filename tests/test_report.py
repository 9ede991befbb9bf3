"""The solver pick of the replay report."""

from __future__ import annotations

from qpbench_husky.report.replay_report import MAX_DU0_N, pick_solver


def _row(solver, p99, median, success=1.0, du0=0.01, mode="cold", profile="default"):
    return {"solver": solver, "path": "qpsolvers", "profile": profile, "mode": mode, "success_rate": success,
            "n_cells": 10, "first_input_error_n_max": du0, "runtime_s": {"p99": p99, "median": median}}


def test_pick_is_the_lowest_p99_among_solvers_that_solved_everything_accurately():
    rows = [_row("fast_but_fails", 1e-5, 1e-6, success=0.9),
            _row("fast_but_off", 2e-5, 1e-6, du0=5 * MAX_DU0_N),
            _row("steady", 5e-5, 4e-5),
            _row("spiky", 9e-5, 1e-5),
            _row("other_mode", 1e-6, 1e-6, mode="warm")]
    assert pick_solver(rows)["solver"] == "steady"
    assert pick_solver(rows, mode="warm")["solver"] == "other_mode"
    assert pick_solver(rows, profile="high_accuracy") is None


def test_ties_on_p99_go_to_the_lower_median():
    rows = [_row("a", 5e-5, 3e-5), _row("b", 5e-5, 2e-5)]
    assert pick_solver(rows)["solver"] == "b"
