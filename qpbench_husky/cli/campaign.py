"""``qpbench-husky campaign FILE.toml``: run a campaign definition (see ``runners/``) (layer: cli)."""

from __future__ import annotations

import json
from pathlib import Path

import click

__all__ = ["command"]


@click.command(name="campaign")
@click.argument("definition", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the simulation summaries and the picks as JSON.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bars on stderr.")
def command(definition: Path, as_json: bool, progress: bool) -> None:
    """Run the campaign in DEFINITION: simulate-and-log runs, a replay across solvers, a report.
    Rerunning resumes (complete logs are reused, finished replay cells skipped)."""
    from ..campaign import load_campaign, run_campaign
    from .demo import print_picks

    result = run_campaign(load_campaign(definition), progress=progress)
    if as_json:
        click.echo(json.dumps(result))
    else:
        print_picks(result["picks"], result["report"])
