"""Point 4: latency emulation (off, fixed, measured, recorded; hold and late on a missed deadline)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpbench_husky.closedloop.experiment import RunConfig, StepMetrics, metrics_row
from qpbench_husky.closedloop.runner import run_scenario
from qpbench_husky.closedloop.spec import RunOptions
from qpbench_husky.controller.delay import InputDelay

DURATION_S = 0.6  # 60 MPC steps: the trot has started (0.3 s), fast enough for the suite


def _run(**changes):  # noqa: ANN003, ANN202
    options = dataclasses.replace(RunOptions("trot", duration_s=DURATION_S, perturb=True, seed=1), **changes)
    return run_scenario(options)


def _same_trace(a, b) -> bool:  # noqa: ANN001
    return all(np.array_equal(a.trace[k], b.trace[k]) for k in ("base_pos_m", "rpy_rad", "thrust_n",
                                                                  "contact_force_n", "controller/u0"))


@pytest.fixture(scope="module")
def plain():  # noqa: ANN201
    return _run()


def test_latency_off_is_exactly_the_plain_run(plain) -> None:  # noqa: ANN001
    off = _run(latency="off", slowdown=7.0, on_miss="late")  # slowdown and policy are unused when off
    assert _same_trace(plain, off)
    assert off.summary["deadline_misses"] == 0 and "controller/latency_s" not in off.trace


def test_fixed_zero_equals_off(plain) -> None:  # noqa: ANN001
    zero = _run(latency="fixed:0")
    assert _same_trace(plain, zero)
    assert np.array_equal(zero.trace["controller/latency_s"], np.zeros(60))


def test_a_fixed_latency_below_the_period_delays_the_input(plain) -> None:  # noqa: ANN001
    late = _run(latency="fixed:4")
    assert late.summary["deadline_misses"] == 0
    assert not _same_trace(plain, late)
    # Thrust is the MPC's u0 thrust part: with 4 ms latency each new value appears 4 steps after its tick.
    assert np.allclose(late.trace["controller/latency_s"], 0.004)


def test_a_fixed_latency_above_the_period_misses_every_step() -> None:
    for policy in ("hold", "late"):
        result = _run(latency="fixed:12", on_miss=policy)
        n_mpc = len(result.trace["controller/t_s"])
        assert result.summary["deadline_misses"] == n_mpc == 60
        if policy == "hold":
            assert result.summary["dropped_answers"] == n_mpc  # every answer dropped, fallback applied
        else:
            assert result.summary["dropped_answers"] < n_mpc  # late answers are applied


def test_recorded_latencies_resimulate_a_run_exactly() -> None:
    measured = _run(latency="measured", slowdown=30.0)
    latencies = tuple(float(v) for v in measured.trace["controller/latency_s"])
    assert len(latencies) == 60 and max(latencies) > 0
    replayed = _run(latency="recorded", recorded_latency_s=latencies)
    assert _same_trace(measured, replayed)
    assert replayed.summary["deadline_misses"] == measured.summary["deadline_misses"]


def test_input_delay_rules() -> None:
    delay = InputDelay(lambda i, t: t, sim_dt_s=0.001, period_s=0.01, on_miss="hold")
    assert delay.submit(0, 0, delay.latency_of(0, 0.0), "a") == "now"
    assert delay.submit(10, 1, delay.latency_of(1, 0.0025), "b") == "pending"
    assert delay.due(12) is None and delay.due(13) == "b"  # ceil(2.5 ms / 1 ms) = 3 steps later
    assert delay.submit(20, 2, delay.latency_of(2, 0.011), "c") == "dropped"
    assert delay.deadline_misses == 1 and delay.dropped == 1
    late = InputDelay(lambda i, t: t, sim_dt_s=0.001, period_s=0.01, on_miss="late")
    assert late.submit(0, 0, late.latency_of(0, 0.025), "old") == "pending"   # due at 25
    assert late.submit(10, 1, late.latency_of(1, 0.002), "new") == "pending"  # due at 12
    assert late.due(12) == "new" and late.due(25) is None  # the older answer is stale by then
    assert late.deadline_misses == 1 and late.dropped == 1
    with pytest.raises(ValueError, match="on_miss"):
        InputDelay(lambda i, t: t, 0.001, 0.01, on_miss="skip")


def test_the_row_counts_misses_and_records_the_latency_per_step() -> None:
    config = RunConfig(solver="quadprog", scenario="trot", duration_s=DURATION_S, latency="fixed:15", reference=False)
    metrics = StepMetrics(reference=False)
    result = run_scenario(config.run_options(), hooks=[metrics])
    row = metrics_row(result, metrics)
    assert row["deadline_misses"] == 60 and row["latency_s"] == [0.015] * 60
    assert row["fallback_uses"] == row["qp_failures"] + 60
    assert len(row["mpc_t_s"]) == 60 and len(metrics.solve_time_s) == 60
