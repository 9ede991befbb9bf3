"""The embedded target path: the targets table and its checks, firmware built with the Debian cross
toolchains, run in QEMU with our counting plugin on a handful of logged beam QPs.

Checked: exact and repeatable instruction counts (two sessions, two replays, one and two workers),
the SysTick cross-check, our KKT check and |du0| on the answers, float32 builds free of
double-precision code (and a build that is not, flagged), footprint from the link map, instruction
budget and a dead emulator as ``timeout`` / ``crashed`` with the rest going on, the board build,
the log parser on the emulator's own output, and one-line errors for bad input.

Tests that need a tool skip, naming it, where it is missing (``.ci/run`` installs them); images are
built once per session into a temporary cache.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from qpbench_husky.bench.kkt import kkt_residuals
from qpbench_husky.bench.reference import reference_solution
from qpbench_husky.bench.warmstart import layout_from_meta
from qpbench_husky.errors import InputError
from qpbench_husky.log.reader import open_dataset
from qpbench_husky.target.table import CPI_KEYS, TARGETS_ENV, load_targets
from qpbench_husky.vocabulary import target_path_parts
from replay_support import run_cli
from target_support import MISSING_TOOLS, PROBLEMS, needs_daqp, needs_tools

_MISSING = MISSING_TOOLS


def _instances(n: int = 3, every: int = 29) -> list:
    return list(itertools.islice(open_dataset(PROBLEMS / "beam-dense").iter_instances(), 0, n * every, every))


def _image(solver: str, target: str, precision: str) -> tuple:
    from qpbench_husky.target.build import built_image

    t = load_targets()[target]
    return built_image(solver, t, precision), t


# ------------------------------------------------------------------------------------------- table
def test_shipped_targets_have_a_complete_cited_cycle_model() -> None:
    targets = load_targets()
    assert {"cortex-m7", "cortex-m4f", "cortex-a72", "nucleo-h743zi"} <= set(targets)
    for t in targets.values():
        assert set(t.cpi) == set(CPI_KEYS) and all(lo <= hi for lo, hi in t.cpi.values())
        assert len(t.cycle_source) > 80 and t.clock_hz > 0
    m4 = targets["cortex-m4f"]
    assert m4.fpu_precision == "float32" and m4.clock_hz == 168e6 and m4.ram_bytes == 192 * 1024
    assert m4.cpi["fp_mac_f32"] == (3, 3) and m4.cpi["fp_divsqrt_f32"] == (14, 14)
    assert "ASSUMPTIONS" in targets["cortex-m7"].cycle_source  # ARM publishes no M7 timings
    assert "NOT VERIFIED" in targets["cortex-a72"].cycle_source
    assert targets["cortex-m4f"].instructions_per_tick == 40.0
    # the model is the weighted sum of the mix
    assert m4.cycles({"alu": 10, "fp_mac_f32": 2, "multi_regs": 3, "branch": 1}) == (10 + 6 + 3 + 1, 10 + 6 + 3 + 4)


def test_a_user_target_extends_a_shipped_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    f = tmp_path / "mine.toml"
    f.write_text('[m4-slow]\nextends = "cortex-m4f"\nclock_hz = 84e6\npart = "STM32F401"\n')
    monkeypatch.setenv(TARGETS_ENV, str(f))
    t = load_targets()["m4-slow"]
    assert t.clock_hz == 84e6 and t.machine == "mps2-an386" and t.source == str(f)
    proc = run_cli("target", "list", "--targets", str(f), "--json")
    assert proc.returncode == 0 and "m4-slow" in {r["target"] for r in json.loads(proc.stdout)}


@pytest.mark.parametrize("text,message", [
    ('[x]\nextends = "cortex-m4f"\nclock_hz = 0\n', "clock_hz must be a positive number"),
    ('[x]\nextends = "cortex-m4f"\nclock_hz = nan\n', "clock_hz must be a positive number"),
    ('[x]\nextends = "cortex-m4f"\ncpi = {alu = [1, 1]}\n', "cpi.mul must be [low, high]"),
    ('[x]\nkind = "qemu-system"\n', "missing key 'platform'"),
    ('[x]\nextends = "nope"\n', "extends 'nope'"),
    ("[x\n", "not valid TOML"),
])
def test_a_malformed_targets_file_is_one_line_exit_2(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    _refused_in_one_line(f, message)


def test_a_targets_file_that_is_not_utf8_is_one_line_exit_2(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_bytes(b"\xff\xfe[x]\n")
    _refused_in_one_line(f, "not UTF-8 text")


def _refused_in_one_line(f: Path, message: str) -> None:
    proc = run_cli("target", "list", "--targets", str(f))
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and str(f) in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


@pytest.mark.parametrize("where,message", [
    ("dataset", "is an instance dataset; write outputs elsewhere"),
    ("device", "is not writable"),
])
def test_export_refuses_an_output_it_must_not_write_before_any_work(tmp_path: Path, where: str, message: str) -> None:
    dataset = tmp_path / "beam-dense"
    subprocess.run(["cp", "-r", str(PROBLEMS / "beam-dense"), str(dataset)], check=True)
    before = sorted(p.name for p in dataset.iterdir())
    out = dataset / "frames.bin" if where == "dataset" else Path("/proc/frames.bin")
    proc = run_cli("target", "export", str(dataset), "--target", "cortex-m4f", "--solver", "daqp", "--limit", "1",
                   "--out", str(out))
    assert proc.returncode == 2 and message in proc.stderr and str(out) in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert sorted(p.name for p in dataset.iterdir()) == before


@pytest.mark.parametrize("sidecar,message", [
    (None, "cannot read the frames' sidecar"),
    ("{}", "not a sidecar of `target export` (no solver, precision)"),
    ("[1, 2]", "not a sidecar of `target export`"),
])
def test_emulate_refuses_frames_without_their_sidecar_in_one_line(tmp_path: Path, sidecar: str | None,
                                                                  message: str) -> None:
    frames = tmp_path / "f.bin"
    frames.write_bytes(b"")
    if sidecar is not None:
        (tmp_path / "f.bin.json").write_text(sidecar)
    proc = run_cli("target", "emulate", str(frames), "--target", "cortex-m4f", "--log", str(tmp_path / "l.txt"))
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "l.txt").exists()


def test_target_path_names() -> None:
    assert target_path_parts("target:cortex-m7") == ("cortex-m7", "float64")
    assert target_path_parts("target:cortex-m4f-float32") == ("cortex-m4f", "float32")
    assert target_path_parts("codegen") is None


@pytest.mark.parametrize("path,message", [
    ("target:nope", "unknown target 'nope'"),
    ("target:nucleo-h743zi", "is a board"),
    ("target:", "not a target path"),
])
def test_bad_target_paths_are_refused_before_any_work(tmp_path: Path, path: str, message: str) -> None:
    proc = run_cli("replay", str(PROBLEMS / "beam-dense"), "--solvers", "daqp", "--paths", path,
                   "--out", str(tmp_path / "r.parquet"), "--no-progress")
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "r.parquet").exists()


def test_a_missing_toolchain_is_one_line_with_the_install_command(tmp_path: Path) -> None:
    code = "from qpbench_husky.cli.main import console_main; console_main()"
    env = {**os.environ, "PATH": str(Path(sys.executable).parent)}  # no cross compiler, no QEMU
    proc = subprocess.run([sys.executable, "-c", code, "replay", str(PROBLEMS / "beam-dense"), "--solvers", "daqp",
                           "--paths", "target:cortex-m4f-float32", "--out", str(tmp_path / "r.parquet"),
                           "--no-progress"], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "missing arm-none-eabi-gcc" in proc.stderr and "apt-get install -y gcc-arm-none-eabi" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    check = subprocess.run([sys.executable, "-c", code, "target", "check"], capture_output=True, text=True, env=env,
                           timeout=60)
    lines = check.stdout.splitlines()
    assert "qemu-system-arm: missing (qemu-system-arm not on PATH)" in lines
    assert lines[-1].startswith("install the tools with: apt-get install -y")


def test_target_check_lists_every_tool_as_json() -> None:
    proc = run_cli("target", "check", "--json")
    rows = json.loads(proc.stdout)
    assert {r["tool"] for r in rows} >= {"gcc", "arm-none-eabi-gcc", "newlib", "qemu-system-arm",
                                         "aarch64-linux-gnu-gcc", "qemu-aarch64"}
    assert all(isinstance(r["present"], bool) for r in rows)


# -------------------------------------------------------------------------------- on the emulator
@needs_tools
@needs_daqp
def test_counts_are_exact_repeatable_and_the_answers_pass_our_kkt_check(target_cache: Path) -> None:
    from qpbench_husky.target.session import EmulatorSession

    image, target = _image("daqp", "cortex-m4f", "float32")
    assert image.meta["double_precision_code"] == []  # pure single precision
    insts = _instances()
    runs = []
    for _ in range(2):
        with EmulatorSession(image, target) as session:
            runs.append([session.solve(i.problem, layout_from_meta(i.meta)) for i in insts])
    for a, b, inst in zip(runs[0], runs[1], insts):
        assert a.outcome is None and a.solved and a.status_text == "solved"
        assert a.instructions == b.instructions and a.mix == b.mix  # exact, instruction for instruction
        assert 1e5 < a.instructions < 1e7
        assert sum(a.mix[k] for k in a.mix if k != "multi_regs") == a.instructions
        assert abs(a.systick_instructions - a.instructions) <= 2 * 40  # SysTick under icount, one tick = 40
        assert a.mix["fp_mac_f32"] > 0.1 * a.instructions and a.mix["fp_mac_f64"] == 0
        assert a.cycles_low <= a.cycles_high and a.time_high_s == pytest.approx(a.cycles_high / 168e6)
        assert a.heap_peak_bytes > 10_000 and 100 < a.stack_peak_bytes < 16_384
        # the driver's phase mark: DAQP's set-up (the LDP of H and A) is most of the count
        assert 0.5 * a.instructions < a.setup_instructions < a.instructions and a.setup_cycles_high < a.cycles_high
        kkt = kkt_residuals(inst.problem, a.x, a.y, a.z, a.z_box)
        assert kkt.primal_residual < 1e-3 and kkt.dual_residual < 1e-3  # float32
        ref = reference_solution(inst.problem)
        index = np.asarray(inst.meta["first_input_index"])
        assert np.max(np.abs(a.x[index] - ref.x[index])) < 1e-2  # N


@needs_tools
@needs_daqp
def test_budget_and_a_dead_emulator_are_outcomes_and_the_session_goes_on(target_cache: Path) -> None:
    from qpbench_husky.target.session import EmulatorSession

    image, target = _image("daqp", "cortex-m4f", "float32")
    inst = _instances(1)[0]
    layout = layout_from_meta(inst.meta)
    with EmulatorSession(image, target, instruction_budget=1000) as session:
        reply = session.solve(inst.problem, layout)
        assert reply.outcome == "timeout" and "past the budget of 1,000" in reply.error
    slow, _ = _image("daqp", "cortex-m4f", "float64")  # software double: ~50 M instructions a QP
    with EmulatorSession(slow, target) as session:
        first = session.solve(inst.problem, layout)
        killer = threading.Timer(0.02, os.kill, (session.pid, signal.SIGKILL))  # dies while solving
        killer.start()
        dead = session.solve(inst.problem, layout)
        killer.join()
        assert dead.outcome == "crashed" and "QEMU exited" in dead.error
        again = session.solve(inst.problem, layout)
        assert again.outcome is None and again.solved and session.boots == 2
        assert again.instructions == first.instructions  # a fresh boot, the same count


@needs_tools
@needs_daqp
def test_float32_builds_are_checked_for_double_precision_code(target_cache: Path) -> None:
    osqp, _ = _image("osqp", "cortex-m4f", "float32")
    assert osqp.meta["double_precision_code"] == []
    # QOCO's float32 build keeps double code (its AMD ordering and utilities): the check finds it
    qoco, _ = _image("qoco", "cortex-m4f", "float32")
    found = qoco.meta["double_precision_code"]
    assert any(f.startswith("routine __aeabi_d") for f in found), found
    fp = osqp.meta["footprint"]
    assert fp["solver_code_bytes"] > 5_000 and fp["solver_static_ram_bytes"] > 50_000  # OSQP's static workspace
    assert fp["io_buffer_bytes"] == 1 << 20  # the frame buffer, reported apart


@needs_tools
@needs_daqp
@pytest.mark.timeout(900)
def test_replay_on_targets_gives_rows_like_every_path_and_identical_counts(target_cache: Path, tmp_path: Path) -> None:
    from qpbench_husky.bench.results import read_results

    paths = "target:cortex-m7,target:cortex-m4f-float32"
    runs = {}
    for name, workers in (("one", "1"), ("two", "2")):
        proc = run_cli("replay", str(PROBLEMS / "beam-dense"), str(PROBLEMS / "push-dense"), "--solvers", "daqp,osqp",
                       "--paths", paths, "--limit", "3", "--no-timing", "--workers", workers, "--out",
                       str(tmp_path / f"{name}.parquet"), "--no-progress", timeout_s=600)
        assert proc.returncode == 0, proc.stderr
        runs[name] = read_results(tmp_path / f"{name}.parquet")[0].set_index(
            ["dataset", "instance_id", "solver", "path"]).sort_index()
    a, b = runs["one"], runs["two"]
    assert len(a) == 2 * 3 * 2 * 2 and set(a["outcome"]) == {"solved"}
    assert list(a["target_instructions"]) == list(b["target_instructions"])  # exact, however split
    assert b["worker_pid"].nunique() == 2
    m7 = a.xs("target:cortex-m7", level="path")
    assert (m7["target_precision"] == "float64").all() and m7["target_double_routines"].isna().all()
    assert m7.xs("daqp", level="solver")["first_input_error_n"].max() < 1e-6
    m4 = a.xs("target:cortex-m4f-float32", level="path")
    assert (m4["target_double_routines"] == False).all()  # noqa: E712 - a column of bools
    assert (m4["target_clock_hz"] == 168e6).all() and (m4["target_cycles_high"] >= m4["target_cycles_low"]).all()
    osqp = m4.xs("osqp", level="solver")
    assert (osqp["allocates_after_setup"].dropna() == False).all() and osqp["target_heap_peak_bytes"].max() == 0  # noqa: E712
    mix = json.loads(m4["target_instruction_mix"].iloc[0])
    assert set(mix) == set(CPI_KEYS)
    summary = run_cli("target", "summary", str(tmp_path / "one.parquet"), "--json")
    facts = json.loads(summary.stdout)
    assert {(f["solver"], f["target"], f["precision"]) for f in facts} == {
        ("daqp", "cortex-m7", "float64"), ("daqp", "cortex-m4f", "float32"), ("osqp", "cortex-m7", "float64"),
        ("osqp", "cortex-m4f", "float32")}


@needs_tools
@needs_daqp
def test_a_user_target_with_a_tiny_budget_gives_timeout_rows_and_the_rest_goes_on(target_cache: Path,
                                                                                   tmp_path: Path) -> None:
    f = tmp_path / "tiny.toml"
    f.write_text('[tiny]\nextends = "cortex-m4f"\ninstruction_budget = 1000\n')
    env_file = os.environ.get(TARGETS_ENV)
    os.environ[TARGETS_ENV] = str(f)
    try:
        proc = run_cli("replay", str(PROBLEMS / "beam-dense"), "--solvers", "daqp", "--paths",
                       "target:tiny-float32,qpsolvers", "--limit", "2", "--no-timing", "--out",
                       str(tmp_path / "r.parquet"), "--no-progress", timeout_s=300)
    finally:
        if env_file is None:
            os.environ.pop(TARGETS_ENV, None)
        else:
            os.environ[TARGETS_ENV] = env_file
    assert proc.returncode == 0, proc.stderr
    from qpbench_husky.bench.results import read_results

    df = read_results(tmp_path / "r.parquet")[0]
    assert set(df[df.path == "target:tiny-float32"]["outcome"]) == {"timeout"}
    assert set(df[df.path == "qpsolvers"]["outcome"]) == {"solved"}


@needs_tools
@needs_daqp
@pytest.mark.timeout(900)
def test_the_board_build_compiles_and_the_log_parser_reads_the_emulators_output(target_cache: Path,
                                                                                tmp_path: Path) -> None:
    proc = run_cli("target", "build", "--target", "nucleo-h743zi", "--solver", "daqp", "--precision", "float32",
                   "--out", str(tmp_path / "fw"), "--json", timeout_s=300)
    assert proc.returncode == 0, proc.stderr
    facts = json.loads(proc.stdout)
    assert facts["double_precision_code"] == []
    nm = subprocess.run(["arm-none-eabi-nm", str(tmp_path / "fw" / "image.elf")], capture_output=True, text=True).stdout
    symbols = {ln.split()[2]: int(ln.split()[0], 16) for ln in nm.splitlines() if len(ln.split()) == 3}
    assert symbols["qpt_vectors"] == 0x08000000  # the part's flash
    meta = json.loads((tmp_path / "fw" / "image.json").read_text())
    assert "-DQPT_COUNTER_DWT" in meta["cflags"]
    # The emulator's own output in the board's format: export, run the frames file, import.
    frames = tmp_path / "qps.bin"
    assert run_cli("target", "export", str(PROBLEMS / "beam-dense"), "--target", "cortex-m7", "--solver", "daqp",
                   "--limit", "3", "--out", str(frames)).returncode == 0
    log = tmp_path / "board.log"
    run = run_cli("target", "emulate", str(frames), "--target", "cortex-m7", "--log", str(log), timeout_s=300)
    assert "status 0" in run.stdout, run.stderr
    lines = log.read_text().splitlines()
    assert lines[0] == "QPT1 hello solver=daqp real=8 counter=ticks" and len(lines) == 4
    log.write_text("openocd: semihosting enabled\n" + log.read_text())  # a debugger's own lines are skipped
    imported = run_cli("target", "import", str(log), "--frames", str(frames) + ".json", "--out",
                       str(tmp_path / "imp.parquet"), timeout_s=300)
    assert imported.returncode == 0, imported.stderr
    from qpbench_husky.bench.results import read_results

    df = read_results(tmp_path / "imp.parquet")[0]
    assert len(df) == 3 and set(df["outcome"]) == {"solved"} and set(df["path"]) == {"target:cortex-m7"}
    assert df["first_input_error_n"].max() < 1e-6 and df["target_systick_instructions"].min() > 1e5
    bad = tmp_path / "bad.log"
    bad.write_text(lines[0] + "\nQPT1 r seq=9 status=1\n")
    refused = run_cli("target", "import", str(bad), "--frames", str(frames) + ".json", "--out",
                      str(tmp_path / "bad.parquet"))
    assert refused.returncode == 2 and "seq 9 is not one of the 3 exported frames" in refused.stderr


@needs_tools
@needs_daqp
@pytest.mark.timeout(900)
def test_cortex_a72_user_mode_and_the_host_daqp_c_path(target_cache: Path, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from qpbench_husky.target.session import EmulatorSession

    image, target = _image("daqp", "cortex-a72", "float64")
    inst = _instances(1)[0]
    with EmulatorSession(image, target) as session:
        reply = session.solve(inst.problem, layout_from_meta(inst.meta))
    assert reply.solved and reply.systick_instructions is None and reply.mix["fp_mac_f64"] > 0
    assert reply.instructions > 1e5
    monkeypatch.setenv("QPBENCH_HUSKY_CODEGEN_CACHE", str(tmp_path / "codegen"))
    proc = run_cli("replay", str(PROBLEMS / "beam-dense"), "--solvers", "daqp", "--paths", "codegen-float32",
                   "--limit", "2", "--no-timing", "--out", str(tmp_path / "r.parquet"), "--no-progress", timeout_s=300)
    assert proc.returncode == 0, proc.stderr
    from qpbench_husky.bench.results import read_results

    df = read_results(tmp_path / "r.parquet")[0]
    assert set(df["outcome"]) == {"solved"} and df["code_size_bytes"].min() > 10_000


@needs_tools
@needs_daqp
def test_a_dask_scheduler_runs_target_cells(target_cache: Path, tmp_path: Path) -> None:
    import distributed  # a required dependency: missing, it fails the test

    from qpbench_husky.bench.plan import CampaignConfig
    from qpbench_husky.bench.replay import replay
    from qpbench_husky.bench.results import read_results

    config = CampaignConfig(solvers=("daqp",), paths=("target:cortex-m4f-float32",), timing=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        replay([PROBLEMS / "beam-dense"], config, tmp_path / "r.parquet", scheduler=cl.scheduler_address, limit=2)
    df = read_results(tmp_path / "r.parquet")[0]
    assert set(df["backend"]) == {"dask"} and set(df["outcome"]) == {"solved"}
    assert df["target_instructions"].min() > 1e5


@needs_tools
@pytest.mark.timeout(600)
def test_an_image_too_large_for_the_machine_is_named_and_the_run_prepares_the_rest(target_cache: Path) -> None:
    """OSQP's generated workspace at horizon 40 overflows the emulated Cortex-M7's RAM: the linker's
    verdict is a named ImageTooLargeError, kept in the cache so no cell builds that image again, and
    preparing a run skips that shape (its cells are failed
    rows) instead of stopping the run."""
    from types import SimpleNamespace

    from qpbench_husky.errors import ImageTooLargeError
    from qpbench_husky.target.build import built_image
    from qpbench_husky.target.paths import prepare
    from qpbench_husky.target.table import get_target

    with pytest.raises(ImageTooLargeError, match="does not fit the emulated machine's memory"):
        built_image("osqp", get_target("cortex-m7"), "float64", "dense", 40)
    (verdict,) = (target_cache / "images").glob("osqp-cortex-m7-float64-dense-N40-*.too-large")
    verdict.write_text(verdict.read_text() + " (kept)")  # the next call reads the kept verdict, builds nothing
    with pytest.raises(ImageTooLargeError, match=r"\(kept\)$"):
        built_image("osqp", get_target("cortex-m7"), "float64", "dense", 40)
    prepare("target:cortex-m7", SimpleNamespace(solvers=("osqp",)), [("dense", 40), ("dense", 5)])
    assert built_image("osqp", get_target("cortex-m7"), "float64", "dense", 5).elf.exists()


def test_a_solver_without_a_target_build_is_refused(tmp_path: Path) -> None:
    from qpbench_husky.target.build import check_build

    with pytest.raises(InputError, match="has no target build"):
        check_build("quadprog", "float64")
    if not _MISSING:  # without the tools the missing toolchain is named first
        proc = run_cli("replay", str(PROBLEMS / "beam-dense"), "--solvers", "quadprog", "--paths", "target:cortex-m7",
                       "--out", str(tmp_path / "r.parquet"), "--no-progress")
        assert proc.returncode == 2 and "none of the solvers (quadprog) has a target build" in proc.stderr
    build = run_cli("target", "build", "--target", "cortex-m7", "--solver", "quadprog")
    assert build.returncode == 2 and "'quadprog' has no target build" in build.stderr


def test_results_without_the_target_columns_read_them_as_null(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from qpbench_husky.bench.paths import TARGET_COLUMNS
    from qpbench_husky.bench.results import ResultsStore, read_results
    from qpbench_husky.target.facts import TARGET_FACT_COLUMNS, target_facts

    session = {"session_id": "s1"}
    store = ResultsStore(tmp_path / "r.parquet")
    store.append([{"dataset": "d", "instance_id": "i0", "solver": "daqp", "profile": "default", "mode": "cold",
                   "path": "qpsolvers", "outcome": "solved"}], session)
    store.compact(session)
    table = pq.read_table(tmp_path / "r.parquet")
    old = table.drop_columns(list(TARGET_COLUMNS)).replace_schema_metadata(table.schema.metadata)
    pq.write_table(old, tmp_path / "r.parquet")
    df, _ = read_results(tmp_path / "r.parquet")
    assert all(df[c].isna().all() for c in TARGET_COLUMNS)
    assert list(target_facts(df).columns) == list(TARGET_FACT_COLUMNS) and target_facts(df).empty
