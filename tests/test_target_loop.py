"""Processor in the loop (closed-loop --latency target:...), the min-clock search and its refusals.

The latency text and the search logic are checked without an emulator (the search on a fake
simulation); one short beam walk runs with DAQP's Cortex-M4F float32 build in the loop, twice: the
robot gets the firmware's float32 answers, each step's latency is its counted cycles at the clock,
and two runs give identical latencies (the counts are exact, so the whole run repeats).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qpbench_husky.cli import main as cli_main
from qpbench_husky.closedloop import experiment
from qpbench_husky.closedloop.experiment import RunConfig, run_config
from qpbench_husky.closedloop.target_latency import parse_clock, parse_target_latency
from target_support import MISSING_TOOLS, PROBLEMS, needs_daqp, needs_tools


def test_the_latency_text_names_build_clock_and_estimate() -> None:
    m4 = parse_target_latency("target:cortex-m4f@168MHz")
    assert (m4.target, m4.precision, m4.clock_hz, m4.cpi) == ("cortex-m4f", "float32", 168e6, "high")  # its FPU's
    assert m4.text == "target:cortex-m4f-float32@168MHz:cpi=high" and m4.replay_path == "target:cortex-m4f-float32"
    m7 = parse_target_latency("target:cortex-m7")  # the part's clock, the FPU's double precision
    assert (m7.precision, m7.clock_hz, m7.replay_path) == ("float64", 480e6, "target:cortex-m7")
    soft = parse_target_latency("target:cortex-m4f-float64@1.5GHz:cpi=low")
    assert (soft.precision, soft.clock_hz, soft.cpi) == ("float64", 1.5e9, "low")
    assert parse_target_latency(soft.text) == soft and parse_clock("84000kHz", "x") == 84e6


@pytest.mark.parametrize("latency, message", [
    ("target:cortex-m9@168MHz", "unknown target 'cortex-m9'"),
    ("target:cortex-m4f@0MHz", "is outside 1MHz to 10GHz"),
    ("target:cortex-m4f@nanMHz", "must be a number and a unit"),
    ("target:cortex-m4f@-168MHz", "must be a number and a unit"),
    ("target:cortex-m4f@168GHz", "is outside 1MHz to 10GHz"),
    ("target:cortex-m4f@168", "must be a number and a unit"),
    ("target:cortex-m4f@168MHz:cpi=mid", "is not cpi=low or cpi=high"),
    ("target:nucleo-h743zi", "is a board, not emulated here"),
])
def test_bad_target_latencies_are_one_line_exit_2_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                  latency: str, message: str) -> None:
    out = tmp_path / "r.parquet"
    with pytest.raises(SystemExit) as code:
        cli_main.main(["closed-loop", "--solvers", "daqp", "--latency", latency, "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())  # nothing created


@pytest.mark.parametrize("argv, message", [
    (["--solvers", "quadprog", "--latency", "target:cortex-m4f"], "solver 'quadprog' has no target build"),
    (["--solvers", "osqp", "--thrust", "off", "--latency", "target:cortex-m4f"], "needs thrust on"),
    (["--solvers", "daqp", "--min-clock"], "--min-clock: the search varies the clock of a target"),
    (["--solvers", "daqp", "--max-slowdown", "--latency", "target:cortex-m4f"], "its search is --min-clock"),
    (["--solvers", "daqp", "--slowdown", "4", "--latency", "target:cortex-m4f"], "change the clock instead"),
])
def test_target_runs_that_cannot_act_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture, argv: list[str],
                                                 message: str) -> None:
    if MISSING_TOOLS and "no target build" not in message and "--min-clock" not in argv:
        pytest.skip(f"without the toolchain ({', '.join(MISSING_TOOLS)}) its absence is named first")
    with pytest.raises(SystemExit) as code:
        cli_main.main(["closed-loop", *argv, "--out", str(tmp_path / "r.parquet"), "--no-progress"])
    err = capsys.readouterr().err
    assert code.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_a_missing_toolchain_is_one_line_with_the_install_command(tmp_path: Path) -> None:
    code = "from qpbench_husky.cli.main import console_main; console_main()"
    env = {**os.environ, "PATH": str(Path(sys.executable).parent)}  # no cross compiler, no QEMU
    proc = subprocess.run([sys.executable, "-c", code, "closed-loop", "--solvers", "daqp", "--latency",
                           "target:cortex-m4f@168MHz", "--out", str(tmp_path / "r.parquet"), "--no-progress"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2 and "apt-get install -y" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r.parquet").exists()


class _Result:
    def __init__(self, survived: bool, missed_all: bool) -> None:
        self.summary = {"survived": survived, "deadline_misses": 10 if missed_all else 0}
        self.trace = {"controller/t_s": [0.0] * 10}


def _fake(monkeypatch: pytest.MonkeyPatch, survives, calls: list, missed_all=lambda hz: False) -> None:  # noqa: ANN001
    def simulate(config, reference, log_dir=None, **changes):  # noqa: ANN001, ANN003, ANN202
        hz = parse_target_latency(changes["latency"]).clock_hz
        calls.append(hz)
        return _Result(survives(hz), missed_all(hz)), experiment.StepMetrics(False)

    monkeypatch.setattr(experiment, "_simulate", simulate)
    monkeypatch.setattr(experiment, "metrics_row", lambda result, metrics: {"survived": result.summary["survived"],
                                                                            "error": None})


def test_min_clock_brackets_then_bisects_to_five_percent(monkeypatch: pytest.MonkeyPatch) -> None:
    config = RunConfig(solver="daqp", scenario="beam", experiment="min_clock", latency=parse_target_latency(
        "target:cortex-m4f@168MHz").text)
    calls: list = []
    _fake(monkeypatch, lambda hz: hz >= 61.3e6, calls)
    out = experiment.min_clock_row(config, experiment._simulate, experiment.metrics_row,
                                   experiment.every_deadline_missed)
    assert 61.3e6 <= out["min_clock_hz"] <= 61.3e6 * 1.05 and out["survived"] is True
    assert calls[:3] == [168e6, 42e6, 84e6] and len(calls) <= 9
    calls.clear()
    _fake(monkeypatch, lambda hz: hz >= 1e9, calls)  # falls at the part's clock: steps up
    out = experiment.min_clock_row(config, experiment._simulate, experiment.metrics_row,
                                   experiment.every_deadline_missed)
    assert 1e9 <= out["min_clock_hz"] <= 1.05e9 and calls[:2] == [168e6, 672e6]
    calls.clear()
    _fake(monkeypatch, lambda hz: False, calls)
    out = experiment.min_clock_row(config, experiment._simulate, experiment.metrics_row,
                                   experiment.every_deadline_missed)
    assert out["min_clock_hz"] is None and "falls at every clock tried, up to 10GHz" in out["error"]


def test_min_clock_is_not_measurable_where_the_walk_needs_no_answer(monkeypatch: pytest.MonkeyPatch) -> None:
    config = RunConfig(solver="daqp", scenario="beam", experiment="min_clock",
                       latency="target:cortex-m4f-float32@168MHz:cpi=high")
    calls: list = []
    _fake(monkeypatch, lambda hz: True, calls, missed_all=lambda hz: hz < 20e6)  # survives with every answer late
    out = experiment.min_clock_row(config, experiment._simulate, experiment.metrics_row,
                                   experiment.every_deadline_missed)
    assert out["min_clock_hz"] is None and out["error"].startswith("not measurable: the robot survived at")
    assert min(calls) < 20e6


@needs_tools
@needs_daqp
@pytest.mark.timeout(600)
def test_daqp_on_the_cortex_m4f_in_the_loop(target_cache: Path) -> None:
    from qpbench_husky.closedloop.processor import ProcessorInLoop
    from qpbench_husky.log.reader import open_dataset

    latency = parse_target_latency("target:cortex-m4f@168MHz")
    inst = next(iter(open_dataset(PROBLEMS / "beam-dense").iter_instances()))
    with ProcessorInLoop(latency, "daqp", "dense", 5, "default", 0.01) as pil:
        import qpsolvers

        sol = qpsolvers.solve_problem(inst.problem, pil.solver_name)
        assert sol.found and np.array_equal(sol.x, sol.x.astype(np.float32).astype(float))  # the float32 answer
        assert pil.latency_s(0, 123.0) == pil.latencies_s[0] > 0.0 and pil.instructions[0] > 1e5
    assert pil.solver_name not in qpsolvers.available_solvers  # unregistered after the run
    config = RunConfig(solver="daqp", scenario="beam", duration_s=0.4, latency=latency.text)
    config.check()
    rows = [run_config(config) for _ in range(2)]
    a, b = rows
    assert a["status"] == "ok" and a["latency_s"] == b["latency_s"]  # exact counts: the same run twice
    assert len(a["latency_s"]) == 40 and min(a["latency_s"]) > 1e-3
    assert a["deadline_misses"] == sum(v > 0.01 for v in a["latency_s"])
    assert a["solve_time_max_s"] == pytest.approx(max(a["latency_s"]))  # the target's time, not the emulation's
    assert a["target_name"] == "cortex-m4f" and a["target_precision"] == "float32" and a["target_cpi"] == "high"
    assert a["target_clock_hz"] == 168e6 and a["target_boots"] == 1
    assert 1e5 < a["target_instructions_median"] <= a["target_instructions_p99"] <= a["target_instructions_max"] < 1e7
    assert a["du0_max_n"] < 0.01  # float32 answers, against the float64 reference (N)
    slow = run_config(RunConfig(**{**config.__dict__, "latency": latency.at_clock(84e6).text}))
    assert slow["latency_s"][0] == pytest.approx(2 * a["latency_s"][0])  # the same first QP at half the clock
