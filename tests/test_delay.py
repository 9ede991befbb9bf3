"""InputDelay's rules one by one (controller/delay.py): when an answer acts, what a miss drops, which
late answer is stale. The closed loop's use of them: tests/test_closedloop_latency.py."""

from __future__ import annotations

import pytest

from qpbench_husky.controller.delay import ON_MISS, InputDelay

DT, PERIOD = 0.001, 0.01


def _delay(on_miss: str = "hold", latency=lambda i, t: t) -> InputDelay:  # noqa: ANN001
    return InputDelay(latency, sim_dt_s=DT, period_s=PERIOD, on_miss=on_miss)


def test_latency_of_records_every_step_and_counts_only_latencies_above_the_period() -> None:
    delay = _delay(latency=lambda i, t: 2.0 * t + i * 1e-3)
    assert delay.latency_of(0, 0.002) == pytest.approx(0.004)
    assert delay.latency_of(6, 0.002) == pytest.approx(0.010)  # exactly the period: not a miss
    assert delay.latency_of(7, 0.002) == pytest.approx(0.011)
    assert delay.latencies_s == pytest.approx([0.004, 0.010, 0.011])
    assert delay.deadline_misses == 1 and delay.dropped == 0  # counting a miss drops nothing by itself


@pytest.mark.parametrize(("latency_s", "steps"), [(0.0, 0), (1e-12, 0), (0.0005, 1), (0.001, 1), (0.003, 3),
                                                  (0.0030001, 4), (0.0099, 10), (0.01, 10)])
def test_an_answer_acts_ceil_latency_over_dt_steps_after_its_tick(latency_s: float, steps: int) -> None:
    delay = _delay()
    verdict = delay.submit(100, 5, latency_s, "a")
    if steps == 0:
        assert verdict == "now" and delay.due(100) is None
        return
    assert verdict == "pending"
    assert delay.due(100 + steps - 1) is None  # not a step early
    assert delay.due(100 + steps) == "a"  # exactly at tick + ceil(L / dt)
    assert delay.due(100 + steps + 1) is None and delay.dropped == 0  # handed back once


def test_a_miss_under_hold_is_dropped_and_counted_but_late_keeps_it() -> None:
    hold, late = _delay("hold"), _delay("late")
    assert hold.submit(0, 0, 0.0101, "x") == "dropped" and hold.dropped == 1
    assert hold.due(1000) is None
    assert hold.submit(0, 1, PERIOD, "y") == "pending"  # at the period: in time
    assert late.submit(0, 0, 0.0101, "x") == "pending" and late.dropped == 0
    assert late.due(10) is None and late.due(11) == "x"


def test_of_several_due_answers_the_newest_acts_and_the_older_are_dropped() -> None:
    delay = _delay("late")
    assert delay.submit(0, 0, 0.025, "tick0") == "pending"  # due at 25
    assert delay.submit(10, 1, 0.012, "tick1") == "pending"  # due at 22
    assert delay.submit(20, 2, 0.001, "tick2") == "pending"  # due at 21
    assert delay.due(20) is None
    assert delay.due(21) == "tick2"
    assert delay.due(22) is None and delay.dropped == 1  # tick1 is older than tick2: stale
    assert delay.due(25) is None and delay.dropped == 2
    both = _delay("late")
    both.submit(0, 3, 0.005, "old")
    both.submit(1, 4, 0.004, "new")  # both due at step 5
    assert both.due(5) == "new" and both.dropped == 1


def test_an_answer_applied_at_once_or_a_fallback_makes_older_pending_answers_stale() -> None:
    delay = _delay("late")
    delay.submit(0, 0, 0.02, "late")  # due at 20
    assert delay.submit(10, 1, 0.0, "now") == "now"
    assert delay.due(20) is None and delay.dropped == 1
    fallback = _delay("late")
    fallback.submit(0, 0, 0.02, "late")
    fallback.applied_now(1)  # the previous plan's next input was applied at tick 1
    assert fallback.due(20) is None and fallback.dropped == 1
    fallback.applied_now(0)  # never moves back
    fallback.submit(30, 2, 0.002, "next")
    assert fallback.due(32) == "next"
    same_tick = _delay("late")
    same_tick.applied_now(4)
    same_tick.submit(40, 4, 0.002, "ok")  # the tick's own answer is not stale
    assert same_tick.due(42) == "ok"


def test_on_miss_is_checked() -> None:
    assert ON_MISS == ("hold", "late")
    with pytest.raises(ValueError, match="on_miss must be one of"):
        _delay("skip")
