"""Point 8: campaigns with [[closed_loop]] sections beside (or instead of) the replay."""

from __future__ import annotations

from pathlib import Path

import pytest

from qpbench_husky.campaign import _closed_loop_grid, load_campaign, run_campaign
from qpbench_husky.closedloop.benchmark import Grid, expand
from qpbench_husky.closedloop.results import read_closed_loop_results
from qpbench_husky.errors import InputError
from qpbench_husky.solvers import available_solvers

RUNNERS = Path(__file__).resolve().parent.parent / "runners"


def test_the_shipped_closed_loop_campaign_covers_every_installed_solver() -> None:
    campaign = load_campaign(RUNNERS / "closed_loop.toml")
    assert campaign.replay_out is None and len(campaign.closed_loop) == 3
    solvers = {info.name for info in available_solvers()}
    configs = [c for s in campaign.closed_loop for c in expand(_closed_loop_grid(s, "t")[0])]
    runs = [c for c in configs if c.experiment == "run"]
    assert {c.solver for c in configs} == solvers
    # solvers x {dense, sparse} x (beam + push with and without thrust) x 3 seeds
    assert len(runs) == len(solvers) * 2 * 3 * 3
    assert {(c.scenario, c.thrust, c.push_force_n) for c in runs} == {("beam", True, None), ("push", True, 15.0),
                                                                      ("push", False, 15.0)}
    slow = [c for c in configs if c.experiment == "max_slowdown"]
    assert len(slow) == len(solvers) * 2 and all(c.latency == "measured" and c.scenario == "beam" for c in slow)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_bad_closed_loop_sections_are_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="needs an out path"):
        load_campaign(_write(tmp_path, 'name = "x"\n[[closed_loop]]\nsolvers = "all"\n'))
    with pytest.raises(InputError, match="unknown keys"):
        load_campaign(_write(tmp_path, 'name = "x"\n[[closed_loop]]\nout = "r.parquet"\nsolverz = "all"\n'))
    with pytest.raises(InputError, match="needs a \\[replay\\] table"):
        load_campaign(_write(tmp_path, 'name = "x"\n'))
    campaign = load_campaign(_write(tmp_path, 'name = "x"\n[[closed_loop]]\nout = "r.parquet"\nseeds = 0\n'))
    with pytest.raises(InputError, match="seeds must be"):
        run_campaign(campaign)


def test_a_campaign_runs_closed_loop_sections_and_writes_tables(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    path = _write(tmp_path, '''name = "tiny"
[[closed_loop]]
solvers = ["quadprog"]
scenarios = ["push"]
thrust = ["on", "off"]
push_force_n = 5.0
duration_s = 0.3
reference = false
out = "out/cl.parquet"
[report]
out = "out/report"
''')
    result = run_campaign(load_campaign(path))
    assert result["closed_loop"][0]["ok"] == 2
    # [report] out = DIR: the full report of every results file of the campaign
    assert Path(result["report"]) == Path("out/report/report.md")
    assert "Closed loop" in (tmp_path / "out" / "report" / "report.html").read_text()
    df, _ = read_closed_loop_results(tmp_path / "out" / "cl.parquet")
    assert sorted(df["thrust"]) == [False, True] and set(df["push_force_n"]) == {5.0}
    text = (tmp_path / "out" / "report" / "closed_loop.md").read_text()  # the closed-loop tables
    assert "| quadprog | default | dense | 5 | cold | off | 1/1 | 1/1 |" in text
    # rerunning resumes: nothing new to run
    assert run_campaign(load_campaign(path))["closed_loop"][0]["planned"] == 0


def test_a_profile_that_does_not_apply_to_a_solver_has_no_runs(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level("WARNING"):
        configs = expand(Grid(solvers=("ecos", "daqp"), profiles=("default", "mid_accuracy"), scenarios=("beam",)))
    assert sorted((c.solver, c.profile) for c in configs) == [
        ("daqp", "default"), ("daqp", "mid_accuracy"), ("ecos", "default")]
    assert "does not apply to ecos" in caplog.text


def test_a_section_of_searches_only_searches_the_push_scenarios_push() -> None:
    """runners/closed_loop_margins.toml and the demo's margin section name no scenario: their max-push
    search is the push scenario's; a grid whose only scenarios have no push is refused."""
    from qpbench_husky.errors import InputError

    configs = expand(Grid(solvers=("daqp",), scenarios=(), thrust=(True, False), max_push=True))
    assert sorted((c.experiment, c.scenario, c.thrust) for c in configs) == [
        ("max_push", "push", False), ("max_push", "push", True)]
    with pytest.raises(InputError, match="none of the scenarios beam has"):
        expand(Grid(solvers=("daqp",), scenarios=("beam",), max_push=True))


def test_the_committed_campaigns_expand(tmp_path: Path) -> None:
    """Every committed campaign's closed-loop sections pass the grid's checks (a check that refused a
    committed campaign would only show on the long run)."""
    from qpbench_husky.campaign import closed_loop_configs, demo_campaign, load_campaign

    root = Path(__file__).resolve().parent.parent
    campaigns = [load_campaign(path) for path in sorted((root / "runners").glob("*.toml"))]
    campaigns.append(demo_campaign(tmp_path / "demo"))
    for campaign in campaigns:
        assert all(closed_loop_configs(campaign)), campaign.name
