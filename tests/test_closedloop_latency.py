"""Point 4: latency emulation (off, fixed, measured, recorded; hold and late on a missed deadline)."""

from __future__ import annotations

import dataclasses
import math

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


# -- the exact physics step at which each answer first acts ---------------------------------------

SIM_DT_S, PERIOD_S, STEPS_PER_TICK = 0.001, 0.01, 10


def _applied_inputs(monkeypatch: pytest.MonkeyPatch, **changes):  # noqa: ANN003, ANN202
    """Run the trot with ``changes``; return the input u0 (16,) the controller applied at every
    physics step, and per MPC tick (step, latency, answer's plan (N, 16), solve status)."""
    from qpbench_husky.controller.mpc_qp import MPCConfig, decision_layout, nominal_inputs
    from qpbench_husky.controller.walking import WalkingController
    from qpbench_husky.robot.params import DEFAULT_PARAMS

    applied: list[np.ndarray] = []
    original = WalkingController.compute

    def compute(self, state):  # noqa: ANN001, ANN202
        out = original(self, state)
        applied.append(self._u0.copy())  # what this step's joint law and thrusters used
        return out

    monkeypatch.setattr(WalkingController, "compute", compute)
    ticks: list[dict] = []

    def hook(problem, outcome, meta) -> None:  # noqa: ANN001
        layout = decision_layout(meta.contact_schedule, MPCConfig(horizon=meta.horizon), meta.formulation)
        assert np.array_equal(layout.first_input_index, meta.first_input_index)
        plan = layout.inputs(outcome.solution.x) if outcome.status == "solved" else None
        nominal = nominal_inputs(meta.contact_schedule[:1], DEFAULT_PARAMS.total_mass_kg)[0]
        ticks.append({"step": STEPS_PER_TICK * meta.step_index, "plan": plan, "status": outcome.status,
                      "nominal": nominal, "outcome": outcome})

    options = dataclasses.replace(RunOptions("trot", duration_s=DURATION_S, perturb=True, seed=1), **changes)
    result = run_scenario(options, hooks=[hook])
    latencies = result.trace.get("controller/latency_s", np.zeros(len(ticks)))  # none recorded when off
    for tick, latency in zip(ticks, latencies, strict=True):
        tick["latency_s"] = float(latency)
    return np.array(applied), ticks, result


def _expected_inputs(ticks: list[dict], n_steps: int, on_miss: str) -> tuple[np.ndarray, list[int]]:
    """The documented rule (controller/delay.py), written out step by step: an answer of latency L
    first acts at step tick + ceil(L / 1 ms); L > period under "hold" drops it and applies the
    previous plan's next input at the tick; a late answer older than the one applied is dropped.
    Also returns the step at which each tick's answer first acts (-1: never)."""
    u = np.zeros(16)
    plan, age, last_tick = None, 0, -1
    pending: list[tuple[int, int]] = []  # (due step, tick index)
    first_acts = [-1] * len(ticks)
    by_step = {t["step"]: i for i, t in enumerate(ticks)}
    out = []
    for step in range(n_steps):
        ready = [p for p in pending if p[0] <= step]
        if ready:
            pending = [p for p in pending if p[0] > step]
            _, i = max(ready, key=lambda p: p[1])
            if i >= last_tick:
                plan, age, last_tick, u = ticks[i]["plan"], 0, i, ticks[i]["plan"][0]
                first_acts[i] = step
        i = by_step.get(step)
        if i is not None:
            latency = ticks[i]["latency_s"]
            if ticks[i]["status"] != "solved" or (latency > PERIOD_S and on_miss == "hold"):
                age += 1  # nothing left to fall back on: the weight on the planned stance legs
                u = plan[age] if plan is not None and age < len(plan) else ticks[i]["nominal"]
            else:
                delay = math.ceil(latency / SIM_DT_S - 1e-9)
                if delay <= 0:
                    plan, age, last_tick, u = ticks[i]["plan"], 0, i, ticks[i]["plan"][0]
                    first_acts[i] = step
                else:
                    pending.append((step + delay, i))
        out.append(u)
    return np.array(out), first_acts


