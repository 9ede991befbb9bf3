"""Timing machinery, settings profiles and the per-solver summary of the replay harness."""

from __future__ import annotations

import gc
import time
import warnings

import numpy as np
import pandas as pd
import pytest
import qpsolvers

from qpbench_husky.bench.kkt import kkt_residuals
from qpbench_husky.bench.profiles import PROFILES, not_applicable_reason, parse_profiles, solver_kwargs
from qpbench_husky.bench.summary import SGM_SHIFT_S, shifted_geometric_mean, summarize
from qpbench_husky.bench.timing import RepeatPolicy, gc_disabled, harness_overhead_s, time_call, timer_resolution_s
from qpbench_husky.errors import InputError


def test_repeats_policy_minimum_count_and_minimum_total() -> None:
    calls = []
    timing = time_call(lambda: calls.append(1), RepeatPolicy(min_repeats=7, min_total_s=0.0, max_repeats=50))
    assert len(timing.times_s) == 7 and len(calls) == 8  # one warm-up call, untimed
    # a >= 1 ms call with a 10 ms minimum total: repeats until the total is reached, then stops at
    # once (how many that takes depends on the machine's load, so only the rule is checked)
    timing = time_call(lambda: time.sleep(1e-3), RepeatPolicy(min_repeats=3, min_total_s=10e-3, max_repeats=100))
    assert 3 <= len(timing.times_s) <= 10 and min(timing.times_s) >= 1e-3
    assert sum(timing.times_s) >= 10e-3
    assert len(timing.times_s) == 3 or sum(timing.times_s[:-1]) < 10e-3  # stops as soon as reached
    assert timing.min_s <= timing.median_s
    # capped by max_repeats however fast the call is
    timing = time_call(lambda: None, RepeatPolicy(min_repeats=2, min_total_s=1.0, max_repeats=9))
    assert len(timing.times_s) == 9


def test_a_call_the_caller_already_made_counts_as_the_warm_up() -> None:
    calls: list[int] = []
    policy = RepeatPolicy(min_repeats=5, min_total_s=0.0, max_repeats=5, warmup=2)
    assert len(time_call(lambda: calls.append(1), policy, warmed_up=1).times_s) == 5
    assert len(calls) == 6  # one more untimed call, not two
    calls.clear()
    time_call(lambda: calls.append(1), policy, warmed_up=3)
    assert len(calls) == 5  # never a negative warm-up


def test_qpsolvers_cell_makes_one_untimed_call_before_its_repeats() -> None:
    """The worker's evaluated call is the warm-up of the qpsolvers path: a cell costs 1 + repeats
    solver calls (counted by wrapping qpsolvers.solve_problem in this process)."""
    from qpbench_husky.bench.protocol import SolveRequest
    from qpbench_husky.bench.worker_child import SOLVE_PATHS

    calls: list[int] = []
    real = qpsolvers.solve_problem

    def counting(problem: object, **kwargs: object) -> object:
        calls.append(1)
        return real(problem, **kwargs)

    problem = qpsolvers.Problem(np.eye(2), np.ones(2))
    policy = RepeatPolicy(min_repeats=5, min_total_s=0.0, max_repeats=5)
    req = SolveRequest(solver="quadprog", profile="default", path="qpsolvers", problem=problem, initvals=None,
                       kwargs={}, timing=True, policy=policy, chain="c", meta={})
    try:
        qpsolvers.solve_problem = counting
        reply = SOLVE_PATHS["qpsolvers"](req, {}, lambda _msg: None)
    finally:
        qpsolvers.solve_problem = real
    assert len(reply.times_s) == 5 and len(calls) == 6


def test_gc_is_off_while_timing_and_restored_after() -> None:
    seen = []
    assert gc.isenabled()
    time_call(lambda: seen.append(gc.isenabled()), RepeatPolicy(min_repeats=3, min_total_s=0.0, warmup=0))
    assert seen == [False, False, False]
    assert gc.isenabled()
    with pytest.raises(RuntimeError):
        with gc_disabled():
            raise RuntimeError("boom")
    assert gc.isenabled()


def test_timer_resolution_and_overhead_are_measured() -> None:
    # How small they are is a property of the machine, checked by scripts/bench_timer.py.
    res = timer_resolution_s(2000)
    assert res["min_step_s"] > 0 and res["declared_s"] > 0
    assert res["median_back_to_back_s"] >= 0
    assert harness_overhead_s(2000) >= 0


