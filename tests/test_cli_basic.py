"""The command line: simulate, solvers, demo, recording, and one-line errors for bad input."""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import qpsolvers

from qpbench_husky.cli import main as cli_main
from qpbench_husky.output import RECORD_NAME

REPO = Path(__file__).resolve().parent.parent


def _run(*args: str, cwd: Path = REPO, prelude: str = "") -> subprocess.CompletedProcess[str]:
    """The real console entry point (what the `qpbench-husky` executable runs) in a fresh process,
    after the Python code ``prelude``: exit codes, stdout and stderr as a user sees them."""
    # Buffered stdout and stderr, as on a user's machine (this one may set PYTHONUNBUFFERED).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    code = f"{prelude}\nfrom qpbench_husky.cli.main import console_main\nconsole_main()"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_simulate_json_prints_exactly_one_summary_object() -> None:
    proc = _run("simulate", "stand", "--duration", "0.3", "--seed", "4", "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1
    summary = json.loads(lines[0])
    assert summary["scenario"] == "stand" and summary["seed"] == 4 and summary["survived"] is True
    assert summary["t_end_s"] == pytest.approx(0.3) and summary["sim_steps"] == 300
    assert abs(summary["final_height_m"] - 0.28) < 0.02
    assert {"final_roll_rad", "final_pitch_rad", "timing_s", "real_time_factor"} <= set(summary)


def test_simulate_human_output_is_an_aligned_table() -> None:
    proc = _run("simulate", "stand", "--duration", "0.2", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    rows = {line.split("  ")[0].strip(): line for line in proc.stdout.splitlines()}
    assert {"final height", "final roll", "final pitch", "survived"} <= set(rows)
    value_columns = {len(line) - len(line[len(line.split("  ")[0]):].lstrip()) for line in proc.stdout.splitlines()}
    assert len(value_columns) == 1  # every value starts in the same column
    assert rows["survived"].endswith("True")


def test_solvers_lists_every_qpsolvers_solver_with_version_and_format(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as code:
        cli_main.main(["solvers", "--json"])
    assert code.value.code == 0
    everything = json.loads(capsys.readouterr().out)
    listed = [s for s in everything if s["installed"]]  # known-but-absent ones: test_solver_coverage.py
    assert [s["name"] for s in listed] == sorted(qpsolvers.available_solvers)
    by_name = {s["name"]: s for s in listed}
    assert by_name["quadprog"]["version"] == importlib.metadata.version("quadprog")
    assert by_name["quadprog"]["matrix_format"] == "dense"
    if "osqp" in by_name:
        assert by_name["osqp"]["sparse"] and by_name["osqp"]["version"] == importlib.metadata.version("osqp")
    for s in listed:
        assert s["dense"] == (s["name"] in qpsolvers.dense_solvers)
        assert s["sparse"] == (s["name"] in qpsolvers.sparse_solvers)
        assert s["version"], f"no version found for {s['name']}"
    with pytest.raises(SystemExit):
        cli_main.main(["solvers"])
    table = capsys.readouterr().out.splitlines()
    assert table[0].split() == ["solver", "package", "version", "matrices", "license"]
    assert len(table) == 1 + len(everything)


@pytest.mark.parametrize("args, needle", [
    (["simulate", "moonwalk"], "unknown scenario 'moonwalk'"),
    (["simulate", "stand", "--solver", "nosuchsolver"], "unknown solver 'nosuchsolver'"),
    (["simulate", "stand", "--duration", "-1"], "duration must be a positive"),
    (["simulate", "stand", "--record", "out.avi"], "must end in .gif or .mp4"),
    (["simulate", "stand", "--formulation", "banded"], "unknown formulation 'banded'"),
    (["simulate", "stand", "--horizon", "0"], "horizon must be an integer >= 1"),
    (["simulate", "stand", "--duration", "abc"], "abc"),
])
def test_bad_input_is_one_line_exit_2_no_traceback(args: list[str], needle: str) -> None:
    proc = _run(*args)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stdout == ""
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1, proc.stderr
    assert err[0].startswith("qpbench-husky: error:") and needle in err[0]
    assert "Traceback" not in proc.stderr


def test_unwritable_record_path_is_one_line_exit_2(tmp_path: Path) -> None:
    blocker = tmp_path / "plain-file"
    blocker.write_text("x")
    proc = _run("simulate", "stand", "--record", str(blocker / "run.gif"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "not a directory" in proc.stderr
    assert str(blocker / "run.gif") in proc.stderr


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_record_renders_frames_following_the_robot(tmp_path: Path, suffix: str,
                                                   capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / f"run{suffix}"
    with pytest.raises(SystemExit) as code:
        cli_main.main(["simulate", "stand", "--duration", "0.2", "--record", str(out), "--fps", "10",
                       "--json", "--no-progress"])
    assert code.value.code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["record_path"] == str(out) and summary["timing_s"]["record"] > 0
    frames = np.stack(list(iio.imiter(out))) if suffix == ".gif" else np.stack(
        list(iio.imiter(out, plugin="FFMPEG")))
    # 0.2 s at 10 fps: frames at t = 0, 0.1 and 0.2 s.
    assert frames.shape == (3, 240, 320, 3)
    centre = frames[:, 90:150, 120:200].astype(float)
    # The dark robot body sits in the middle of every frame (the camera follows the base).
    assert np.all(centre.reshape(3, -1, 3).mean(axis=2).min(axis=1) < 80)
    # no temporary file left behind; the output policy's record says the video is qpbench-husky's
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, RECORD_NAME])


def test_demo_logs_replays_reports_and_resumes(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "demo"
    with pytest.raises(SystemExit) as code:
        cli_main.main(["demo", "--quick", "--out", str(out), "--duration", "0.3", "--json", "--no-progress"])
    assert code.value.code == 0
    first = json.loads(capsys.readouterr().out)
    assert first["simulation"]["scenario"] == "beam" and first["simulation"]["survived"]
    assert (out / "report.md").exists() and (out / "report.html").exists() and (out / "replay.parquet").exists()
    pick = first["picks"]["default/cold"]
    assert pick is not None and pick["p99_s"] > 0
    if first["target_step_skipped"] is None:  # the toolchain is here: DAQP on the emulated Cortex-M4F in the loop
        assert [line for line in first["target_step"] if line.startswith(
            "on the target: daqp on cortex-m4f (float32) at 168 MHz in the loop, beam 0.3 s: survived")]
    else:
        assert "apt-get install -y" in first["target_step_skipped"] or "target fetch" in first["target_step_skipped"]
    # A second run reuses the complete log and the finished replay cells.
    with pytest.raises(SystemExit) as code:
        cli_main.main(["demo", "--quick", "--out", str(out), "--duration", "0.3", "--json", "--no-progress"])
    assert code.value.code == 0
    second = json.loads(capsys.readouterr().out)
    assert second["simulation"] is None and second["picks"] == first["picks"]


def test_the_executable_runs_atexit_handlers_and_flushes_what_they_print(tmp_path: Path) -> None:
    marker = tmp_path / "atexit-ran"
    # A handler's few bytes stay in stdout's buffer (click flushes its own echo): the exit must
    # flush them after running the handlers.
    prelude = (f"import atexit, pathlib, sys\natexit.register(pathlib.Path({str(marker)!r}).write_text, 'yes')\n"
               "atexit.register(lambda: sys.stdout.write('tail-from-atexit'))")
    proc = _run("solvers", "--json", prelude=prelude)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.endswith("tail-from-atexit")
    listed = json.loads(proc.stdout[:-len("tail-from-atexit")])
    assert {s["name"] for s in listed if s["installed"]} == set(qpsolvers.available_solvers)
    assert marker.read_text() == "yes"


def test_the_executable_waits_for_a_live_thread_before_it_exits(tmp_path: Path) -> None:
    # A non-daemon thread that writes only once the main thread is done: the normal exit (which
    # joins it) must run, not the fast one, which would end the process before the write.
    marker = tmp_path / "thread-finished"
    prelude = (f"import pathlib, threading, time\n"
               f"def write_when_main_ends():\n"
               f"    while threading.main_thread().is_alive():\n"
               f"        time.sleep(0.01)\n"
               f"    pathlib.Path({str(marker)!r}).write_text('yes')\n"
               f"threading.Thread(target=write_when_main_ends).start()")
    proc = _run("solvers", "--json", prelude=prelude)
    assert proc.returncode == 0, proc.stderr
    assert marker.read_text() == "yes"