# Per-tick latencies (ms) covering every case: at once, within the period (1, 2.5 -> 3, 10 steps),
# exactly the period, and misses (10.5, 12 ms) alone and two in a row.
_PATTERN_MS = (0.0, 4.0, 2.5, 10.0, 12.0, 1.0, 10.5, 11.0, 7.0, 0.3)


@pytest.mark.parametrize("on_miss", ["hold", "late"])
def test_each_answer_first_acts_at_its_tick_plus_its_latency(monkeypatch: pytest.MonkeyPatch, on_miss: str) -> None:
    latencies = tuple(_PATTERN_MS[i % len(_PATTERN_MS)] * 1e-3 for i in range(60))
    applied, ticks, result = _applied_inputs(monkeypatch, latency="recorded", recorded_latency_s=latencies,
                                             on_miss=on_miss)
    assert len(applied) == 600 and len(ticks) == 60
    expected, first_acts = _expected_inputs(ticks, len(applied), on_miss)
    np.testing.assert_array_equal(applied, expected)
    # Spelled out for the first ticks: 0 ms acts at its tick, 4 ms four steps later, 2.5 ms three.
    assert first_acts[:4] == [0, 14, 23, 40]
    if on_miss == "hold":
        # Tick 3's answer (10 ms) lands at step 40, the step of tick 4, whose 12 ms answer is dropped:
        # the previous plan's next input acts from 40 until tick 5's answer (1 ms) lands at 51.
        assert first_acts[4] == -1 and first_acts[5] == 51
        np.testing.assert_array_equal(applied[40:51], np.repeat(ticks[3]["plan"][[1]], 11, axis=0))
        np.testing.assert_array_equal(applied[51], ticks[5]["plan"][0])
        assert result.summary["dropped_answers"] == 18  # 3 misses in each of the 6 rounds of the pattern
    else:  # late: 12 ms after tick 4 is step 52, but tick 5's answer (1 ms) acted at 51: stale
        assert first_acts[4] == -1 and first_acts[5] == 51
    assert result.summary["deadline_misses"] == 18


def test_measured_latencies_act_at_the_step_their_latency_gives(monkeypatch: pytest.MonkeyPatch) -> None:
    applied, ticks, result = _applied_inputs(monkeypatch, latency="measured", slowdown=10.0)
    expected, first_acts = _expected_inputs(ticks, len(applied), "hold")
    # Exact but for the nominal fallback's weight share, whose mass is summed in another order here.
    np.testing.assert_allclose(applied, expected, rtol=0.0, atol=1e-9)
    for tick, first in zip(ticks, first_acts):
        if tick["latency_s"] <= PERIOD_S:
            assert first == tick["step"] + math.ceil(tick["latency_s"] / SIM_DT_S - 1e-9)
    assert result.summary["deadline_misses"] == sum(t["latency_s"] > PERIOD_S for t in ticks)


def test_without_latency_each_answer_acts_at_its_own_tick(monkeypatch: pytest.MonkeyPatch) -> None:
    applied, ticks, _ = _applied_inputs(monkeypatch)
    expected, first_acts = _expected_inputs(ticks, len(applied), "hold")
    np.testing.assert_array_equal(applied, expected)
    assert first_acts == [t["step"] for t in ticks]


def test_a_run_of_missed_deadlines_uses_up_the_plan_then_the_weight_share(monkeypatch: pytest.MonkeyPatch) -> None:
    """Seven answers in a row miss their deadline: the last plan's inputs 1-4 act in turn, then (the
    horizon used up) the nominal weight share on the planned stance legs, until an answer is in time."""
    latencies = tuple(0.012 if 2 <= i <= 8 else 0.0 for i in range(60))
    applied, ticks, result = _applied_inputs(monkeypatch, latency="recorded", recorded_latency_s=latencies)
    expected, _ = _expected_inputs(ticks, len(applied), "hold")
    np.testing.assert_allclose(applied, expected, rtol=0.0, atol=1e-9)
    for age, tick in enumerate(range(2, 6), start=1):
        np.testing.assert_array_equal(applied[10 * tick], ticks[1]["plan"][age])
    np.testing.assert_allclose(applied[60], ticks[6]["nominal"], atol=1e-9)  # age 5 = the horizon
    assert result.summary["dropped_answers"] == 7