def test_shifted_geometric_mean() -> None:
    # (30 + 10) us * (150 + 10) us = (80 us)^2, so the shifted geometric mean is 80 - 10 = 70 us
    assert shifted_geometric_mean(np.array([30e-6, 150e-6])) == pytest.approx(70e-6, rel=1e-12)
    # (0 + 10) (30 + 10) (150 + 10) us^3 = (40 us)^3: 30 us
    assert shifted_geometric_mean(np.array([0.0, 30e-6, 150e-6])) == pytest.approx(30e-6, rel=1e-12)
    assert shifted_geometric_mean(np.full(4, 3e-6)) == pytest.approx(3e-6, rel=1e-9)
    # less sensitive to one outlier than the arithmetic mean
    assert shifted_geometric_mean(np.array([1e-5, 1e-5, 1e-5, 1e-2])) < np.mean([1e-5, 1e-5, 1e-5, 1e-2]) / 10
    assert SGM_SHIFT_S == 10e-6
    with pytest.raises(ValueError):
        shifted_geometric_mean(np.array([-1.0]))


def test_summary_statistics_over_per_instance_medians() -> None:
    medians = np.arange(1, 101) * 1e-6
    df = pd.DataFrame({"solver": "s", "profile": "default", "mode": "cold", "path": "qpsolvers",
                       "outcome": ["solved"] * 98 + ["crashed", "invalid-input"],
                       "timed": True, "runtime_median_s": medians, "first_call_s": medians,
                       "build_time_s": np.nan, "solve_time_s": np.nan, "setup_time_s": np.nan,
                       "primal_residual": 1e-9, "dual_residual": 1e-9, "duality_gap": 1e-9,
                       "cost_error": 0.0, "first_input_error_n": 0.5})
    (entry,) = summarize(df)
    assert entry["outcomes"]["solved"] == 98 and entry["outcomes"]["crashed"] == 1
    assert entry["success_rate"] == pytest.approx(98 / 99)  # invalid inputs are not the solver's fault
    rt = entry["runtime_s"]
    answered = medians[:98]
    assert rt["median"] == pytest.approx(np.median(answered))
    assert rt["p90"] == pytest.approx(np.quantile(answered, 0.9))
    assert rt["p99"] == pytest.approx(np.quantile(answered, 0.99))
    assert rt["max"] == pytest.approx(98e-6)
    assert rt["shifted_geometric_mean"] == pytest.approx(shifted_geometric_mean(answered))


def test_profiles_match_qpbenchmark_meaning() -> None:
    assert {name: p.tolerance for name, p in PROFILES.items()} == {
        "default": 1.0, "low_accuracy": 1e-3, "mid_accuracy": 1e-6, "high_accuracy": 1e-9}
    assert solver_kwargs("osqp", "default") == {}
    assert solver_kwargs("osqp", "mid_accuracy") == {"eps_abs": 1e-6, "eps_rel": 0.0}
    assert solver_kwargs("proxqp", "high_accuracy") == {
        "eps_abs": 1e-9, "eps_duality_gap_abs": 1e-9, "eps_rel": 0.0, "eps_duality_gap_rel": 0.0,
        "check_duality_gap": True}
    assert solver_kwargs("quadprog", "high_accuracy") == {}
    assert parse_profiles("default,high_accuracy") == ["default", "high_accuracy"]
    assert parse_profiles("all") == list(PROFILES)
    with pytest.raises(InputError, match="unknown profile 'fast'"):
        parse_profiles("default,fast")


def _box_qp() -> tuple[qpsolvers.Problem, np.ndarray]:
    # min 1/2 |x - c|^2 s.t. x <= u, sum(x) = 1 ... known solution by construction below
    c = np.array([0.3, 2.0, -1.0, 0.5])
    G = np.eye(4)
    h = np.array([1.0, 1.0, 1.0, 1.0])
    return qpsolvers.Problem(np.eye(4), -c, G, h), np.minimum(c, h)


def _one_step_ocp() -> tuple[qpsolvers.Problem, np.ndarray]:
    # HPIPM's OCP interface takes only QPs with stages: variables [x_1, u_0], dynamics x_1 - u_0 = 0,
    # min 1/2 (x_1^2 + u_0^2) - x_1 - u_0 with u_0 <= 0.5: the optimum x_1 = u_0 = 0.5
    problem = qpsolvers.Problem(np.eye(2), -np.ones(2), A=np.array([[1.0, -1.0]]), b=np.zeros(1),
                                lb=np.array([-np.inf, -10.0]), ub=np.array([np.inf, 0.5]))
    return problem, np.array([0.5, 0.5])


