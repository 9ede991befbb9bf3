"""Campaign definitions (runners/*.toml): parsing, errors, and a small campaign end to end."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from qpbench_husky.bench.results import read_results
from qpbench_husky.campaign import load_campaign, run_campaign
from qpbench_husky.cli import main as cli_main
from qpbench_husky.errors import InputError

RUNNERS = Path(__file__).resolve().parent.parent / "runners"


@pytest.mark.parametrize("path", sorted(RUNNERS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_campaigns_parse(path: Path) -> None:
    campaign = load_campaign(path)
    assert campaign.name and campaign.replay_out.suffix == ".parquet"
    assert campaign.simulate or campaign.datasets


@pytest.mark.parametrize("text, message", [
    ("name = ", "not valid TOML"),
    ("description = 'x'", "needs a name"),
    ("name = 'x'", "[replay] table"),
    ("name = 'x'\n[replay]\nout = 'r.parquet'\n[[simulate]]\nscenario = 'beam'", "needs a scenario and a log"),
    ("name = 'x'\n[replay]\nout = 'r.parquet'\n[[simulate]]\nscenario = 'beam'\nlog = 'l'\nspeed = 2",
     "unknown keys ['speed']"),
])
def test_bad_campaign_files_are_named_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_campaign(path)


def test_cli_reports_a_missing_campaign_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as code:
        cli_main.main(["campaign", str(tmp_path / "nope.toml")])
    assert code.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.toml" in err[0] and "Traceback" not in err[0]


def test_a_small_campaign_logs_replays_and_reports(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(
        "name = 'tiny'\n[[simulate]]\nscenario = 'trot'\nduration_s = 0.2\nlog = 'out/trot'\n"
        "[replay]\nsolvers = ['quadprog', 'daqp']\nout = 'out/r.parquet'\n")
    result = run_campaign(load_campaign(tmp_path / "c.toml"))
    assert result["simulations"][0]["survived"]
    assert len(re.findall(r"^\| quadprog +\|", Path(result["report"]).read_text(), re.MULTILINE)) == 1
    assert result["picks"]["default/cold"]["solver"] in ("quadprog", "daqp")
    first, _ = read_results(tmp_path / "out" / "r.parquet")
    again = run_campaign(load_campaign(tmp_path / "c.toml"))  # resumes: the log is reused
    assert again["simulations"] == [None] and again["picks"] == result["picks"]
    resumed, sessions = read_results(tmp_path / "out" / "r.parquet")
    assert len(resumed) == len(first) > 0 and len(sessions) == 2  # no cell replayed twice
    assert set(resumed["finished_unix_s"]) == set(first["finished_unix_s"])  # the same rows, untouched
    assert json.loads(json.dumps(again)) == again  # plain JSON types only, as --json prints it