def test_a_failed_solve_falls_back_at_its_tick_and_is_counted(monkeypatch: pytest.MonkeyPatch) -> None:
    from qpbench_husky.controller import walking
    from qpbench_husky.controller.types import SolveOutcome

    original, calls = walking.solve_checked, {"n": 0}

    def failing_every_fifth(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        out = original(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] % 10 == 0:  # no answer at all
            return SolveOutcome(None, "failed", out.solve_time_s, False, "injected")
        if calls["n"] % 10 == 5:  # an answer our check rejects: kept for the log, not applied
            return SolveOutcome(out.solution, "inaccurate", out.solve_time_s, False, "injected")
        return out

    monkeypatch.setattr(walking, "solve_checked", failing_every_fifth)
    applied, ticks, result = _applied_inputs(monkeypatch, latency="fixed:3")
    expected, first_acts = _expected_inputs(ticks, len(applied), "hold")
    np.testing.assert_array_equal(applied, expected)
    failed = [t for t in ticks if t["status"] != "solved"]
    assert len(failed) == 12 and result.summary["qp_failures"] == 12
    for t in failed:  # what the hooks (the instance log) see of a failure
        out = t["outcome"]
        assert out.used_fallback is True and out.error == "injected" and out.solve_time_s > 0
        assert (out.solution is None) == (t["status"] == "failed")  # a rejected answer is kept for the log
    assert all(not t["outcome"].used_fallback for t in ticks if t["status"] == "solved")


def test_the_joint_law_is_timed_as_leg_control(monkeypatch: pytest.MonkeyPatch) -> None:
    """A 0.2 ms stall added to every call of the compiled joint law shows up in the controller's
    leg_control time, every step of it (and nowhere near as much without it)."""
    import time as _time

    from qpbench_husky.controller import walking

    original, stalls = walking.step_commands, []

    def slow(*args):  # noqa: ANN002, ANN202
        t0 = _time.perf_counter()
        _time.sleep(2e-4)
        stalls.append(_time.perf_counter() - t0)
        return original(*args)

    monkeypatch.setattr(walking, "step_commands", slow)
    _, _, result = _applied_inputs(monkeypatch)
    leg_control = result.summary["timing_s"]["leg_control"]
    # The first call is the compile warm-up in the controller's constructor, outside every bucket (on
    # a loaded machine one sleep can take milliseconds, so it is left out rather than tolerated).
    timed = sum(stalls[1:])
    assert len(stalls) > 600 and timed >= 600 * 2e-4 and leg_control >= 0.99 * timed
    assert leg_control <= result.summary["timing_s"]["controller"]


def test_a_delayed_answer_refreshes_the_leg_plan_when_it_lands(monkeypatch: pytest.MonkeyPatch) -> None:
    """The stance legs' feed-forward (J^T f) needs the new forces the step they act: the leg plan is
    refreshed at every tick and again when a delayed answer lands, with that answer's input."""
    from qpbench_husky.controller import walking

    original, seen = walking.plan_legs, []

    def recording(*args):  # noqa: ANN002, ANN202
        seen.append(np.array(args[6]))  # the input u0 the plan is made with
        return original(*args)

    monkeypatch.setattr(walking, "plan_legs", recording)
    applied, ticks, _ = _applied_inputs(monkeypatch, latency="fixed:4")
    in_loop = seen[-2 * len(ticks):]  # (the controller's set-up warms the compiled plan once before)
    assert len(in_loop) == 2 * len(ticks) and len(seen) - len(in_loop) <= 1  # every tick, every landing 4 steps later
    for i, tick in enumerate(ticks):
        np.testing.assert_array_equal(in_loop[2 * i + 1], tick["plan"][0])
