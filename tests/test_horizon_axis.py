"""The horizon as an axis: closed-loop grids and campaigns over horizons and formulations, the key
column and older results files, the block size in the instance log, and the replay's thinning."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from qpbench_husky.bench.sources import load_source
from qpbench_husky.campaign import load_campaign, parse_campaign, run_campaign
from qpbench_husky.closedloop.benchmark import Grid, expand
from qpbench_husky.closedloop.results import CLOSED_LOOP_SCHEMA, read_closed_loop_results
from qpbench_husky.errors import InputError
from qpbench_husky.log.reader import open_dataset
from report_support import closed_loop_row

ROOT = Path(__file__).resolve().parent.parent
FAST = ("--scenarios", "trot", "--duration", "0.3", "--no-progress")


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    entry = "from qpbench_husky.cli.main import console_main; console_main()"
    return subprocess.run([sys.executable, "-c", entry, *args], capture_output=True, text=True, timeout=600,
                          cwd=cwd or ROOT)


def test_closed_loop_runs_every_formulation_at_every_horizon_and_logs_the_block_size(tmp_path: Path) -> None:
    out, logs = tmp_path / "r.parquet", tmp_path / "logs"
    proc = _cli("closed-loop", "--solvers", "daqp", "--formulations", "dense,partial:2", "--horizons", "5,8", *FAST,
                "--out", str(out), "--log", str(logs), "--json", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)["rows"]
    assert sorted((r["formulation"], r["horizon"]) for r in rows) == [("dense", 5), ("dense", 8), ("partial:2", 5),
                                                                      ("partial:2", 8)]
    assert all(r["survived"] and r["qp_failures"] == 0 for r in rows)
    names = sorted(p.name for p in logs.iterdir())
    assert "run_trot_daqp_default_dense_cold_nothrust_seed0" not in names  # thrust is on by default
    assert "run_trot_daqp_default_partial2_h8_cold_thrust_seed0" in names
    assert "run_trot_daqp_default_dense_cold_thrust_seed0" in names  # the paper's horizon: names as before
    inst = next(iter(open_dataset(logs / "run_trot_daqp_default_partial2_h8_cold_thrust_seed0").iter_instances()))
    assert inst.meta["formulation"] == "partial:2" and inst.meta["horizon"] == 8 and inst.meta["block_size"] == 2
    assert inst.problem.A.shape[0] == 12 * 4  # four blocks of two steps: four kept states
    table = pq.read_table(next((logs / "run_trot_daqp_default_dense_cold_thrust_seed0").glob("chunk-*.parquet")))
    assert set(table.column("block_size").to_pylist()) == {5}
    # resumed: every (formulation, horizon) is a key of its own
    again = _cli("closed-loop", "--solvers", "daqp", "--formulations", "dense,partial:2", "--horizons", "5,8", *FAST,
                 "--out", str(out), "--json")
    assert json.loads(again.stdout)["summary"]["skipped"] == 4


@pytest.mark.parametrize("args, message", [
    (("--horizons", "0"), "--horizons: a horizon is an integer number of MPC steps from 1 to 100, got 0"),
    (("--horizons", "five"), "--horizons: a horizon is an integer"),
    (("--horizons", ","), "--horizons: no horizon given"),
    (("--formulations", "partial:6", "--horizons", "5,10"), "formulation at horizon 5: 'partial:6'"),
    (("--formulations", "partial:two"), "block size B of partial:B must be an integer"),
])
def test_bad_horizons_and_block_sizes_are_one_line(tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    proc = _cli("closed-loop", "--solvers", "daqp", *FAST, *args, "--out", str(tmp_path / "r.parquet"))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "r.parquet").exists()


def test_simulate_takes_partial_condensing_and_refuses_a_block_above_the_horizon() -> None:
    proc = _cli("simulate", "trot", "--duration", "0.3", "--formulation", "partial:3", "--horizon", "7",
                "--solver", "daqp", "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.splitlines()[0])
    assert summary["formulation"] == "partial:3" and summary["horizon"] == 7 and summary["survived"]
    proc = _cli("simulate", "trot", "--formulation", "partial:8", "--horizon", "7")
    assert proc.returncode == 2 and "from 1 to the horizon 7" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_results_written_before_the_horizon_column_read_as_horizon_5(tmp_path: Path) -> None:
    """Every closed-loop run before the horizon was an axis ran the paper's 5 steps: an older file
    (no horizon column) reads with horizon 5, and a rerun of its grid finds its rows done."""
    row = closed_loop_row("trot", "daqp", duration_s=0.3)
    old_schema = pa.schema([f for f in CLOSED_LOOP_SCHEMA if f.name != "horizon"])
    table = pa.Table.from_pylist([{k: v for k, v in row.items() if k != "horizon"}], schema=old_schema)
    meta = {b"qpbench_husky.kind": b"closed-loop-results", b"qpbench_husky.schema_version": b"1",
            b"qpbench_husky.sessions": b"[]"}
    path = tmp_path / "old.parquet"
    pq.write_table(table.replace_schema_metadata(meta), path)
    df, _ = read_closed_loop_results(path)
    assert list(df["horizon"]) == [5]
    from qpbench_husky.closedloop.results import ClosedLoopStore

    config = expand(Grid(solvers=("daqp",), scenarios=("trot",), thrust=(True,), duration_s=0.3))[0]
    assert config.key() in ClosedLoopStore(path, writable=False).finished_keys()


def test_a_grid_runs_each_formulation_at_each_horizon() -> None:
    configs = expand(Grid(solvers=("daqp",), formulations=("dense", "partial:4"), horizons=(5, 10), seeds=2))
    assert sorted({(c.formulation, c.horizon) for c in configs}) == [("dense", 5), ("dense", 10), ("partial:4", 5),
                                                                     ("partial:4", 10)]
    assert len(configs) == 8 and all(c.run_options().horizon == c.horizon for c in configs)


CAMPAIGN = """name = "sweep"
[[simulate]]
scenario = "trot"
solver = "daqp"
formulations = ["dense", "partial:2"]
horizons = [5, 8]
duration_s = 0.3
log = "out/logs"
[replay]
solvers = ["daqp", "osqp"]
paths = ["qpsolvers", "native"]
prefer_native = true
every = 10
repeats = 2
timeout_s = 0.5
out = "out/replay.parquet"
[[closed_loop]]
solvers = ["daqp"]
horizons = [5, 8]
scenarios = ["trot"]
duration_s = 0.3
out = "out/loop.parquet"
[report]
out = "out/report"
"""


def test_campaign_sweeps_horizons_and_formulations(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    campaign = load_campaign(tmp_path / "c.toml")
    assert [s.log.name for s in campaign.simulate] == ["trot-dense-h5", "trot-partial2-h5", "trot-dense-h8",
                                                       "trot-partial2-h8"]
    assert campaign.replay_tuning == {"every": 10, "repeats": 2, "timeout_s": 0.5, "prefer_native": True}
    trial = load_campaign(tmp_path / "c.toml", horizons=(8,))
    assert [s.options["horizon"] for s in trial.simulate] == [8, 8]
    result = run_campaign(campaign)
    assert set(result["stage_wall_s"]) == {"simulate", "replay", "closed_loop", "report"}
    assert result["wall_s"] >= sum(result["stage_wall_s"].values()) - 1.0
    from qpbench_husky.bench.results import read_results

    replay, _ = read_results(tmp_path / "out" / "replay.parquet")
    # every 10th of 30 QPs per log; daqp and osqp have native paths: no qpsolvers cells
    assert replay.groupby("dataset")["instance_id"].nunique().tolist() == [3] * 4
    assert set(replay["path"]) == {"native"} and set(replay["horizon"]) == {5, 8}
    assert set(replay["block_size"]) == {2, 5, 8}
    loop, _ = read_closed_loop_results(tmp_path / "out" / "loop.parquet")
    assert sorted(loop["horizon"]) == [5, 8]
    text = (tmp_path / "out" / "report" / "report.md").read_text()
    assert "## Horizon and condensing" in text and "Fastest configuration at each horizon" in text
    proc = _cli("campaign", str(tmp_path / "c.toml"), "--horizons", "5", "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1].startswith("campaign sweep: ") and " s wall (simulate " in proc.stdout


@pytest.mark.parametrize("change, message", [
    (("horizons = [5, 8]", "horizons = [5, 8]\nhorizon = 5"), "give horizon or horizons, not both"),
    (("horizons = [5, 8]", "horizons = [5, 0]"), "a horizon is an integer number of MPC steps"),
    (("horizons = [5, 8]", "horizons = ['5']"), "horizons must be an integer or a list of integers"),
    (("prefer_native = true", "prefer_native = 1"), "prefer_native must be true or false"),
    (("every = 10", "every = 0"), "every must be >= 1"),
    (('paths = ["qpsolvers", "native"]', 'paths = ["native"]'), "prefer_native needs paths with both"),
])
def test_bad_sweep_keys_are_named(change: tuple[str, str], message: str) -> None:
    with pytest.raises(InputError, match=message):
        parse_campaign(CAMPAIGN.replace(*change, 1), "c.toml")


def test_horizons_override_needs_a_sweep() -> None:
    with pytest.raises(InputError, match="no \\[\\[simulate\\]\\] or \\[\\[closed_loop\\]\\] entry of this campaign "
                                         "sweeps horizons"):
        parse_campaign("name = 'x'\n[replay]\nout = 'r.parquet'\ndatasets = ['d']\n", "c.toml", horizons=(5,))


def test_replay_thins_a_dataset_and_older_logs_give_their_block_size() -> None:
    """Every k-th instance, the first included; the shipped datasets predate the block-size column,
    which their readers derive (H for dense, 1 for sparse)."""
    every = load_source(ROOT / "problems" / "beam-dense", every=7)
    whole = load_source(ROOT / "problems" / "beam-dense")
    assert [i.instance_id for i in every.instances] == [i.instance_id for i in whole.instances][::7]
    assert [i.instance_id for i in load_source(ROOT / "problems" / "beam-dense", limit=3, every=7).instances] == \
        [i.instance_id for i in every.instances][:3]
    for name, block in (("beam-dense", 5), ("beam-sparse", 1)):
        path = ROOT / "problems" / name
        assert "block_size" not in pq.read_schema(next(path.glob("chunk-*.parquet"))).names
        assert next(iter(open_dataset(path).iter_instances())).meta["block_size"] == block