#: Solver and profile pairs that stop short of the profile's tolerance, with the error they reach:
#: HiGHS has no duality-gap setting and stops at a gap of ~2e-7 (|x - x*| ~1e-7) when asked for 1e-9.
_KNOWN_MISSES = {("highs", "high_accuracy"): 1e-6}


@pytest.mark.parametrize("solver", qpsolvers.available_solvers)
@pytest.mark.parametrize("profile", ["low_accuracy", "high_accuracy"])
def test_every_installed_solver_accepts_its_profile_settings(solver: str, profile: str) -> None:
    problem, x_star = _box_qp() if solver != "hpipm_ocp" else _one_step_ocp()
    if not_applicable_reason(solver, profile) is not None:  # never run (ECOS): test_solver_coverage.py
        with pytest.raises(InputError, match="does not apply"):
            solver_kwargs(solver, profile)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = qpsolvers.solve_problem(problem, solver, **solver_kwargs(solver, profile))
    assert sol.found
    report = kkt_residuals(problem, sol.x, sol.y, sol.z, sol.z_box)
    # The requested tolerance is what the solver aims at; its own residual norms and scaling differ
    # from our check's by less than a factor 10 (measured: every solver within 0.8 x tol of x* here).
    # P = I, so |x - x*| is the error the residuals allow, not smaller: a wrong answer fails.
    tol = PROFILES[profile].tolerance
    limit = _KNOWN_MISSES.get((solver, profile), 10.0 * tol)
    assert np.max(np.abs(sol.x - x_star)) < limit, (solver, profile, sol.x)
    assert report.primal_residual < limit


class _FakeClock:
    """A perf_counter that moves only when the timed function runs, by the durations given (s)."""

    def __init__(self, durations_s: list[float]) -> None:
        self.now, self.durations, self.calls = 0.0, durations_s, 0

    def __call__(self) -> float:
        return self.now

    def work(self) -> None:
        self.now += self.durations[self.calls % len(self.durations)]
        self.calls += 1


def test_adaptive_repeats_stop_once_the_median_is_known_to_2_percent(monkeypatch: pytest.MonkeyPatch) -> None:
    """ci_rel: a steady call stops at min_repeats with the interval within +-2 %; a call whose time
    alternates by a factor 2 never gets there and runs to max_repeats; max_total_s caps the repeats.
    On a fake clock, so the counts are exact on any machine load."""
    from qpbench_husky.bench import timing
    from qpbench_husky.bench.timing import median_ci_rel

    def timed(durations_s: list[float], policy: RepeatPolicy) -> tuple[int, float, int]:
        clock = _FakeClock(durations_s)
        monkeypatch.setattr(timing.time, "perf_counter", clock)
        result = time_call(clock.work, policy)
        monkeypatch.undo()
        return len(result.times_s), result.ci_rel, clock.calls

    n, ci, calls = timed([1e-3], RepeatPolicy(min_repeats=5, max_repeats=2000, ci_rel=0.02, max_total_s=10.0))
    assert (n, ci, calls) == (5, 0.0, 6)  # one warm-up call, then the five that settle it
    n, ci, _ = timed([1e-3, 2e-3], RepeatPolicy(min_repeats=5, max_repeats=40, ci_rel=0.02, max_total_s=1.0))
    assert n == 40 and ci > 0.02  # 40 calls are 60 ms, below the 1 s cap: the count cap ends it
    # Time cap: 1 + 2 + 1 + 2 ms reach 5 ms at the fourth call, long before the interval or 10,000 calls.
    n, _, _ = timed([1e-3, 2e-3], RepeatPolicy(min_repeats=2, max_repeats=10_000, ci_rel=0.02, max_total_s=5e-3,
                                              warmup=0))
    assert n == 4
    # Fixed rule (no ci_rel): calls until their total reaches min_total_s.
    n, _, _ = timed([1e-3], RepeatPolicy(min_repeats=2, max_repeats=100, min_total_s=7.5e-3, warmup=0))
    assert n == 8
    # The interval of 5 values spans min..max; of 100 values, ranks 39..60 (0-based).
    assert median_ci_rel([1.0, 1.0, 1.0, 1.0, 2.0]) == 0.5
    values = [float(v) for v in range(100)]
    assert median_ci_rel(values) == (60.0 - 39.0) / (2.0 * 49.5)
    with pytest.raises(ValueError):
        RepeatPolicy(ci_rel=0.0)
