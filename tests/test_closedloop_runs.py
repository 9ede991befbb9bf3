"""Points 2, 3, 5: one configuration per row, its metrics, seeds, determinism, and the margins."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from qpbench_husky.closedloop import experiment
from qpbench_husky.closedloop.experiment import RunConfig, run_config
from qpbench_husky.closedloop.results import CLOSED_LOOP_SCHEMA, KEY_COLUMNS
from qpbench_husky.closedloop.spec import PERTURB_ANGLE_RAD, PERTURB_POS_M, PERTURB_PUSH_S, perturbation
from qpbench_husky.controller.walking import WalkingConfig
from qpbench_husky.errors import InputError

TRACES = ("trace_t_s", "trace_y_m", "trace_roll_rad", "trace_thrust_total_n")


@pytest.fixture(scope="module")
def row() -> dict:
    return run_config(RunConfig(solver="quadprog", scenario="trot", duration_s=0.6, seed=2))


def test_a_row_has_every_column_of_the_contract(row: dict) -> None:
    execution = {"backend", "n_workers", "worker_pid", "max_push_n", "max_slowdown", "planned_duration_s",
                 "min_clock_hz"}
    assert set(CLOSED_LOOP_SCHEMA.names) - set(row) <= execution
    assert set(row) <= set(CLOSED_LOOP_SCHEMA.names)
    assert tuple(row[k] for k in KEY_COLUMNS) == RunConfig(solver="quadprog", scenario="trot", duration_s=0.6,
                                                            seed=2).key()


def test_the_metrics_describe_the_run(row: dict) -> None:
    assert row["status"] == "ok" and row["survived"] is True and row["t_fail_s"] is None
    assert row["duration_s"] == pytest.approx(0.6)
    assert run_config(RunConfig(solver="quadprog", scenario="trot", duration_s=0.2))["planned_duration_s"] == 0.2
    # The commanded speed ramps from 0 at the gait start to v_des over speed_ramp_s: by 0.6 s the
    # reference has moved v_des / ramp x (0.6 - start)^2 / 2 (22.5 mm). The MPC tracks it with a lag
    # (the robot starts from rest, and the trot's first steps push less): measured 65 % of it.
    cfg = WalkingConfig()
    walking_s = 0.6 - cfg.gait.start_s
    commanded_m = cfg.v_des_m_s / cfg.speed_ramp_s * walking_s**2 / 2
    assert 0.5 * commanded_m < row["distance_m"] < 1.1 * commanded_m
    assert row["rms_height_err_m"] < 0.03 and row["max_abs_roll_rad"] < 0.2
    assert len(row["peak_thrust_n"]) == 4 and len(row["mean_thrust_n"]) == 4
    total = np.asarray(row["trace_thrust_total_n"])
    assert row["thrust_impulse_ns"] == pytest.approx(total.sum() * 0.01)
    assert row["qp_failures"] == 0 and row["fallback_uses"] == 0 and row["max_consecutive_failures"] == 0
    assert 0 < row["solve_time_median_s"] <= row["solve_time_p99_s"] <= row["solve_time_max_s"] < 1.0
    # quadprog solves the dense QP exactly: its first input matches the reference to rounding
    assert row["du0_max_n"] < 1e-6 and row["du0_median_n"] <= row["du0_max_n"]
    assert len(row["trace_t_s"]) == 60 and all(len(row[k]) == 60 for k in TRACES)
    assert len(row["mpc_t_s"]) == 60 and row["latency_s"] == [0.0] * 60
    assert 0.0 < row["max_friction_ratio_mpc"] <= 0.6 + 1e-6  # the MPC's pyramid holds


def test_a_looser_profile_moves_the_first_input_and_no_reference_leaves_du0_empty() -> None:
    base = RunConfig(solver="osqp", scenario="trot", duration_s=0.4, profile="low_accuracy")
    low = run_config(base)
    assert low["du0_max_n"] > 1e-4  # OSQP at 1e-3 is visibly off the exact answer
    none = run_config(dataclasses.replace(base, reference=False))
    assert none["du0_max_n"] is None and none["du0_median_n"] is None


def test_same_seed_same_run_and_seeds_perturb_the_start(row: dict) -> None:
    again = run_config(RunConfig(solver="quadprog", scenario="trot", duration_s=0.6, seed=2))
    for key in TRACES + ("mpc_t_s",):
        assert again[key] == row[key]
    other = run_config(RunConfig(solver="quadprog", scenario="trot", duration_s=0.6, seed=3))
    assert other["trace_y_m"] != row["trace_y_m"]
    p = perturbation(3)
    assert np.all(np.abs(p.base_pos_m) <= PERTURB_POS_M) and np.all(np.abs(p.base_rpy_rad) <= PERTURB_ANGLE_RAD)
    assert abs(p.push_shift_s) <= PERTURB_PUSH_S and perturbation(3).push_shift_s == p.push_shift_s


def test_the_seed_shifts_the_push_onset() -> None:
    from qpbench_husky.closedloop.scenarios import SCENARIOS

    spec = SCENARIOS["push"]
    config = RunConfig(solver="quadprog", scenario="push", seed=5)
    start = spec.world_config(config.run_options()).pushes[0].start_s
    assert start == pytest.approx(1.0 + perturbation(5).push_shift_s) and start != 1.0


def test_bad_configurations_are_refused() -> None:
    with pytest.raises(InputError, match="unknown profile"):
        RunConfig(solver="quadprog", scenario="beam", profile="best").check()
    with pytest.raises(InputError, match="max_slowdown needs"):
        RunConfig(solver="quadprog", scenario="beam", experiment="max_slowdown").check()
    with pytest.raises(InputError, match="max_push needs"):
        RunConfig(solver="quadprog", scenario="beam", experiment="max_push").check()


class _FakeResult:
    """Ten MPC steps, ``missed`` of them past their deadline."""

    def __init__(self, survived: bool, solve_s: float, missed: int = 0) -> None:
        self.summary = {"survived": survived, "deadline_misses": missed}
        self.trace = {"controller/t_s": [0.0] * 10}
        self.solve_s = solve_s


def _fake_simulation(monkeypatch: pytest.MonkeyPatch, survives, calls: list,  # noqa: ANN001
                     missed=lambda value: 0.0) -> None:  # noqa: ANN001
    """Replace the simulation by a rule on the varied parameter (``missed``: the fraction of answers
    past their deadline); metrics_row passes the verdict through."""
    def simulate(config, reference, log_dir=None, **changes):  # noqa: ANN001, ANN003, ANN202
        value = changes.get("push_force_n", changes.get("slowdown"))
        calls.append(value)
        metrics = experiment.StepMetrics(False)
        metrics.solve_time_s = [0.0005] * 10
        return _FakeResult(survives(value), 0.0005, round(10 * missed(value))), metrics

    monkeypatch.setattr(experiment, "_simulate", simulate)
    monkeypatch.setattr(experiment, "metrics_row", lambda result, metrics: {"survived": result.summary["survived"],
                                                                            "error": None})


def test_max_push_bisects_to_half_a_newton(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list = []
    _fake_simulation(monkeypatch, lambda f: f <= 23.3, calls)
    out = experiment._max_push(RunConfig(solver="quadprog", scenario="push", experiment="max_push"))
    assert out["max_push_n"] == 23.0 and out["survived"] is True
    assert calls[:2] == [60.0, 0.0] and len(calls) <= 10
    assert all(c % 0.5 == 0 for c in calls)
    calls.clear()
    _fake_simulation(monkeypatch, lambda f: True, calls)
    assert experiment._max_push(RunConfig(solver="quadprog", scenario="push", experiment="max_push"))["max_push_n"] == 60.0


def test_max_slowdown_bisects_to_ten_percent(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list = []
    _fake_simulation(monkeypatch, lambda s: s <= 17.0, calls)
    config = RunConfig(solver="quadprog", scenario="beam", experiment="max_slowdown", latency="measured")
    out = experiment._max_slowdown(config)
    assert 17.0 / 1.1 <= out["max_slowdown"] <= 17.0 and calls[0] == 1.0
    calls.clear()
    _fake_simulation(monkeypatch, lambda s: s < 1.0, calls)
    assert experiment._max_slowdown(config)["max_slowdown"] is None and calls == [1.0]
    assert math.isfinite(experiment.MAX_SLOWDOWN_LIMIT)


def test_max_slowdown_is_not_measurable_when_the_walk_needs_no_answer(monkeypatch: pytest.MonkeyPatch) -> None:
    # The walk survives every slowdown; beyond 50x every answer misses its 10 ms deadline (the robot
    # walked on the fallback input alone). The search used to report 1e4 ("survives a CPU 10 000x slower").
    calls: list = []
    _fake_simulation(monkeypatch, lambda s: True, calls, missed=lambda s: min(1.0, s / 50))
    config = RunConfig(solver="quadprog", scenario="beam", experiment="max_slowdown", latency="measured")
    out = experiment._max_slowdown(config)
    assert out["max_slowdown"] is None and calls[-1] >= 50
    assert out["error"].startswith("not measurable: the robot survived slowdown") and "every answer" in out["error"]
    # A walk that falls from 12x on, with answers in time below it: a margin, from runs that used them.
    _fake_simulation(monkeypatch, lambda s: s < 12, calls, missed=lambda s: min(1.0, s / 50))
    out = experiment._max_slowdown(config)
    assert 12 / 1.1 <= out["max_slowdown"] < 12 and out["error"] is None
