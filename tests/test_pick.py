"""The embedded solver pick's rules, on synthetic results (one rule broken at a time)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from qpbench_husky.cli import main as cli_main
from qpbench_husky.errors import InputError
from qpbench_husky.report.inputs import ResultsSet
from qpbench_husky.report.pick import PickRules, pick_configurations

N = 20


def replay_rows(solver: str, time_s: float, *, path: str = "qpsolvers", residual: float = 1e-10,
                du0: float = 1e-6, outcome: str = "solved", spike_s: float | None = None, **extra) -> list[dict]:
    rows = []
    for i in range(N):
        rows.append({"dataset": "d", "instance_id": f"i{i:03d}", "solver": solver, "path": path,
                     "profile": "default", "formulation": "dense", "mode": "cold", "outcome": outcome,
                     "timed": True, "runtime_median_s": spike_s if (spike_s and i == N - 1) else time_s,
                     "first_call_s": time_s, "primal_residual": residual, "dual_residual": residual,
                     "duality_gap": residual, "first_input_error_n": du0, **extra})
    return rows


def loop_row(solver: str, survived: bool, *, scenario: str = "push", thrust: bool = True, latency: str = "off",
             slowdown: float = 1.0) -> dict:
    return {"experiment": "run", "solver": solver, "profile": "default", "formulation": "dense", "horizon": 5,
            "mode": "cold",
            "scenario": scenario, "thrust": thrust, "seed": 0, "push_force_n": 15.0, "latency": latency,
            "slowdown": slowdown, "period_ms": 10.0, "on_miss": "hold", "status": "ok", "survived": survived,
            "t_fail_s": None if survived else 1.4, "fail_reason": None if survived else "|roll| 0.81 rad exceeds 0.8 rad",
            "error": None}


def results(replay: list[dict], loop: list[dict] | None = None) -> ResultsSet:
    return ResultsSet(replay=pd.DataFrame(replay), closed_loop=pd.DataFrame(loop or []))


def by_solver(entries: list[dict]) -> dict[str, dict]:
    return {e["solver"]: e for e in entries}


def test_a_solver_that_fails_only_in_the_closed_loop_is_out():
    res = results(replay_rows("daqp", 50e-6) + replay_rows("osqp", 40e-6),
                  [loop_row("daqp", True), loop_row("osqp", False)])
    entries = pick_configurations(res, PickRules())
    got = by_solver(entries)
    assert got["daqp"]["qualified"] and got["daqp"]["rank"] == 1
    assert not got["osqp"]["qualified"] and got["osqp"]["rank"] is None
    assert got["osqp"]["reasons_failed"] == [got["osqp"]["reason"]]  # timing and accuracy passed
    assert "fell in 1/1" in got["osqp"]["reason"] and "roll" in got["osqp"]["reason"]
    assert entries[0]["solver"] == "daqp"  # qualified first, although osqp is faster


def test_a_solver_that_fits_only_without_the_margin():
    res = results(replay_rows("proxqp", 1e-3, spike_s=9e-3))  # one 9 ms solve in a 10 ms period
    strict = pick_configurations(res, PickRules(margin=0.2))[0]
    assert not strict["qualified"] and "9,000 us > budget 8,000 us" in strict["reason"]
    loose = pick_configurations(res, PickRules(margin=0.0))[0]
    assert loose["qualified"] and "<= budget 10,000 us" in loose["reason"]


def test_slowdown_scales_the_measured_times():
    res = results(replay_rows("daqp", 1e-3))
    assert pick_configurations(res, PickRules(slowdown=7.9))[0]["qualified"]
    slow = pick_configurations(res, PickRules(slowdown=8.5))[0]
    assert not slow["qualified"] and "x slowdown 8.5 = 8,500 us" in slow["reason"]


def test_tolerance_first_input_and_failed_instances():
    res = results(replay_rows("a", 1e-4, residual=1e-5) + replay_rows("b", 1e-4, du0=3.0)
                  + replay_rows("c", 1e-4, outcome="failed"))
    got = by_solver(pick_configurations(res, PickRules(tolerance=1e-6)))
    assert "0/20 instances with residuals <= 1e-06" in got["a"]["reason"]
    assert by_solver(pick_configurations(res, PickRules(tolerance=1e-4)))["a"]["qualified"]
    assert "max |du0| 3 N > 1 N" in got["b"]["reason"]
    assert not got["c"]["qualified"] and "no solve time for 20/20" in got["c"]["reason"]


def test_ranking_is_time_margin_then_accuracy():
    res = results(replay_rows("slow", 2e-4) + replay_rows("fast_coarse", 1e-4, du0=0.5)
                  + replay_rows("fast_fine", 1e-4, du0=1e-3))
    order = [e["solver"] for e in pick_configurations(res, PickRules())]
    assert order == ["fast_fine", "fast_coarse", "slow"]


def test_closed_loop_cases_that_defeat_every_solver_count_for_none_and_emulated_latency_wins():
    both_fall = [loop_row("daqp", False, thrust=False), loop_row("osqp", False, thrust=False)]
    res = results(replay_rows("daqp", 5e-5) + replay_rows("osqp", 5e-5), both_fall + [loop_row("daqp", True)])
    got = by_solver(pick_configurations(res, PickRules()))
    assert got["daqp"]["qualified"] and "1 more where no solver kept it up" in got["daqp"]["reason"]
    assert (got["daqp"]["loop_runs"], got["daqp"]["loop_not_counted"]) == (1, 1)
    # Runs with latency emulated at the target's slowdown replace the latency-free ones.
    loop = [loop_row("daqp", True), loop_row("osqp", True), loop_row("daqp", True, latency="measured", slowdown=4.0),
            loop_row("osqp", False, latency="measured", slowdown=4.0)]
    res = results(replay_rows("daqp", 5e-5) + replay_rows("osqp", 5e-5), loop)
    assert by_solver(pick_configurations(res, PickRules(slowdown=1.0)))["osqp"]["qualified"]
    at4 = by_solver(pick_configurations(res, PickRules(slowdown=4.0)))
    assert at4["daqp"]["qualified"] and not at4["osqp"]["qualified"]
    assert "latency emulated at slowdown 4" in at4["osqp"]["reason"]


def test_license_and_dynamic_memory_filters_use_the_facts_table():
    res = results(replay_rows("quadprog", 5e-5) + replay_rows("daqp", 5e-5) + replay_rows("clarabel", 5e-5))
    lic = by_solver(pick_configurations(res, PickRules(license="permissive")))
    assert not lic["quadprog"]["qualified"] and "GPL-2.0-or-later is copyleft" in lic["quadprog"]["reason"]
    assert lic["daqp"]["qualified"] and lic["clarabel"]["qualified"]
    mem = by_solver(pick_configurations(res, PickRules(no_dynamic_memory=True)))
    assert "allocates memory after setup" in mem["quadprog"]["reason"]
    assert "not documented" in mem["clarabel"]["reason"] and mem["daqp"]["qualified"]


def test_codegen_ranks_generated_c_on_its_own_timings_or_refuses():
    plain = results(replay_rows("osqp", 5e-5))
    with pytest.raises(InputError, match="--codegen: the results hold no generated-C timings"):
        pick_configurations(plain, PickRules(codegen=True))
    rows = (replay_rows("osqp", 5e-5)
            + replay_rows("osqp", 9e-3, path="codegen", c_solve_time_s=2e-5, code_size_bytes=40_000,
                          data_size_bytes=8_000, allocates_after_setup=False)
            + replay_rows("daqp", 9e-3, path="codegen-float32", c_solve_time_s=1e-5, code_size_bytes=20_000,
                          data_size_bytes=4_000, allocates_after_setup=True))
    entries = pick_configurations(results(rows), PickRules(codegen=True, no_dynamic_memory=True))
    assert {e["path"] for e in entries} == {"codegen", "codegen-float32"}
    got = by_solver(entries)
    assert got["osqp"]["qualified"] and got["osqp"]["max_s"] == pytest.approx(2e-5)  # time inside C, not 9 ms
    assert got["osqp"]["code_size_bytes"] == 40_000
    assert "allocates memory after setup" in got["daqp"]["reason"]  # measured, overriding the facts table


def test_a_configuration_never_run_in_the_loop_is_untested_and_ranks_after_every_tested_one():
    res = results(replay_rows("fast", 1e-5) + replay_rows("slow", 5e-4), [loop_row("slow", True)])
    entries = pick_configurations(res, PickRules())
    assert [e["solver"] for e in entries] == ["slow", "fast"]  # although "fast" has the larger time margin
    fast = by_solver(entries)["fast"]
    assert fast["qualified"] and not fast["loop_tested"] and fast["rank"] == 2
    assert fast["reason"].endswith("untested in the loop (no closed-loop run of it)")
    assert not any("loop" in r for r in fast["reasons_passed"])  # the rule is not passed by default
    from qpbench_husky.cli.pick import format_verdicts

    assert format_verdicts(entries)[1].startswith("  2. UNTESTED fast qpsolvers")


def target_rows(solver: str, cycles_high: float, *, path: str = "target:cortex-m4f-float32", heap: int = 50_000,
                static: int = 6_000, flash: int = 60_000, allocates: bool = False) -> list[dict]:
    return replay_rows(solver, 0.01, path=path, target_cycles_high=cycles_high, target_cycles_low=cycles_high / 2,
                       target_clock_hz=168e6, target_static_ram_bytes=static, target_heap_peak_bytes=heap,
                       target_stack_peak_bytes=800, target_qp_data_bytes=53_440, target_flash_bytes=flash,
                       allocates_after_setup=allocates)


def pil_row(solver: str, survived: bool, clock_hz: float = 168e6, *, experiment: str = "run",
            min_clock_hz: float | None = None) -> dict:
    latency = f"target:cortex-m4f-float32@{clock_hz / 1e6:g}MHz:cpi=high"
    return {**loop_row(solver, survived, scenario="beam", latency=latency), "experiment": experiment,
            "target_name": "cortex-m4f", "target_precision": "float32", "target_cpi": "high",
            "target_clock_hz": clock_hz, "min_clock_hz": min_clock_hz}


def test_the_target_pick_judges_cycles_at_the_clock_memory_and_the_processor_in_the_loop():
    rows = (target_rows("daqp", 1.2e6) + target_rows("osqp", 1.0e6, heap=150_000)
            + target_rows("qoco", 1.1e6, allocates=True) + replay_rows("quadprog", 1e-4))
    loop = [pil_row("daqp", True), loop_row("qoco", True), pil_row("qoco", False, 200e6), pil_row("daqp", True, 200e6)]
    got = by_solver(pick_configurations(results(rows, loop), PickRules(target="cortex-m4f@168MHz")))
    assert set(got) == {"daqp", "osqp", "qoco"}  # the target's rows only
    daqp = got["daqp"]
    assert daqp["qualified"] and daqp["loop_tested"] and daqp["rank"] == 1
    assert "p99 7,143 us, max 7,143 us (high cycle estimate at 168MHz) <= budget 8,000 us" in daqp["reason"]
    assert "survived 1/1 processor-in-the-loop runs at 168MHz" in daqp["reason"]
    assert "RAM 110,240 B (static 6,000 + heap 50,000 + stack 800 + QP data 53,440) <= STM32F405RG's 196,608 B" \
        in daqp["reason"]
    assert "> STM32F405RG's 196,608 B" in got["osqp"]["reason"] and not got["osqp"]["qualified"]
    # a desktop run says nothing about the C build; a fall at a faster clock does
    assert "fell in a processor-in-the-loop run at 200MHz, faster than the target" in got["qoco"]["reason"]
    slower = by_solver(pick_configurations(results(rows, loop), PickRules(target="cortex-m4f@140MHz")))
    assert "> budget 8,000 us" in slower["daqp"]["reason"]  # 1.2 M cycles at 140 MHz: 8.6 ms
    mem = by_solver(pick_configurations(results(rows), PickRules(target="cortex-m4f@200MHz", no_dynamic_memory=True)))
    assert "allocates memory after setup" in mem["qoco"]["reason"]
    assert mem["daqp"]["qualified"] and not mem["daqp"]["loop_tested"] and "untested in the loop" in mem["daqp"]["reason"]
    searched = results(rows, [pil_row("daqp", True, 120e6, experiment="min_clock", min_clock_hz=120e6)])
    assert "min clock 120MHz" in by_solver(pick_configurations(searched, PickRules(target="cortex-m4f")))["daqp"]["reason"]
    low = by_solver(pick_configurations(searched, PickRules(target="cortex-m4f@100MHz", margin=0.0)))["daqp"]
    assert not low["qualified"] and "min clock 120MHz (beam walk, processor in the loop) > 100MHz" in low["reason"]


def test_the_target_pick_refuses_what_it_cannot_judge():
    host = results(replay_rows("daqp", 5e-5))
    with pytest.raises(InputError, match="the results hold no replay on that target"):
        pick_configurations(host, PickRules(target="cortex-m4f"))
    for kwargs, msg in (({"codegen": True}, "--target and --codegen"), ({"slowdown": 2.0}, "change the clock instead"),
                        ({}, "unknown target 'cortex-m9'")):
        with pytest.raises(InputError, match=msg):
            PickRules(target="cortex-m9" if not kwargs else "cortex-m4f", **kwargs)
    only_target = results(target_rows("daqp", 1e6))
    with pytest.raises(InputError, match="judge them on their target with --target"):
        pick_configurations(only_target, PickRules())
    mixed = by_solver(pick_configurations(results(target_rows("daqp", 1e6) + replay_rows("osqp", 5e-5)), PickRules()))
    assert set(mixed) == {"osqp"}  # the desktop pick leaves the target paths out


def test_bad_rules_are_input_errors():
    for kwargs, msg in (({"slowdown": 0}, "--slowdown"), ({"margin": 1.0}, "--margin"),
                        ({"period_ms": -1}, "--period-ms"), ({"tolerance": 0}, "--tolerance")):
        with pytest.raises(InputError, match=msg):
            PickRules(**kwargs)


def test_pick_command_prints_every_configuration_with_its_reason(tmp_path: Path, capsys: pytest.CaptureFixture):
    from qpbench_husky.bench.results import ResultsStore
    from report_support import write_closed_loop

    store = ResultsStore(tmp_path / "r.parquet")
    rows = replay_rows("daqp", 5e-5) + replay_rows("quadprog", 6e-5)
    store.append(rows, {"session_id": "t"})
    store.compact()
    loop = write_closed_loop(tmp_path / "cl.parquet", [loop_row("daqp", True), loop_row("quadprog", False)])
    with pytest.raises(SystemExit) as code:
        cli_main.main(["pick", str(tmp_path / "r.parquet"), str(loop), "--period-ms", "10", "--slowdown", "2"])
    assert code.value.code == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("target: 10 ms period, slowdown 2, margin 0.2 -> 8,000 us per solve; 1 of 2")
    assert out[1].startswith("  1. PASS daqp qpsolvers default dense cold: p99 50 us")
    assert out[2].startswith("  -. FAIL quadprog") and "fell in 1/1" in out[2]
    with pytest.raises(SystemExit) as code:
        cli_main.main(["pick", str(tmp_path / "r.parquet"), "--json"])
    data = json.loads(capsys.readouterr().out)
    assert [e["qualified"] for e in data["configurations"]] == [True, True] and data["rules"]["budget_s"] == 0.008


@pytest.mark.parametrize("argv, message", [
    (["pick"], "no results files given"),
    (["pick", "RESULTS", "--slowdown", "0"], "--slowdown must be a positive factor"),
    (["pick", "RESULTS", "--codegen"], "--codegen: the results hold no generated-C timings"),
    (["pick", "NOPE"], "no such results file"),
])
def test_pick_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture, argv, message):
    from qpbench_husky.bench.results import ResultsStore

    store = ResultsStore(tmp_path / "r.parquet")
    store.append(replay_rows("daqp", 5e-5), {"session_id": "t"})
    store.compact()
    argv = [a.replace("RESULTS", str(tmp_path / "r.parquet")).replace("NOPE", str(tmp_path / "x.parquet"))
            for a in argv]
    with pytest.raises(SystemExit) as code:
        cli_main.main(argv)
    assert code.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]


# -- what each verdict counts and says (mutation testing: scripts/mutation.py) ----------------------

def test_the_entry_counts_instances_and_says_when_it_was_not_in_the_loop():
    rows = replay_rows("daqp", 2e-5)
    for row in rows[:2]:
        row["outcome"] = "invalid-input"  # rejected before any solver: counts for no solver
    entry = pick_configurations(results(rows), PickRules())[0]
    assert (entry["n_instances"], entry["n_solved"], entry["n_invalid"]) == (N - 2, N - 2, 2)
    assert entry["qualified"] and "18/18 instances solved at profile default" in entry["reason"]
    assert (entry["loop_runs"], entry["loop_survived"], entry["loop_not_counted"]) == (0, 0, 0)
    assert not entry["loop_tested"] and entry["reasons_untested"] == ["untested in the loop (no closed-loop run of it)"]


def test_no_valid_instance_and_unanswered_instances():
    none_valid = pick_configurations(results(replay_rows("a", 2e-5, outcome="invalid-input")), PickRules())[0]
    assert not none_valid["qualified"] and none_valid["reasons_failed"][0] == "no valid replayed instance"
    assert none_valid["p99_s"] is None and none_valid["max_s"] is None and none_valid["time_margin_s"] is None
    one = pick_configurations(results(replay_rows("b", 2e-5)[:1]), PickRules())[0]
    assert one["qualified"] and one["n_instances"] == 1
    rows = replay_rows("c", 2e-5)
    for row in rows[:2]:
        row["outcome"] = "failed"  # no answer, so no solve time
    partly = pick_configurations(results(rows), PickRules())[0]
    assert not partly["qualified"] and "no solve time for 2/20 instances (no answer)" in partly["reason"]
    assert partly["p99_s"] == pytest.approx(2e-5) and partly["max_s"] == pytest.approx(2e-5)


def test_untimed_cells_use_their_first_call_and_times_print_with_their_precision():
    rows = replay_rows("a", 5e-6)
    for row in rows:
        row.update(timed=None, runtime_median_s=None, first_call_s=5e-6)  # an accuracy-only replay
    entry = pick_configurations(results(rows), PickRules())[0]
    assert entry["p99_s"] == pytest.approx(5e-6) and "p99 5.0 us, max 5.0 us" in entry["reason"]
    ten = pick_configurations(results(replay_rows("b", 10e-6)), PickRules())[0]
    assert "p99 10 us, max 10 us" in ten["reason"]


def _fall(solver: str, **changes) -> dict:
    return {**loop_row(solver, False), **changes}


def test_the_closed_loop_reason_names_the_run_that_fell():
    replay = replay_rows("daqp", 5e-5) + replay_rows("osqp", 5e-5)
    cases = [
        ({}, "push (thrust on, push 15 N, seed 0) at 1.40 s: |roll| 0.81 rad exceeds 0.8 rad"),
        ({"thrust": False}, "push (thrust off, push 15 N, seed 0) at 1.40 s"),
        ({"push_force_n": None, "scenario": "beam", "t_fail_s": None}, "beam (thrust on, seed 0): |roll|"),
        ({"status": "crashed", "error": "worker died", "survived": None}, "run crashed: worker died"),
        ({"status": "ok", "survived": None}, "fell in 1/1"),  # an unknown survival is not survival
    ]
    for changes, text in cases:
        survivor = {**loop_row("daqp", True), **{k: v for k, v in changes.items() if k in ("thrust", "push_force_n",
                                                                                             "scenario")}}
        got = by_solver(pick_configurations(results(replay, [survivor, _fall("osqp", **changes)]), PickRules()))
        assert not got["osqp"]["qualified"] and text in got["osqp"]["reason"], (changes, got["osqp"]["reason"])
        assert "fell in 1/1 closed-loop runs another solver survived" in got["osqp"]["reason"]
        assert (got["osqp"]["loop_runs"], got["osqp"]["loop_survived"]) == (1, 0)


def test_without_runs_at_the_target_slowdown_the_slower_cpus_do_not_count():
    replay = replay_rows("daqp", 5e-5) + replay_rows("osqp", 5e-5)
    base = [loop_row("daqp", True), loop_row("osqp", True)]
    # A fall at 8x says nothing about a 4x target; one at 2x does.
    at8 = base + [loop_row("daqp", True, latency="measured", slowdown=8.0),
                  loop_row("osqp", False, latency="measured", slowdown=8.0)]
    got = by_solver(pick_configurations(results(replay, at8), PickRules(slowdown=4.0)))
    assert got["osqp"]["qualified"] and got["osqp"]["loop_runs"] == 1  # only the latency-free run counts
    assert "survived 1/1 closed-loop runs" in got["osqp"]["reason"]
    at2 = base + [loop_row("daqp", True, latency="measured", slowdown=2.0),
                  loop_row("osqp", False, latency="measured", slowdown=2.0)]
    got = by_solver(pick_configurations(results(replay, at2), PickRules(slowdown=4.0)))
    assert not got["osqp"]["qualified"] and "fell in 1/2 closed-loop runs" in got["osqp"]["reason"]
    # A target faster than the measuring machine: the latency-free runs still count.
    fast = [loop_row("daqp", True), _fall("osqp")]
    got = by_solver(pick_configurations(results(replay, fast), PickRules(slowdown=0.5)))
    assert not got["osqp"]["qualified"] and got["daqp"]["qualified"]


def test_runs_no_solver_survived_are_marked():
    from qpbench_husky.report.pick import no_solver_survived

    loop = pd.DataFrame([loop_row("a", True), loop_row("b", False), loop_row("a", False, thrust=False),
                         loop_row("b", False, thrust=False), {**loop_row("a", False, scenario="beam"), "survived": None}])
    assert no_solver_survived(loop).tolist() == [False, False, True, True, True]


def test_dynamic_memory_of_a_solver_the_facts_do_not_know():
    got = pick_configurations(results(replay_rows("nosuch", 5e-5)), PickRules(no_dynamic_memory=True))[0]
    assert not got["qualified"] and "dynamic memory after setup not documented" in got["reason"]
    measured = replay_rows("quadprog", 5e-5, allocates_after_setup=False)  # measured, wins over the facts table
    assert pick_configurations(results(measured), PickRules(no_dynamic_memory=True))[0]["qualified"]


def test_the_rules_edges_are_inclusive():
    """Exactly the budget, exactly the tolerance, exactly 1 N: each passes; just over fails."""
    at = by_solver(pick_configurations(results(replay_rows("b", 8e-3) + replay_rows("c", 8.001e-3)), PickRules()))
    assert at["b"]["qualified"] and "8,000 us <= budget 8,000 us" in at["b"]["reason"]
    assert not at["c"]["qualified"] and "> budget" in at["c"]["reason"]
    tol = pick_configurations(results(replay_rows("d", 1e-4, residual=1e-6)), PickRules(tolerance=1e-6))[0]
    assert tol["qualified"] and "20/20 instances with residuals <= 1e-06" in tol["reason"]
    du0 = by_solver(pick_configurations(results(replay_rows("e", 1e-4, du0=1.0) + replay_rows("f", 1e-4, du0=1.01)),
                                        PickRules()))
    assert du0["e"]["qualified"] and "max |du0| 1 N <= 1 N" in du0["e"]["reason"]
    assert not du0["f"]["qualified"] and "max |du0| 1 N > 1 N" in du0["f"]["reason"]


def test_a_failed_accuracy_rule_disqualifies_and_the_entry_carries_its_figures():
    entry = pick_configurations(results(replay_rows("a", 2e-5, residual=1e-5)), PickRules(tolerance=1e-6))[0]
    assert not entry["qualified"] and entry["reasons_failed"] == ["0/20 instances with residuals <= 1e-06"]
    assert entry["residual_max"] == pytest.approx(1e-5) and entry["median_s"] == pytest.approx(2e-5)
    assert entry["budget_s"] == pytest.approx(8e-3) and entry["time_margin_s"] == pytest.approx(8e-3 - 2e-5)
    failed = pick_configurations(results(replay_rows("c", 1e-4, outcome="failed")), PickRules())[0]
    assert failed["max_s"] is None and failed["p99_s"] is None and failed["median_s"] is None


def test_unmeasured_first_inputs_and_unknown_licenses_fail_by_name():
    none = pick_configurations(results(replay_rows("a", 1e-4, du0=None)), PickRules())[0]
    assert none["reasons_failed"] == ["|du0| unmeasured (no reference solution)"]
    rows = replay_rows("b", 1e-4)
    rows[3]["first_input_error_n"] = None
    some = pick_configurations(results(rows), PickRules())[0]
    assert some["reasons_failed"] == ["|du0| unmeasured on some instances (no reference solution)"]
    lic = pick_configurations(results(replay_rows("nosuch", 1e-4)), PickRules(license="permissive"))[0]
    assert lic["reasons_failed"] == ["license unknown (not in the solver-facts table)"]
    measured = replay_rows("quadprog", 5e-5, allocates_after_setup=False)
    entry = pick_configurations(results(measured), PickRules(no_dynamic_memory=True))[0]
    assert "no dynamic memory after setup" in entry["reasons_passed"]


def test_ties_rank_by_residual_and_the_unqualified_follow_in_key_order():
    rows = (replay_rows("zeta", 1e-4, residual=1e-9) + replay_rows("alpha", 1e-4, residual=1e-7)
            + replay_rows("omega", 1e-4, du0=5.0) + replay_rows("beta", 1e-4, du0=5.0))
    order = [e["solver"] for e in pick_configurations(results(rows), PickRules())]
    assert order == ["zeta", "alpha", "beta", "omega"]
    rows = replay_rows("a", 1e-4)
    for row in rows:
        row["formulation"] = None
    assert pick_configurations(results(rows), PickRules())[0]["formulation"] == "unknown"


def test_runs_at_the_target_slowdown_replace_a_latency_free_fall():
    replay = replay_rows("daqp", 5e-5) + replay_rows("osqp", 5e-5)
    loop = [loop_row("daqp", True), _fall("osqp"), loop_row("daqp", True, latency="measured", slowdown=3.0),
            loop_row("osqp", True, latency="measured", slowdown=3.0)]
    got = by_solver(pick_configurations(results(replay, loop), PickRules(slowdown=3.0)))
    assert got["osqp"]["qualified"] and got["osqp"]["loop_runs"] == 1 and got["osqp"]["loop_not_counted"] == 0
    assert got["osqp"]["reasons_passed"][-1] == "survived 1/1 latency emulated at slowdown 3 runs"  # no "more where"


def test_rules_and_codegen_refusals_name_the_problem():
    with pytest.raises(InputError, match="--period-ms must be a positive number of milliseconds, got 0"):
        PickRules(period_ms=0)
    assert PickRules(period_ms=0.5).budget_s == pytest.approx(0.4e-3)
    with pytest.raises(InputError, match="--license accepts only 'permissive', got 'gpl'"):
        PickRules(license="gpl")
    with pytest.raises(InputError, match="no replay results given: the pick needs replayed solve times"):
        pick_configurations(results([]), PickRules())
    no_c = replay_rows("osqp", 5e-5, path="codegen", c_solve_time_s=None)
    with pytest.raises(InputError, match="--codegen: the results hold no generated-C timings .*codegen or "
                                         "codegen-float32"):
        pick_configurations(results(no_c), PickRules(codegen=True))
    rows = replay_rows("osqp", 9e-3, path="codegen", c_solve_time_s=2e-5, code_size_bytes=40_000,
                       data_size_bytes=8_000)
    entry = pick_configurations(results(rows), PickRules(codegen=True))[0]
    assert (entry["code_size_bytes"], entry["data_size_bytes"]) == (40_000, 8_000)


def test_the_target_pick_credits_processor_in_the_loop_runs_to_their_own_horizon_only():
    """A build that survived in the loop at horizon 5 says nothing of the same build at horizon 3
    (a different controller): that configuration is untested in the loop."""
    rows = [{**r, "horizon": h} for h in (3, 5) for r in target_rows("daqp", 1.0e6)]
    loop = [{**pil_row("daqp", True), "horizon": 5}]
    got = {e["horizon"]: e for e in pick_configurations(results(rows, loop), PickRules(target="cortex-m4f@168MHz"))}
    assert got[5]["loop_tested"] and "survived 1/1 processor-in-the-loop runs at 168MHz" in got[5]["reason"]
    assert got[3]["qualified"] and not got[3]["loop_tested"] and "untested in the loop" in got[3]["reason"]
    assert (got[5]["rank"], got[3]["rank"]) == (1, 2)
